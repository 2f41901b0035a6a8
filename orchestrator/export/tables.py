"""A log as tidy tables, one per message family: a row per message, a column per figure.

``poses``
    every body at every ``world/state`` tick (the world's truth);
``statuses``
    each agent's ``status``: its command and the behavior state behind it;
``senses``
    each agent's ``sense``: its own pose and how many bodies it sensed, of which yielding
    or silent, and the nearest one's distance;
``links``
    each agent's ``link``: what the radio measured;
``events``
    what the orchestrator did or saw (launch, death, kill, restart, end).

Column names carry their unit (``t_s``, ``x_m``, ``rssi_dbm``); times are the simulated
time of the tick, except the events' ``wall_s`` (since the run's start). Messages that do
not decode are left out, as every analysis of the log does.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from commflock.bus.log import LogContents, read_log
from commflock.bus.messages import Event, Link, Sense, Status, WorldState
from commflock.orchestrator.export.table_files import Column, Table, write_table

__all__ = ["FAMILIES", "log_tables", "export_tables"]

_K = Column("k", "int", "tick")
_T = Column("t_s", "float", "simulated time of the tick [s]")
_AGENT = Column("agent", "int", "agent id")

#: every family's columns, in order
FAMILIES: dict[str, tuple[Column, ...]] = {
    "poses": (_K, _T, _AGENT,
              Column("x_m", "float", "position x [m]"), Column("y_m", "float", "position y [m]"),
              Column("theta_rad", "float", "heading [rad]"),
              Column("vx_m_per_s", "float", "velocity x [m/s]"), Column("vy_m_per_s", "float", "velocity y [m/s]"),
              Column("omega_rad_per_s", "float", "turn rate [rad/s]"),
              Column("alive", "bool", "its liveliness token was present")),
    "statuses": (_K, _T, _AGENT,
                 Column("behavior", "str"), Column("mode", "str", "the behavior's mode"),
                 Column("cmd_kind", "str", "velocity | unicycle | car | accel"),
                 Column("u0", "float", "first command input: vx or v [m/s], or a [m/s^2]"),
                 Column("u1", "float", "second command input: vy [m/s], omega [rad/s] or steering [rad]"),
                 Column("yield_until_k", "int", "last tick it stands still yielding (-1: none)"),
                 Column("offered_bytes", "int", "bytes offered to the radio this tick"),
                 Column("buffer_bytes", "int", "bytes in its buffer"),
                 Column("lag_m", "float", "lag behind its waypoint [m]"),
                 Column("waypoint_x_m", "float", "waypoint x [m] (null: not planning)"),
                 Column("waypoint_y_m", "float", "waypoint y [m] (null: not planning)"),
                 Column("safe_region_vertices", "int", "vertices of its safe region (0: none)")),
    "senses": (_K, _T, _AGENT,
               Column("x_m", "float", "own position x [m]"), Column("y_m", "float", "own position y [m]"),
               Column("theta_rad", "float", "own heading [rad]"),
               Column("neighbours", "int", "bodies sensed within r_max"),
               Column("yielding_neighbours", "int", "of which yielding"),
               Column("silent_neighbours", "int", "of which silent (token gone)"),
               Column("nearest_m", "float", "centre distance to the nearest sensed body [m] (null: none)")),
    "links": (_K, _T, _AGENT,
              Column("rssi_dbm", "int", "measured RSSI [dBm] (null: no link)"),
              Column("snr_db", "float", "SNR [dB]"), Column("prr", "float", "packet reception ratio [0, 1]"),
              Column("capacity_bit_per_s", "float", "link capacity [bit/s]"),
              Column("delivered_bytes", "int", "bytes delivered to the base station in the last tick")),
    "events": (Column("wall_s", "float", "wall time since the run's start [s]"),
               Column("k", "int", "last tick seen"), Column("kind", "str"), Column("target", "str"),
               Column("detail_json", "str", "the event's details as a JSON object")),
}


def log_tables(log: LogContents) -> dict[str, Table]:
    """Every family's table of ``log`` (an empty table where the log has no such messages)."""
    tables = {name: Table(name, columns) for name, columns in FAMILIES.items()}
    for st in log.decoded("commflock/*/world/state", WorldState):
        for i, pose, vel, alive in zip(st.ids, st.poses, st.velocities, st.alive):
            tables["poses"].append(st.k, st.t, i, *pose, *vel, alive)
    for s in log.decoded("commflock/*/agent/*/status", Status):
        wx, wy = s.waypoint if s.waypoint is not None else (None, None)
        tables["statuses"].append(s.k, s.t, s.id, s.behavior, s.mode, s.cmd_kind, s.u[0], s.u[1], s.yield_until,
                                  s.offered_bytes, s.buffer_bytes, s.lag_m, wx, wy, len(s.safe_region))
    for s in log.decoded("commflock/*/agent/*/sense", Sense):
        x, y = s.pose[0], s.pose[1]
        nearest = min((math.hypot(px - x, py - y) for px, py in s.neighbor_positions), default=None)
        tables["senses"].append(s.k, s.t, s.id, x, y, s.pose[2], len(s.neighbor_ids), sum(s.neighbor_yielding),
                                sum(s.neighbor_silent), nearest)
    for ln in log.decoded("commflock/*/agent/*/link", Link):
        tables["links"].append(ln.k, ln.t, ln.id, ln.rssi_dbm, ln.snr_db, ln.prr, ln.capacity_bps,
                               ln.delivered_bytes)
    for e in log.decoded("commflock/*/events", Event):
        tables["events"].append(e.wall_s, e.k, e.kind, e.target, json.dumps(e.detail, sort_keys=True))
    return tables


def export_tables(log_path: Path, folder: Path, fmt: str) -> dict[str, Path]:
    """Write every family's table of the log at ``log_path`` into ``folder``; the files by family.

    Parameters
    ----------
    log_path : Path
        A commflock log (``log.mcap``).
    folder : Path
        The folder to write ``<family>.parquet`` or ``<family>.csv`` into (created).
    fmt : str
        ``"parquet"`` or ``"csv"``.

    Raises
    ------
    CommflockError
        If the log cannot be read or is corrupt, or Parquet is asked for without pyarrow.
    """
    log = read_log(log_path)
    log.require_intact("no tables were written")
    return {name: write_table(table, folder, fmt) for name, table in log_tables(log).items()}
