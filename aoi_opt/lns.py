"""Large-neighbourhood search on a plan: re-solve windows of frames exactly, the rest fixed.

Rule
----
Given a legal plan, pick a window of frames ``[t0, t0 + H)``. Everything before it is kept;
the UAV cells and cluster ages at ``t0`` are the window's start. The window is re-solved by
the MILP of :mod:`aoi_opt.milp` with two end conditions that make any window solution join
the fixed rest of the plan without changing its cost except through the window:

- **End cells.** After the window's last move the UAVs occupy the same cells (as a multiset)
  as the plan's UAVs do; the rest of the plan is then handed to the UAVs by cell. UAVs are
  interchangeable in P1, so the moves and services after the window, and their power, are
  unchanged.
- **Terminal age cost.** After the window the services are fixed, so cluster k's ages until
  its next fixed service at frame ``t0 + H + f_k + 1`` are ``min(a + j, A_max)``,
  ``j = 1..f_k``, from its age a at the window's end, and all later ages do not depend on a.
  The model pays ``w_k sum_j min(a + j, A_max)`` for ending at age a (``f_k`` runs to T if
  k is never served again).

So the model's objective of a window solution is exactly the change it makes to P1 (up to a
constant), the plan's own window is a feasible point of the model (it is the warm start), and
an accepted move never raises the objective. Each candidate plan is replayed in the simulator
and kept only when its replayed objective is lower; the reported objective is that replay.

Windows slide over the horizon with stride ``stride`` (overlapping when ``stride < H``), in
passes, until a pass improves nothing or the time budget runs out. Each window solve gets
``window_time`` seconds (the budget left caps it); a window cut short by its limit returns
its incumbent, which is never worse than the warm start.

Complexity: each window MILP has about ``H / T`` of the full model's variables (about 2 700
per frame at the paper's scale).

Examples
--------
>>> from aoi_opt import Scenario, make_instance
>>> from aoi_opt.plan import Plan
>>> import numpy as np
>>> inst = make_instance(Scenario.preset("tiny", horizon=4), seed=0)
>>> hover = Plan(np.full((4, inst.scenario.uavs), 4), np.zeros((4, inst.scenario.uavs), int))
>>> res = improve_plan(inst, hover, window=2, time_limit=20)
>>> res.objective <= res.extra["start_objective"]
True
"""

from __future__ import annotations

import time

import numpy as np

from .errors import AoiOptError
from .instance import Instance
from .milp import solve_milp
from .plan import Plan, evaluate_plan
from .references import FEASIBLE, ReferenceResult
from .rollout import replay
from .simulator import SwarmSimulator

__all__ = ["plan_states", "terminal_age_cost", "reoptimise_window", "improve_plan"]


