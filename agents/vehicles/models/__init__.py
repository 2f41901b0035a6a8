"""Vehicle models as pure integrators, with their footprints (thesis eq. 3.1, 4.16, §4.5.2).

Four platforms are modelled, each a frozen dataclass with a pure
``step(state, command, dt) -> state``:

=================  ==================  ===============================================
model              command             kinematics
=================  ==================  ===============================================
:class:`~commflock.agents.vehicles.models.bodies.Holonomic`     ``(vx, vy)``    world-frame velocity, |v| <= v_max, heading kept
:class:`~commflock.agents.vehicles.models.bodies.Unicycle`      ``(v, omega)``  eq. (3.1), differential drive
:class:`~commflock.agents.vehicles.models.bodies.KinematicCar`  ``(v, delta)``  eq. (4.16), ``theta' = v tan(delta) / L``
:class:`~commflock.agents.vehicles.models.bodies.DynamicCar`    ``(a, delta)``  eq. (4.16) with ``v' = a`` (§4.5.2), |v| <= v_max
=================  ==================  ===============================================

A command is held constant over a tick, so every step is exact: with constant curvature
the reference point moves on a circular arc (or a straight line) whose shape depends only
on the signed distance driven, also while the dynamic car accelerates.

Reference point and footprint
-----------------------------
The pose ``(x, y, theta)`` of a disc robot is its centre. The pose of a car is the
**midpoint of its rear axle**, the point whose velocity eq. (4.16) describes; its
rectangular footprint spans ``[-rear_overhang, length - rear_overhang]`` along the
heading and ``[-width/2, width/2]`` across it. Disc footprints are returned as regular
polygons *circumscribing* the disc, so a polygon test is conservative.

Swept checks
------------
:func:`~commflock.agents.vehicles.models.footprint.swept_violation` checks that the footprint stays inside a safe region *between*
sampled poses too: between two poses joined by a constant-curvature arc no footprint
point travels farther than the bound of :func:`~commflock.agents.vehicles.models.footprint.point_travel`, so every point of the swept
set lies within half that distance of the footprint at one of the two ends. Inflating
each sampled footprint by that half distance therefore covers the swept set
(:func:`~commflock.agents.vehicles.models.footprint.swept_inflation`).

Many footprints of a car against one region are checked by :class:`~commflock.agents.vehicles.models.footprint.FootprintCheck` in
closed form (a support function against W's convex hull, a separating-axis test
against the walls of W's pockets and holes) instead of one shapely polygon each; it
answers exactly as shapely does, deferring to shapely the footprints within about
``tol`` of W's boundary.

Modules
-------
``poses``      pose, body velocity, ground drift, the arc of a constant-curvature move
``bodies``     the four platforms and their footprints
``footprint``  footprints against a safe region: swept checks, margins, the batched check
"""
