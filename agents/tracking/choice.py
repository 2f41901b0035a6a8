"""Which tracking controller to use: the iterate and table policy of least simulated closed-loop cost.

Relaxed value iteration does not settle for the tracking problem ((3.10) never holds, see
:mod:`commflock.agents.tracking.rdp`): the kept set ``Pi_k`` keeps changing with ``k``, and
the controller read from it with the thesis's policy may cycle after one count and never
drive after the next (the sweep in docs/tracking.md). So the controller is not taken from
one iteration count but chosen by a measured criterion: among the iterates ``k`` in
:data:`CANDIDATE_COUNTS` (80 to 150, step 5) and the table policies, the one whose closed
loop, simulated from rest, has the least mean stage cost over its limit cycle. The
candidate set does not depend on any one iteration count, so neither does the choice.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from commflock.agents.tracking.model import (
    POLICIES,
    RDP_CACHE_VERSION,
    TrackingController,
    TrackingParams,
    controller_from_result,
    default_cache_dir,
    rdp_iterates_or_load,
)
from commflock.agents.tracking.rdp.result import RDPResult

__all__ = ["CANDIDATE_COUNTS", "SIM_DURATION_S", "SIM_FROM_S", "CHOSEN", "Choice", "candidate_table",
           "closed_loop_cost", "choose", "chosen_or_load"]

CANDIDATE_COUNTS: tuple[int, ...] = tuple(range(80, 151, 5))
"""Iteration counts whose ``Pi_k`` are candidates (the thesis used 100)."""
SIM_DURATION_S = 80.0
"""Simulated time of each candidate's closed loop from rest, s."""
SIM_FROM_S = 20.0
"""Start of the part measured (the limit cycle), s."""
CHOSEN = "chosen"
"""The ``controller_policy`` of ``track`` that uses the rule (:func:`chosen_or_load`)."""


@dataclass(frozen=True)
class Choice:
    """The chosen controller and what it was chosen by.

    Attributes
    ----------
    iterations : int
        Iteration count of the chosen ``Pi_k``.
    policy : str
        Table policy (see :meth:`TrackingController.from_rdp`).
    cost : float
        Its mean stage cost per sample over the measured part.
    controller : TrackingController
        The table (its ``meta`` records the choice).
    """

    iterations: int
    policy: str
    cost: float
    controller: TrackingController


def candidate_table(result: RDPResult, params: TrackingParams, policy: str) -> TrackingController:
    """The table of ``policy`` read from ``result`` (``params`` as synthesised)."""
    return controller_from_result(result, params, policy=policy)


def closed_loop_cost(
    controller: TrackingController,
    params: TrackingParams,
    *,
    duration: float = SIM_DURATION_S,
    t_from: float = SIM_FROM_S,
) -> dict:
    """Simulate ``controller`` from rest and measure its limit cycle.

    The cost is the mean over the samples in ``[t_from, duration)`` of the stage cost
    ``l(x, u) = x^T Q x + R u^2`` of (3.6) (undiscounted: with ``lambda = 0.9`` per 0.1 s the
    discounted sum would weigh only the first second), ``Q`` and ``R`` of ``params``. A
    controller that never drives lets the lag grow and its cost with it.

    Parameters
    ----------
    controller : TrackingController
        The table.
    params : TrackingParams
        Model and cost parameters.
    duration, t_from : float, optional
        Simulated time and start of the measured part, s.

    Returns
    -------
    dict
        ``cost`` (per sample), ``period_s`` (None without two cycles), ``drive_share``.
    """
    from commflock.agents.analysis.tracking_sim import limit_cycle, simulate

    sim = simulate(controller.act, params, duration)
    sel = sim.t[:-1] >= t_from
    x = sim.x[:-1][sel]
    u = sim.u[sel]
    stage = np.einsum("ni,ij,nj->n", x, params.Q, x) + params.r_weight * u**2
    lc = limit_cycle(sim, t_from, duration)
    return {"cost": float(stage.mean()), "period_s": lc["period_s"], "drive_share": lc["drive_share"]}


