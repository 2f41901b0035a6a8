"""Pictures of a run: render, plots, Foxglove export, the live watch."""
