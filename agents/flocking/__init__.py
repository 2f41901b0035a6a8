"""Voronoi flocking towards a goal among obstacles (thesis §4.3, Algorithm 2) and its deadlock yielding."""
