"""Communication-aware tracking over the real radio process (§3.3): RDP against naive policies."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from bus.log import read_log
from bus.messages import BaseReceived, Status
from orchestrator.reproduce import ReproductionResult, register, save_figure

__all__ = ["run_policy"]


def run_policy(policy: str, out_dir: Path, *, duration_s: float | None = None) -> dict:
    """Run the built-in ``track`` scenario with ``policy``; buffer, lag and stop figures."""
    from orchestrator.run import RunOptions, run_scenario
    from orchestrator.scenarios import resolve_scenario

    base = resolve_scenario("track").with_overrides(duration_s=duration_s)
    group = base.groups[0]
    scenario = replace(base, groups=(replace(group, params={**group.params, "policy": policy}),))
    run_scenario(scenario, RunOptions(out_dir=out_dir, quiet=True))
    log = read_log(out_dir / "log.mcap")
    statuses = list(log.decoded("commflock/*/agent/0/status", Status))
    received = 0
    for base in log.decoded("commflock/*/radio/base", BaseReceived):
        received = base.total_bytes[0]
    buf = np.array([s.buffer_bytes for s in statuses], dtype=float)
    lag = np.array([s.lag_m for s in statuses])
    t = np.array([s.t for s in statuses])
    last = statuses[-1].extra
    return {
        "policy": policy, "t": t, "buffer": buf, "lag": lag,
        "buffer_mean_bytes": float(buf.mean()), "buffer_final_bytes": float(buf[-1]),
        "lag_rms_m": float(np.sqrt(np.mean(lag ** 2))), "lag_mean_m": float(lag.mean()),
        "stop_share": float(np.mean([s.mode == "stop" for s in statuses])),
        "received_bytes": int(received),
        "c_d_bps": last.get("c_d_bps"), "c_s_bps": last.get("c_s_bps"),
    }


@register("track-radio", title="Communication-aware tracking over the radio process vs naive policies",
          thesis="Stopping at good points with the RDP controller keeps the buffer bounded and the lag oscillating "
                 "around zero; never stopping lets the buffer grow, stopping whenever data wait loses the reference.")
def track_radio(out_dir: Path) -> ReproductionResult:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = {p: run_policy(p, out_dir / f"track-{p}") for p in ("rdp", "never-stop", "stop-when-buffered")}
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for policy, m in runs.items():
        axes[0].plot(m["t"], m["buffer"] / 1000, label=policy)
        axes[1].plot(m["t"], m["lag"], label=policy)
    axes[0].set_ylabel("buffer [kB]")
    axes[1].set_ylabel("lag Δ [m]")
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    save_figure(fig, out_dir, "track-radio")
    figures = {p: {k: v for k, v in m.items() if k not in ("t", "buffer", "lag")} for p, m in runs.items()}
    rdp = figures["rdp"]
    ok = abs(rdp["lag_mean_m"]) < 2.0 and rdp["buffer_final_bytes"] < figures["never-stop"]["buffer_final_bytes"]
    note = (f"rdp: lag mean {rdp['lag_mean_m']:.1f} m (rms {rdp['lag_rms_m']:.1f}), buffer mean "
            f"{rdp['buffer_mean_bytes'] / 1000:.1f} kB, stopped {rdp['stop_share']:.0%}; never-stop: buffer ends at "
            f"{figures['never-stop']['buffer_final_bytes'] / 1000:.1f} kB; stop-when-buffered: lag mean "
            f"{figures['stop-when-buffered']['lag_mean_m']:.1f} m; measured c_d {rdp['c_d_bps']:.0f} and c_s "
            f"{rdp['c_s_bps']:.0f} bit/s for a rate of 11500 (the controller assumes symmetric rates)")
    return ReproductionResult(figures=figures, verdict="reproduced" if ok else "differs", note=note)
