"""``commflock watch RUN``: a live picture of a run while it goes on.

A zenoh **client** of the run's router subscribes to the keys the recorder records for the
picture (``world/state``, and ``world/log`` for every agent's status, however it reached
the world: on zenoh or a local link), plus ``control`` and the world's
liveliness token to know when the run ends. Payloads that do not decode are counted and
dropped, as in every other loop. The picture is drawn with the same helpers as
``commflock render`` (:func:`commflock.orchestrator.views.render.draw_map`, :func:`~commflock.orchestrator.views.render.draw_state`):

* with a display (``$DISPLAY`` or ``$WAYLAND_DISPLAY`` set and a GUI backend importable),
  in a window, redrawn at most every ``interval_s``;
* otherwise as files: ``OUT/watch.png``, re-rendered at most every ``interval_s`` when
  something new arrived, and ``OUT/watch.html``, a page that reloads itself every second
  and shows the PNG under a status line (tick, simulated time, alive agents, contacts).
  Both are replaced atomically, so a reader never sees half a file.

The watch ends when the orchestrator publishes ``stop`` on ``control``, when the world's
token ``alive/world/0`` has been gone for more than ``world_gone_s`` (a restarted world
comes back sooner), when the run's orchestrator process is gone (runs found through
:func:`commflock.orchestrator.runtime.live.find_run`), when the window is closed, or on Ctrl-C.
"""

from __future__ import annotations

import html
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from commflock.bus import keys
from commflock.bus.errors import CommflockError
from commflock.bus.messages import RejectCounter, Status, Stop, WorldState, statuses_in_world_log
from commflock.bus.scenario import Scenario

__all__ = ["WatchOptions", "WatchResult", "Snapshot", "watch_run", "draw_snapshot", "status_line", "write_page"]

_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}
_GUI_BACKENDS = ("QtAgg", "TkAgg", "GTK4Agg", "GTK3Agg", "WXAgg", "MacOSX")


@dataclass(frozen=True)
class WatchOptions:
    """How to watch a run.

    Attributes
    ----------
    out_dir : Path, optional
        Folder of ``watch.png`` and ``watch.html`` (default: the run's output folder +
        ``/watch``; with ``connect`` and no live-run entry, ``./watch-<run>``).
    interval_s : float
        Shortest time [s] between two redraws.
    once : bool
        Write one frame (files, never a window) after the first state and return.
    connect : tuple of str
        The run's router endpoints; empty: look the run up with :func:`commflock.orchestrator.runtime.live.find_run`.
    scenario : str, optional
        Scenario file or built-in name, for the map and the bodies' shapes.
    window : bool, optional
        Force a window (True) or files (False); None: a window when a display exists.
    first_state_timeout_s : float
        With ``once``: how long to wait for the first ``world/state``.
    world_gone_s : float
        How long the world's token may be gone before the run counts as ended.
    """

    out_dir: Path | None = None
    interval_s: float = 1.0
    once: bool = False
    connect: tuple[str, ...] = ()
    scenario: str | None = None
    window: bool | None = None
    first_state_timeout_s: float = 60.0
    world_gone_s: float = 3.0


@dataclass
class WatchResult:
    """How a watch ended: ``reason``, frames drawn, last tick seen, payloads rejected, the PNG."""

    reason: str
    frames: int = 0
    last_tick: int = -1
    rejected: int = 0
    png: Path | None = None


@dataclass
class Snapshot:
    """The newest world state and each agent's newest status, as drawn."""

    run: str
    state: WorldState | None = None
    statuses: dict[int, Status] = field(default_factory=dict)
    rejected: int = 0
    ended: str = ""


