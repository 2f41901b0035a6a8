"""Communication-aware tracking of a moving reference with a data buffer (thesis §3.3)."""
