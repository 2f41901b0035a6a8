"""Low-level controllers of the two-level architecture (thesis Fig. 4.4, §4.5.2, Fig. 4.18).

The high level hands each agent a waypoint and a safe region ``W`` (a shapely Polygon)
every planning period; the low level, called every control tick, drives the platform's
reference point to the waypoint (final heading free) while the **whole footprint stays in
W**. Every candidate motion is checked by sweeping the footprint along the predicted path
(:func:`commflock.agents.vehicles.models.footprint.swept_violation`), and a per-tick guard re-checks the motion of the
coming tick; when no motion is safe the vehicle stops (for the dynamic car: brakes as hard
as it can, steering along the safest brake path).

Controllers, chosen by the vehicle type
---------------------------------------
Holonomic disc
    Straight towards the waypoint at bounded speed; the tick's step is shortened to the
    last sample whose swept disc is inside W.
Unicycle (differential drive)
    Turn on the spot towards the waypoint, then drive along the arc through it (a straight
    line up to the heading tolerance), shortened as for the holonomic disc.
Kinematic and dynamic cars (§4.5.2)
    The shortest paths with bounded curvature are made of minimum-radius arcs and straight
    segments (Dubins), so the primary path turns towards the waypoint at ``r_min`` at a
    slow speed (``turn_speed``) and then drives straight at full speed; on the straight
    the car steers along the single arc through the waypoint, which closes the loop on
    pose errors. When the waypoint is inside the minimum turning circle or that path would
    leave W, the controller searches, cheapest first (time, plus ``gear_penalty`` per
    change between forward and reverse), among

    * the same turn-then-straight leg in reverse, or turning the other way;
    * one or two prefix moves (forward or reverse; left, straight or right, up to a
      quarter turn) followed by such a leg -- e.g. reversing with opposite steer until
      the waypoint is reachable (Fig. 4.18 c), or a three-point turn;
    * Dubins turn-straight-turn paths ending at the waypoint with a heading at which the
      footprint fits there (needed when W is tight around the waypoint);
    * a multi-point turn: alternate forward and reverse moves at opposite full steer,
      each as long as W allows, until one of the above closes;

    and commits to the first whose swept footprint stays in W (the sweeps of many
    candidates are checked at once, coarse samples first, by
    :class:`commflock.agents.vehicles.models.footprint.FootprintCheck`: the decisions are those of sweeping every
    sample of each candidate in turn, at a small fraction of the cost). While committed, it
    switches as soon as a direct leg from the current pose becomes feasible and cheaper
    ("reverse until the waypoint is reachable, then go"). If nothing reaches the waypoint,
    it follows the feasible part of the candidate ending closest to it, and stops
    (``mode = "blocked"``) when no progress is possible, holding until a new waypoint or
    W arrives. The dynamic car (acceleration input) follows the same geometric path (the
    path of a car with instantaneous steering depends only on the distance driven) with a
    speed profile bounded by ``a_max``: it brakes at ``brake_ratio * a_max`` to stop at
    every change of gear and at the waypoint, and its guard requires that after the
    coming tick a full brake at ``a_max`` along some constant steering still keeps the
    footprint in W.

Modes (:data:`~commflock.agents.vehicles.lowlevel.state.MODES`): ``idle`` (nothing planned yet), ``drive`` (on the closing
turn-then-straight leg), ``maneuver`` (committed moves first), ``approach`` (the waypoint
cannot be reached: getting closer), ``arrived``, ``blocked`` (stopped; the disc robots
re-evaluate every tick, the cars hold until a new waypoint or W).

The controller is pure: :func:`~commflock.agents.vehicles.lowlevel.controller.lowlevel_step` maps
``(state, pose, waypoint, W, dt)`` to ``(state, command)`` with a frozen
:class:`~commflock.agents.vehicles.lowlevel.state.ControllerState`, so a replay re-runs it exactly;
:class:`~commflock.agents.vehicles.lowlevel.controller.LowLevelController` wraps it with ``plan`` / ``act``.

Modules
-------
``state``       tuning (``LowLevelParams``), path pieces, the frozen controller state
``stopping``    brake length, lag clearance and stop run-on (also what the claims grow by)
``paths``       geometry of car paths: turn-then-straight legs, arcs, sampled poses, cost
``checks``      footprint checks of planned motion: plan margins, batched swept checks
``discs``       the holonomic disc's and the unicycle's controllers
``planning``    the cars' candidate paths and the choice among them
``guard``       the cars' per-tick guard and brake
``execution``   the cars' tick: following, switching, the speed profile
``controller``  ``lowlevel_step`` and ``LowLevelController``; an example of use
"""
