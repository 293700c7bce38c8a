r"""Lower bounds on P1 that ignore the trajectories: a scheduling LP and a counting bound.

Both bounds are finite-horizon bounds: they start from the ages ``A_0`` at frame 0, cap
every age at ``A_max`` and count exactly the T frames of P1. Neither is a steady-state
formula (over 60 frames from ``A_0 = 1`` the early frames are cheaper than steady state,
so a steady-state value is not a bound), and neither uses the uncapped bound of Kadota et
al. (2018), which is invalid once ages are capped.

Derivation
----------
Notation: frames ``t = 1..T``; clusters ``k`` with weights ``w_k`` (summed theta_d);
``pc = zeta / D``; ``P[c, k]`` = ``Instance.service_power`` (objective unit).

*Power floors.* After t moves a UAV is at a cell at most t grid steps (through allowed
cells) from its start. Let ``R_t`` be the allowed cells within t steps of *some* UAV's start
and define, for every frame t and cluster k,

.. math::  p_k(t) = pc \min_{c \in R_t} P[c, k], \qquad p_{\min}(t) = \min_k p_k(t).

Any service of cluster k at frame t costs at least ``p_k(t)`` and any service at all costs
at least ``p_min(t)``. (``R_t`` grows with t and equals every reachable cell once t reaches
the grid's radius, so ``p_k(t)`` then becomes the least power over all allowed cells.)

*Scheduling relaxation.* Take any feasible plan; let ``S_t`` be the set of distinct
clusters it serves at frame t and ``s_k(t) = [k in S_t]``. Each of the U UAVs serves exactly
one cluster each frame (simulator semantics: two UAVs on one cluster both pay), so
``|S_t| <= U`` and, picking one UAV per cluster of ``S_t`` and counting the rest at the floor,

.. math::  \text{power}(t) \ge \sum_{k \in S_t} p_k(t) + (U - |S_t|)\, p_{\min}(t)
           = U p_{\min}(t) + \sum_k s_k(t)\, q_k(t), \quad q_k(t) = p_k(t) - p_{\min}(t) \ge 0.

The ages are a function of the schedule alone (exact capped recursion:
``A_k(t) = 1`` if ``s_k(t)`` else ``min(A_k(t-1) + 1, A_max)``, ``A_k(0) = A_0``). Hence

.. math::  P1 \ge \min_{s \in \{0,1\}^{T \times C},\ \sum_k s_k(t) \le U}
           \frac1T \sum_t \Big[U p_{\min}(t) + \sum_k \big(w_k A_k(t) + q_k(t) s_k(t)\big)\Big].

*LP and Lagrangian.* For one cluster, a schedule is a path in the DAG whose nodes are
(frame, age before the frame) and whose two arcs per node are "serve" (to age 1, cost
``w_k + q_k(t)``) and "skip" (to ``min(a + 1, A_max)``, cost ``w_k min(a + 1, A_max)``). The
LP relaxation is a unit flow per cluster through its DAG plus the T coupling rows
``sum_k (serve flow at t) <= U``: ``T C A_max 2`` variables (43 200 at the paper's scale).
Dualising the coupling rows with multipliers ``lambda_t >= 0`` gives

.. math::  L(\lambda) = \frac1T\Big[\sum_t U (p_{\min}(t) - \lambda_t)
           + \sum_k \min_{\text{path of } k} \sum_t \big(w_k A_k(t) + (q_k(t) + \lambda_t) s_k(t)\big)\Big],

which separates into C shortest-path problems (a backward DP over ``T x A_max`` states,
vectorised over clusters). By weak duality **every** ``lambda >= 0`` gives
``L(lambda) <= `` the relaxation's optimum ``<= P1``, whatever its accuracy. Because each
cluster's DAG polytope is integral, ``max_lambda L(lambda)`` equals the LP optimum.

*What is reported, rigorously.* :func:`scheduling_bound` solves the LP with HiGHS, reads the
duals of the coupling rows, clips them at 0 and **reports** ``L(lambda_LP)``, evaluated
exactly by the DP. So the reported value never rests on the LP solver's primal accuracy or
termination: it is a valid bound for any multipliers, and it equals the LP value to the
solver's dual tolerance when HiGHS finishes (``extra["lp_value"]`` and
``extra["dual_gap"]`` record both). Only floating-point rounding of a sum of T C positive
terms (relative ~1e-15) separates it from an exact bound. If the LP fails, or with
``method="subgradient"``, projected subgradient ascent on ``lambda`` runs instead and the best
``L`` seen is reported.

*Counting bound.* :func:`counting_bound` drops the per-frame structure and keeps only the
service counts ``n_k`` (``0 <= n_k <= T``, ``sum_k n_k <= U T``) and the time-invariant
floors ``p_k = pc min_{c in R_T} P[c, k]``. A cluster served ``n`` times at frames
``t_1 < ... < t_n`` has ages summing to
``h(t_1 - 1) + sum_i g(t_{i+1} - t_i)`` (``t_{n+1} = T + 1``), where
``g(I) = sum_{j=1..I} min(j, A_max)`` (a segment that starts with a service) and
``h(I) = sum_{j=1..I} min(A_0 + j, A_max)`` (the frames before the first service). g is
convex, so for a fixed total length the n segments are best balanced, and

.. math::  F_n = \min_{0 \le I_0 \le T - n} h(I_0) + G_n(T - I_0), \quad
           G_n(L) = r\,g(\lceil L/n\rceil) + (n - r)\,g(\lfloor L/n \rfloor)\ (r = L \bmod n).

With ``Cost_k(n) = w_k F_n + n (p_k - p_min)`` the bound is
``(1/T)[T U p_min + min sum_k conv Cost_k(n_k)]`` subject to the count constraints, where
``conv`` is the lower convex envelope in n (so the allocation is an exact greedy over
marginal costs). It is **weaker than the scheduling bound**: decompose each cluster's LP
flow into paths; a path with n services costs at least ``Cost_k(n)`` (its floors
``q_k(t) >= p_k - p_min`` termwise, since ``p_k(t) >= p_k`` and
``U p_min(t) + sum_k s_k (p_k(t) - p_min(t)) >= U p_min + sum_k s_k (p_k - p_min)`` when
``sum_k s_k <= U``); Jensen on ``conv Cost_k`` and ``sum_k E[n_k] <= U T`` then give
LP value ``>=`` counting bound, and ``L(lambda_LP)`` equals the LP value up to solver
tolerance. The tests check both inequalities.

Complexity
----------
LP: ``2 T C A_max`` variables, ``T C A_max + T`` rows, about ``5 T C A_max`` non-zeros; HiGHS
interior point (with crossover) solves the paper's instance in about 0.4 s. One evaluation of
``L(lambda)``: ``O(T C A_max)``. Counting bound: ``O(C T^2)``.

Examples
--------
>>> from aoi_opt import Scenario, make_instance
>>> inst = make_instance(Scenario.preset("tiny"), seed=0)
>>> res = scheduling_bound(inst)
>>> res.bound >= counting_bound(inst).bound - 1e-9
True
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy import sparse
from scipy.optimize import linprog

from .errors import AoiOptError
from .instance import Instance
from .references import ReferenceResult

__all__ = ["power_floors", "lagrangian", "scheduling_bound", "counting_bound", "cluster_dp"]

_METHODS = ("lp", "subgradient")


# ---------------------------------------------------------------------- data
def power_floors(instance: Instance) -> np.ndarray:
    """Least power term of one service of each cluster at each frame, shape (T, C).

    Entry ``[t - 1, k]`` is ``p_k(t)``, the least ``service_cost[c, k]`` (``(zeta / D)
    service_power[c, k]``) over the allowed cells c within t moves of some UAV's start
    (objective unit).
    """
    s = instance.scenario
    steps = instance.grid.steps_from(instance.start_flat)
    power = instance.service_cost  # scaling by zeta / D > 0 before the min: the same floats
    finite = steps[np.isfinite(steps)].astype(np.int64)
    levels = int(finite.max()) if finite.size else 0
    # floor[d, k]: least power over cells within d moves, d = 0..levels.
    floor = np.full((levels + 1, instance.n_clusters), np.inf)
    for d in range(levels + 1):
        cells = np.flatnonzero(steps <= d)
        floor[d] = power[cells].min(axis=0)
    t = np.minimum(np.arange(1, s.horizon + 1), levels)
    return floor[t]


def _data(instance: Instance):
    s = instance.scenario
    p = power_floors(instance)  # (T, C)
    pmin = p.min(axis=1)  # (T,)
    return s, instance.cluster_weights.astype(float), p - pmin[:, None], pmin


# ---------------------------------------------------------------------- Lagrangian
def cluster_dp(w, q, lam, a_max, a_init, want_schedule=False):
    """Per-cluster shortest paths of the Lagrangian (all clusters at once).

    Returns the summed optimal path costs (sum units, not divided by T) and, if asked, the
    serve indicators of one optimal path per cluster, shape (T, C).
    """
    horizon, n_clusters = q.shape
    nxt = np.minimum(np.arange(2, a_max + 2), a_max) - 1  # skip: age index a -> next index
    skip_stage = w[:, None] * (nxt + 1)[None, :]  # (C, A): cost w_k * new age
    value = np.zeros((n_clusters, a_max))
    serve_better = np.empty((horizon, n_clusters, a_max), dtype=bool) if want_schedule else None
    for t in range(horizon - 1, -1, -1):
        skip = skip_stage + value[:, nxt]
        serve = (w + q[t] + lam[t] + value[:, 0])[:, None]
        if want_schedule:
            serve_better[t] = serve < skip
        value = np.minimum(skip, serve)
    total = float(value[:, a_init - 1].sum())
    if not want_schedule:
        return total, None
    sched = np.zeros((horizon, n_clusters), dtype=bool)
    age = np.full(n_clusters, a_init - 1)
    cols = np.arange(n_clusters)
    for t in range(horizon):
        sched[t] = serve_better[t, cols, age]
        age = np.where(sched[t], 0, nxt[age])
    return total, sched


def lagrangian(instance: Instance, multipliers) -> float:
    """``L(lambda)``: a valid lower bound on P1 for any multipliers ``lambda >= 0``.

    Parameters
    ----------
    instance : Instance
    multipliers : array_like, shape (T,)
        Multipliers of the per-frame rows ``sum_k s_k(t) <= U`` (objective unit times T,
        i.e. of the summed, not averaged, objective). Negative entries raise.
    """
    s, w, q, pmin = _data(instance)
    lam = np.asarray(multipliers, dtype=float)
    if lam.shape != (s.horizon,) or not np.isfinite(lam).all() or (lam < 0).any():
        raise AoiOptError(f"multipliers must be {s.horizon} finite values >= 0")
    return _lagrangian(s, w, q, pmin, lam)[0]


def _lagrangian(s, w, q, pmin, lam, want_schedule=False):
    paths, sched = cluster_dp(w, q, lam, s.a_max, s.a_init, want_schedule)
    value = (s.uavs * float((pmin - lam).sum()) + paths) / s.horizon
    return value, sched


def _subgradient(s, w, q, pmin, lam0, iterations):
    """Projected subgradient ascent with a diminishing step; returns (best L, its lambda)."""
    lam = lam0.copy()
    best, best_lam = -math.inf, lam.copy()
    scale = max(float(w.max()) * s.a_max, 1e-12)  # size of one multiplier's effect
    for i in range(iterations):
        val, sched = _lagrangian(s, w, q, pmin, lam, want_schedule=True)
        if val > best:
            best, best_lam = val, lam.copy()
        grad = sched.sum(axis=1) - s.uavs  # (T,)
        norm = float(np.abs(grad).max())
        if norm == 0:
            break
        lam = np.maximum(0.0, lam + scale / math.sqrt(i + 1) * grad / (norm * s.uavs))
    return best, best_lam


# ---------------------------------------------------------------------- LP
def _build_lp(s, w, q):
    """The scheduling LP (summed objective): ``(c, A_eq, b_eq, A_ub, b_ub)``.

    Variable ``x[k, t, a, v]`` (flat index ``((k T + t) A + a) 2 + v``) is the flow of cluster
    k through age index a (age a + 1) before frame t, skipping (v = 0) or serving (v = 1).
    """
    horizon, n_clusters, a_max = s.horizon, w.size, s.a_max
    shape = (n_clusters, horizon, a_max, 2)
    idx = np.arange(math.prod(shape)).reshape(shape)
    nxt = np.minimum(np.arange(2, a_max + 2), a_max) - 1  # skip: next age index

    # Objective: weighted age after the frame, plus the serve floor q_k(t).
    cost = np.empty(shape)
    cost[..., 0] = w[:, None, None] * (nxt + 1)[None, None, :]
    cost[..., 1] = w[:, None, None] + q.T[:, :, None]

    # Flow conservation, one row per (k, t, a): out-flow of node (t, a) equals in-flow.
    row = np.arange(n_clusters * horizon * a_max).reshape(n_clusters, horizon, a_max)
    out_r = np.repeat(row[..., None], 2, axis=-1).ravel()
    out_c = idx.ravel()
    in_skip_r = row[:, 1:, :][:, :, nxt].ravel()  # skip from (t-1, a) enters (t, nxt[a])
    in_skip_c = idx[:, :-1, :, 0].ravel()
    in_serve_r = np.broadcast_to(row[:, 1:, :1], idx[:, :-1, :, 1].shape).ravel()
    in_serve_c = idx[:, :-1, :, 1].ravel()
    a_eq = sparse.csr_matrix(
        (
            np.concatenate([np.ones(out_r.size), -np.ones(in_skip_r.size + in_serve_r.size)]),
            (
                np.concatenate([out_r, in_skip_r, in_serve_r]),
                np.concatenate([out_c, in_skip_c, in_serve_c]),
            ),
        ),
        shape=(row.size, idx.size),
    )
    b_eq = np.zeros(row.shape)
    b_eq[:, 0, s.a_init - 1] = 1.0  # one unit of flow enters each cluster at age A_0

    # Coupling, one row per frame: at most U clusters served.
    serve = idx[..., 1].transpose(1, 0, 2).reshape(horizon, -1)
    a_ub = sparse.csr_matrix(
        (np.ones(serve.size), (np.repeat(np.arange(horizon), serve.shape[1]), serve.ravel())),
        shape=(horizon, idx.size),
    )
    b_ub = np.full(horizon, float(s.uavs))
    return cost.ravel(), a_eq, b_eq.ravel(), a_ub, b_ub


def scheduling_bound(
    instance: Instance, method: str = "lp", iterations: int = 300
) -> ReferenceResult:
    """The scheduling lower bound on P1 (see the module docstring for the derivation).

    Parameters
    ----------
    instance : Instance
    method : {"lp", "subgradient"}
        ``"lp"``: multipliers from the HiGHS LP duals (falls back to subgradient ascent if
        HiGHS does not finish). ``"subgradient"``: projected subgradient ascent from 0.
    iterations : int
        Subgradient iterations (``"subgradient"`` or fallback), >= 1.

    Returns
    -------
    ReferenceResult
        ``method="bound"``, ``status="bound"`` (a bound, not a plan), ``bound`` = ``L(lambda)`` (mean per frame, the unit of
        P1), ``objective`` and ``plan`` None. ``extra`` holds ``lp_value`` (None without LP),
        ``dual_gap`` (LP value minus reported bound), ``multiplier_method`` and
        ``multipliers`` (list of T floats, summed-objective units).
    """
    if method not in _METHODS:
        raise AoiOptError(f"method must be one of {', '.join(_METHODS)}, got {method!r}")
    if int(iterations) != iterations or iterations < 1:
        raise AoiOptError(f"iterations must be an integer >= 1, got {iterations!r}")
    start = time.perf_counter()
    s, w, q, pmin = _data(instance)
    lp_value, how, info = None, method, ""
    lam = np.zeros(s.horizon)
    if method == "lp":
        c, a_eq, b_eq, a_ub, b_ub = _build_lp(s, w, q)
        res = linprog(
            c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=(0, None), method="highs-ipm"
        )
        info = res.message
        if res.status == 0:
            lam = np.maximum(0.0, -np.asarray(res.ineqlin.marginals, dtype=float))
            lp_value = (float(res.fun) + s.uavs * float(pmin.sum())) / s.horizon
        else:
            how = "subgradient (LP failed)"
    if lp_value is None:
        value, lam = _subgradient(s, w, q, pmin, lam, int(iterations))
    else:
        value, _ = _lagrangian(s, w, q, pmin, lam)
    return ReferenceResult.lower_bound(
        "bound",
        float(value),
        time.perf_counter() - start,
        bound="scheduling",
        lp_value=lp_value,
        dual_gap=None if lp_value is None else lp_value - float(value),
        multiplier_method=how,
        solver_message=info,
        multipliers=lam.tolist(),
        power_floor_term=s.uavs * float(pmin.mean()),
    )


# ---------------------------------------------------------------------- counting bound
def _segment_sums(a_max: int, a_init: int, horizon: int):
    j = np.arange(1, horizon + 1)
    g = np.concatenate([[0.0], np.cumsum(np.minimum(j, a_max))])  # g[I], I = 0..T
    h = np.concatenate([[0.0], np.cumsum(np.minimum(a_init + j, a_max))])  # h[I]
    return g, h


def _least_age_sums(a_max: int, a_init: int, horizon: int) -> np.ndarray:
    """``F_n``: least sum over the T frames of one cluster's age with n services, n = 0..T."""
    g, h = _segment_sums(a_max, a_init, horizon)
    out = np.empty(horizon + 1)
    out[0] = h[horizon]
    for n in range(1, horizon + 1):
        i0 = np.arange(0, horizon - n + 1)  # frames before the first service
        length = horizon - i0
        base, r = np.divmod(length, n)
        balanced = r * g[np.minimum(base + 1, horizon)] + (n - r) * g[base]
        out[n] = (h[i0] + balanced).min()
    return out


