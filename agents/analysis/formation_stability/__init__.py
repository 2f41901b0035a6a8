"""Stability analysis of Voronoi formation control (thesis §4.4.3–§4.4.4).

* The formations studied: ``x*`` of Theorem 4.4.2 (Fig. 4.11b), hexagonal patches
  (Fig. 4.13), the 29-agent formation of Fig. 4.14.
* The closed-loop map (4.12) written out with the vertex formula (4.13), as the thesis
  prints it and with its three misprints corrected — an independent closed form of
  :func:`commflock.agents.formation.control.formation_map` at ``x*``, differentiable by complex step.
* The Jacobian of the map at a formation, its eigenvalues, and how the unit-modulus
  eigenvectors relate to rigid motions (translations, rotation about the centroid).
* The one-step field of a perturbed centre agent (Fig. 4.12) and the single-agent
  perturbation a formation attenuates (Fig. 4.13), by simulation and bisection.

Positions are ``(N, 2)`` arrays in metres; the stacked state of §4.4.1 is
``x = [x_1, y_1, ..., x_N, y_N]``.

Findings (d = 1; see ``orchestrator/experiments/reproductions/formation.py``)
----------------------------------------------------------------
* ``x*`` is a fixed point of :func:`~commflock.agents.formation.control.formation_map`; near it the map
  equals (4.12) with three vertex triples corrected (as printed, agents 3, 4 and 9 would
  move at ``x*``).
* The Jacobian at ``x*`` has *three* unit eigenvalues, spanning exactly the translations
  in x and y and the rotation about the centroid (the thesis reports two, "rotations");
  every other eigenvalue has modulus at most 0.891.
* A displaced middle agent of the 19-agent patch is attenuated up to about ``d/√3``
  (0.575–0.5875 d, towards a Voronoi vertex) under the literal Algorithm 3, as in the
  thesis (0.57 d), and up to about ``d`` under the extended rule table; beyond that the
  patch settles into a distorted shape that keeps drifting although ``φ ≡ 1``.

Modules
-------
``formations``    the formations studied
``closed_form``   the map (4.12)-(4.13), printed and corrected
``jacobians``     Jacobians and eigenvalues modulo rigid motions
``field``         the centre agent's field (Fig. 4.12)
``perturbation``  perturbed formations run to rest (Fig. 4.13)
"""
