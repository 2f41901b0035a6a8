"""Reproductions of communication-aware trajectory tracking, thesis §3.3 (Figures 3.9-3.13).

The controller is the one the rule of :mod:`commflock.agents.tracking.choice` picks: relaxed
dynamic programming (Algorithm 1, with the parameters of §3.3.4: ``tau = 0.1 s``,
``k_v = 100``, ``R = 1``, ``Q = diag(1, 0, 1, 5, 0)``, ``alpha = 2``, ``lambda = 0.9``) run
once to 150 iterations, and among ``Pi_k`` for ``k = 80, 85, ..., 150`` and every table
policy the controller of least simulated closed-loop cost (the thesis used ``Pi_100`` and
its own policy, which drives after some counts and not after others: docs/tracking.md).
The syntheses are cached on disk (:func:`commflock.agents.tracking.model.rdp_iterates_or_load`,
keyed by a hash of the parameters). The buffer rates are ``r - c_s = -1`` and
``r - c_d = +1``: the thesis prints the opposite signs, which contradict its own model
``c_d < r < c_s``. The closed loop is simulated with 100 sub-steps per sample and the
buffer clamped at 0.
"""

from __future__ import annotations

import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from commflock.agents.tracking.choice import (  # noqa: E402
    CANDIDATE_COUNTS,
    CHOSEN,
    Choice,
    candidate_table,
    choose,
    closed_loop_cost,
)
from commflock.agents.tracking.rdp.criterion import UntilCriterion, run_until_criterion  # noqa: E402
from commflock.agents.tracking.rdp.result import RDPResult  # noqa: E402
from commflock.agents.tracking.model import (  # noqa: E402
    DRIVE,
    POLICIES,
    STOP,
    THESIS_PARAMS,
    TrackingController,
    TrackingParams,
    controller_from_result,
    rdp_iterates_or_load,
    rdp_or_load,
)
from commflock.agents.analysis.tracking_sim import (  # noqa: E402
    Disturbances,
    SimResult,
    limit_cycle,
    never_stop_policy,
    simulate,
    stop_when_buffered_policy,
    summarise,
    unicycle_path,
)
from commflock.orchestrator.experiments.verdict import about, bound, printed, qualitative  # noqa: E402
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register, save_figure  # noqa: E402

__all__ = ["PARAMS", "CACHE_DIR", "POLICY", "COUNTS", "synthesis", "chosen", "clear_synthesis_cache"]

PARAMS: TrackingParams = THESIS_PARAMS
"""Parameters of every reproduction here (tests may substitute fewer iterations)."""
CACHE_DIR: Path | None = None
"""Where the synthesised controller is cached; None: :func:`commflock.agents.tracking.model.default_cache_dir`."""
POLICY = CHOSEN
"""Controller of the figures: the rule's pick (:data:`commflock.agents.tracking.choice.CHOSEN`), or
one table policy (see :meth:`TrackingController.from_rdp`) read from ``Pi_k`` after ``PARAMS.iterations``."""
COUNTS: tuple[int, ...] = CANDIDATE_COUNTS
"""The rule's candidate iteration counts; the largest is also the cap of the literal loop of fig3.9."""

EXTRA_DATA_T = 40.0  # s, when the buffer disturbance of Fig. 3.12 arrives
EXTRA_DATA = 3.0  # data units (the thesis does not state the amount)
THESIS_PERIOD = 5.6  # s, Fig. 3.12
_MEMO: dict[tuple, object] = {}


def clear_synthesis_cache() -> None:
    """Forget the syntheses, choices and checks memoised in this process (the disk cache stays)."""
    _MEMO.clear()


def _memo(key: tuple, make):
    full = (key, PARAMS, COUNTS, None if CACHE_DIR is None else str(CACHE_DIR))
    if full not in _MEMO:
        _MEMO[full] = make()
    return _MEMO[full]


