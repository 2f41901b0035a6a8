"""Relaxed dynamic programming for switched linear systems (thesis §3.3.3, Algorithm 1).

The value function of the discounted switched LQ problem (3.6) is approximated by a
minimum of quadratic forms, ``V_k(x) = min_{P in Pi_k} x^T P x``, one matrix per candidate
switching sequence. Value iteration (3.7) propagates every kept matrix one step backwards
through every mode with the Riccati recursion (3.8); relaxed dynamic programming (Lincoln
and Rantzer, 2006) keeps a propagated candidate only when it is needed to represent the
value function within the relative bounds ``alpha_low <= 1 <= alpha_high`` of (3.10).

Where the discount enters
-------------------------
The thesis prints (3.7)–(3.9) without the decay factor ``lambda`` of (3.6). Here the
iteration is ``V_{k+1}(x) = min_{u, sigma} l(x, u) + lambda V_k(f(x, u, sigma))``, which for
``V_k = x^T P x`` gives

    P' = Q + lambda Phi^T P Phi
         - lambda^2 Phi^T P Gamma (R + lambda Gamma^T P Gamma)^{-1} Gamma^T P Phi,
    u  = -L x,  L = lambda (R + lambda Gamma^T P Gamma)^{-1} Gamma^T P Phi,

i.e. (3.8)–(3.9) applied to ``lambda P``. The stopping criterion (3.10) is checked with the
same discount, ``min {lambda V_k(f) + alpha_low l} <= V_k <= min {lambda V_k(f) + alpha_high l}``.

The stopping criterion (3.10), and what holds instead
-----------------------------------------------------
Algorithm 1 guarantees, every iteration, ``min {lambda V_{k-1}(f) + alpha_low l} <= V_k <=
min {lambda V_{k-1}(f) + alpha_high l}`` (recorded as ``RDPResult.bracket_ratio``); from
``V_0 = 0`` it follows by induction that ``alpha_low V*_k <= V_k <= alpha_high V*_k``, with
``V*_k`` the exact ``k``-step cost, and with the discount ``V*_k`` is within about
``lambda^k`` (3e-5 at ``k = 100``) of ``V*``. The stopping criterion (3.10), the same with
``V_k`` on the outer sides too, would extend the bound to every later ``k``; it holds once
``V_k`` has settled (``V_k = V_{k-1}`` gives it from the bracket). For the tracking problem
it does not settle: which candidates survive the trace-ordered discarding changes from one
iteration to the next (``N_k`` wanders between about 240 and 350), and ``V_k`` may lie
anywhere between the two propagations of ``V_{k-1}``, a factor ``alpha_high / alpha_low =
4`` apart. Measured over iterations 91-100 at 4000 random directions: ``V_k`` still moves by
9-29 % between iterations at some direction (``RDPResult.value_change``) and the lower
inequality of (3.10) misses by 8-15 %, the upper by 1-5 %; on the physical slice (``x_5 =
1``, ``z >= 0``, a box around the limit cycle) the upper inequality holds and the lower
misses by 3.5-7 %. Not the cause: the SDP tolerance (1e-2 instead of 1e-6 misses by as
much), the singular ``Q`` (``Q = diag(1, 0.01, 1, 5, 0.01)`` misses by as much), the
directions checked (the slice misses too). (The discount must stand in (3.10) where it
stands in the iteration; the printed form without it only makes the lower side harder,
``V(f) > lambda V(f)``.) Since the stage cost is about a tenth of ``V`` (``lambda =
0.9``), a miss of 7 % in the ratio means the lower inequality would need ``alpha_low``
near 0 (:func:`~commflock.agents.analysis.rdp_checks.effective_alphas`): (3.10) as a certificate is out of reach for this
iterate; the per-iteration bracket is what the synthesised controller rests on.

The test of step 8 and the constant state
-----------------------------------------
A candidate ``P_upper_i`` is discarded when a convex combination of the kept matrices lies
below it, ``sum_j mu_j P_j <= P_upper_i`` with ``mu_j >= 0, sum_j mu_j = 1``: an LMI in
``mu`` (the S-procedure of the thesis) that implies ``min_j x^T P_j x <= x^T P_upper_i x``
for all ``x``. The LMI is posed over all of ``R^n``. For the tracking model, whose last
state is the constant ``x_5 = 1``, that is no extra restriction: inequalities between
quadratic forms are homogeneous of degree two and the rays through ``{x : x_5 = 1}`` are
dense in ``R^n``, so such an inequality holds on the slice iff it holds on ``R^n``. (The
constraint ``z >= 0`` of (3.6) is not imposed; that can only keep more candidates.)

Comparisons are relative (``A <= (1 + tol) B``), in the coordinates where ``P_upper_i = I``:
the matrices' eigenvalues span many decades (with ``k_v = 100`` a velocity error costs
almost nothing in stop), and an absolute tolerance settles the many near-ties arbitrarily.

Speed
-----
Most candidates are settled without an SDP (see :class:`~commflock.agents.tracking.rdp.pruning._Pruner`): by a state where the
candidate beats ``V_k`` (keep), by a single kept matrix below it (discard; most of the
kept matrices are ruled out by a closed-form bound before any eigenvalue), or by a
discarding combination re-used from the nearest candidates discarded last iteration or
earlier in this one (discard). The rest go to a small SDP, posed for CLARABEL directly
(persistent solvers whose data are overwritten, no re-setup) or through cvxpy, over a few
kept matrices at a time (column generation on the dual certificate). None of these
shortcuts changes a decision; ``bench/rdp.py`` measures them.

Modules
-------
``riccati``    the discounted Riccati step, batched, and the value of a minimum of quadratics
``result``     what the iteration returns, saved as ``.npz``
``sdp``        the small SDPs of step 8
``pruning``    step 8: which candidates are kept
``iteration``  :func:`~commflock.agents.tracking.rdp.iteration.relaxed_value_iteration`, and
               ``relaxed_value_iterates``, which yields ``Pi_k`` after every iteration
``criterion``  (3.10) decided with a certificate either way (a breaking state, or LMI weights),
               and Algorithm 1 run while it is not fulfilled

The offline checks (exact values by enumeration, how far (3.10) holds) are in
:mod:`commflock.agents.analysis.rdp_checks`.
"""