class _Feed:
    """The subscriptions' side: callbacks on zenoh's threads fill a locked snapshot."""

    def __init__(self, run: str) -> None:
        self.run = run
        self.cond = threading.Condition()
        self.state: WorldState | None = None
        self.statuses: dict[int, Status] = {}
        self.rejects = RejectCounter()
        self.version = 0  # bumped on every accepted message, to know when to redraw
        self.stopped = False
        self.world_seen = False
        self.world_gone_at: float | None = None

    def on_state(self, sample: Any) -> None:
        with self.cond:
            msg = self.rejects.decode(sample.payload.to_bytes(), WorldState)
            if msg is not None:  # one publisher, in order: the newest is the last
                self.state = msg
                self.version += 1
                self.cond.notify_all()

    def on_world_log(self, sample: Any) -> None:
        """The statuses the world took since its last ``world/log`` (on zenoh or a local link)."""
        for _, payload in statuses_in_world_log(sample.payload.to_bytes()):
            self.on_status_payload(payload)

    def on_status_payload(self, payload: bytes) -> None:
        with self.cond:
            msg = self.rejects.decode(payload, Status)
            if msg is not None:
                old = self.statuses.get(msg.id)
                if old is None or msg.k >= old.k:
                    self.statuses[msg.id] = msg
                    self.version += 1
                    self.cond.notify_all()

    def on_stop(self, sample: Any) -> None:
        with self.cond:
            if self.rejects.decode(sample.payload.to_bytes(), Stop) is not None:
                self.stopped = True
                self.cond.notify_all()

    def on_world_token(self, sample: Any) -> None:
        import zenoh

        with self.cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.world_seen, self.world_gone_at = True, None
            elif self.world_gone_at is None:
                self.world_gone_at = time.monotonic()
            self.cond.notify_all()

    def snapshot(self) -> Snapshot:
        with self.cond:
            return Snapshot(self.run, self.state, dict(self.statuses), self.rejects.total)

    def wait(self, timeout_s: float) -> None:
        with self.cond:
            self.cond.wait(timeout_s)

    def end_reason(self, world_gone_s: float) -> str:
        with self.cond:
            if self.stopped:
                return "run ended"
            if self.world_gone_at is not None and time.monotonic() - self.world_gone_at > world_gone_s:
                return "world gone"
            return ""

    def statuses_caught_up(self) -> bool:
        """Every living agent has a status of the newest state's tick (or later)."""
        with self.cond:
            if self.state is None:
                return False
            want = [i for i, a in zip(self.state.ids, self.state.alive) if a]
            return all(i in self.statuses and self.statuses[i].k >= self.state.k for i in want)


# --- drawing ------------------------------------------------------------------------------


def status_line(snap: Snapshot) -> str:
    """One line about the snapshot: tick, simulated time, alive agents, contacts."""
    st = snap.state
    if st is None:
        text = f"run {snap.run}: waiting for the first world/state"
    else:
        text = (f"run {snap.run}: tick {st.k}, t = {st.t:.1f} s, agents alive {sum(st.alive)}/{len(st.alive)}, "
                f"contacts agent-agent {st.contacts_agent_agent}, agent-obstacle {st.contacts_agent_obstacle}")
    if snap.rejected:
        text += f", {snap.rejected} payload(s) rejected"
    if snap.ended:
        text += f" — {snap.ended}"
    return text


def draw_snapshot(ax: Any, snap: Snapshot, scenario: Scenario | None,
                  extent: list[float] | None = None) -> None:
    """Clear ``ax`` and draw the snapshot: the map (with ``scenario``), bodies, regions, waypoints.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Where to draw.
    snap : Snapshot
        What to draw.
    scenario : Scenario or None
        The run's scenario; without it the axis is sized to the bodies' extent.
    extent : list of float, optional
        ``[xmin, ymin, xmax, ymax]`` kept between calls when there is no scenario: it only
        grows, so the view does not jump as the agents move. Updated in place.
    """
    from commflock.orchestrator.views.render import draw_map, draw_state

    ax.cla()
    if scenario is not None:
        draw_map(ax, scenario)
    st = snap.state
    if st is not None and st.poses:
        poses = np.asarray(st.poses, dtype=float)
        draw_state(ax, scenario, poses, st.alive, snap.statuses)
        if scenario is None:
            box = _grow(extent if extent is not None else [], poses[:, :2])
            ax.set_xlim(box[0], box[2])
            ax.set_ylim(box[1], box[3])
            ax.set_aspect("equal")
            ax.grid(True, lw=0.3, color="0.85")
    title = snap.run if st is None else f"{snap.run}: t = {st.t:.1f} s (tick {st.k})"
    ax.set_title(title + (f" — {snap.ended}" if snap.ended else ""))


def _grow(extent: list[float], xy: np.ndarray) -> list[float]:
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    margin = max(1.0, 0.1 * float(np.max(hi - lo)))
    box = [lo[0] - margin, lo[1] - margin, hi[0] + margin, hi[1] + margin]
    if len(extent) == 4:
        box = [min(extent[0], box[0]), min(extent[1], box[1]), max(extent[2], box[2]), max(extent[3], box[3])]
    extent[:] = box
    return box


def write_page(out_dir: Path, snap: Snapshot, png_name: str = "watch.png") -> Path:
    """Write ``out_dir/watch.html``: reloads itself every second, shows the PNG and a status line."""
    tick = snap.state.k if snap.state is not None else -1
    page = (
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">\n"
        "<meta http-equiv=\"refresh\" content=\"1\">\n"
        f"<title>commflock watch {html.escape(snap.run)}</title>\n"
        "<style>body{font-family:sans-serif;margin:1em}img{max-width:100%}</style>\n"
        "</head><body>\n"
        f"<p id=\"status\">{html.escape(status_line(snap))}</p>\n"
        f"<img src=\"{html.escape(png_name)}?tick={tick}\" alt=\"run {html.escape(snap.run)}\">\n"
        "</body></html>\n"
    )
    path = Path(out_dir) / "watch.html"
    _replace(path, page.encode())
    return path


