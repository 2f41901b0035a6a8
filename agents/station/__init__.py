"""Communication-aware positioning around a fixed point (thesis §3.2, §3.4)."""
