r"""The window decomposition bound with one price for every inner cut: one MILP for the middle.

Derivation
----------
As in :mod:`aoi_opt.window_bound`, cut the horizon at ``0 = t_0 < ... < t_m = T`` into
windows of ``L`` frames (the last may be shorter); for any prices ``phi_1..phi_{m-1}`` on
the states (with ``phi_0 = phi_m = 0``) the summed objective of every plan telescopes to
``sum_i [cost_i + phi_{i+1}(x_{i+1}) - phi_i(x_i)]``, and each bracket is at least the
least value ``M_i`` of that bracket over a set of start states containing every state a
plan can reach after ``t_i`` frames. Hence ``P1 >= (1/T) sum_i M_i``.

Here every inner cut gets the **same** prices, ``phi_i = phi`` for ``1 <= i <= m - 1``, and
the inner windows ``i = 1..m-2`` (all of length L) all get the **same** start set ``S``, the
union of the reachable sets of :func:`aoi_opt.window_bound.start_states` over their start
frames: cells within ``t_{m-2}`` moves of a start cell; for each age the union of the ages
allowed; at most U clusters at an age only where every one of those frames caps it.
P1's costs and dynamics do not depend on the frame, so these ``m - 2`` brackets have one
and the same least value ``M_mid`` (a MILP of one window), and

.. math::  P1 \ge \frac1T\big(M_0 + (m - 2) M_{\text{mid}} + M_{m-1}\big),

``M_0`` from the instance's own start state with end prices ``phi``, ``M_{m-1}`` with start
set and prices of frame ``t_{m-1}`` and no end price. Three MILPs instead of m, so each gets
a larger share of the time, and the middle one's proven value counts ``m - 2`` times.

The prices are the trajectory Lagrangian's cost-to-go (:mod:`aoi_opt.lagrangian`) at one
frame ``at`` (default: the middle cut): ``phi(x) = sum_u V_at(c_u) + sum_k W_{at,k}(a_k)``.
Any prices give a valid bound (they only change its strength). Each ``M`` is HiGHS's proven
dual bound (to its tolerances, 1e-7 relative by default); a window whose solver stops
without one makes the whole bound ``-inf`` (reported, never used).

Examples
--------
>>> from aoi_opt import Scenario, make_instance
>>> inst = make_instance(Scenario.preset("tiny", horizon=6), seed=0)
>>> res = stationary_window_bound(inst, window=2, iterations=100)
>>> res.bound > 0
True
"""

from __future__ import annotations

import time

import numpy as np

from .errors import AoiOptError
from .instance import Instance
from .lagrangian import lagrangian_potentials, trajectory_lagrangian
from .milp import FreeStart, build_model
from .references import ReferenceResult
from .sequence_window import MAX_COLUMNS, sequence_window_model, sequence_window_value
from .window_bound import (
    checked_multipliers,
    priced_start,
    start_states,
    window_cuts,
    window_value,
)

__all__ = ["union_start_states", "stationary_window_bound"]


def union_start_states(instance: Instance, frames, reach_steps: np.ndarray, prices) -> FreeStart:
    """A start set containing :func:`~aoi_opt.window_bound.start_states` at every frame of
    ``frames``, priced by ``-phi`` (``prices = (age_value, cell_value)``, one frame's)."""
    sets = [start_states(instance, int(t), reach_steps, prices) for t in frames]
    cells = np.logical_or.reduce([fs.cells for fs in sets])
    ages = np.logical_or.reduce([fs.ages for fs in sets])
    # An age stays capped only where every frame that allows it caps it.
    capped = np.ones(instance.scenario.a_max + 1, dtype=bool)
    for fs in sets:
        allowed = fs.ages.any(axis=0)
        capped &= ~allowed | (fs.age_cap > 0)
    cap = np.where(capped & ages.any(axis=0), instance.scenario.uavs, 0)
    return priced_start(cells, ages, cap.astype(np.int64), prices)


