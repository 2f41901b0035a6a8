"""Group antenna diversity (thesis §3.2.4): a lattice whose best-connected member carries the traffic."""
