"""One iteration of Voronoi flocking, Algorithm 2 of the thesis (§4.3.2), for bodies.

The step, for agent i at q with sensed neighbours N_i:

1. mirror all neighbours when q is not interior to their convex hull (lines 6–10);
2. safe region ``W = V_i ∩ L_i ∩ S_i`` (line 11), with the Voronoi cell ``V_i`` of
   eq. (4.1), the line-of-sight set ``L_i`` and the open sensing disc ``S_i`` of radius
   ``R_max / 2`` (an inscribed regular polygon);
3. weighted centroid ``c(W)`` of eq. (4.3), ``φ = exp(-k_φ NF)``;
4. the waypoint ``q'`` closest to ``c(W)`` subject to (4.5)–(4.9), or ``q' = q``.

Bodies. The thesis's agents are points. Here every agent is a disc of radius
``body_radius`` and keeps ``margin`` spare, ``δ = body_radius + margin``. Constraints
(4.6)–(4.8) use the *shrunk* safe region ``W_δ``: the Voronoi half-planes, world box and
sensing disc moved inwards by δ (Minkowski erosion, exact for half-planes and discs),
intersected with the line-of-sight set of the obstacles grown by δ. A waypoint in
``W_δ`` is at least δ from every cell boundary, so two agents that sense each other end
at least 2δ apart, and the straight path to it keeps the body δ clear of obstacles
(the visibility is computed in configuration space, which also covers the swept disc).
Agents that do not sense each other are farther than R_max apart and each moves less
than ``R_max/2 - δ``. The centroid is taken over the unshrunk W, as in the thesis.

Modules
-------
``params``    parameters, the safe region W and what a step returns
``polygons``  polygon helpers of the reference (shapely) step
``search``    the fall-back search of the constrained waypoint
``region``    the safe region (4.3)
``centroid``  the weighted centroid (4.2)
``waypoint``  the step itself, :func:`~commflock.agents.flocking.step.waypoint.flocking_step`, and yielding

The compiled kernels are in :mod:`commflock.agents.flocking.kernels`; an offline simulation
of a whole flock is :func:`commflock.agents.analysis.flocking_sim.simulate_flocking`.
"""