def synthesis(params: TrackingParams | None = None) -> tuple[RDPResult, float]:
    """The relaxed-DP result for ``params`` (default :data:`PARAMS`) and the seconds it took
    to get it here (synthesis, or loading from the cache); memoised per process."""
    p = params or PARAMS

    def make() -> tuple[RDPResult, float]:
        start = time.perf_counter()
        result = rdp_or_load(p, CACHE_DIR)
        return result, time.perf_counter() - start

    return _memo(("synthesis", p), make)


def _iterates() -> dict[int, RDPResult]:
    """``Pi_k`` for every ``k`` in :data:`COUNTS` (one run, cached on disk)."""
    return _memo(("iterates",), lambda: rdp_iterates_or_load(PARAMS, COUNTS, CACHE_DIR))


def chosen() -> Choice:
    """The rule's controller for :data:`PARAMS` among :data:`COUNTS` and every policy; memoised."""
    return _memo(("chosen",), lambda: choose(_iterates(), PARAMS))


def _controller(policy: str | None = None) -> TrackingController:
    policy = policy or POLICY
    if policy == CHOSEN:
        return chosen().controller
    result, _ = synthesis()
    return controller_from_result(result, PARAMS, policy=policy)


def _csv_rows(sim: SimResult) -> list[list]:
    rows = []
    for n in range(sim.mode.size):
        x = sim.x[n]
        rows.append([round(float(sim.t[n]), 3), int(sim.mode[n]), float(x[0]), float(x[1]), float(x[3])])
    return rows


# --------------------------------------------------------------------------- Fig. 3.9


def _literal_loop() -> UntilCriterion:
    """Algorithm 1 while (3.10), decided exactly, is not fulfilled, up to ``max(COUNTS)``."""
    return _memo(("until",), lambda: run_until_criterion(
        PARAMS.modes(), PARAMS.Q, PARAMS.R, alpha_low=1.0 / PARAMS.alpha, alpha_high=PARAMS.alpha,
        discount=PARAMS.discount, cap=max(COUNTS)))


