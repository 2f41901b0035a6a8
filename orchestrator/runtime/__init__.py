"""A run while it goes on: launching, supervision, faults, the recorder, live runs."""
