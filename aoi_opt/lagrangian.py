r"""A Lagrangian lower bound on P1 that keeps the UAV trajectories.

Derivation
----------
Write a plan of P1 with ``z[t, u, k] = 1`` when UAV u serves cluster k at frame t (one k per
UAV and frame) and ``s[t, k] = 1`` when cluster k is reset at frame t. The simulator resets a
cluster exactly when some UAV serves it, so every plan satisfies

.. math::  s[t, k] \le \sum_u z[t, u, k] \qquad (t = 1..T,\ k = 1..C).          \tag{C}

P1's summed objective is ``sum_{t,k} w_k A_k(t) + sum_{t,u} pc P[c_u(t), k_u(t)]``, where the
ages ``A_k`` follow the capped recursion of the schedule ``s`` alone and ``c_u(t)`` is UAV u's
cell after its t-th move. Drop the rule "``s`` equals the indicator of ``sum_u z >= 1``" and keep
only (C): the minimum can only fall. Dualise (C) with multipliers ``mu[t, k] >= 0``:

.. math::  L(\mu) = \frac1T\Big[\sum_k \min_{s_k} \sum_t \big(w_k A_k(t) + \mu_{tk} s_k(t)\big)
           + \sum_u \min_{\text{path of } u} \sum_t \min_k \big(pc\,P[c_u(t), k] - \mu_{tk}\big)\Big].

For any plan and any ``mu >= 0`` the dualised term ``sum mu (s - sum_u z)`` is ``<= 0`` by (C),
so ``L(mu) <= `` the plan's objective: **every** ``mu >= 0`` gives a lower bound on the optimum
of P1 (weak duality), whatever method chose ``mu`` and however far it is from the best one.
``L`` separates into

- C *age problems*: a shortest path over the states (frame, age before the frame) of each
  cluster, arcs "serve" (to age 1, cost ``w_k + mu[t, k]``) and "skip" (to
  ``min(a + 1, A_max)``, cost ``w_k min(a + 1, A_max)``): the DP of
  :func:`aoi_opt.bounds.cluster_dp` with ``mu`` as the per-frame serve price;
- U *trajectory problems*: a shortest path on the time-expanded graph of the allowed cells
  (the grid's legal moves, hover included), where arriving at cell c at frame t costs
  ``min_k (pc P[c, k] - mu[t, k])`` (the UAV serves the cluster of best reduced cost). UAVs
  that start in one cell share one problem.

Both are exact integer minimisations, so ``L(mu)`` is evaluated exactly (up to floating-point
rounding of sums of ``T (C + U)`` terms). The best ``L`` over ``mu >= 0`` equals the LP
relaxation of the MILP of :mod:`aoi_opt.milp` (both subproblem polytopes are integral); the
point of this module is that it is reached at the paper's scale in seconds, where that LP
(about 160 000 columns) takes minutes.

``mu`` is chosen by projected subgradient ascent with a Polyak step towards a target value
(an upper bound such as a plan's objective), a subgradient ``s - sum_u z`` from the
minimisers, and the step halved after ``patience`` iterations without progress. The
reported bound is the best ``L`` seen; since each value is an exact ``L(mu)`` of a
``mu >= 0``, the choice of method only affects how strong the bound is, never its validity.

Complexity: one evaluation of ``L`` costs ``O(T (n_cells (C + 5) + C A_max))``.

Examples
--------
>>> from aoi_opt import Scenario, make_instance
>>> inst = make_instance(Scenario.preset("tiny"), seed=0)
>>> res = trajectory_bound(inst, iterations=50)
>>> res.bound > 0
True
"""

from __future__ import annotations

import time

import numpy as np

from .bounds import cluster_dp
from .errors import AoiOptError
from .instance import Instance
from .references import ReferenceResult

__all__ = ["trajectory_lagrangian", "trajectory_bound", "lagrangian_potentials"]


def _data(instance: Instance):
    s = instance.scenario
    grid = instance.grid
    power = instance.flyable_service_cost  # (n_cells, C), objective unit, inf on no-fly cells
    starts, counts = np.unique(instance.start_flat, return_counts=True)
    return s, grid, power, instance.cluster_weights.astype(float), starts, counts


