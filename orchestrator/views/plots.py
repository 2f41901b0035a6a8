"""Time series of a run and the radio map, for ``commflock render --plots`` and ``--radio``.

Series come from the log: ``buffer`` (bytes held, from statuses), ``lag`` (m, tracking
lag Δ), ``mode`` (each agent's behavior mode over time), ``rssi`` (dBm, measured, from
links) and ``distances`` (the smallest and largest inter-agent distance and the mean
nearest-neighbour distance, from world states). The radio map is the noise-free received
power on a grid around the base stations, from the same model the radio process uses.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from commflock.bus.errors import CommflockError
from commflock.bus.log import read_log
from commflock.bus.messages import Link, Status
from commflock.bus.scenario import Scenario, scenario_from_dict

__all__ = ["SERIES", "write_plots", "draw_radio_map"]

SERIES = ("buffer", "lag", "mode", "rssi", "distances")


def _statuses(log, key: str) -> dict[int, list[Status]]:
    out: dict[int, list[Status]] = {}
    for st in log.decoded(key, Status):
        out.setdefault(st.id, []).append(st)
    return out


def write_plots(log_path: Path, out_dir: Path, series: list[str]) -> list[Path]:
    """Write ``out_dir/<series>.png`` for each requested series; return the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unknown = [s for s in series if s not in SERIES]
    if unknown:
        raise CommflockError(f"--plots: unknown series {', '.join(unknown)}; choose from {', '.join(SERIES)}")
    log = read_log(log_path)
    out_dir.mkdir(parents=True, exist_ok=True)
    statuses = _statuses(log, "commflock/*/agent/*/status") if set(series) & {"buffer", "lag", "mode"} else {}
    written = []
    for name in series:
        fig, ax = plt.subplots(figsize=(7, 3.2))
        if name in ("buffer", "lag"):
            for agent, sts in sorted(statuses.items()):
                values = [s.buffer_bytes / 1000 if name == "buffer" else s.lag_m for s in sts]
                ax.plot([s.t for s in sts], values, lw=0.8, label=f"agent {agent}")
            ax.set_ylabel("buffer [kB]" if name == "buffer" else "lag Δ [m]")
        elif name == "mode":
            modes = sorted({s.mode for sts in statuses.values() for s in sts})
            for agent, sts in sorted(statuses.items()):
                ax.step([s.t for s in sts], [modes.index(s.mode) + 0.02 * agent for s in sts], lw=0.8, where="post")
            ax.set_yticks(range(len(modes)), modes)
        elif name == "rssi":
            by_agent: dict[int, list[Link]] = {}
            for link in log.decoded("commflock/*/agent/*/link", Link):
                by_agent.setdefault(link.id, []).append(link)
            for agent, links in sorted(by_agent.items()):
                ax.plot([lk.t for lk in links], [np.nan if lk.rssi_dbm is None else lk.rssi_dbm for lk in links],
                        lw=0.8, label=f"agent {agent}")
            ax.set_ylabel("RSSI [dBm]")
        else:
            from commflock.orchestrator.logs.flock_metrics import load_trajectories
            from scipy.spatial.distance import pdist, squareform

            tr = load_trajectories(log_path)
            t = tr.ticks * tr.scenario.dt_s
            lo, hi, nn = [], [], []
            for p in tr.positions:
                if len(p) < 2:
                    lo.append(np.nan), hi.append(np.nan), nn.append(np.nan)
                    continue
                d = squareform(pdist(p))
                np.fill_diagonal(d, np.inf)
                lo.append(d.min()), nn.append(d.min(axis=1).mean())
                np.fill_diagonal(d, 0.0)
                hi.append(d.max())
            ax.plot(t, lo, label="smallest")
            ax.plot(t, nn, label="mean nearest neighbour")
            ax.plot(t, hi, label="largest")
            ax.set_ylabel("inter-agent distance [m]")
        ax.set_xlabel("t [s]")
        if name != "mode" and ax.get_legend_handles_labels()[0] and len(ax.get_legend_handles_labels()[0]) <= 12:
            ax.legend(fontsize=7)
        path = out_dir / f"{name}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        written.append(path)
    return written


def draw_radio_map(ax: Any, scenario: Scenario, *, resolution: int = 200) -> None:
    """Shade the received power [dBm] over the world, as the radio process computes it."""
    from commflock.radio.model import RadioModel

    if not scenario.radio.base_stations:
        raise CommflockError("--radio: the run's scenario has no [radio] base station to map")
    xmin, ymin, xmax, ymax = scenario.world.bounds
    xs = np.linspace(xmin, xmax, resolution)
    ys = np.linspace(ymin, ymax, resolution)
    gx, gy = np.meshgrid(xs, ys)
    power = RadioModel(scenario).rssi_at(np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
    mesh = ax.pcolormesh(gx, gy, power, shading="auto", cmap="viridis", alpha=0.6, zorder=0)
    ax.figure.colorbar(mesh, ax=ax, label="received power [dBm]", shrink=0.8)
    for b in scenario.radio.base_stations:
        ax.plot(*b.position, marker="^", color="k", ms=9)


def scenario_of(log_path: Path) -> Scenario:
    log = read_log(log_path)
    return scenario_from_dict(json.loads(log.metadata["scenario_json"]))
