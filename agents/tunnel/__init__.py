"""Robots as mobile relays (thesis Fig. 1.6): static sensor nodes, most-delivering routing, relay placement."""
