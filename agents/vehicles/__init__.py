"""Vehicle models, the two-level architecture and its low-level controllers (thesis §4.2.4, §4.5)."""
