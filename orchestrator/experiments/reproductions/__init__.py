"""Reproductions of the thesis's figures, one module per topic (see commflock.orchestrator.experiments.reproduce)."""