def _trajectory_paths(grid, power, mu, starts, want_path=False):
    """Least reduced cost of a UAV path from each start cell (summed units), and if asked the
    service counts ``z`` of one least path per start, shape (len(starts), T, C).

    ``mu`` has shape (T, C); ``power`` is ``inf`` on no-fly cells, which are never entered.
    """
    horizon = mu.shape[0]
    reduced = power[None, :, :] - mu[:, None, :]  # (T, n_cells, C)
    best_k = reduced.argmin(axis=2)  # (T, n_cells)
    stage = np.take_along_axis(reduced, best_k[..., None], axis=2)[..., 0]  # (T, n_cells)
    nxt = grid.next_cell  # (n_cells, 5)
    illegal = ~grid.legal
    value = np.zeros(grid.n_cells)  # cost-to-go after the last frame
    choice = np.empty((horizon, grid.n_cells), dtype=np.int64) if want_path else None
    for t in range(horizon - 1, -1, -1):
        arrive = stage[t][nxt] + value[nxt]  # (n_cells, 5): move from a cell at frame t
        arrive[illegal] = np.inf
        if want_path:
            choice[t] = arrive.argmin(axis=1)
        value = arrive.min(axis=1)
    totals = value[starts]
    if not want_path:
        return totals, None
    z = np.zeros((starts.size, horizon, mu.shape[1]))
    for i, cell in enumerate(starts):
        c = int(cell)
        for t in range(horizon):
            c = int(nxt[c, choice[t, c]])
            z[i, t, best_k[t, c]] = 1.0
    return totals, z


def _evaluate(s, grid, power, w, starts, counts, mu, want_subgradient=False):
    ages, sched = cluster_dp(w, mu, np.zeros(s.horizon), s.a_max, s.a_init, want_subgradient)
    paths, z = _trajectory_paths(grid, power, mu, starts, want_subgradient)
    value = (ages + float(counts @ paths)) / s.horizon
    if not want_subgradient:
        return value, None
    served = np.einsum("i,itk->tk", counts.astype(float), z)
    return value, sched.astype(float) - served


def trajectory_lagrangian(instance: Instance, multipliers) -> float:
    """``L(mu)`` of the module docstring: a lower bound on P1 for any ``mu >= 0``.

    Parameters
    ----------
    instance : Instance
    multipliers : array_like, shape (T, C)
        Multipliers of the rows ``s[t, k] <= sum_u z[t, u, k]``, in summed-objective units
        (the objective times T). Negative or non-finite entries raise.

    Returns
    -------
    float
        The bound, mean per frame (the unit of P1).
    """
    s, grid, power, w, starts, counts = _data(instance)
    mu = np.asarray(multipliers, dtype=float)
    if mu.shape != (s.horizon, s.n_clusters) or not np.isfinite(mu).all() or (mu < 0).any():
        raise AoiOptError(
            f"multipliers must be a ({s.horizon}, {s.n_clusters}) array of finite values >= 0"
        )
    return _evaluate(s, grid, power, w, starts, counts, mu)[0]


