"""Geometry an agent computes from what it senses: Voronoi cells, centroids, visibility, the navigation function."""
