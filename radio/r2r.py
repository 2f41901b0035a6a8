"""Robot-to-robot frames through the radio as a pure step (``robot_to_robot = "radio"``).

The world relays in ``world/state`` k the frames the statuses of tick k - 1 offered
(:class:`commflock.bus.messages.R2RFrame`, each sender taken from the key its status came
on). :func:`deliver` decides, for each frame and each of its receivers, whether it
arrives, and returns every agent's :class:`~commflock.bus.messages.Inbox` of tick k with
what it holds, and the tick's :class:`~commflock.bus.messages.R2RFrames` record.

Rules (docs/messages.md, "Robot-to-robot messages"):

* **receivers**: a broadcast (``to = -1``: yield notices, headings) goes to every robot
  alive within the sender's ``r_max_m`` at tick k; a relay to its one receiver;
* **reception**: each (frame, receiver) arrives with the PRR of their link at the
  positions of tick k (:class:`commflock.radio.robot_links.RobotLinks`), one uniform draw
  from a generator seeded by (radio seed, k, sender), in the order of the frames and,
  for each, of the receivers' ids;
* **latency**: a sender's frames of one tick go on the air back to back from the start
  of tick k, each taking ``T_f = 8 frame_bytes / nominal_bps``; the i-th (from 0) is in the
  inbox of tick ``k + floor((i + 1) T_f / dt)``. Frames that fit in one tick are seen at
  tick k, where the ideal delivery shows them; a relay of ``B`` bytes is
  ``ceil(B / frame_bytes)`` frames;
* **what a receiver holds**: the newest yield notice of each sender (shown while it covers
  the tick), the heading with the latest stamp (the tick its leader set it), the relayed
  bytes that arrived this tick, the newest SNR report of each sender, the beacons that
  arrived this tick with the RSSI of each (the link's power in whole dB, as the CC2420
  reports it) and the routed data that arrived this tick, by sender and destination.

Collisions between senders and acknowledgements are not modelled: each frame is one try.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from commflock.bus.messages import R2R_FAMILIES, Inbox, R2RFrame, R2RFrames, WorldState
from commflock.radio.robot_links import RobotLinks

__all__ = ["R2RConfig", "R2RState", "initial_state", "deliver"]


@dataclass(frozen=True)
class R2RConfig:
    """The scenario's constants of robot-to-robot delivery: link model, seed, ranges [m], tick [s]."""

    links: RobotLinks
    seed: int
    r_max_m: np.ndarray
    dt_s: float
    frame_bytes: int
    nominal_bps: float


@dataclass(frozen=True)
class _Arrival:
    k: int
    family: str
    sender: int
    receiver: int
    value: float
    stamp: int
    rssi_dbm: float = 0.0


@dataclass(frozen=True)
class R2RState:
    """What the radio holds between world states (never written to: :func:`deliver` copies).

    ``pending``: frames on the air, by arrival tick; ``yields[r]``: sender -> (last tick
    yielding, tick announced) of the notices r received; ``headings[r]``: (alpha, stamp,
    sender) or None; ``counts``: family -> [sent, delivered, lost]; ``reports[r]``: sender ->
    (SNR [dB], tick measured) of the newest SNR report r received (empty: none).
    """

    pending: tuple[_Arrival, ...]
    yields: tuple[dict[int, tuple[int, int]], ...]
    headings: tuple[tuple[float, int, int] | None, ...]
    counts: dict[str, tuple[int, int, int]] = field(default_factory=dict)
    reports: tuple[dict[int, tuple[float, int]], ...] = ()


def initial_state(n: int) -> R2RState:
    """Nothing on the air, nothing received, nothing counted, for ``n`` agents."""
    return R2RState(pending=(), yields=tuple({} for _ in range(n)), headings=(None,) * n,
                    counts={f: (0, 0, 0) for f in R2R_FAMILIES}, reports=tuple({} for _ in range(n)))


def _receivers(frame: R2RFrame, positions: np.ndarray, alive: np.ndarray, r_max: float) -> list[int]:
    n = len(positions)
    s = frame.sender
    if frame.to >= 0:
        return [frame.to] if frame.to < n and frame.to != s else []
    d = np.hypot(*(positions - positions[s]).T)
    return [int(j) for j in np.flatnonzero((d <= r_max) & alive) if j != s]


def _split(frame: R2RFrame, frame_bytes: int) -> list[R2RFrame]:
    """A relay or routed data as the frames it takes (each carrying its bytes and the
    destination stamp); any other frame is one."""
    if frame.family not in ("relay", "data"):
        return [frame]
    total = max(0, int(frame.value))
    sizes = [min(frame_bytes, total - i) for i in range(0, total, frame_bytes)]
    return [R2RFrame(family=frame.family, sender=frame.sender, to=frame.to, value=float(b), stamp=frame.stamp)
            for b in sizes]


