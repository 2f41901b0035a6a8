"""A tunnel run's data flow read from its log: generated and delivered bytes per tick, reconnection.

For a scenario with ``sensor`` nodes (:mod:`commflock.agents.tunnel.behavior`),
:func:`tunnel_ticks` gathers per tick the cumulative bytes every node generated, delivered
to itself as a sink, and dropped at its full queue (from the ``extra`` of its statuses;
a dead node keeps its last counts), and :func:`tunnel_summary` turns them into the
``tunnel`` section of ``summary.json``:

* ``first_delivery_s``: the first time data generated on one side reached the other side's
  sink (every byte a sink receives crossed the gap: nodes address only the other group's
  sink);
* ``reconnected_s``: the first time the delivery ratio over the trailing window
  (``window_s``: delivered over generated there) reached ``ratio_threshold``;
* ``delivery_ratio_after``: from ``reconnected_s`` to the end, the bytes delivered over the
  bytes that ended their journey there (delivered, lost on the air, dropped at a full
  queue). Bytes lost on the air up to tick k are those sent up to k - 1 (``forwarded``)
  less those that arrived up to k (``received``), as a frame sent in one tick arrives in
  the next. The backlog made before the chain existed counts where it ends, so the ratio
  is the share of the span's journeys the routes completed, at most 1;
  ``throughput_Bps``: the bytes delivered per second over that span;
* drops by cause [B]: ``queue_full`` (nodes' queues) and ``air`` (as above); the data frames
  the radio sent and lost (``data_frames``, from ``r2r_frames``); the bytes still queued at the end.

With a relay killed (a fault on a ``relay`` agent after reconnecting), ``recovered_s`` is
the first time after the kill the windowed ratio is back at the threshold, and
``recovery_s`` the time it took.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from commflock.bus.log import LogContents
from commflock.bus.messages import R2RFrames, Status
from commflock.bus.scenario import Scenario

__all__ = ["TunnelTicks", "tunnel_ticks", "tunnel_summary", "WINDOW_S", "RATIO_THRESHOLD"]

#: the trailing window of the delivery ratio, seconds
WINDOW_S = 5.0
#: the windowed delivery ratio that counts as reconnected
RATIO_THRESHOLD = 0.5


@dataclass(frozen=True)
class TunnelTicks:
    """Cumulative byte counts per tick [B], summed over the nodes (``ticks`` (T,), the rest (T,));
    ``lost_air``: bytes lost on the air up to the tick."""

    ticks: np.ndarray
    generated: np.ndarray
    delivered: np.ndarray
    dropped_queue: np.ndarray
    queued: np.ndarray
    lost_air: np.ndarray


def _nodes(scenario: Scenario, behaviors: tuple[str, ...]) -> list[int]:
    out, first = [], 0
    for g in scenario.groups:
        if g.behavior in behaviors:
            out.extend(range(first, first + g.count))
        first += g.count
    return out


def tunnel_ticks(scenario: Scenario, log: LogContents) -> TunnelTicks | None:
    """The run's byte counts tick by tick (None without ``sensor`` nodes or statuses)."""
    nodes = _nodes(scenario, ("sensor", "relay"))
    if not _nodes(scenario, ("sensor",)):
        return None
    names = ("generated_bytes", "delivered_bytes", "dropped_queue_bytes", "forwarded_bytes", "received_bytes")
    rows: dict[int, dict[int, tuple[int, ...]]] = {}
    for st in log.decoded("commflock/*/agent/*/status", Status):
        if st.id in nodes:
            e = st.extra
            rows.setdefault(st.k, {})[st.id] = tuple(int(e.get(n, 0) or 0) for n in names) + (int(st.buffer_bytes),)
    if not rows:
        return None
    ticks = sorted(rows)
    last: dict[int, tuple[int, ...]] = {}
    sums = []
    for k in ticks:
        last.update(rows[k])
        sums.append(np.sum(list(last.values()), axis=0))
    a = np.array(sums, dtype=np.int64).reshape(len(ticks), 6)
    sent_before = np.concatenate([[0], a[:-1, 3]])  # forwarded up to the tick before
    return TunnelTicks(np.array(ticks), a[:, 0], a[:, 1], a[:, 2], a[:, 5], sent_before - a[:, 4])