def stationary_window_bound(
    instance: Instance,
    window: int = 4,
    multipliers: np.ndarray | None = None,
    at: int | None = None,
    iterations: int = 2000,
    target: float | None = None,
    time_limit: float | None = None,
    rel_gap: float = 1e-4,
    threads: int = 1,
    formulation: str = "auto",
    progress=None,
) -> ReferenceResult:
    """The stationary-price window bound (module docstring).

    Parameters
    ----------
    instance : Instance
    window : int
        Frames per window L, >= 1; with fewer than three windows there is no middle window
        and this is the plain window bound with stationary prices.
    multipliers : array, shape (T, C), optional
        Lagrangian multipliers for the prices; default: :func:`trajectory_bound` with
        ``iterations`` and ``target``.
    at : int, optional
        Frame whose cost-to-go gives the prices, in ``[0, T)``; default the middle cut.
    time_limit : float, optional
        Seconds for the three MILPs, shared in proportion to how often each counts.
    rel_gap : float
        Relative gap at which a MILP stops (its dual bound is used either way).
    threads : int
        HiGHS threads.
    formulation : str
        How each window MILP is written: ``"compact"`` (:func:`aoi_opt.milp.build_model`),
        ``"sequences"`` (:mod:`aoi_opt.sequence_window`: one column per UAV service sequence,
        much tighter; ``C^L`` columns) or ``"auto"``: sequences where ``C^L`` is at most
        :data:`~aoi_opt.sequence_window.MAX_COLUMNS`, else compact. Both give proven bounds.
    progress : callable, optional
        Called with one line of text after each MILP.

    Returns
    -------
    ReferenceResult
        ``method="stationary-window-bound"``, ``status="bound"``; ``extra``: ``windows``
        (per MILP: frames, count, ``M`` / T, status), ``window``, ``at``, ``lagrangian``.
    """
    start = time.perf_counter()
    s = instance.scenario
    T = s.horizon
    if formulation not in ("auto", "compact", "sequences"):
        raise AoiOptError(
            f"formulation: got {formulation!r}; allowed: 'auto', 'compact', 'sequences'"
        )
    if formulation == "auto":
        formulation = "sequences" if s.n_clusters ** int(window) <= MAX_COLUMNS else "compact"
    mu = checked_multipliers(instance, window, time_limit, multipliers, iterations, target)
    cuts = window_cuts(T, int(window))
    m = len(cuts) - 1
    at = cuts[m // 2] if at is None else int(at)
    if not 0 <= at < T:
        raise AoiOptError(f"at: got {at}; must be in [0, {T})")
    lag = trajectory_lagrangian(instance, mu)
    age_value, cell_value = lagrangian_potentials(instance, mu)
    prices = (age_value[at], np.where(np.isfinite(cell_value[at]), cell_value[at], 0.0))
    jobs = _window_jobs(instance, cuts, prices)
    solve = {"time_limit": time_limit, "rel_gap": rel_gap, "threads": threads}
    total, rows = _solve_jobs(instance, jobs, prices, start, solve, formulation, progress)
    return ReferenceResult.lower_bound(
        "stationary-window-bound",
        float(total / T),
        time.perf_counter() - start,
        bound="stationary-window-decomposition",
        lagrangian=lag,
        windows=rows,
        window=int(window),
        at=at,
        formulation=formulation,
    )


def _window_jobs(instance: Instance, cuts: list[int], prices) -> list[tuple]:
    """``(frames, count, start set or None, end priced?)`` of the first window, the one
    middle window that stands for all m - 2 inner ones (the union of their start sets), and
    the last window."""
    m = len(cuts) - 1
    reach = instance.grid.steps_from(instance.start_flat)
    jobs = [((cuts[0], cuts[1]), 1, None, m > 1)]
    if m > 2:
        inner = cuts[1 : m - 1]
        jobs.append(
            ((cuts[1], cuts[2]), m - 2, union_start_states(instance, inner, reach, prices), True)
        )
    if m > 1:
        jobs.append(
            ((cuts[m - 1], cuts[m]), 1, start_states(instance, cuts[m - 1], reach, prices), False)
        )
    return jobs


def _solve_jobs(instance, jobs, prices, start, solve, formulation, progress):
    """Solve each window MILP with its share of the time left (in proportion to how often
    it counts); return ``sum count * proven value`` (summed units) and a row per MILP (the
    first window's row last)."""
    T = instance.scenario.horizon
    time_limit = solve["time_limit"]
    # the first window (fixed start) last: it is the slowest to prove, and takes what the
    # others leave of their shares
    jobs = jobs[1:] + jobs[:1]
    weights = np.array([count for _, count, _, _ in jobs], dtype=float)
    total, rows = 0.0, []
    for j, ((t0, t1), count, free, priced_end) in enumerate(jobs):
        kw = {"horizon": t1 - t0}
        if priced_end:
            kw["terminal_cost"] = prices[0]
            kw["end_cell_cost"] = prices[1]
        if free is not None:
            kw["free_start"] = free
        left = None
        if time_limit is not None:
            share = weights[j] / weights[j:].sum()
            left = (time_limit - (time.perf_counter() - start)) * share
        if formulation == "sequences":
            model = sequence_window_model(instance, **kw)
            value, status = sequence_window_value(model, left, solve["rel_gap"], solve["threads"])
        else:
            model = build_model(instance, **kw)
            value, status = window_value(model, left, solve["rel_gap"], solve["threads"])
        if value is None:
            value = -np.inf
        total += count * value
        rows.append({"frames": [t0, t1], "count": count, "value": value / T, "status": status})
        if progress is not None:
            progress(f"window {t0}-{t1} x{count}: {value / T:.6f} ({status})")
    return total, rows
