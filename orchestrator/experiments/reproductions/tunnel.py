"""Robots as mobile relays round a bend of a tunnel (Fig. 1.6, the project's extension): runs of the swarm.

The course is ``tunnel-bend``: an L-shaped bore whose rock between the legs costs
``wall_loss_db`` a wall, eleven sensor nodes along it, one in the corner. Three gaps are
opened by failing nodes at tick 1 (the corner node; the corner and two nodes each side;
the corner and three each side), and for each the row runs one relay robot, then from the
narrower gap's least count (a wider gap needs no fewer) up to the planning figure, stopping
at the first count that reconnects: the windowed delivery ratio of
``summary.json``'s ``tunnel`` reaches 0.5 and the delivery ratio from then on is at least
``DELIVERY_BAR`` (the windowed ratio alone reaches 0.5 when the backlog made before the
chain existed arrives, even over a chain that then loses half its bytes). That count is
the least robots that reconnect the gap. One robot is the thesis's single-robot
positioning (its slot, the §3.2 sampling there, no chain). The least count is set beside the planning figure
(:func:`~commflock.agents.tunnel.placement.path_relays_needed`: the fewest relays whose
planned hops, path loss, walls and a shadowing margin, all reach 15 dB). A fault run
kills the middle one of four relays in the middle gap once the chain delivers (three
reconnect that gap). The picture
is the widest gap's last run (its least reconnecting count) at its end: links coloured by PRR, the routes in use.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from commflock.bus.scenario import FaultSpec, Scenario
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register, run_unless_finished, save_figure
from commflock.orchestrator.experiments.verdict import bound, qualitative

__all__ = ["BEND_COURSE", "GAPS", "bend_variant", "planned_relays"]

#: the built-in scenario the row runs
BEND_COURSE = "tunnel-bend"
#: the gaps: name -> the nodes failed at tick 1 (5 is the corner node)
GAPS: dict[str, tuple[int, ...]] = {"corner": (5,), "corner ±2": (3, 4, 5, 6, 7), "corner ±3": (2, 3, 4, 5, 6, 7, 8)}
#: the SNR every planned hop must reach for the planning figure [dB] (a 50-byte frame's PRR is 0.999 there)
REQUIRED_SNR_DB = 15.0
#: the most relays tried where the planning gives no figure
MAX_RELAYS = 4
#: the delivery ratio after reconnecting a count must reach to reconnect the gap: a route of
#: seven hops at the PRR 0.97 the sampled slots aim for delivers 0.81
DELIVERY_BAR = 0.8
#: the fault run: its gap, its relays, and the tick the middle one is killed (after the chain delivers)
FAULT_GAP = "corner ±2"
FAULT_RELAYS = 4
FAULT_TICK = 300
FAULT_DURATION_S = 90.0


def _relay_group(scenario: Scenario) -> int:
    return next(i for i, g in enumerate(scenario.groups) if g.behavior == "relay")


def bend_variant(base: Scenario, failed: tuple[int, ...], relays: int, *, kill_middle_at: int | None = None) -> Scenario:
    """``base`` with the nodes ``failed`` killed at tick 1 and ``relays`` robots (the middle one
    killed at ``kill_middle_at`` if given)."""
    gi = _relay_group(base)
    groups = tuple(replace(g, count=relays) if i == gi else g for i, g in enumerate(base.groups))
    faults = [FaultSpec(action="kill", target=f"agent/{n}", at_tick=1) for n in failed]
    first_relay = sum(g.count for g in groups[:gi])
    out = replace(base, groups=groups, faults=tuple(faults))
    if kill_middle_at is not None:
        out = replace(out, faults=out.faults + (FaultSpec(action="kill", target=f"agent/{first_relay + relays // 2}",
                                                          at_tick=kill_middle_at),),
                      duration_s=FAULT_DURATION_S)
    return out


def planned_relays(scenario: Scenario, failed: tuple[int, ...]) -> tuple[int | None, float]:
    """The planning figure for a gap (relays, None beyond 6) and the gap's length along the path [m]."""
    import shapely

    from commflock.agents.tunnel.behavior import planned_snr, tunnel_layout
    from commflock.agents.tunnel.placement import gap_ends, path_relays_needed

    layout = tunnel_layout(scenario)
    s = scenario.groups[_relay_group(scenario)].settings.behavior
    path = s.path
    ends = gap_ends(layout.group_a, layout.group_b, set(failed))
    a, b = layout.group_a[ends[0]], layout.group_b[ends[1]]
    line = shapely.LineString(path)
    length = abs(line.project(shapely.Point(b)) - line.project(shapely.Point(a)))
    need = path_relays_needed(path, a, b, REQUIRED_SNR_DB, snr_db=planned_snr(scenario, clearance_m=s.plan_clearance_m,
                                                                                margin_db=s.plan_margin_db),
                              step_m=s.plan_step_m)
    return need, round(float(length), 2)


