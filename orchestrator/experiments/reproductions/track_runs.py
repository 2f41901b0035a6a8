"""Communication-aware tracking over the real radio process (§3.3): RDP against naive policies.

The RDP robot measures its link's capacities from the bytes the radio delivers and uses
the controller table synthesised for the measured rates (:mod:`commflock.agents.tracking.behavior`);
:func:`verdict` checks the thesis's claims on the logs, one by one.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from commflock.bus.log import read_log
from commflock.bus.messages import BaseReceived, Status
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register, save_figure
from commflock.orchestrator.experiments.verdict import Part, qualitative

__all__ = ["claim_parts", "run_policy", "verdict"]


def run_policy(policy: str, out_dir: Path, *, duration_s: float | None = None, scenario: str = "track") -> dict:
    """Run the built-in ``scenario`` (``track``, or ``track-car``) with ``policy``; buffer,
    lag and stop figures."""
    from commflock.orchestrator.runtime.run import RunOptions, run_scenario
    from commflock.orchestrator.scenarios import resolve_scenario

    base = resolve_scenario(scenario).with_overrides(duration_s=duration_s)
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
    late = t >= 0.5 * t[-1]  # the second half: after the rates have been measured
    tables = [s.extra.get("table_rho") for s in statuses]
    return {
        "policy": policy, "t": t, "buffer": buf, "lag": lag,
        "buffer_mean_bytes": float(buf.mean()), "buffer_final_bytes": float(buf[-1]),
        "buffer_max_first_half_bytes": float(buf[~late].max()), "buffer_max_second_half_bytes": float(buf[late].max()),
        "lag_rms_m": float(np.sqrt(np.mean(lag ** 2))), "lag_mean_m": float(lag.mean()),
        "lag_mean_second_half_m": float(lag[late].mean()),
        "lag_range_second_half_m": [float(lag[late].min()), float(lag[late].max())],
        "stop_share": float(np.mean([s.mode == "stop" for s in statuses])),
        "stops": int(sum(b.mode == "stop" and a.mode != "stop" for a, b in zip(statuses[:-1], statuses[1:]))),
        "parked_ticks": int(sum(bool(s.extra.get("parked")) for s in statuses)),
        "modes": sorted({s.mode for s in statuses}),
        "received_bytes": int(received),
        "c_d_bps": last.get("c_d_bps"), "c_s_bps": last.get("c_s_bps"),
        "rho_measured": last.get("rho_measured"), "table_rho_final": last.get("table_rho"),
        "table_switches": int(sum(a != b for a, b in zip(tables[:-1], tables[1:]))),
        "rates_in_model": last.get("rates_in_model"),
        "table_far_final": bool(last.get("table_far")),
    }


def verdict(figures: dict, rate_bps: float) -> tuple[bool, dict[str, bool]]:
    """Whether the runs show what the thesis claims, claim by claim.

    ``figures`` maps each policy to the figures of :func:`run_policy`; ``rate_bps`` is the
    data rate. The RDP run must keep its buffer bounded (no higher in the second half than
    in the first, or within 5 s of data, and ending far below never-stop's), keep the lag
    oscillating around zero in the second half (mean within 1 m, both signs), stop for a
    sensible share (20-80 %); never stopping must let the buffer grow and stopping
    whenever data wait must lose the reference (mean lag below -5 m).
    """
    rdp, never, eager = figures["rdp"], figures["never-stop"], figures["stop-when-buffered"]
    five_s = 5.0 * rate_bps / 8.0
    lo, hi = rdp["lag_range_second_half_m"]
    checks = {
        "buffer_bounded": rdp["buffer_max_second_half_bytes"] <= max(rdp["buffer_max_first_half_bytes"], five_s)
        and rdp["buffer_final_bytes"] <= 0.25 * never["buffer_final_bytes"],
        "lag_around_zero": abs(rdp["lag_mean_second_half_m"]) < 1.0 and lo < 0.0 < hi,
        "stop_share_sensible": 0.2 <= rdp["stop_share"] <= 0.8,
        "never_stop_buffer_grows": never["buffer_final_bytes"] >= rdp["buffer_final_bytes"] + five_s,
        "eager_stop_loses_reference": eager["lag_mean_m"] < -5.0,
    }
    return all(checks.values()), checks


def claim_parts(figures: dict, rate_bps: float) -> list[Part]:
    """The claims of :func:`verdict` as parts, each with its measured value and bar."""
    rdp, never, eager = figures["rdp"], figures["never-stop"], figures["stop-when-buffered"]
    five_s = 5.0 * rate_bps / 8.0
    return [
        qualitative("rdp: buffer bounded", "second-half buffer max / max(first-half max, 5 s of data)",
                    rdp["buffer_max_second_half_bytes"] / max(rdp["buffer_max_first_half_bytes"], five_s), at_most=1.0,
                    why="no higher in the second half than in the first"),
        qualitative("rdp: buffer far below never-stop's", "final buffer / never-stop's",
                    rdp["buffer_final_bytes"] / max(never["buffer_final_bytes"], 1.0), at_most=0.25,
                    why="a quarter of never-stop's at most"),
        qualitative("rdp: lag around zero", "|mean lag| over the second half", abs(rdp["lag_mean_second_half_m"]),
                    at_most=1.0, unit="m", why="within 1 m, about a robot length"),
        qualitative("rdp: stops for a share", "share of time stopped", rdp["stop_share"], at_least=0.2, at_most=0.8,
                    why="neither never nor always"),
        qualitative("never-stop: buffer grows", "final buffer above rdp's [bytes]",
                    never["buffer_final_bytes"] - rdp["buffer_final_bytes"], at_least=five_s, unit="B",
                    why="by 5 s of data at least"),
        qualitative("stop-when-buffered: loses the reference", "mean lag", eager["lag_mean_m"], at_most=-5.0,
                    unit="m", why="5 m behind on average"),
    ]


@register("track-radio", title="Communication-aware tracking over the radio process vs naive policies",
          ran_as="processes", extension=True,
          thesis="(The project's: §3.3's controller over the radio process, against naive policies.) Stopping at good points with the RDP controller keeps the buffer bounded and the lag oscillating "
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
    from commflock.orchestrator.scenarios import resolve_scenario

    rate_bps = resolve_scenario("track").groups[0].settings.behavior.rate_bps
    ok, checks = verdict(figures, rate_bps)
    figures["checks"] = checks
    rdp, never, eager = figures["rdp"], figures["never-stop"], figures["stop-when-buffered"]
    failed = [name for name, passed in checks.items() if not passed]
    rho = rdp["rho_measured"]
    note = (f"rdp: lag mean {rdp['lag_mean_m']:+.2f} m (second half {rdp['lag_mean_second_half_m']:+.2f}, "
            f"range {rdp['lag_range_second_half_m'][0]:.1f} to {rdp['lag_range_second_half_m'][1]:.1f} m; rms "
            f"{rdp['lag_rms_m']:.1f}), buffer mean {rdp['buffer_mean_bytes'] / 1000:.1f} kB (max "
            f"{rdp['buffer_max_first_half_bytes'] / 1000:.1f} / {rdp['buffer_max_second_half_bytes'] / 1000:.1f} kB in "
            f"the first / second half, final {rdp['buffer_final_bytes'] / 1000:.1f}), stopped {rdp['stop_share']:.0%}; "
            f"measured c_d {rdp['c_d_bps']:.0f} and c_s {rdp['c_s_bps']:.0f} bit/s for a rate of {rate_bps:.0f} "
            f"(rho {'n/a' if rho is None else f'{rho:.2f}'}; table rho {rdp['table_rho_final']}, "
            f"{rdp['table_switches']} switches). never-stop: buffer ends at {never['buffer_final_bytes'] / 1000:.1f} kB, "
            f"lag rms {never['lag_rms_m']:.2f} m; stop-when-buffered: lag mean {eager['lag_mean_m']:.1f} m, buffer ends "
            f"at {eager['buffer_final_bytes'] / 1000:.1f} kB"
            + (f". Failed: {', '.join(failed)}" if failed else ""))
    return ReproductionResult(figures=figures, parts=claim_parts(figures, rate_bps), note=note)
