"""Reproduction of Fig. 4.18: representative trajectories of the low-level car controller.

Three scenarios with the dynamic car of §4.5.2 (acceleration input, bounded speed):
(a) room to turn: minimum-radius turn at a slow speed, then straight ahead faster;
(b) a safe region W (dashed) that the direct turn would leave, so the car manoeuvres
inside it; (c) a waypoint inside the minimum turning circle, so the car reverses before
driving ahead. Each run is simulated with :func:`commflock.agents.vehicles.lowlevel.controller.lowlevel_step` and the
exact model :meth:`commflock.agents.vehicles.models.bodies.DynamicCar.step`; the footprint's margin to W's
boundary is measured at every physics sub-step.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon, box

from commflock.agents.vehicles.lowlevel.controller import lowlevel_step
from commflock.agents.vehicles.lowlevel.paths import sample_path, turn_then_straight
from commflock.agents.vehicles.lowlevel.state import LowLevelParams, Segment, initial_state
from commflock.agents.vehicles.models.bodies import DynamicCar
from commflock.agents.vehicles.models.footprint import footprint_margin, swept_violation
from commflock.agents.vehicles.models.poses import PoseState
from commflock.orchestrator.experiments.verdict import bound
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register, save_figure

__all__ = ["CAR", "SCENARIOS", "simulate", "direct_turn", "run"]

#: A small car-like robot: 2 m x 1 m, wheelbase 1.4 m, r_min ~ 2.05 m, 1 m/s, 0.5 m/s^2.
CAR = DynamicCar(length=2.0, width=1.0, wheelbase=1.4, delta_max=0.6, v_max=1.0, a_max=0.5)

#: name -> (start pose, waypoint, safe region W, caption)
SCENARIOS: dict[str, tuple[PoseState, tuple[float, float], Polygon, str]] = {
    "a": (PoseState(0.0, 0.0, 0.0), (3.0, 6.0), box(-4.0, -4.0, 8.0, 9.0),
          "a: room to turn"),
    "b": (PoseState(0.0, 0.0, 0.0), (-2.0, 3.5), box(-4.0, -1.5, 2.3, 5.0),
          "b: W (dashed) must not be passed"),
    "c": (PoseState(0.0, 0.0, 0.0), (1.0, 1.2), box(-4.0, -3.0, 5.0, 4.0),
          "c: waypoint too close: reverse, then ahead"),
}

DT = 0.05          # control tick, s
SUBSTEPS = 5       # physics sub-steps per tick for the margin check
HORIZON = 60.0     # s


def simulate(start: PoseState, waypoint: tuple[float, float], region: Polygon,
             params: LowLevelParams | None = None) -> dict:
    """Drive ``CAR`` from ``start`` to ``waypoint`` inside ``region``.

    Returns
    -------
    dict
        ``poses`` (list of PoseState at every sub-step), ``commands``, ``time`` (s),
        ``path_length`` (m), ``reversed`` (bool), ``min_margin`` (m), ``final_error`` (m),
        ``mode`` (the controller's final mode), ``max_abs_accel`` (m/s^2).
    """
    state = initial_state(CAR, params)
    pose = start
    poses = [pose]
    commands = []
    margin = footprint_margin(CAR.footprint(pose), region)
    length = 0.0
    t = 0.0
    while t < HORIZON:
        state, cmd = lowlevel_step(state, pose, waypoint, region, DT)
        commands.append(cmd)
        for _ in range(SUBSTEPS):
            nxt = CAR.step(pose, cmd, DT / SUBSTEPS)
            length += math.hypot(nxt.x - pose.x, nxt.y - pose.y)
            pose = nxt
            poses.append(pose)
            margin = min(margin, footprint_margin(CAR.footprint(pose), region))
        t += DT
        if state.mode in ("arrived", "blocked") and abs(pose.speed) < 1e-9 and not state.retry:
            break
    return {
        "poses": poses,
        "commands": commands,
        "time": t,
        "path_length": length,
        "reversed": any(p.speed < -1e-6 for p in poses),
        "min_margin": margin,
        "final_error": math.hypot(pose.x - waypoint[0], pose.y - waypoint[1]),
        "mode": state.mode,
        "max_abs_accel": max(abs(c[0]) for c in commands) if commands else 0.0,
    }


def direct_turn(start: PoseState, waypoint, region: Polygon) -> dict:
    """Whether the plain forward turn (towards the waypoint's side) then straight is possible.

    Returns ``inside_turning_circle``: the waypoint lies inside the minimum turning circle
    on its side ("too close"), and ``direct_turn_stays_in_W``: that turn-then-straight
    path exists and keeps the swept footprint in W.
    """
    pose = start.as_array()
    dx, dy = waypoint[0] - start.x, waypoint[1] - start.y
    side = 1 if -math.sin(start.theta) * dx + math.cos(start.theta) * dy >= 0.0 else -1
    leg = turn_then_straight(pose, waypoint, CAR.r_min, +1, side)
    if leg is None:
        return {"inside_turning_circle": True, "direct_turn_stays_in_W": False}
    segs = [Segment(+1, side / CAR.r_min, leg[0]), Segment(+1, 0.0, leg[1])]
    poses, _, _ = sample_path(CAR, pose, segs, 0.01)
    return {"inside_turning_circle": False,
            "direct_turn_stays_in_W": swept_violation(CAR, poses, region) is None}


def _draw(ax, name: str, run: dict, start: PoseState, waypoint, region: Polygon, caption: str) -> None:
    xs, ys = region.exterior.xy
    ax.plot(xs, ys, "k--", lw=1.0, label="safe region W" if name == "a" else None)
    poses = run["poses"]
    ax.plot([p.x for p in poses], [p.y for p in poses], "-", color="tab:blue", lw=1.2)
    every = max(1, int(round(1.0 / (DT / SUBSTEPS))))   # a footprint every second
    for k in range(0, len(poses), every):
        fx, fy = CAR.footprint(poses[k]).exterior.xy
        ax.plot(fx, fy, "-", color="tab:gray", lw=0.6, alpha=0.8)
    fx, fy = CAR.footprint(poses[-1]).exterior.xy
    ax.plot(fx, fy, "-", color="tab:blue", lw=1.0)
    h = 0.45
    tri = np.array([[h, 0.0], [-0.6 * h, 0.5 * h], [-0.6 * h, -0.5 * h], [h, 0.0]])
    c, s = math.cos(start.theta), math.sin(start.theta)
    ax.fill(start.x + c * tri[:, 0] - s * tri[:, 1], start.y + s * tri[:, 0] + c * tri[:, 1],
            color="k")
    ax.plot([waypoint[0]], [waypoint[1]], "x", color="tab:red", ms=10, mew=2)
    ax.set_title(caption, fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


@register(
    "fig4.18",
    title="Three representative trajectories of the low-level car controller",
    thesis=("Fig. 4.18, §4.5.2: from any pose the car turns towards the waypoint at minimum radius and then "
            "drives straight; when the safe region is too tight or the waypoint too close "
            "it manoeuvres (parallel parking / reversing) without leaving the safe region."),
)
def run(out_dir: Path) -> ReproductionResult:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13.5, 4.6))
    figures: dict[str, object] = {
        "car": {"length_m": CAR.length, "width_m": CAR.width, "wheelbase_m": CAR.wheelbase,
                "r_min_m": round(CAR.r_min, 4), "v_max_m_s": CAR.v_max, "a_max_m_s2": CAR.a_max,
                "dt_s": DT},
    }
    rows = []
    for ax, (name, (start, waypoint, region, caption)) in zip(axes, SCENARIOS.items()):
        res = simulate(start, waypoint, region)
        _draw(ax, name, res, start, waypoint, region, caption)
        figures[name] = {
            **direct_turn(start, waypoint, region),
            "path_length_m": round(res["path_length"], 3),
            "time_s": round(res["time"], 2),
            "reversed": bool(res["reversed"]),
            "min_margin_m": round(res["min_margin"], 4),
            "final_error_m": round(res["final_error"], 4),
            "mode": res["mode"],
            "max_abs_accel_m_s2": round(res["max_abs_accel"], 4),
        }
        for i, p in enumerate(res["poses"][::SUBSTEPS]):
            rows.append([name, round(i * DT, 3), round(p.x, 4), round(p.y, 4), round(p.theta, 4),
                         round(p.speed, 4)])
    save_figure(fig, out_dir, "fig4.18")
    margins = [figures[k]["min_margin_m"] for k in "abc"]
    parts = [
        bound("a: turn then straight, no reversing (reversed)", int(figures["a"]["reversed"]), at_most=0),
        bound("b: the direct turn would leave the region (stays in W)",
              int(figures["b"]["direct_turn_stays_in_W"]), at_most=0),
        bound("b: region too tight, manoeuvres (reversed)", int(figures["b"]["reversed"]), at_least=1),
        bound("c: waypoint inside the turning circle", int(figures["c"]["inside_turning_circle"]), at_least=1),
        bound("c: waypoint too close, manoeuvres (reversed)", int(figures["c"]["reversed"]), at_least=1),
        bound("never leaves the safe region (smallest margin)", min(margins), at_least=0.0, unit="m"),
        bound("reaches every waypoint (cases arrived)", sum(figures[k]["mode"] == "arrived" for k in "abc"),
              at_least=3),
        bound("acceleration within the car's a_max (largest)", max(figures[k]["max_abs_accel_m_s2"] for k in "abc"),
              at_most=CAR.a_max + 1e-4, unit="m/s2"),
    ]
    note = (
        f"a: turn then straight, {figures['a']['path_length_m']} m in {figures['a']['time_s']} s "
        f"without reversing; b: the direct turn would leave W, so the car manoeuvres inside "
        f"it (reversing), {figures['b']['path_length_m']} m in {figures['b']['time_s']} s; "
        f"c: the waypoint is inside the minimum turning circle, so the car reverses, then "
        f"drives ahead, {figures['c']['path_length_m']} m in {figures['c']['time_s']} s. "
        f"Smallest footprint-to-boundary margins {margins[0]}, {margins[1]}, {margins[2]} m"
        f"{' (all >= 0)' if min(margins) >= 0 else ' (W was left!)'}. The thesis shows the "
        "three path shapes qualitatively, without numbers."
    )
    return ReproductionResult(
        figures=figures,
        parts=parts,
        note=note,
        csv_header=("scenario", "t_s", "x_m", "y_m", "theta_rad", "speed_m_s"),
        csv_rows=rows,
    )