def plan_states(instance: Instance, plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """UAV cells and cluster ages along a plan: shapes (T + 1, U) and (T + 1, C).

    Row t is the state after t frames (row 0: the start).
    """
    sim = SwarmSimulator(instance)
    start = sim.reset(1)
    states = [start] + [frame.result.state for frame in replay(plan, sim)]
    return np.array([s.cells[0] for s in states]), np.array([s.ages[0] for s in states])


def terminal_age_cost(instance: Instance, clusters_after: np.ndarray) -> np.ndarray:
    """Cost of each terminal age given the services after a window, shape (C, A_max + 1).

    Parameters
    ----------
    clusters_after : array of int, shape (F, U)
        The clusters served in the F frames after the window (F may be 0).

    Returns
    -------
    ndarray
        ``[k, a]`` = ``w_k sum_{j=1..f_k} min(a + j, A_max)`` (summed units), ``f_k`` the frames
        before k's next service (F if none); column 0 is 0.
    """
    s = instance.scenario
    a_max = s.a_max
    frames = clusters_after.shape[0]
    served = np.zeros((frames, s.n_clusters), dtype=bool)
    for t in range(frames):
        served[t, clusters_after[t]] = True
    first = np.where(served.any(axis=0), served.argmax(axis=0), frames)  # f_k
    a = np.arange(a_max + 1)
    j = np.arange(1, frames + 1)
    ages = np.minimum(a[:, None] + j[None, :], a_max)  # (A + 1, F)
    mask = j[None, :] <= first[:, None]  # (C, F)
    cost = instance.cluster_weights[:, None] * (mask.astype(float) @ ages.T)  # (C, A + 1)
    cost[:, 0] = 0.0
    return cost


def reoptimise_window(
    instance: Instance,
    plan: Plan,
    t0: int,
    horizon: int,
    time_limit: float | None = 30.0,
    rel_gap: float = 1e-6,
    threads: int = 1,
    states: tuple[np.ndarray, np.ndarray] | None = None,
) -> Plan | None:
    """The plan with frames ``[t0, t0 + horizon)`` re-solved by the MILP (module docstring).

    Returns the new plan (not yet replayed), or None when the solve found nothing better than
    the window it was warm-started from.
    """
    T = plan.horizon
    if not 0 <= t0 < T:
        raise AoiOptError(f"t0: got {t0}; must be in [0, {T})")
    H = min(int(horizon), T - t0)
    cells, ages = plan_states(instance, plan) if states is None else states
    end = t0 + H
    window = {"start_cells": cells[t0], "ages0": ages[t0], "horizon": H}
    if end < T:
        window["end_cells"] = cells[end]
        window["terminal_cost"] = terminal_age_cost(instance, plan.clusters[end:])
    warm = Plan(plan.moves[t0:end], plan.clusters[t0:end])
    res = solve_milp(
        instance,
        time_limit=time_limit,
        rel_gap=rel_gap,
        threads=threads,
        warm_start=warm,
        max_variables=10**9,  # the window is small by construction; the caller sizes H
        **window,
    )
    if res.plan is None or res.objective >= res.extra["warm_start_objective"] - 1e-12:
        return None
    moves = plan.moves.copy()
    clusters = plan.clusters.copy()
    moves[t0:end] = res.plan.moves
    clusters[t0:end] = res.plan.clusters
    if end < T:  # hand the fixed rest to the UAVs by the cell they end the window in
        grid = instance.grid
        new_end = cells[t0].copy()
        for t in range(H):
            new_end = grid.next_cell[new_end, res.plan.moves[t]]
        owner = np.empty(new_end.size, dtype=np.int64)
        free = list(range(new_end.size))
        for u, c in enumerate(new_end):
            v = next(v for v in free if cells[end][v] == c)
            free.remove(v)
            owner[u] = v
        moves[end:] = plan.moves[end:][:, owner]
        clusters[end:] = plan.clusters[end:][:, owner]
    return Plan(moves, clusters, instance_digest=instance.digest, meta=dict(plan.meta))


def _check_search(window, stride, time_limit, window_time, max_passes) -> int:
    """Check :func:`improve_plan`'s options; returns the stride (default ``window // 2``)."""
    if int(window) != window or window < 1:
        raise AoiOptError(f"window: got {window!r}; must be an integer >= 1")
    stride = max(1, int(window) // 2) if stride is None else stride
    if int(stride) != stride or not 1 <= stride <= window:
        raise AoiOptError(f"stride: got {stride!r}; must be an integer in [1, window = {window}]")
    if time_limit is not None and not time_limit > 0:
        raise AoiOptError(f"time_limit: got {time_limit}; must be > 0 seconds or None")
    if not window_time > 0:
        raise AoiOptError(f"window_time: got {window_time}; must be > 0 seconds")
    if int(max_passes) != max_passes or max_passes < 1:
        raise AoiOptError(f"max_passes: got {max_passes!r}; must be an integer >= 1")
    return stride


def _window_starts(horizon: int, window: int, stride: int) -> list[int]:
    """First frames of the windows of one pass: every ``stride``, the last one flush with T."""
    starts = list(range(0, max(horizon - window, 0) + 1, stride))
    if starts[-1] + window < horizon:
        starts.append(horizon - window)
    return starts


def _one_pass(instance, best, best_obj, starts, deadline, solve, count, progress):
    """One pass of windows over the horizon: ``(best plan, its objective, out of time)``.

    ``solve`` holds the window solves' options, ``count`` the running counts (updated).
    """
    for t0 in starts:
        left = None if deadline is None else deadline - time.perf_counter()
        if left is not None and left <= 0.5:
            return best, best_obj, True
        limit = solve["window_time"] if left is None else min(solve["window_time"], left)
        candidate = reoptimise_window(
            instance,
            best,
            t0,
            solve["window"],
            limit,
            solve["rel_gap"],
            solve["threads"],
            plan_states(instance, best),
        )
        count["windows"] += 1
        value = None if candidate is None else evaluate_plan(instance, candidate).objective
        if value is not None and value < best_obj - 1e-12:
            best, best_obj = candidate, value
            count["improvements"] += 1
        if progress is not None:
            progress(count["passes"], t0, best_obj)
    return best, best_obj, False


def improve_plan(
    instance: Instance,
    plan: Plan,
    window: int = 8,
    stride: int | None = None,
    time_limit: float | None = 300.0,
    window_time: float = 30.0,
    rel_gap: float = 1e-6,
    threads: int = 1,
    max_passes: int = 20,
    progress=None,
) -> ReferenceResult:
    """Improve a legal plan by sliding-window re-optimisation (module docstring).

    Parameters
    ----------
    instance : Instance
    plan : Plan
        A legal plan of the instance (T frames).
    window : int
        Frames H re-solved at once, >= 1.
    stride : int, optional
        Frames between window starts, in ``[1, window]`` (default ``window // 2``).
    time_limit : float or None
        Seconds for the whole search (None: until a pass improves nothing).
    window_time : float
        Seconds per window solve, > 0.
    rel_gap : float
        Relative gap of each window solve.
    threads : int
        HiGHS threads.
    max_passes : int
        Most passes over the horizon, >= 1.
    progress : callable, optional
        Called as ``progress(pass, t0, objective)`` after each window.

    Returns
    -------
    ReferenceResult
        ``method="lns"``, ``status="feasible"``, the best plan and its replayed objective;
        ``extra``: ``start_objective``, ``windows`` solved, ``improvements``, ``passes``.
    """
    start = time.perf_counter()
    stride = _check_search(window, stride, time_limit, window_time, max_passes)
    best = Plan(plan.moves, plan.clusters, instance.digest, dict(plan.meta))
    best_obj = evaluate_plan(instance, best).objective  # raises on an illegal plan
    start_obj = best_obj
    starts = _window_starts(plan.horizon, int(window), int(stride))
    count = {"windows": 0, "improvements": 0, "passes": 0}
    deadline = None if time_limit is None else start + time_limit
    solve = {"window": window, "window_time": window_time, "rel_gap": rel_gap, "threads": threads}
    out_of_time = False
    while count["passes"] < max_passes and not out_of_time:
        count["passes"] += 1
        before = count["improvements"]
        best, best_obj, out_of_time = _one_pass(
            instance, best, best_obj, starts, deadline, solve, count, progress
        )
        if count["improvements"] == before:
            break
    best.meta.update(method="lns", objective=best_obj, status=FEASIBLE)
    seconds = time.perf_counter() - start
    extra = {"start_objective": start_obj, **count, "window": int(window), "stride": int(stride)}
    return ReferenceResult.solved("lns", FEASIBLE, best, best_obj, None, seconds, **extra)