def choose(
    results: Mapping[int, RDPResult],
    params: TrackingParams,
    *,
    policies: Sequence[str] = POLICIES,
) -> Choice:
    """The candidate of least :func:`closed_loop_cost` among ``results`` and ``policies``.

    Ties (equal costs) go to the smaller count, then the earlier policy.

    Parameters
    ----------
    results : mapping of int to RDPResult
        ``Pi_k`` by iteration count ``k`` (e.g. :func:`commflock.agents.tracking.model.rdp_iterates_or_load`
        for :data:`CANDIDATE_COUNTS`).
    params : TrackingParams
        The parameters the results were synthesised for (``iterations`` is ignored).
    policies : sequence of str, optional
        Table policies to consider.
    """
    if not results or not policies:
        raise ValueError("choose needs at least one result and one policy")
    best: tuple[float, int, int] | None = None
    for k in sorted(results):
        for j, policy in enumerate(policies):
            cost = closed_loop_cost(candidate_table(results[k], params, policy), params)["cost"]
            if np.isfinite(cost) and (best is None or (cost, k, j) < best):
                best = (cost, k, j)
    if best is None:
        raise ValueError("no candidate controller has a finite closed-loop cost")
    cost, k, j = best
    table = candidate_table(results[k], params, policies[j])
    meta = {**table.meta, "chosen": {"iterations": k, "policy": policies[j], "cost": cost,
                                     "counts": sorted(int(c) for c in results), "policies": list(policies)}}
    controller = TrackingController(table.matrices, table.modes, table.gains, meta)
    return Choice(k, policies[j], cost, controller)


CHOICE_VERSION = 1
"""Bumped whenever the rule (candidates, simulation, cost) changes (invalidates cached choices)."""


def _choice_meta(params: TrackingParams, counts: Sequence[int], policies: Sequence[str]) -> dict:
    p = params.as_dict()
    p.pop("iterations")  # the rule does not depend on it
    return {"params": p, "counts": sorted(int(k) for k in counts), "policies": list(policies),
            "rule": CHOICE_VERSION, "rdp": RDP_CACHE_VERSION, "duration_s": SIM_DURATION_S, "from_s": SIM_FROM_S}


def chosen_or_load(
    params: TrackingParams,
    cache_dir: str | Path | None = None,
    *,
    counts: Sequence[int] = CANDIDATE_COUNTS,
    policies: Sequence[str] = POLICIES,
) -> TrackingController:
    """The table :func:`choose` picks for ``params``, from ``cache_dir`` when chosen before.

    The syntheses come from :func:`commflock.agents.tracking.model.rdp_iterates_or_load`
    (one run to the largest count, cached per count); the choice is saved as
    ``chosen-<hash>.npz``, so an agent process loads it without simulating.

    Parameters
    ----------
    params : TrackingParams
        Model, cost and relaxation parameters (``iterations`` is ignored).
    cache_dir : path, optional
        Directory of cached results; default :func:`commflock.agents.tracking.model.default_cache_dir`.
    counts, policies : sequence, optional
        The candidates (default :data:`CANDIDATE_COUNTS` and every policy).
    """
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    meta = _choice_meta(params, counts, policies)
    blob = json.dumps(meta, sort_keys=True)
    path = directory / f"chosen-{hashlib.sha256(blob.encode()).hexdigest()[:16]}.npz"
    if path.exists():
        try:
            cached = TrackingController.load(path)
        except (OSError, ValueError, KeyError):
            cached = None  # unreadable: choose again
        if cached is not None and json.dumps(cached.meta.get("rule_key"), sort_keys=True) == blob:
            return cached
    picked = choose(rdp_iterates_or_load(params, counts, directory), params, policies=policies).controller
    table = TrackingController(picked.matrices, picked.modes, picked.gains, {**picked.meta, "rule_key": meta})
    directory.mkdir(parents=True, exist_ok=True)
    tmp = directory / f".{path.name}.{os.getpid()}.tmp"
    table.save(tmp)
    os.replace(tmp, path)
    return table