def _lower_convex_envelope(y: np.ndarray) -> np.ndarray:
    """Lower convex envelope of points ``(n, y[n])``, n = 0..len(y) - 1, evaluated at n."""
    hull = []
    for n, v in enumerate(y):
        while len(hull) >= 2:
            (n1, v1), (n2, v2) = hull[-2], hull[-1]
            if (v2 - v1) * (n - n1) >= (v - v1) * (n2 - n1):
                hull.pop()
            else:
                break
        hull.append((n, v))
    xs, vs = zip(*hull, strict=True)
    return np.interp(np.arange(len(y)), xs, vs)


def counting_bound(instance: Instance) -> ReferenceResult:
    """The counting lower bound on P1 (module docstring): weaker, closed-form cross-check.

    Returns
    -------
    ReferenceResult
        Status ``bound``, ``bound`` the mean per frame (the unit of P1), no plan.
    """
    start = time.perf_counter()
    s = instance.scenario
    horizon = s.horizon
    p = power_floors(instance)[-1]  # least power over every cell reachable within T moves
    pmin = float(p.min())
    w = instance.cluster_weights.astype(float)
    ages = _least_age_sums(s.a_max, s.a_init, horizon)  # (T + 1,)
    n = np.arange(horizon + 1)
    cost = w[:, None] * ages[None, :] + n[None, :] * (p - pmin)[:, None]  # (C, T + 1)
    env = np.stack([_lower_convex_envelope(row) for row in cost])
    marginal = np.diff(env, axis=1).ravel()  # nondecreasing within each cluster
    budget = min(s.uavs * horizon, marginal.size)
    taken = np.sort(marginal)[:budget]
    total = env[:, 0].sum() + taken[taken < 0].sum() + horizon * s.uavs * pmin
    return ReferenceResult.lower_bound(
        "counting-bound", float(total / horizon), time.perf_counter() - start, bound="counting"
    )
