"""Robot-to-robot messages by radio (the project's extension): fig4.7 and fig4.14 as rows.

Each row runs its built-in scenario three times, lock-step
(:mod:`commflock.orchestrator.experiments.r2r_rows`): robot-to-robot messages ``ideal`` (the
bus, as the thesis's figures assume), then through the radio in the ``lab`` and the
``corridor`` fields, and the radio-lab run a second time. fig4.7 flocks with yielding, so
its robot-to-robot traffic is the yield notices; fig4.14's formation is steered by its
leader's heading flooding hop by hop. Measured from the logs, for each field:

* contacts: none (Thm. 4.4.1; safe regions come from sensed positions, a lost notice
  leaves the bisector: docs/behaviors.md, "Robot-to-robot messages over the radio");
* frames lost: some, and as many as the link budget says: the share lost against the mean
  of ``1 - PRR`` over the frames sent, the PRR the radio evaluated for each at the bodies'
  positions (policy ``sampled``; the frames' PRRs differ, and a sum of unequal Bernoulli
  draws varies less than a binomial of their mean, so the binomial band is the wider one);
* what the robots do: fig4.7's iterations to the goal, fig4.14's formation error, under
  radio against ideal, within the thesis's "about" precision (20 %);
* reproducible: the second radio-lab run equals the first at every tick, positions and
  every frame's PRR and arrival, bit for bit.

The picture: each field's run over the ideal one's trajectories, and at the tick with the
most frames lost the links of that tick coloured by PRR, the lost frames crossed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from commflock.bus.messages import R2RFrames
from commflock.orchestrator.experiments import r2r_rows
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register, save_figure
from commflock.orchestrator.experiments.verdict import ABOUT_RELATIVE, bound, qualitative, sampled
from commflock.orchestrator.logs.flock_metrics import Trajectories, load_trajectories

__all__ = ["differing_ticks", "measure"]

#: the radio fields each row runs in (r2r_rows.VARIANTS' radio entries)
FIELDS = tuple(env for delivery, env in r2r_rows.VARIANTS if delivery == "radio")


def differing_ticks(first: Path, second: Path) -> int:
    """Ticks at which two runs' world states (poses) or robot-to-robot records (PRR, arrival) differ, bit for bit.

    A tick logged by one run only counts as differing.
    """
    a, b = load_trajectories(first / "log.mcap"), load_trajectories(second / "log.mcap")
    ticks = set(a.ticks.tolist()) ^ set(b.ticks.tolist())
    common = np.intersect1d(a.ticks, b.ticks)
    ia, ib = np.searchsorted(a.ticks, common), np.searchsorted(b.ticks, common)
    moved = np.any(a.positions[ia] != b.positions[ib], axis=(1, 2))
    ticks |= set(common[moved].tolist())
    ra = {r.k: (r.prr, r.arrival, r.sender, r.receiver) for r in r2r_rows.frame_records(first)}
    rb = {r.k: (r.prr, r.arrival, r.sender, r.receiver) for r in r2r_rows.frame_records(second)}
    ticks |= {k for k in ra.keys() | rb.keys() if ra.get(k) != rb.get(k)}
    return len(ticks)


def measure(name: str, out_dir: Path) -> dict[str, Any]:
    """The three runs' figures (``r2r_rows.row``) by field (``"ideal"`` for the bus) and the rerun's differing ticks."""
    runs = {env or "ideal": r2r_rows.row(name, delivery, env, out_dir) for delivery, env in r2r_rows.VARIANTS}
    again = r2r_rows.run_folder(name, "radio", FIELDS[0], out_dir, again=True)
    return {"runs": runs, "rerun_differing_ticks": differing_ticks(Path(runs[FIELDS[0]]["folder"]), again)}


def _lost(run: dict) -> tuple[int, int]:
    """(frames sent, frames lost) over every family."""
    return sum(c["sent"] for c in run["frames"].values()), sum(c["lost"] for c in run["frames"].values())


def _radio_parts(m: dict[str, Any], what: tuple[str, str, float, str]) -> list:
    """The parts common to both rows; ``what`` names the behaviour figure compared with ideal:
    (part name, key of the run's figures, bar half-width, why)."""
    label, key, half, why = what
    ideal = m["runs"]["ideal"]
    parts = []
    for env in FIELDS:
        run = m["runs"][env]
        c = run["contacts"]
        sent, lost = _lost(run)
        parts.append(bound(f"{env}: no collisions (contacts, agent and obstacle)", c["agent_agent"] + c["agent_obstacle"],
                           at_most=0))
        parts.append(bound(f"{env}: frames are lost and counted (frames lost)", lost, at_least=1))
        parts.append(sampled(f"{env}: frames lost as the link budget says (share lost)", run["expected_lost"] / sent,
                             lost / sent, n=sent, formula="mean of 1 - PRR over the frames sent"))
        if key == "iterations":
            ratio = None if run[key] is None or ideal[key] is None else run[key] / ideal[key]
            parts.append(qualitative(f"{env}: {label}", "radio / ideal", ratio, at_least=1 - half, at_most=1 + half,
                                     why=why))
        else:
            parts.append(qualitative(f"{env}: {label}", "radio - ideal [m]", run[key] - ideal[key], at_least=-half,
                                     at_most=half, why=why, unit="m"))
    parts.append(bound(f"reproducible: a second {FIELDS[0]} run (ticks differing)", m["rerun_differing_ticks"], at_most=0))
    return parts


def _busiest_tick(records: list[R2RFrames]) -> int:
    """The tick with the most frames lost (the first of equals; the busiest tick when none was lost)."""
    return max(records, key=lambda r: (sum(a < 0 for a in r.arrival), len(r.prr), -r.k)).k


def _picture(name: str, m: dict[str, Any], out_dir: Path, repro_id: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from commflock.orchestrator.views.links import draw_links, frame_links, prr_colorbar
    from commflock.orchestrator.views.render import draw_map

    ideal = load_trajectories(Path(m["runs"]["ideal"]["folder"]) / "log.mcap")
    fig, axes = plt.subplots(2, len(FIELDS), figsize=(6.5 * len(FIELDS), 11), gridspec_kw={"height_ratios": [1.1, 1]})
    for col, env in enumerate(FIELDS):
        folder = Path(m["runs"][env]["folder"])
        tr = load_trajectories(folder / "log.mcap")
        records = r2r_rows.frame_records(folder)
        k = _busiest_tick(records)
        t = int(np.searchsorted(tr.ticks, k))
        top, zoom = axes[0, col], axes[1, col]
        draw_map(top, tr.scenario)
        for i in range(tr.positions.shape[1]):
            top.plot(*ideal.positions[:, i].T, color="0.6", lw=0.6, ls="--")
            top.plot(*tr.positions[:, i].T, color=f"C{i % 10}", lw=0.8)
        top.plot(*tr.positions[t].T, "k.", ms=4)
        lo, hi = _window(tr.positions[t])
        top.plot([lo[0], hi[0], hi[0], lo[0], lo[0]], [lo[1], lo[1], hi[1], hi[1], lo[1]], color="k", lw=0.7, ls=":")
        top.set_title(f"{name}, radio in the {env} field (dashed grey: ideal delivery); box: tick {k}", fontsize=9)
        draw_map(zoom, tr.scenario)
        links = frame_links(next(r for r in records if r.k == k), tr.positions[t])
        mappable = draw_links(zoom, links)
        zoom.plot(*tr.positions[t].T, "o", color="k", ms=5, zorder=5)
        zoom.set_xlim(lo[0], hi[0])
        zoom.set_ylim(lo[1], hi[1])
        prr_colorbar(fig, mappable, zoom)
        if links.lost.any():
            zoom.legend(loc="upper left", fontsize=7)
        zoom.set_title(f"tick {k}: {len(links)} frames to receivers in range, {int(links.lost.sum())} lost "
                       f"(least PRR {links.prr.min():.3f})", fontsize=9)
    save_figure(fig, out_dir, repro_id)


def _window(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A square about ``pts`` [m] with a metre to spare: the zoomed map's corners."""
    centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
    half = float(np.ptp(pts, axis=0).max()) / 2 + 1.0
    return centre - half, centre + half


def _runs_note(m: dict[str, Any], behaviour: str) -> str:
    """The three runs in a sentence each: contacts, the behaviour figure, frames sent / lost (1 - PRR summed)."""
    out = []
    for env, run in m["runs"].items():
        c = run["contacts"]
        text = f"{env}: contacts {c['agent_agent']}, {c['agent_obstacle']}, min gap {run['min_gap_m']:.3f} m, {behaviour.format(**run)}"
        if run["frames"]:
            sent, lost = _lost(run)
            text += f", frames sent {sent}, lost {lost} (1 - PRR summed: {run['expected_lost']:.1f})"
        out.append(text)
    return "; ".join(out) + f"; a second {FIELDS[0]} run differs at {m['rerun_differing_ticks']} ticks"


@register("r2r-fig4.7", title="fig4.7 with yielding, yield notices by radio (lab, corridor) against ideal", ran_as="processes",
          extension=True,
          thesis="(The project's: robot-to-robot radio with §4.3.3 and Thm. 4.4.1.) Yield notices sent through the radio, each frame "
                 "delivered with the PRR of its link (§2.4.1): frames are lost, the flock stays collision-free and "
                 "reaches the goal in about as many iterations as with ideal delivery.")
def r2r_fig4_7(out_dir: Path) -> ReproductionResult:
    m = measure("fig4.7", out_dir)
    parts = _radio_parts(m, ("iterations to the goal as with ideal delivery", "iterations", ABOUT_RELATIVE,
                             "the thesis states fig4.7's count as 'about' (±20 %): a change within it is one the "
                             "thesis could not tell apart"))
    _picture("fig4.7", m, out_dir, "r2r-fig4.7")
    note = (_runs_note(m, "{iterations} iterations to the goal") + ". Lost notices change which neighbour yields to "
            "whom, so the flock takes another path; safety does not rest on a notice (the safe regions come from "
            "sensed positions, a lost notice leaves the bisector).")
    return ReproductionResult(figures=m, parts=parts, note=note)


@register("r2r-fig4.14", title="fig4.14's steering heading flooded by radio (lab, corridor) against ideal", ran_as="processes",
          extension=True,
          thesis="(The project's: robot-to-robot radio with §4.4.4 and Thm. 4.4.1.) The formation's heading told by its leader and "
                 "flooded hop by hop through the radio, each frame delivered with the PRR of its link: frames are lost, "
                 "the formation stays collision-free and keeps its spacing about as with ideal delivery.")
def r2r_fig4_14(out_dir: Path) -> ReproductionResult:
    m = measure("fig4.14", out_dir)
    d = m["runs"]["ideal"]["d_m"]
    parts = _radio_parts(m, ("formation error as with ideal delivery (mean nearest-neighbour distance - d)", "nn_error_m",
                             ABOUT_RELATIVE * d, f"within 20 % of the spacing d = {d:g} m, the 'about' precision "
                                                 "applied to the distance the formation holds (fig4.14-lib's bar on "
                                                 "the neighbour distances)"))
    _picture("fig4.14", m, out_dir, "r2r-fig4.14")
    note = (_runs_note(m, "formation error {nn_error_m:+.3f} m (spread {nn_std_m:.3f}), end centroid {centroid_end_m}")
            + ". Under radio the heading reaches the far side of the formation some hops later than a schedule change; "
            "a lost copy is made up by the other neighbours' copies.")
    return ReproductionResult(figures=m, parts=parts, note=note)