def _windowed_ratio(t: TunnelTicks, w: int) -> np.ndarray:
    """Delivered over generated in the trailing ``w`` ticks, per tick (0 where nothing was generated)."""
    gen = t.generated - np.concatenate([np.zeros(w, dtype=np.int64), t.generated[:-w]])[:len(t.generated)]
    dlv = t.delivered - np.concatenate([np.zeros(w, dtype=np.int64), t.delivered[:-w]])[:len(t.delivered)]
    return np.where(gen > 0, dlv / np.maximum(gen, 1), 0.0)


def _first(mask: np.ndarray, ticks: np.ndarray, dt: float, after: int = -1) -> float | None:
    hits = np.flatnonzero(mask & (ticks > after))
    return None if len(hits) == 0 else round(float(ticks[hits[0]]) * dt, 6)


def tunnel_summary(scenario: Scenario, log: LogContents, faults: list[dict[str, Any]] | None = None) -> dict[str, Any] | None:
    """The ``tunnel`` section of ``summary.json`` (see the module docstring; None without sensors)."""
    t = tunnel_ticks(scenario, log)
    if t is None:
        return None
    dt = scenario.dt_s
    w = max(1, round(WINDOW_S / dt))
    ratio = _windowed_ratio(t, w)
    full = t.ticks >= w  # a window that lies inside the run
    first = _first(t.delivered > 0, t.ticks, dt)
    recon = _first(full & (ratio >= RATIO_THRESHOLD), t.ticks, dt)
    air = {"sent": 0, "lost": 0}
    for frames in log.decoded("commflock/*/radio/r2r", R2RFrames):
        air = {"sent": frames.sent.get("data", 0), "lost": frames.lost.get("data", 0)}
    out: dict[str, Any] = {
        "window_s": WINDOW_S, "ratio_threshold": RATIO_THRESHOLD,
        "relays": len(_nodes(scenario, ("relay",))),
        "generated_bytes": int(t.generated[-1]), "delivered_bytes": int(t.delivered[-1]),
        "delivery_ratio": round(float(t.delivered[-1] / max(1, t.generated[-1])), 6),
        "first_delivery_s": first, "reconnected_s": recon,
        "delivery_ratio_after": None, "throughput_Bps": None,
        "dropped_bytes": {"queue_full": int(t.dropped_queue[-1]), "air": int(t.lost_air[-1])},
        "data_frames": air, "queued_at_end_bytes": int(t.queued[-1]),
        "windowed_ratio_min_after": None, "relay_killed_s": None, "recovered_s": None, "recovery_s": None,
    }
    if recon is not None:
        k0 = round(recon / dt)
        i0 = int(np.searchsorted(t.ticks, k0))
        dlv = t.delivered[-1] - t.delivered[i0]
        ended = dlv + (t.lost_air[-1] - t.lost_air[i0]) + (t.dropped_queue[-1] - t.dropped_queue[i0])
        span = (t.ticks[-1] - t.ticks[i0]) * dt
        out["delivery_ratio_after"] = round(float(dlv / max(1, ended)), 6)
        out["throughput_Bps"] = round(float(dlv / span), 3) if span > 0 else None
    relays = {f"agent/{i}" for i in _nodes(scenario, ("relay",))}
    kills = sorted(int(f["tick"]) for f in (faults or []) if f.get("target") in relays
                   and f.get("action") == "kill" and f.get("tick") is not None)
    if kills and recon is not None:
        kk = int(kills[0])
        out["relay_killed_s"] = round(kk * dt, 6)
        after = (t.ticks > kk) & full
        out["windowed_ratio_min_after"] = round(float(ratio[after].min()), 6) if after.any() else None
        # recovered: the window lies wholly after the kill and its ratio is back at the threshold
        rec = _first((t.ticks >= kk + w) & (ratio >= RATIO_THRESHOLD), t.ticks, dt)
        out["recovered_s"] = rec
        out["recovery_s"] = None if rec is None else round(rec - kk * dt, 6)
    return out