def deliver(cfg: R2RConfig, state: R2RState, world: WorldState) -> tuple[R2RState, tuple[Inbox, ...], R2RFrames]:
    """Send the frames ``world`` relays and hand each agent what has arrived by tick k.

    Parameters
    ----------
    cfg : R2RConfig
        The scenario's constants.
    state : R2RState
        The radio's robot-to-robot state before ``world``.
    world : WorldState
        Tick k: positions [m], alive flags and the frames offered during tick k - 1.

    Returns
    -------
    (R2RState, tuple of Inbox, R2RFrames)
        The next state, every agent's inbox of tick k, and the record of this tick's frames.
    """
    k, n = world.k, len(state.headings)
    positions = np.array(world.poses, dtype=float)[:, :2]
    alive = np.array(world.alive, dtype=bool)
    frames = world.frames if isinstance(world.frames, tuple) else ()
    airtime_s = 8.0 * cfg.frame_bytes / cfg.nominal_bps
    counts = {f: list(c) for f, c in state.counts.items()}
    pending = list(state.pending)
    rec: dict[str, list] = {"family": [], "sender": [], "receiver": [], "prr": [], "arrival": []}
    by_sender: dict[int, list[R2RFrame]] = {}
    for frame in frames:
        if 0 <= frame.sender < n:
            by_sender.setdefault(frame.sender, []).extend(_split(frame, cfg.frame_bytes))
    for sender in sorted(by_sender):
        rng = np.random.default_rng([cfg.seed, k, sender, 0x2A2])
        for i, frame in enumerate(by_sender[sender]):
            to = _receivers(frame, positions, alive, float(cfg.r_max_m[sender]))
            if not to:
                continue
            power = cfg.links.power_dbm(np.repeat(positions[[sender]], len(to), axis=0), positions[to])
            prr = cfg.links.prr_at(power)
            arrives = rng.random(len(to)) < prr
            rssi = np.rint(power) if frame.family == "beacon" else np.zeros(len(to))
            at = k + math.floor((i + 1) * airtime_s / cfg.dt_s)
            for j, p, ok, r in zip(to, prr, arrives, rssi):
                ok = bool(ok and alive[j])
                rec["family"].append(frame.family)
                rec["sender"].append(sender)
                rec["receiver"].append(j)
                rec["prr"].append(float(p))
                rec["arrival"].append(at if ok else -1)
                c = counts[frame.family]
                c[0] += 1
                c[1 if ok else 2] += 1
                if ok:
                    pending.append(_Arrival(at, frame.family, sender, j, frame.value, frame.stamp, float(r)))
    yields = [dict(y) for y in state.yields]
    headings = list(state.headings)
    reports = [dict(r) for r in state.reports] if state.reports else [{} for _ in range(n)]
    relayed: list[dict[int, int]] = [{} for _ in range(n)]
    beacons: list[list[tuple[int, int, float, float]]] = [[] for _ in range(n)]
    data: list[dict[tuple[int, int], int]] = [{} for _ in range(n)]
    for a in (a for a in pending if a.k <= k):
        if a.family == "yield":
            if a.sender not in yields[a.receiver] or yields[a.receiver][a.sender][1] <= a.stamp:
                yields[a.receiver][a.sender] = (int(a.value), a.stamp)
        elif a.family == "heading":
            held = headings[a.receiver]
            if held is None or held[1] < a.stamp:
                headings[a.receiver] = (a.value, a.stamp, a.sender)
        elif a.family == "snr":
            if a.sender not in reports[a.receiver] or reports[a.receiver][a.sender][1] <= a.stamp:
                reports[a.receiver][a.sender] = (a.value, a.stamp)
        elif a.family == "beacon":
            beacons[a.receiver].append((a.sender, a.stamp, a.value, a.rssi_dbm))
        elif a.family == "data":
            key = (a.sender, a.stamp)
            data[a.receiver][key] = data[a.receiver].get(key, 0) + int(a.value)
        else:
            relayed[a.receiver][a.sender] = relayed[a.receiver].get(a.sender, 0) + int(a.value)
    for y in yields:  # a notice that no longer covers a tick is of no use
        for s in [s for s, (until, _) in y.items() if until < k]:
            del y[s]
    inboxes = tuple(
        Inbox(seq=0, k=k, t=world.t, id=r,
              yielding=tuple((s, until) for s, (until, _) in sorted(yields[r].items())),
              heading=None if headings[r] is None else (headings[r][0], headings[r][1]),
              heading_from=-1 if headings[r] is None else headings[r][2],
              relayed=tuple(sorted(relayed[r].items())),
              snr=tuple((s, v, st) for s, (v, st) in sorted(reports[r].items())),
              beacons=tuple(sorted(beacons[r])),
              data=tuple((s, d, b) for (s, d), b in sorted(data[r].items())))
        for r in range(n))
    record = R2RFrames(seq=0, k=k, family=tuple(rec["family"]), sender=tuple(rec["sender"]),
                       receiver=tuple(rec["receiver"]), prr=tuple(rec["prr"]), arrival=tuple(rec["arrival"]),
                       sent={f: c[0] for f, c in counts.items()}, delivered={f: c[1] for f, c in counts.items()},
                       lost={f: c[2] for f, c in counts.items()})
    out = R2RState(pending=tuple(a for a in pending if a.k > k), yields=tuple(yields), headings=tuple(headings),
                   counts={f: tuple(c) for f, c in counts.items()}, reports=tuple(reports))
    return out, inboxes, record
