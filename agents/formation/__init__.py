"""Voronoi formation control steered by a weight function (thesis §4.4, Algorithm 3)."""