def _run(scenario: Scenario, folder: Path) -> dict[str, Any]:
    """Run ``scenario`` into ``folder`` unless a finished run is there; its summary."""
    return json.loads((run_unless_finished(scenario, folder) / "summary.json").read_text())


def _figures(summary: dict[str, Any]) -> dict[str, Any]:
    t = summary["tunnel"]
    c = summary["collisions"]
    return {"reconnected_s": t["reconnected_s"], "delivery_ratio_after": t["delivery_ratio_after"],
            "throughput_Bps": t["throughput_Bps"], "data_frames": t["data_frames"],
            "dropped_bytes": t["dropped_bytes"], "contacts": int(c["agent_agent"]) + int(c["agent_obstacle"]),
            "recovery_s": t["recovery_s"], "relay_killed_s": t["relay_killed_s"],
            "windowed_ratio_min_after": t["windowed_ratio_min_after"]}


def _reconnects(run: dict[str, Any]) -> bool:
    return run["reconnected_s"] is not None and run["delivery_ratio_after"] >= DELIVERY_BAR


def _recovery_bound_s(scenario: Scenario, failed: tuple[int, ...], relays: int) -> float:
    """The time a re-plan needs [s]: the survivors' longest move between their slots at the top
    speed, the nine samples' dwell, a routing window to learn the new links and the 5 s
    delivery window to fill after the kill."""
    from commflock.agents.tunnel.behavior import planned_snr, tunnel_layout
    from commflock.agents.tunnel.placement import gap_ends, path_slots
    from commflock.orchestrator.logs.tunnel_log import WINDOW_S

    layout = tunnel_layout(scenario)
    g = scenario.groups[_relay_group(scenario)]
    s = g.settings.behavior
    ends = gap_ends(layout.group_a, layout.group_b, set(failed))
    a, b = layout.group_a[ends[0]], layout.group_b[ends[1]]
    snr = planned_snr(scenario, clearance_m=s.plan_clearance_m, margin_db=s.plan_margin_db)
    before = path_slots(s.path, a, b, relays, snr_db=snr, step_m=s.plan_step_m)
    after = path_slots(s.path, a, b, relays - 1, snr_db=snr, step_m=s.plan_step_m)
    survivors = [r for r in range(relays) if r != relays // 2]
    move = max(float(np.hypot(*(before[r] - after[i]))) for i, r in enumerate(survivors))
    dt = scenario.dt_s
    return round(move / g.v_max + s.n_samples * s.dwell_ticks * dt + s.window_ticks * dt + WINDOW_S, 2)


def _picture(folder: Path, out_dir: Path, repro_id: str, title: str) -> None:
    """The run's end: bore and walls, nodes (failed ones crossed), relay paths, links by PRR, routes in use."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from commflock.bus.log import read_log
    from commflock.bus.messages import Status
    from commflock.orchestrator.logs.flock_metrics import load_trajectories
    from commflock.orchestrator.views.render import draw_map
    from commflock.radio.model import RadioModel

    tr = load_trajectories(folder / "log.mcap")
    sc = tr.scenario
    kinds = [g.behavior for g in sc.groups for _ in range(g.count)]
    final = tr.positions[-1]
    alive = tr.alive[-1]
    hops: dict[int, dict[str, int]] = {}
    for st in read_log(folder / "log.mcap").decoded("commflock/*/agent/*/status", Status):
        hops[st.id] = {k: int(v) for k, v in st.extra.items() if k.startswith("next_hop_to_") and v is not None}
    links = RadioModel(sc).r2r.links
    live = [i for i in range(len(final)) if alive[i]]
    i, j = np.triu_indices(len(live), k=1)
    a, b = final[np.array(live)[i]], final[np.array(live)[j]]
    prr = links.prr(a, b)
    keep = prr >= 0.05

    fig, ax = plt.subplots(figsize=(8, 8))
    draw_map(ax, sc)
    segs = LineCollection(np.stack([a[keep], b[keep]], axis=1), cmap="viridis", norm=plt.Normalize(0.0, 1.0),
                          linewidths=3.0, alpha=0.85, zorder=1)
    segs.set_array(prr[keep])
    ax.add_collection(segs)
    fig.colorbar(segs, ax=ax, shrink=0.7, label="link PRR (50-byte frame) at the run's end")
    from commflock.agents.tunnel.behavior import tunnel_layout

    # the two directions bowed apart, so that a hop used both ways shows both arrows
    for dest, colour, bow in zip(tunnel_layout(sc).destinations, ("crimson", "darkorange"), (0.25, -0.25)):
        key = f"next_hop_to_{dest}"
        for node in live:
            nh = hops.get(node, {}).get(key, -1)
            if nh >= 0 and nh != node and alive[nh]:
                ax.annotate("", xy=final[nh], xytext=final[node],
                            arrowprops=dict(arrowstyle="->", color=colour, lw=1.3, alpha=0.9,
                                            connectionstyle=f"arc3,rad={bow}"), zorder=3)
        ax.plot([], [], color=colour, lw=2, label=f"next hops in use towards sink {dest}")
    for k in range(len(final)):
        if kinds[k] == "relay":
            ax.plot(*tr.positions[:, k].T, color="tab:blue", lw=0.8, alpha=0.6, ls=":")
            ax.plot(*final[k], "s", color="tab:blue" if alive[k] else "grey", ms=7)
        else:
            ax.plot(*final[k], "o", color="k" if alive[k] else "grey", ms=5)
            if not alive[k]:
                ax.plot(*final[k], "x", color="red", ms=10, mew=2)
    ax.plot([], [], "o", color="k", label="sensor node")
    ax.plot([], [], "x", color="red", mew=2, label="failed node")
    ax.plot([], [], "s", color="tab:blue", label="relay robot (dotted: its path)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    save_figure(fig, out_dir, repro_id)


@register("fig1.6-tunnel", title="Relay robots reconnect a tunnel's sensor network round a bend (extension of Fig. 1.6)",
          ran_as="processes", extension=True,
          thesis="Fig. 1.6, §1 (motivation): robots sent into a tunnel place themselves to reconnect two "
                 "disconnected sensor networks; not measured in the thesis, whose §3.2 positions one robot.")
def fig1_6_tunnel(out_dir: Path) -> ReproductionResult:
    from commflock.orchestrator.scenarios import resolve_scenario

    base = resolve_scenario(BEND_COURSE)
    runs: dict[str, dict[str, Any]] = {}
    least: dict[str, int | None] = {}
    planned: dict[str, int | None] = {}
    lengths: dict[str, float] = {}
    floor = 1
    for name, failed in GAPS.items():
        planned[name], lengths[name] = planned_relays(base, failed)
        least[name] = None
        runs[name] = {}
        # one robot (the baseline) always; then from the narrower gap's least count up to the planned one
        for m in [1] + list(range(max(2, floor), (planned[name] or MAX_RELAYS) + 1)):
            folder = out_dir / "tunnel-runs" / f"{'-'.join(map(str, failed))}-m{m}"
            runs[name][m] = _figures(_run(bend_variant(base, failed, m), folder))
            if _reconnects(runs[name][m]):
                least[name] = floor = m
                break
    failed = GAPS[FAULT_GAP]
    fault = _figures(_run(bend_variant(base, failed, FAULT_RELAYS, kill_middle_at=FAULT_TICK),
                          out_dir / "tunnel-runs" / f"{'-'.join(map(str, failed))}-m{FAULT_RELAYS}-kill"))
    recovery_bar = _recovery_bound_s(base, failed, FAULT_RELAYS)
    widest = list(GAPS)[-1]
    shown = max(runs[widest])  # the least count that reconnects, or the most tried
    _picture(out_dir / "tunnel-runs" / f"{'-'.join(map(str, GAPS[widest]))}-m{shown}", out_dir,
             "fig1.6-tunnel", f"{BEND_COURSE}, gap '{widest}' ({lengths[widest]} m along the bore): "
                              f"{shown} relays, at the run's end")
    ordered = [least[g] if least[g] is not None else (planned[g] or MAX_RELAYS) + 1 for g in GAPS]
    single = runs[widest][1]
    parts = [bound(f"least robots that reconnect, gap '{g}' ({lengths[g]} m), at most the planned {planned[g]}",
                   least[g], at_most=planned[g] if planned[g] is not None else MAX_RELAYS) for g in GAPS]
    parts += [
        qualitative("robots needed rise with the gap", "least robots, widest gap less narrowest",
                    ordered[-1] - ordered[0], at_least=1,
                    why="round the bend a gap wider by a node on each side lengthens two hops by 6 m"),
        qualitative("the single robot (the thesis's positioning) does not reconnect the widest gap",
                    "its delivery ratio after reconnecting (0: never reconnected)",
                    single["delivery_ratio_after"] if single["reconnected_s"] is not None else 0.0,
                    at_most=DELIVERY_BAR, why="the bar a count must pass to reconnect"),
        bound("no collisions (contacts, every run)", sum(r["contacts"] for g in runs.values() for r in g.values())
              + fault["contacts"], at_most=0),
        qualitative("the rest re-plan after a relay dies", "recovery after the kill [s]", fault["recovery_s"],
                    at_most=recovery_bar, unit="s",
                    why="the survivors' longest move at top speed, the nine samples' dwell, a routing window "
                        "and the 5 s delivery window"),
    ]
    rows = "; ".join(
        f"gap '{g}' ({lengths[g]} m, planned {planned[g]}): "
        + ", ".join(f"{m} relay{'s' if m > 1 else ''} "
                    + (f"windowed ratio 0.5 at {r['reconnected_s']} s, delivery after {r['delivery_ratio_after']:.3f}, "
                       f"{r['throughput_Bps']:.0f} B/s" if r["reconnected_s"] is not None else "never 0.5")
                    for m, r in runs[g].items())
        for g in GAPS)
    note = (f"{BEND_COURSE}: {rows}. A count reconnects when its delivery after the windowed ratio reached 0.5 "
            f"is at least {DELIVERY_BAR}: least robots " + ", ".join(f"'{g}' {least[g]}" for g in GAPS)
            + f". The single robot (the thesis's positioning, §3.2 sampling at its slot) reconnects "
            f"{sum(1 for g in GAPS if _reconnects(runs[g][1]))} of {len(GAPS)} gaps. Fault (gap '{FAULT_GAP}', "
            f"{FAULT_RELAYS} relays, the middle one killed at "
            f"{fault['relay_killed_s']} s): windowed ratio down to {fault['windowed_ratio_min_after']}, recovered "
            f"in {fault['recovery_s']} s (bar {recovery_bar} s)")
    figures = {"gaps": {g: {"failed": list(GAPS[g]), "length_m": lengths[g], "planned": planned[g],
                            "least": least[g], "runs": {str(m): r for m, r in runs[g].items()}} for g in GAPS},
               "fault": fault, "recovery_bar_s": recovery_bar}
    return ReproductionResult(figures=figures, parts=parts, note=note)
