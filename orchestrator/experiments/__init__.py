"""Sweeps and the reproductions of the thesis's figures, with their report."""