@register(
    "fig3.9",
    title="Number of kept switching sequences N_k in relaxed DP (alpha = 2, lambda = 0.9)",
    thesis="N_k stops growing after about 50 iterations, indicating that (3.10) is fulfilled; "
    "without discarding, M_k = 2^k.",
)
def fig3_9(out_dir: Path) -> ReproductionResult:
    result, seconds = synthesis()
    until = _literal_loop()
    k = np.arange(1, result.n_k.size + 1)
    n_k = result.n_k
    peak = int(n_k.max())
    k_peak = int(k[np.argmax(n_k)])
    k_plateau = int(k[np.argmax(n_k >= 0.9 * peak)])  # first k within 10 % of the peak
    late = n_k[k > k_plateau]
    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    ax.semilogy(k, 2.0**k, "k--", label="$M_k = 2^k$ (no discarding)")
    ax.semilogy(k, n_k, "b-", label="$N_k$ (relaxed DP)")
    ax.set_xlabel("iteration $k$")
    ax.set_ylabel("number of matrices")
    ax.set_ylim(0.8, 2.0 ** (k[-1] + 2))
    ax.axvline(k_plateau, color="0.7", lw=0.8)
    ax.legend(loc="upper left")
    ax.set_title(r"$\bar\alpha = \underline{\alpha}^{-1} = %g$, $\lambda = %g$" % (PARAMS.alpha, PARAMS.discount))
    save_figure(fig, out_dir, "fig3.9")
    st = result.stats
    ratio = result.criterion_ratio
    figures = {
        "iterations": int(k[-1]),
        "n_k_final": int(n_k[-1]),
        "n_k_peak": peak,
        "k_peak": k_peak,
        "k_within_10pct_of_peak": k_plateau,
        "n_k_after_plateau_min": int(late.min()) if late.size else None,
        "n_k_after_plateau_max": int(late.max()) if late.size else None,
        "criterion_3_10_first_k": result.first_criterion_k,
        "criterion_3_10_held_iterations": int(result.criterion.sum()),
        "criterion_lower_ratio_final": float(ratio[-1, 0]),
        "criterion_upper_ratio_final": float(ratio[-1, 1]),
        "bracket_held_iterations": int(np.sum(np.all(result.bracket_ratio <= 1.0 + 1e-5, axis=1))),
        "bracket_max_ratios": [float(result.bracket_ratio[:, 0].max()), float(result.bracket_ratio[:, 1].max())],
        "value_change_last10_max": float(np.nanmax(result.value_change[-10:])),
        "value_change_last10_min": float(np.nanmin(result.value_change[-10:])),
        "relative_tolerance": result.tol,
        "seconds_to_obtain": round(seconds, 2),
        "stats": {name: getattr(st, name) for name in st.__dataclass_fields__},
    }
    last = until.checks[-10:]
    lower = [c.lower_ratio for c in last]
    upper = [c.upper_ratio for c in last]
    figures["criterion_3_10_exact"] = {
        "cap": max(COUNTS),
        "held_at": until.held_at,
        "iterations_run": until.iterations,
        **until.outcomes,
        "lower_ratio_last10": [min(lower), max(lower)],
        "upper_ratio_last10": [min(upper), max(upper)],
        "sides_broken_last10": sorted({c.side for c in last if c.side is not None}),
    }
    parts = [about("iterations until N_k stops growing", 50, k_plateau),
             bound(f"iterations at which (3.10) holds, exact test, k <= {until.iterations}",
                   0 if until.held_at is None else 1, at_least=1)]
    if until.held_at is not None:
        literal = f"it first held at k = {until.held_at}"
    else:
        o = until.outcomes
        literal = (
            f"it never held up to the cap of k = {until.iterations}: a state breaking it was found at "
            f"{o['failed']} iterations ({o['undecided']} undecided), over the last 10 the lower side missing by "
            f"{100 * (min(lower) - 1):.1f}-{100 * (max(lower) - 1):.1f} % and the upper by "
            f"{100 * (min(upper) - 1):.1f}-{100 * (max(upper) - 1):.1f} % (max ratio - 1)"
        )
    note = (
        f"N_k grows to a peak of {peak} at k = {k_peak} (within 10 % of it from k = {k_plateau}) and "
        f"then stays at {figures['n_k_after_plateau_min']}-{figures['n_k_after_plateau_max']} "
        f"(N_{int(k[-1])} = {int(n_k[-1])}), "
        f"against 2^k; the thesis reports N_k stops growing after about 50 iterations, indicating (3.10). "
        f"Run literally, while (3.10) is not fulfilled, with (3.10) decided exactly at every iteration (a state "
        f"breaking it, or LMI certificates that it holds; agents/tracking/rdp/criterion.py), {literal}. "
        f"V_k has not settled, it still "
        f"moves by {100 * (figures['value_change_last10_min'] - 1):.0f}-"
        f"{100 * (figures['value_change_last10_max'] - 1):.0f} % between the last 10 iterations at some direction "
        "(the discarding keeps a different subset each time), and (3.10) misses by that order; not the SDP "
        "tolerance or the singular Q (see agents/tracking/rdp/__init__.py). What Algorithm 1 guarantees, V_k between the "
        "alpha_low and alpha_high propagations of V_{k-1} (so alpha_low V*_k <= V_k <= alpha_high V*_k), held "
        f"in {figures['bracket_held_iterations']} of {int(k[-1])} iterations. So the plateau, not (3.10), is "
        "what stops the growth. N_k depends on the SDP tolerance (relative 1e-6 here; 1e-2 gives a plateau "
        "near 100)."
    )
    rows = [[int(kk), int(nn), float(2.0**kk), float(a), float(b)] for kk, nn, (a, b) in zip(k, n_k, ratio)]
    return ReproductionResult(
        figures, parts, note, ("k", "n_k", "two_pow_k", "criterion_lower", "criterion_upper"), rows
    )


# --------------------------------------------------------------------------- Fig. 3.10