def trajectory_bound(
    instance: Instance,
    iterations: int = 2000,
    target: float | None = None,
    time_limit: float | None = None,
    initial: np.ndarray | None = None,
    patience: int = 40,
) -> ReferenceResult:
    """The trajectory Lagrangian bound (module docstring), by projected subgradient ascent.

    Parameters
    ----------
    instance : Instance
    iterations : int
        Most subgradient iterations, >= 1.
    target : float, optional
        An upper value of P1 (e.g. a plan's objective) the Polyak step aims at; default
        1.05 times the first ``L``, raised whenever a better ``L`` passes it.
    time_limit : float, optional
        Seconds; the ascent stops after the iteration that passes it.
    initial : array, shape (T, C), optional
        Starting multipliers (summed units), e.g. from an earlier run; default: each
        cluster's weight times ``A_max / 2`` (the order of one service's age saving).
    patience : int
        Iterations without a better ``L`` before the step factor is halved.

    Returns
    -------
    ReferenceResult
        ``method="trajectory-bound"``, ``status="bound"``, ``bound`` the best ``L`` seen (mean
        per frame). ``extra``: ``iterations`` run, ``multipliers`` (the best ``mu``, T x C
        nested list, summed units), ``bound`` = ``"trajectory-lagrangian"``.
    """
    if int(iterations) != iterations or iterations < 1:
        raise AoiOptError(f"iterations must be an integer >= 1, got {iterations!r}")
    if time_limit is not None and not time_limit > 0:
        raise AoiOptError(f"time_limit: got {time_limit}; must be > 0 seconds")
    start = time.perf_counter()
    s, grid, power, w, starts, counts = _data(instance)
    if initial is None:
        mu = np.broadcast_to(w * (s.a_max / 2.0), (s.horizon, s.n_clusters)).copy()
    else:
        mu = np.maximum(np.asarray(initial, dtype=float), 0.0)
        if mu.shape != (s.horizon, s.n_clusters):
            raise AoiOptError(f"initial: need shape ({s.horizon}, {s.n_clusters})")
    best, best_mu = -np.inf, mu.copy()
    factor, stale, done = 1.0, 0, 0
    goal = None if target is None else float(target) * s.horizon  # summed units
    while done < int(iterations):
        done += 1
        value, grad = _evaluate(s, grid, power, w, starts, counts, mu, want_subgradient=True)
        if not np.isfinite(best) or value > best + 1e-12 * abs(best):
            best, best_mu, stale = value, mu.copy(), 0
        else:
            stale += 1
            if stale >= patience:
                factor, stale = factor / 2.0, 0
        if goal is None or goal <= best * s.horizon:
            goal = 1.05 * best * s.horizon if goal is None else 1.01 * best * s.horizon
        # Project the direction too: a multiplier at 0 with a negative slope cannot move.
        grad = np.where((mu <= 0) & (grad < 0), 0.0, grad)
        norm2 = float((grad * grad).sum())
        if norm2 == 0 or factor < 1e-6:
            break
        mu = np.maximum(0.0, mu + factor * (goal - value * s.horizon) / norm2 * grad)
        if time_limit is not None and time.perf_counter() - start >= time_limit:
            break
    return ReferenceResult.lower_bound(
        "trajectory-bound",
        float(best),
        time.perf_counter() - start,
        bound="trajectory-lagrangian",
        iterations=done,
        multipliers=best_mu.tolist(),
    )


def lagrangian_potentials(instance: Instance, multipliers) -> tuple[np.ndarray, np.ndarray]:
    """Cost-to-go of the two subproblems of ``L(mu)``, for the window decomposition bound.

    Returns
    -------
    age_value : ndarray, shape (T + 1, C, A_max + 1)
        ``[t, k, a]``: least cost (summed units) of cluster k's age problem over frames
        ``t + 1..T`` from age a after frame t (column 0 unused, 0; row T is 0).
    cell_value : ndarray, shape (T + 1, n_cells)
        ``[t, c]``: least reduced cost of one UAV's path over frames ``t + 1..T`` from cell c
        (``inf`` on no-fly cells; row T is 0).
    """
    s, grid, power, w, _, _ = _data(instance)
    mu = np.asarray(multipliers, dtype=float)
    if mu.shape != (s.horizon, s.n_clusters) or not np.isfinite(mu).all() or (mu < 0).any():
        raise AoiOptError(
            f"multipliers must be a ({s.horizon}, {s.n_clusters}) array of finite values >= 0"
        )
    T, C, A = s.horizon, s.n_clusters, s.a_max
    nxt_age = np.minimum(np.arange(2, A + 2), A) - 1  # skip: age index a -> next index
    age_value = np.zeros((T + 1, C, A + 1))
    value = np.zeros((C, A))
    reduced = power[None, :, :] - mu[:, None, :]
    stage = reduced.min(axis=2)  # (T, n_cells)
    cell_value = np.zeros((T + 1, grid.n_cells))
    cells = np.zeros(grid.n_cells)
    for t in range(T - 1, -1, -1):
        skip = w[:, None] * (nxt_age + 1)[None, :] + value[:, nxt_age]
        serve = (w + mu[t] + value[:, 0])[:, None]
        value = np.minimum(skip, serve)
        age_value[t, :, 1:] = value
        arrive = stage[t][grid.next_cell] + cells[grid.next_cell]
        arrive[~grid.legal] = np.inf
        cells = arrive.min(axis=1)
        cell_value[t] = cells
    return age_value, cell_value