def _replace(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


class _FileView:
    """Renders to ``watch.png`` and ``watch.html`` without any GUI (an Agg canvas of its own)."""

    def __init__(self, out_dir: Path, scenario: Scenario | None) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.out_dir = Path(out_dir)
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CommflockError(f"cannot create the watch folder {self.out_dir}: {exc.strerror}; "
                                 "choose another with --out") from None
        self.scenario = scenario
        self.fig = Figure(figsize=_figsize(scenario))
        FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_subplot()
        self.extent: list[float] = []
        self.png = self.out_dir / "watch.png"

    def show(self, snap: Snapshot) -> None:
        import io

        draw_snapshot(self.ax, snap, self.scenario, self.extent)
        buf = io.BytesIO()
        self.fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
        _replace(self.png, buf.getvalue())
        write_page(self.out_dir, snap, self.png.name)

    def alive(self) -> bool:
        return True

    def pause(self, seconds: float, feed: _Feed) -> None:
        time.sleep(seconds)  # not woken by every message: a fast run sends hundreds a second

    def close(self) -> None:
        pass


class _WindowView:
    """Draws in a matplotlib window; closing the window ends the watch."""

    def __init__(self, plt: Any, scenario: Scenario | None, run: str) -> None:
        self.plt = plt
        self.scenario = scenario
        plt.ion()
        self.fig, self.ax = plt.subplots(figsize=_figsize(scenario), num=f"commflock watch {run}")
        self.extent: list[float] = []
        self.png = None
        plt.show(block=False)

    def show(self, snap: Snapshot) -> None:
        draw_snapshot(self.ax, snap, self.scenario, self.extent)
        self.fig.canvas.draw_idle()

    def alive(self) -> bool:
        return self.plt.fignum_exists(self.fig.number)

    def pause(self, seconds: float, feed: _Feed) -> None:
        self.plt.pause(seconds)  # runs the GUI's event loop meanwhile

    def close(self) -> None:
        self.plt.close(self.fig)


def _figsize(scenario: Scenario | None) -> tuple[float, float]:
    if scenario is None:
        return (7.0, 6.5)
    xmin, ymin, xmax, ymax = scenario.world.bounds
    return (7.0, max(3.0, 7.0 * (ymax - ymin) / (xmax - xmin)))


def _gui_pyplot() -> Any:
    """pyplot, switched to a GUI backend that imports, when a display exists; else None."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return None
    requested = os.environ.get("MPLBACKEND", "")
    if requested.lower() in _NON_INTERACTIVE:
        return None
    import matplotlib.pyplot as plt

    for name in ((requested,) if requested else ()) + _GUI_BACKENDS:
        try:
            plt.switch_backend(name)
            return plt
        except Exception:  # the toolkit is missing or cannot reach the display
            continue
    return None


# --- the watch ------------------------------------------------------------------------------


def watch_run(run: str, options: WatchOptions = WatchOptions()) -> WatchResult:
    """Watch the live run ``run`` until it ends (or one frame with ``options.once``).

    Parameters
    ----------
    run : str
        The run's name on the bus (see ``commflock ps``).
    options : WatchOptions
        Where to draw, how often, and how to reach the run.

    Returns
    -------
    WatchResult
        Why the watch ended (``once``, ``run ended``, ``world gone``, ``window closed``,
        ``interrupted``), frames drawn, the last tick seen and payloads rejected.

    Raises
    ------
    CommflockError
        If the run is not live here (and no ``connect`` was given), its router cannot be
        reached, the scenario does not resolve, or with ``once`` no state arrives in time.
    """
    import zenoh

    from commflock.bus.session import BusConfig, zenoh_config

    try:
        keys.validate_run_name(run)
    except ValueError as exc:
        raise CommflockError(str(exc)) from None
    endpoints, login, default_out, still_running = _locate(run, options.connect)
    scenario = None
    if options.scenario:
        from commflock.orchestrator.scenarios import resolve_scenario

        scenario = resolve_scenario(options.scenario)
    out_dir = Path(options.out_dir) if options.out_dir is not None else default_out
    feed = _Feed(run)
    conf = BusConfig(mode="client", connect=endpoints, extra=login)
    try:
        session = zenoh.open(zenoh_config(conf))
    except zenoh.ZError as exc:
        why = str(exc).split(" at /")[0].strip()  # zenoh appends its source location
        raise CommflockError(f"cannot reach run {run!r} at {', '.join(endpoints)} ({why}); is it still going? "
                             "(see 'commflock ps')") from None
    with session:
        subs = [
            session.declare_subscriber(keys.world_state(run), feed.on_state),
            session.declare_subscriber(keys.world_log(run), feed.on_world_log),
            session.declare_subscriber(keys.control_stop(run), feed.on_stop),
            session.liveliness().declare_subscriber(keys.alive(run, "world", 0), feed.on_world_token, history=True),
        ]
        try:
            if options.once:
                return _watch_once(feed, _FileView(out_dir, scenario), options, still_running)
            plt = None
            if options.window is not False:
                plt = _gui_pyplot()
                if plt is None and options.window:
                    raise CommflockError("no display for a window ($DISPLAY unset or no GUI backend "
                                         "importable); leave 'window' unset to get watch.png and watch.html")
            view = _open_window(plt, scenario, run, forced=bool(options.window)) if plt is not None else None
            if view is None:
                view = _FileView(out_dir, scenario)
            return _watch_loop(feed, view, options, still_running)
        finally:
            for sub in subs:
                sub.undeclare()


def _open_window(plt: Any, scenario: Scenario | None, run: str, forced: bool) -> "_WindowView | None":
    try:
        return _WindowView(plt, scenario, run)
    except Exception as exc:  # the backend imported but cannot open a window on this display
        if forced:
            raise CommflockError(f"cannot open a window ({exc.__class__.__name__}: {exc})") from None
        plt.switch_backend("Agg")
        return None


def _locate(run: str, connect: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[tuple[str, str], ...], Path,
                                                          Callable[[], bool]]:
    """Endpoints, login (on a closed bus, the run's operator), default output folder and a
    'run still going' check for ``run``, all from the run's one listing."""
    from commflock.orchestrator.runtime.live import client_config, find_run, list_runs

    if connect:
        info = next((i for i in list_runs() if i["run"] == run), None)
        out = Path(info["out_dir"]) / "watch" if info and info.get("out_dir") else Path(f"watch-{run}")
        login = client_config(info).extra if info and info.get("endpoints") else ()
        return tuple(connect), login, out, lambda: True
    info = find_run(run)
    conf = client_config(info)
    pid = int(info.get("orchestrator_pid", -1))
    return conf.connect, conf.extra, Path(info["out_dir"]) / "watch", lambda: _pid_alive(pid)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except PermissionError:
        return True
    except (ProcessLookupError, OverflowError, ValueError):
        return False


def _watch_once(feed: _Feed, view: _FileView, options: WatchOptions, still_running: Callable[[], bool]) -> WatchResult:
    deadline = time.monotonic() + options.first_state_timeout_s
    while feed.snapshot().state is None:
        reason = feed.end_reason(options.world_gone_s) or ("" if still_running() else "run ended")
        if reason:
            raise CommflockError(f"run {feed.run!r} ended before any world/state arrived; nothing to draw")
        if time.monotonic() > deadline:
            raise CommflockError(f"no world/state from run {feed.run!r} in {options.first_state_timeout_s:.0f} s; "
                                 "is it ticking? (see 'commflock ps')")
        feed.wait(0.1)
    settle = time.monotonic() + 1.0  # the statuses of that tick follow the state
    while not feed.statuses_caught_up() and time.monotonic() < settle:
        feed.wait(0.05)
    snap = feed.snapshot()
    view.show(snap)
    return WatchResult("once", 1, snap.state.k if snap.state else -1, snap.rejected, view.png)


def _watch_loop(feed: _Feed, view: Any, options: WatchOptions, still_running: Callable[[], bool]) -> WatchResult:
    frames, drawn_version, last_draw = 0, -1, -float("inf")
    next_check = 0.0
    reason = ""
    try:
        while True:
            reason = feed.end_reason(options.world_gone_s)
            now = time.monotonic()
            if not reason and now >= next_check:
                next_check = now + 1.0
                if not still_running():
                    reason = "run ended"
            if not reason and not view.alive():
                reason = "window closed"
            if reason:
                break
            if feed.version != drawn_version and now - last_draw >= options.interval_s:
                drawn_version = feed.version
                view.show(feed.snapshot())
                frames += 1
                last_draw = now
            view.pause(min(0.1, options.interval_s), feed)
    except KeyboardInterrupt:
        reason = "interrupted"
    snap = feed.snapshot()
    snap.ended = reason
    if reason != "window closed" and snap.state is not None:
        try:
            view.show(snap)  # the last picture says the run is over
            frames += 1
        except KeyboardInterrupt:
            pass
    view.close()
    return WatchResult(reason, frames, snap.state.k if snap.state else -1, snap.rejected, view.png)