@register(
    "fig3.10",
    title="Control law on the slice phi = -v_ref, Delta_I = 0 (u forced to 0 where stopping)",
    thesis="A stop region for small Delta; for decreasing Delta the controller accelerates, and "
    "for too large Delta it slows the robot down.",
)
def fig3_10(out_dir: Path) -> ReproductionResult:
    ctl = _controller()
    deltas = np.linspace(-10.0, 10.0, 201)
    zs = np.linspace(0.0, 2.0, 81)
    dd, zz = np.meshgrid(deltas, zs)
    x = np.column_stack(
        [dd.ravel(), np.full(dd.size, -PARAMS.v_ref), np.zeros(dd.size), zz.ravel(), np.ones(dd.size)]
    )
    sigma, u = ctl.act_many(x)
    u = np.where(sigma == STOP, 0.0, u).reshape(dd.shape)
    sigma = sigma.reshape(dd.shape)
    fig = plt.figure(figsize=(11, 4.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot_surface(dd, zz, u, cmap="viridis", linewidth=0, antialiased=True)
    ax.set_xlabel(r"$\Delta$ [m]")
    ax.set_ylabel("$z$")
    ax.set_zlabel("$u$ [m/s$^2$]")
    ax.view_init(elev=28, azim=-125)
    ax2 = fig.add_subplot(1, 2, 2)
    mesh = ax2.pcolormesh(dd, zz, u, cmap="viridis", shading="auto")
    ax2.contour(dd, zz, sigma, levels=[0.5], colors="w", linewidths=1.2)
    ax2.set_xlabel(r"$\Delta$ [m]")
    ax2.set_ylabel("$z$")
    ax2.set_title(r"$u(x)$, $\varphi=-v_{ref}$, $\Delta_I=0$; white: stop boundary")
    fig.colorbar(mesh, ax=ax2, label="$u$ [m/s$^2$]")
    save_figure(fig, out_dir, "fig3.10")

    def stop_interval(z: float) -> list[float] | None:
        row = sigma[int(np.argmin(np.abs(zs - z)))]
        centre = int(np.argmin(np.abs(deltas)))
        if row[centre] != STOP:
            return None
        lo = hi = centre
        while lo > 0 and row[lo - 1] == STOP:
            lo -= 1
        while hi < row.size - 1 and row[hi + 1] == STOP:
            hi += 1
        return [round(float(deltas[lo]), 2), round(float(deltas[hi]), 2)]

    behind = (dd < 0.0) & (sigma == DRIVE)
    ahead = (dd > 0.0) & (sigma == DRIVE)
    figures = {
        "stop_share_of_slice": float(np.mean(sigma == STOP)),
        "stop_interval_around_0": {f"z={z:g}": stop_interval(z) for z in (0.0, 0.5, 1.0, 1.5)},
        "u_mean_driving_behind": float(u[behind].mean()) if behind.any() else None,
        "u_mean_driving_ahead": float(u[ahead].mean()) if ahead.any() else None,
        "u_max": float(u.max()),
        "u_min": float(u.min()),
        "table_entries": len(ctl),
    }
    intervals = [v for v in figures["stop_interval_around_0"].values() if v is not None]
    stops_small = bool(intervals) and all(lo < 0.0 < hi for lo, hi in intervals)
    accelerates = behind.any() and figures["u_mean_driving_behind"] > 0.0
    slows = (not ahead.any()) or figures["u_mean_driving_ahead"] < 0.0
    parts = [
        bound("a stop region for small Delta (z values whose stop interval holds 0)",
              sum(lo < 0.0 < hi for lo, hi in intervals) if stops_small else 0, at_least=4),
        qualitative("accelerates for decreasing Delta", "mean u driving behind", figures["u_mean_driving_behind"],
                    at_least=1e-9, why="positive: speeding up"),
        qualitative("slows down for large Delta", "mean u driving ahead", figures["u_mean_driving_ahead"],
                    at_most=-1e-9, why="negative: slowing down"),
    ]
    widths = ", ".join(f"{k}: {v}" for k, v in figures["stop_interval_around_0"].items())
    note = (
        f"Standing still with Delta_I = 0 the controller stops for small |Delta| (stop intervals {widths} m, "
        + (f"widening with z), drives with mean u = {figures['u_mean_driving_behind']:.2f} when far behind and "
           if behind.any() else "widening with z), never drives when behind and ")
        + (f"with mean u = {figures['u_mean_driving_ahead']:.2f} when far ahead" if ahead.any()
           else "keeps stopping when far ahead")
        + "; the thesis shows a stop region for small Delta, acceleration for decreasing Delta and "
        "slowing down for large Delta."
    )
    return ReproductionResult(figures, parts, note)


# --------------------------------------------------------------------------- Fig. 3.11


@register(
    "fig3.11",
    title="Curved reference path (v_ref = 1, omega_ref = sin 0.8t) in (q1, q2, z)",
    thesis="The robot follows the reference path, stopping from time to time to empty its buffer.",
)
def fig3_11(out_dir: Path) -> ReproductionResult:
    ctl = _controller()
    sim = simulate(ctl.act, PARAMS, 30.0)
    path = unicycle_path(sim)
    fig = plt.figure(figsize=(8, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(path.q_ref[:, 0], path.q_ref[:, 1], np.zeros(path.t.size), "k-", lw=3, label="reference path")
    every = int(round(0.5 / (path.t[1] - path.t[0])))  # a sample every 0.5 s
    idx = np.arange(0, path.t.size, every)
    zs = sim.z[idx]
    for i, zi in zip(idx, zs):
        ax.plot([path.q[i, 0]] * 2, [path.q[i, 1]] * 2, [0.0, zi], color="0.6", lw=0.8)
    ax.scatter(path.q[idx, 0], path.q[idx, 1], np.zeros(idx.size), c="b", s=10, label="robot")
    ax.scatter(path.q[idx, 0], path.q[idx, 1], zs, c="r", s=14, label="buffer $z$")
    ax.set_xlabel("$q_1$ [m]")
    ax.set_ylabel("$q_2$ [m]")
    ax.set_zlabel("$z$")
    ax.legend(loc="upper left")
    save_figure(fig, out_dir, "fig3.11")
    on_path = np.column_stack([np.interp(path.s, path.t, path.q_ref[:, i]) for i in range(2)])
    ok = (path.s >= 0.0) & (path.s <= path.t[-1])
    stops = int(np.sum((sim.mode[1:] == STOP) & (sim.mode[:-1] == DRIVE)))
    s = summarise(sim)
    figures = {
        "duration_s": 30.0,
        "stops": stops,
        "stop_share": s["stop_share"],
        "z_max": s["z_max"],
        "delta_max_abs_m": s["delta_max_abs"],
        "max_distance_from_path_m": float(np.max(np.hypot(*(path.q[ok] - on_path[ok]).T))),
        "min_gamma": float(np.min(1.0 + sim.x_fine[:, 1] / PARAMS.v_ref)),
    }
    parts = [
        qualitative("follows the reference path", "largest distance from the path", figures["max_distance_from_path_m"],
                    at_most=0.01, unit="m", why="within a centimetre"),
        qualitative("stops from time to time", "stops in 30 s", stops, at_least=2, why="'from time to time': more "
                                                                                      "than once"),
    ]
    note = (
        f"Over 30 s the robot stays on the reference path (max distance {figures['max_distance_from_path_m']:.1e} m), "
        f"stops {stops} times ({100 * s['stop_share']:.0f} % of the time) and keeps z <= {s['z_max']:.1f}, "
        f"within {s['delta_max_abs']:.1f} m of the reference; as in the thesis's stop-and-go picture."
    )
    return ReproductionResult(figures, parts, note)


# --------------------------------------------------------------------------- Fig. 3.12


def _naive_comparison(duration: float) -> dict:
    out = {}
    ctl = _controller()
    for name, policy in (
        ("relaxed_dp", ctl.act),
        ("never_stop", never_stop_policy(PARAMS)),
        ("stop_when_buffered", stop_when_buffered_policy(PARAMS)),
    ):
        out[name] = summarise(simulate(policy, PARAMS, duration))
    return out


@register(
    "fig3.12",
    title="Limit cycle from rest and rejection of extra data at t = 40 s",
    thesis="A limit cycle with period 5.6 s, 50 % of the time in each mode; Delta oscillates "
    "around zero with a small static error in z; extra data at 40 s is attenuated.",
)
def fig3_12(out_dir: Path) -> ReproductionResult:
    ctl = _controller()
    duration = 80.0
    dist = Disturbances(extra_data=((EXTRA_DATA_T, EXTRA_DATA),))
    sim = simulate(ctl.act, PARAMS, duration, disturbances=dist)
    before = limit_cycle(sim, 20.0, EXTRA_DATA_T)
    after = limit_cycle(sim, 60.0, duration)
    # recovery: the buffer peaks when a stop begins; the disturbance is worked off when the
    # peaks are back within 10 % of the cycle's
    onsets = np.flatnonzero((sim.mode[1:] == STOP) & (sim.mode[:-1] == DRIVE)) + 1
    onsets = onsets[sim.t[onsets] > EXTRA_DATA_T]
    peaks = sim.x[onsets, 3]
    back = np.flatnonzero(peaks <= 1.1 * before["z_max"] + 1e-9)
    recovery = float(sim.t[onsets[back[0]]] - EXTRA_DATA_T) if back.size else None
    later = sim.t_fine > EXTRA_DATA_T + 0.01
    # every candidate of the rule, from rest without the disturbance: how much luck one count is
    iterates = _iterates()
    per_count = {
        policy: {int(k): closed_loop_cost(candidate_table(iterates[k], PARAMS, policy), PARAMS) for k in COUNTS}
        for policy in POLICIES
    }

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    axes[0].plot(sim.t_fine, sim.x_fine[:, 0], "b-")
    axes[0].axhline(0.0, color="0.6", lw=0.8)
    axes[0].set_ylabel(r"$\Delta$ [m]")
    axes[1].plot(sim.t_fine, sim.x_fine[:, 3], "r-")
    axes[1].set_ylabel("$z$")
    axes[2].step(sim.t[:-1], sim.mode, where="post", color="k")
    axes[2].set_yticks([0, 1], ["stop", "drive"])
    axes[2].set_xlabel("$t$ [s]")
    for ax in axes:
        ax.axvline(EXTRA_DATA_T, color="0.7", ls="--", lw=0.8)
    axes[0].set_title(
        f"period {_period_text(before['period_s'])}, drive {100 * before['drive_share']:.0f} %; "
        f"+{EXTRA_DATA:g} data at t = {EXTRA_DATA_T:g} s"
    )
    save_figure(fig, out_dir, "fig3.12")

    figures = {
        "period_s": before["period_s"],
        "drive_share": before["drive_share"],
        "stop_share": before["stop_share"],
        "period_after_disturbance_s": after["period_s"],
        "drive_share_after_disturbance": after["drive_share"],
        "delta_mean_m": before["delta_mean"],
        "delta_range_m": [before["delta_min"], before["delta_max"]],
        "z_mean": before["z_mean"],
        "z_max_in_cycle": before["z_max"],
        "extra_data": EXTRA_DATA,
        "z_peak_after_disturbance": float(sim.z[later].max()),
        "recovery_s": recovery,
        "policy": POLICY,
        "controller": _controller_figures(),
        "candidates_from_rest": per_count,
        "candidates_in_band": {policy: [k for k, m in rows.items() if _in_band(m)] for policy, rows in per_count.items()},
        "naive_policies_80s": _naive_comparison(duration),
    }
    parts = [printed("limit cycle period", str(THESIS_PERIOD), before["period_s"], unit="s"),
             printed("time driving", "50", 100.0 * before["drive_share"], unit="%"),
             qualitative("extra data at 40 s attenuated", "buffer peak after / before the disturbance - 1 [data units]",
                         after["z_max"] - before["z_max"] if recovery is not None else None, at_most=0.5,
                         why="back to the cycle's buffer within half a unit")]
    thesis_band = figures["candidates_in_band"]["thesis"]
    naive = figures["naive_policies_80s"]
    note = (
        f"{_controller_text()}. "
        f"From rest the loop settles into a limit cycle of period {_period_text(before['period_s'])} (thesis 5.6 s) with "
        f"{100 * before['drive_share']:.0f} % driving (thesis 50 %), Delta oscillating around "
        f"{before['delta_mean']:+.2f} m and z around {before['z_mean']:.2f}; {EXTRA_DATA:g} extra data units at "
        f"40 s are worked off in {recovery if recovery is None else round(recovery, 1)} s. Naive policies over 80 s: "
        f"never stopping ends with z = {naive['never_stop']['z_final']:.0f}; stopping whenever data are buffered "
        f"lags {naive['stop_when_buffered']['delta_rms']:.1f} m rms. With the thesis's own policy the controller "
        f"drives in the band (period within 20 % of 5.6 s, 40-60 % driving) after {len(thesis_band)} of the "
        f"{len(COUNTS)} counts {COUNTS[0]}-{COUNTS[-1]} ({', '.join(map(str, thesis_band)) or 'none'})."
    )
    return ReproductionResult(figures, parts, note, ("t_s", "mode", "delta", "phi", "z"), _csv_rows(sim))


def _in_band(m: dict) -> bool:
    """Period within 20 % of the thesis's 5.6 s and 40-60 % of the time driving."""
    return (m["period_s"] is not None and abs(m["period_s"] - THESIS_PERIOD) <= 0.2 * THESIS_PERIOD
            and m["drive_share"] is not None and 0.4 <= m["drive_share"] <= 0.6)


def _period_text(period: float | None) -> str:
    return "none (fewer than two cycles)" if period is None else f"{period:.1f} s"


def _controller_figures() -> dict:
    if POLICY != CHOSEN:
        return {"rule": None, "iterations": PARAMS.iterations, "policy": POLICY}
    c = chosen()
    return {"rule": "least closed-loop cost", "iterations": c.iterations, "policy": c.policy,
            "cost_per_sample": c.cost, "counts": list(COUNTS), "policies": list(POLICIES)}


def _controller_text() -> str:
    if POLICY != CHOSEN:
        return f"Controller: policy {POLICY} after {PARAMS.iterations} iterations"
    c = chosen()
    return (f"Controller chosen by least simulated closed-loop cost among Pi_k, k = {COUNTS[0]}-{COUNTS[-1]}, and "
            f"the policies {', '.join(POLICIES)}: policy {c.policy} after {c.iterations} iterations "
            f"(mean stage cost {c.cost:.1f} per sample over 20-80 s)")


# --------------------------------------------------------------------------- naive policies


@register(
    "track-naive",
    title="Relaxed-DP controller against the naive policies (never stop; stop whenever buffered)",
    thesis="(The project's.) The trade-off the controller makes between buffer size and tracking.",
    extension=True,
)
def track_naive(out_dir: Path) -> ReproductionResult:
    ctl = _controller()
    duration = 60.0
    runs = {
        "relaxed DP": simulate(ctl.act, PARAMS, duration),
        "never stop": simulate(never_stop_policy(PARAMS), PARAMS, duration),
        "stop when buffered": simulate(stop_when_buffered_policy(PARAMS), PARAMS, duration),
    }
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for (name, sim), colour in zip(runs.items(), ("b", "r", "g")):
        axes[0].plot(sim.t_fine, sim.z, colour, label=name)
        axes[1].plot(sim.t_fine, sim.x_fine[:, 0], colour, label=name)
    axes[0].set_ylabel("buffer $z$")
    axes[0].set_yscale("symlog", linthresh=1.0)
    axes[1].set_ylabel(r"lag $\Delta$ [m]")
    axes[1].set_xlabel("$t$ [s]")
    axes[0].legend()
    save_figure(fig, out_dir, "track-naive")
    figures = {name.replace(" ", "_"): summarise(sim) for name, sim in runs.items()}
    rdp, never, eager = figures["relaxed_DP"], figures["never_stop"], figures["stop_when_buffered"]
    parts = [
        qualitative("buffer far below never-stop's", "z_max / never-stop's", rdp["z_max"] / never["z_max"],
                    at_most=0.25, why="a quarter at most"),
        qualitative("tracks better than stop-when-buffered", "rms lag / stop-when-buffered's",
                    rdp["delta_rms"] / eager["delta_rms"], at_most=1.0, why="less lag at all"),
    ]
    note = (
        f"Over {duration:g} s: relaxed DP keeps z <= {rdp['z_max']:.1f} with {rdp['delta_rms']:.2f} m rms lag; "
        f"never stopping tracks perfectly but z grows to {never['z_max']:.0f}; stopping whenever data wait keeps "
        f"z <= {eager['z_max']:.1f} but lags {eager['delta_rms']:.1f} m rms."
    )
    return ReproductionResult(figures, parts, note)


# --------------------------------------------------------------------------- Fig. 3.13


@register(
    "fig3.13",
    title="Robustness to white noise on the stop-mode capacity c_s (c_s = 3, c_d = 1, r = 2)",
    thesis="With zero-mean white Gaussian noise of standard deviation 2 on c_s (the caption says 1), "
    "Delta still oscillates around 0 and the buffer stays bounded.",
)
def fig3_13(out_dir: Path) -> ReproductionResult:
    c_s, c_d, r = 3.0, 1.0, 2.0
    if (r - c_s, r - c_d) != (PARAMS.r_minus_cs, PARAMS.r_minus_cd):  # same rates as the synthesis
        raise ValueError("PARAMS buffer rates must equal r - c_s = -1, r - c_d = 1 for fig3.13")
    ctl = _controller()
    duration = 100.0
    noise = 2.0
    sim = simulate(ctl.act, PARAMS, duration, disturbances=Disturbances(cs_noise_std=noise, seed=13))
    quiet = simulate(ctl.act, PARAMS, duration)
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axes[0].plot(sim.t_fine, sim.x_fine[:, 0], "b-", label=f"noise std {noise:g}")
    axes[0].plot(quiet.t_fine, quiet.x_fine[:, 0], "0.6", lw=0.8, label="no noise")
    axes[0].axhline(0.0, color="0.6", lw=0.8)
    axes[0].set_ylabel(r"$\Delta$ [m]")
    axes[0].legend(loc="upper right")
    axes[1].plot(sim.t_fine, sim.z, "r-")
    axes[1].plot(quiet.t_fine, quiet.z, "0.6", lw=0.8)
    axes[1].set_ylabel("$z$")
    axes[1].set_xlabel("$t$ [s]")
    save_figure(fig, out_dir, "fig3.13")
    s = summarise(sim)
    tail = sim.t_fine >= 20.0
    d = sim.x_fine[tail, 0]
    figures = {
        "c_s": c_s,
        "c_d": c_d,
        "r": r,
        "noise_std": noise,
        "noise_held_per_sample_s": PARAMS.tau,
        "z_max": s["z_max"],
        "z_mean": s["z_mean"],
        "delta_mean_after_20s_m": float(d.mean()),
        "delta_range_after_20s_m": [float(d.min()), float(d.max())],
        "stop_share": s["stop_share"],
        "noise_free": summarise(quiet),
    }
    parts = [
        qualitative("Delta oscillates around 0", "mean lag after 20 s", abs(float(d.mean())), at_most=0.5, unit="m",
                    why="within half a metre, both signs") if d.min() < 0.0 < d.max() else
        qualitative("Delta oscillates around 0", "mean lag after 20 s (one sign only)", None, at_most=0.5, unit="m",
                    why="within half a metre, both signs"),
        qualitative("the buffer stays bounded", "largest z", s["z_max"], at_most=0.1 * (r - c_d) * duration,
                    why="a tenth of what never stopping accumulates over the run"),
    ]
    note = (
        f"With c_s = 3 + N(0, {noise:g}^2) (one draw per 0.1 s sample), c_d = 1, r = 2 the lag oscillates around "
        f"{d.mean():+.2f} m within [{d.min():.1f}, {d.max():.1f}] m and z stays <= {s['z_max']:.1f} "
        "(bounded), as in the thesis; its caption says std 1, its text 2 (used here)."
    )
    return ReproductionResult(figures, parts, note)
