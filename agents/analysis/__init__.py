"""Offline analysis of the controllers: what no robot process imports."""
