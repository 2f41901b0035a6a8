"""Pictures and animations of a run, from its log alone.

``render_log(log, out)`` draws the map (obstacles, world bounds, the goal and its
radius), optional navigation-function contours, every agent's trajectory, the bodies at
the last tick (discs, or car rectangles with their heading), each agent's last safe region
and waypoint, and killed agents crossed out. ``.png`` is the final state; ``.gif`` and
``.mp4`` animate it (frames are subsampled to at most ``max_frames``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from commflock.bus.errors import CommflockError
from commflock.bus.log import read_log
from commflock.bus.messages import MessageError, Status, WorldState, decode_as
from commflock.bus.scenario import Scenario, scenario_from_dict
from commflock.bus.vehicles import CARS

__all__ = ["RunFrames", "load_frames", "render_log", "draw_map", "draw_state"]


@dataclass
class RunFrames:
    """Everything drawn, per tick: poses (T, N, 3), alive (T, N), last status per agent and tick."""

    scenario: Scenario
    ticks: np.ndarray
    poses: np.ndarray
    alive: np.ndarray
    statuses: dict[int, dict[int, Status]]


def load_frames(log_path: Path) -> RunFrames:
    log = read_log(log_path)
    text = log.metadata.get("scenario_json")
    if not text:
        raise CommflockError(f"{log_path}: the log does not carry its scenario; cannot draw the map")
    scenario = scenario_from_dict(json.loads(text))
    by_k: dict[int, WorldState] = {}
    statuses: dict[int, dict[int, Status]] = {}
    for rec in log.records:
        if rec.key.endswith("/world/state"):
            try:
                st = decode_as(rec.payload, WorldState)
                by_k[st.k] = st
            except MessageError:
                continue
        elif rec.key.endswith("/status"):
            try:
                st2 = decode_as(rec.payload, Status)
                statuses.setdefault(st2.id, {})[st2.k] = st2
            except MessageError:
                continue
    if not by_k:
        raise CommflockError(f"{log_path}: no world/state messages to draw")
    ks = np.array(sorted(by_k))
    poses = np.array([by_k[k].poses for k in ks], dtype=float)
    alive = np.array([by_k[k].alive for k in ks], dtype=bool)
    return RunFrames(scenario, ks, poses, alive, statuses)


def draw_map(ax: Any, scenario: Scenario, nav: Callable | None = None) -> None:
    """Draw ``scenario``'s map on ``ax``: obstacles, world bounds, goals and their radius.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Where to draw; its limits are set to the world bounds, aspect equal.
    scenario : Scenario
        The run's scenario.
    nav : callable, optional
        A navigation function on (M, 2) points [m] whose contours are drawn underneath.
    """
    from matplotlib.patches import Circle, Polygon as PatchPolygon

    xmin, ymin, xmax, ymax = scenario.world.bounds
    if nav is not None:
        xs = np.linspace(xmin, xmax, 200)
        ys = np.linspace(ymin, ymax, 200)
        gx, gy = np.meshgrid(xs, ys)
        values = np.asarray(nav(np.column_stack([gx.ravel(), gy.ravel()])), dtype=float).reshape(gx.shape)
        values[~np.isfinite(values)] = np.nan
        ax.contour(gx, gy, values, levels=20, linewidths=0.4, colors="0.7")
    for obstacle in scenario.world.obstacles:
        ax.add_patch(PatchPolygon(obstacle.polygon, closed=True, color="0.35"))
    ax.plot([xmin, xmax, xmax, xmin, xmin], [ymin, ymin, ymax, ymax, ymin], color="k", lw=1)
    goals = {scenario.agent_goal(i) for i in range(scenario.agent_count)} - {None}
    for g in goals:
        ax.plot(*g, marker="x", color="tab:red", ms=10, mew=2)
        ax.add_patch(Circle(g, scenario.goal.radius_m, fill=False, ls="--", color="tab:red", lw=0.8))
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")



def draw_state(ax: Any, scenario: Scenario | None, poses: Any, alive: Any,
               statuses: Mapping[int, Status | None]) -> list:
    """Draw the bodies of one tick, with each living agent's safe region and waypoint.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Where to draw.
    scenario : Scenario or None
        Gives each body's shape (disc radius, or a car's length and width); without it
        every body is a dot of fixed screen size.
    poses : array_like, shape (N, 3)
        x [m], y [m], theta [rad] of agent ``i`` in row ``i``.
    alive : array_like of bool, shape (N,)
        Killed agents are grey and crossed out, and their regions are not drawn.
    statuses : mapping of int to Status
        The newest status of each agent (missing or None: nothing drawn for it).

    Returns
    -------
    list
        The artists added, so an animation can remove them before the next frame.
    """
    from matplotlib.patches import Circle, Polygon as PatchPolygon

    artists = []
    specs = None
    if scenario is not None:
        from commflock.world.physics import body_specs

        specs = body_specs(scenario)
    for i, (x, y, th) in enumerate(np.asarray(poses, dtype=float)):
        dead = not bool(alive[i])
        color = "0.5" if dead else f"C{i % 10}"
        spec = specs[i] if specs is not None and i < len(specs) else None
        if spec is None:
            artists.append(ax.plot(x, y, marker="o", ms=7, color=color, alpha=0.8, ls="none")[0])
        else:
            if spec.vehicle in CARS:
                c, s = math.cos(th), math.sin(th)
                hl, hw = spec.length / 2, spec.width / 2
                corners = [(x + c * a - s * b, y + s * a + c * b)
                           for a, b in ((-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw))]
                patch = PatchPolygon(corners, closed=True, color=color, alpha=0.8)
                artists.append(ax.plot([x, x + c * hl], [y, y + s * hl], color="k", lw=0.8)[0])
            else:
                patch = Circle((x, y), spec.radius, color=color, alpha=0.8)
            artists.append(ax.add_patch(patch))
        if dead:
            artists.append(ax.plot(x, y, marker="x", color="k", ms=8)[0])
        status = statuses.get(i)
        if status is not None and not dead:
            if len(status.safe_region) >= 3:
                artists.append(ax.add_patch(PatchPolygon(status.safe_region, closed=True, fill=False,
                                                         ec=color, lw=0.6, ls=":")))
            if status.waypoint is not None:
                artists.append(ax.plot(*status.waypoint, marker=".", color=color, ms=4)[0])
    return artists


def _draw_bodies(ax: Any, frames: RunFrames, index: int) -> list:
    k = int(frames.ticks[index])
    statuses = {i: _last_status(frames.statuses.get(i, {}), k) for i in range(frames.poses.shape[1])}
    return draw_state(ax, frames.scenario, frames.poses[index], frames.alive[index], statuses)


def _last_status(by_k: dict[int, Status], k: int) -> Status | None:
    if k in by_k:
        return by_k[k]
    earlier = [kk for kk in by_k if kk <= k]
    return by_k[max(earlier)] if earlier else None


def _use_bundled_ffmpeg() -> None:
    """Point matplotlib at the ffmpeg that the imageio-ffmpeg wheel ships, when there is no other."""
    import shutil

    import matplotlib

    if shutil.which(str(matplotlib.rcParams["animation.ffmpeg_path"])):
        return
    try:
        import imageio_ffmpeg
    except ImportError:
        return
    matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()


def render_log(log_path: Path, out: Path, *, nav: Callable | None = None, max_frames: int = 300,
               fps: int = 15, trail: bool = True, radio: bool = False, progress: Callable | None = None) -> Path:
    """Draw ``log_path`` to ``out`` (``.png``, ``.gif`` or ``.mp4``).

    Parameters
    ----------
    nav : callable, optional
        A navigation function on (M, 2) points [m] whose contours are drawn.
    max_frames : int
        Most animation frames (ticks are subsampled evenly).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".png", ".gif", ".mp4"):
        raise CommflockError(f"{out}: the output must end in .png, .gif or .mp4")
    frames = load_frames(log_path)
    xmin, ymin, xmax, ymax = frames.scenario.world.bounds
    aspect = (ymax - ymin) / (xmax - xmin)
    fig, ax = plt.subplots(figsize=(7, max(3.0, 7 * aspect)))
    if radio:
        from commflock.orchestrator.views.plots import draw_radio_map

        draw_radio_map(ax, frames.scenario)
    draw_map(ax, frames.scenario, nav)
    ax.set_title(f"{frames.scenario.name}: t = {frames.ticks[-1] * frames.scenario.dt_s:.1f} s")
    if suffix == ".png":
        if trail:
            for i in range(frames.poses.shape[1]):
                ax.plot(frames.poses[:, i, 0], frames.poses[:, i, 1], lw=0.7, color=f"C{i % 10}", alpha=0.7)
        _draw_bodies(ax, frames, len(frames.ticks) - 1)
        fig.savefig(out, dpi=120, bbox_inches="tight")
        plt.close(fig)
        return out
    from matplotlib.animation import FFMpegWriter, PillowWriter

    indices = np.unique(np.linspace(0, len(frames.ticks) - 1, min(max_frames, len(frames.ticks))).astype(int))
    if suffix == ".mp4":
        _use_bundled_ffmpeg()
        if not FFMpegWriter.isAvailable():
            raise CommflockError("writing .mp4 needs ffmpeg on the PATH (apt-get install ffmpeg); or use .gif")
        writer: Any = FFMpegWriter(fps=fps)
    else:
        writer = PillowWriter(fps=fps)
    trails = [ax.plot([], [], lw=0.7, color=f"C{i % 10}", alpha=0.7)[0] for i in range(frames.poses.shape[1])]
    with writer.saving(fig, str(out), dpi=90):
        for index in indices:
            artists = _draw_bodies(ax, frames, index)
            for i, line in enumerate(trails):
                line.set_data(frames.poses[: index + 1, i, 0], frames.poses[: index + 1, i, 1])
            ax.set_title(f"{frames.scenario.name}: t = {frames.ticks[index] * frames.scenario.dt_s:.1f} s")
            writer.grab_frame()
            if progress is not None:
                progress(len(indices))
            for a in artists:
                a.remove()
    plt.close(fig)
    return out


def render_snapshots(log_path: Path, out: Path, *, ticks: list[int] | None = None, nav: Callable | None = None,
                     title: str | None = None) -> Path:
    """The thesis's way of drawing a run: agent positions at a few ticks on the map.

    Snapshots alternate stars and dots (as in Figs. 4.7–4.10); by default four, evenly
    spaced from the first tick to the last.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = load_frames(log_path)
    if ticks is None:
        chosen = np.linspace(0, len(frames.ticks) - 1, 4).astype(int)
    else:
        chosen = np.array([int(np.argmin(np.abs(frames.ticks - k))) for k in ticks])
    xmin, ymin, xmax, ymax = frames.scenario.world.bounds
    fig, ax = plt.subplots(figsize=(7, max(3.0, 7 * (ymax - ymin) / (xmax - xmin))))
    draw_map(ax, frames.scenario, nav)
    for n, index in enumerate(chosen):
        p = frames.poses[index]
        marker = "*" if n % 2 == 0 else "."
        ax.plot(p[:, 0], p[:, 1], marker, color=f"C{n}", ms=7 if marker == "*" else 6,
                label=f"t = {frames.ticks[index] * frames.scenario.dt_s:.1f} s")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(title or frames.scenario.name)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return Path(out)
