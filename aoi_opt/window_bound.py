r"""A lower bound on P1 stronger than its LP: exact MILPs on windows of frames, joined by prices.

Derivation
----------
Cut the horizon at frames ``0 = t_0 < t_1 < ... < t_m = T`` and write ``x_i`` for the state
after ``t_i`` frames (the multiset of UAV cells and the vector of cluster ages). P1's summed
objective is ``sum_i cost_i``, where ``cost_i`` is the cost of frames ``t_i + 1..t_{i+1}``,
which depends only on that window's decisions and its start state ``x_i``. For **any**
functions ``phi_1, ..., phi_{m-1}`` of the state, with ``phi_m = 0``, the sum telescopes:

.. math::  \sum_i \text{cost}_i = \sum_{i=0}^{m-1}
           \big[\text{cost}_i + \phi_{i+1}(x_{i+1}) - \phi_i(x_i)\big] \qquad (\phi_0 := 0).

Each bracket is at least ``M_i``, the least value of the bracket over *every* start state
``x_i`` the window may have and every decision in the window (window 0 starts at the
instance's own state). Hence, for every plan, ``sum_i cost_i >= sum_i M_i``, and

.. math::  P1 \ge \frac1T \sum_i M_i .

``M_i`` is a MILP of the window's size (:func:`aoi_opt.milp.build_model` with a
:class:`~aoi_opt.milp.FreeStart`): the window's exact model of P1 whose start cells and
ages are variables, each priced by ``-phi_i``, and whose end cells and ages are priced by
``phi_{i+1}``. The start state ranges over a superset of the states any plan can reach
after ``t_i`` frames: UAV cells within ``t_i`` moves of a start cell; cluster ages in
``{1..min(t_i, A_max)}`` (served at frame ``t_i - a + 1``) or ``min(A_0 + t_i, A_max)``
(never served), with at most U clusters at each age ``a <= min(t_i, A_max - 1)`` (they
were all served at the one frame ``t_i - a + 1``, which serves at most U clusters).
Enlarging the set can only lower ``M_i``, so the bound stays valid. Where HiGHS stops
before proving ``M_i`` optimal, its proven dual bound (``<= M_i``) is used instead, or the
Lagrangian's share of the window (below) where that is larger, so every term is a proven
lower bound whatever the time limit.

The prices are separable, ``phi_i(x) = sum_u V_i(c_u) + sum_k W_{i,k}(a_k)``, taken from the
trajectory Lagrangian (:mod:`aoi_opt.lagrangian`) with multipliers ``mu``: ``V_i`` and
``W_i`` are the cost-to-go of its path and age problems from frame ``t_i``
(:func:`~aoi_opt.lagrangian.lagrangian_potentials`). With these prices the Lagrangian
restricted to window i is worth exactly 0 for ``i >= 1`` and ``T L(mu)`` summed for window
0, and each window MILP is at least its Lagrangian (weak duality inside the window: the
window's rows (C) dualised with the same ``mu`` give a relaxation of ``M_i`` whose value,
by the dynamic programmes behind the prices, is that share), so the bound is at least
``L(mu)``
(to solver tolerance); it is larger by what integrality within the windows adds. Any
other prices would be valid too (they only change the strength).

Tolerance: each ``M_i`` is a HiGHS dual bound, exact up to its feasibility and optimality
tolerances (1e-7 relative by default); nothing else is approximate.

Examples
--------
>>> from aoi_opt import Scenario, make_instance
>>> inst = make_instance(Scenario.preset("tiny", horizon=4), seed=0)
>>> res = window_bound(inst, window=2, iterations=100)
>>> res.bound > 0
True
"""

from __future__ import annotations

import math
import time

import numpy as np

from .errors import AoiOptError
from .instance import Instance
from .lagrangian import lagrangian_potentials, trajectory_bound, trajectory_lagrangian
from .milp import FreeStart, build_model, highs_model, reset_highs_threads
from .references import ReferenceResult

__all__ = ["window_cuts", "start_states", "window_bound"]


def window_cuts(horizon: int, window: int) -> list[int]:
    """Frames ``t_0 = 0 < t_1 < ... < t_m = T`` of windows of ``window`` frames (last shorter)."""
    return list(range(0, horizon, window)) + [horizon]


def start_states(instance: Instance, t: int, reach_steps: np.ndarray, prices) -> FreeStart:
    """The start states a window at frame ``t`` may take (module docstring), priced by
    ``-phi_t``: ``prices = (age_value[t], cell_value[t])``."""
    s = instance.scenario
    A = s.a_max
    ages = np.zeros(A + 1, dtype=bool)
    ages[1 : min(t, A) + 1] = True
    ages[min(s.a_init + t, A)] = True
    cap = np.zeros(A + 1, dtype=np.int64)
    cap[1 : min(t, A - 1) + 1] = s.uavs
    cells = instance.grid.allowed & (reach_steps <= t)
    return priced_start(cells, np.broadcast_to(ages, (s.n_clusters, A + 1)).copy(), cap, prices)


def priced_start(cells, ages, age_cap, prices) -> FreeStart:
    """The start set (``cells`` (n_cells,), ``ages`` (C, A_max + 1), ``age_cap``
    (A_max + 1,)) priced by ``-phi``: ``prices = (age_value, cell_value)``, one frame's, its
    cell price applied on the set's cells only."""
    age_value, cell_value = prices
    return FreeStart(
        cells=cells,
        ages=ages,
        age_cap=age_cap,
        cell_cost=-np.where(cells, cell_value, 0.0),
        age_cost=-age_value,
    )


def window_value(model, time_limit, rel_gap, threads, highs_options=None):
    """Proven lower bound on the window MILP (summed units) and the solver's status text;
    ``(None, status)`` when HiGHS stops without a finite dual bound. ``highs_options``: more
    HiGHS options (a dict), e.g. ``{"presolve": "off"}``."""
    options = {"mip_rel_gap": rel_gap, "threads": threads, "output_flag": False}
    options.update(highs_options or {})
    if time_limit is not None:
        options["time_limit"] = max(float(time_limit), 0.1)
    h = highs_model(model, options, False)
    reset_highs_threads()
    h.run()
    status = h.getModelStatus().name
    info = h.getInfo()
    dual = info.mip_dual_bound
    if status not in ("kOptimal", "kTimeLimit", "kInterrupt") or not math.isfinite(dual):
        return None, status
    return (float(dual) + model.offset) * model.horizon, status


def _window_model(instance: Instance, t0: int, t1: int, reach, age_value, cell_value):
    """The MILP of frames ``t0..t1``: a free start priced by the potentials (after the first
    window) and the potentials' costs at its end (before the last)."""
    kw = {"horizon": t1 - t0}
    if t1 < instance.scenario.horizon:
        kw["terminal_cost"] = age_value[t1]
        kw["end_cell_cost"] = np.where(np.isfinite(cell_value[t1]), cell_value[t1], 0.0)
    if t0 > 0:
        kw["free_start"] = start_states(instance, t0, reach, (age_value[t0], cell_value[t0]))
    return build_model(instance, **kw)


def checked_multipliers(instance, window, time_limit, multipliers, iterations, target):
    """Check a window bound's ``window`` and ``time_limit``; return the multipliers given, or
    else the trajectory bound's (``iterations``, ``target``), as a (T, C) array."""
    if int(window) != window or window < 1:
        raise AoiOptError(f"window: got {window!r}; must be an integer >= 1")
    if time_limit is not None and not time_limit > 0:
        raise AoiOptError(f"time_limit: got {time_limit}; must be > 0 seconds")
    if multipliers is None:
        multipliers = trajectory_bound(instance, iterations=iterations, target=target).extra[
            "multipliers"
        ]
    return np.asarray(multipliers, dtype=float)


def window_bound(
    instance: Instance,
    window: int = 6,
    multipliers: np.ndarray | None = None,
    iterations: int = 2000,
    target: float | None = None,
    time_limit: float | None = None,
    rel_gap: float = 1e-4,
    threads: int = 1,
    progress=None,
) -> ReferenceResult:
    """The window decomposition bound (module docstring).

    Parameters
    ----------
    instance : Instance
    window : int
        Frames per window, >= 1 (the last window may be shorter).
    multipliers : array, shape (T, C), optional
        Lagrangian multipliers for the prices; default: :func:`trajectory_bound` with
        ``iterations`` and ``target``.
    time_limit : float, optional
        Seconds for all the window MILPs together, shared out evenly over the windows left;
        a window cut short contributes its proven dual bound.
    rel_gap : float
        Relative gap at which a window MILP stops (its dual bound is used either way).
    threads : int
        HiGHS threads.
    progress : callable, optional
        Called as ``progress(i, m, bound_so_far)`` after window i of m.

    Returns
    -------
    ReferenceResult
        ``method="window-bound"``, ``status="bound"``. ``extra``: ``lagrangian`` (the
        ``L(mu)`` of the prices), ``windows`` (per window: frames, ``M_i`` / T and status),
        ``window``.
    """
    start = time.perf_counter()
    s = instance.scenario
    mu = checked_multipliers(instance, window, time_limit, multipliers, iterations, target)
    lag = trajectory_lagrangian(instance, mu)
    age_value, cell_value = lagrangian_potentials(instance, mu)
    reach = instance.grid.steps_from(instance.start_flat)
    cuts = window_cuts(s.horizon, int(window))
    m = len(cuts) - 1
    total, rows = 0.0, []
    for i in range(m):
        t0, t1 = cuts[i], cuts[i + 1]
        model = _window_model(instance, t0, t1, reach, age_value, cell_value)
        used = time.perf_counter() - start
        left = None if time_limit is None else (time_limit - used) / (m - i)
        value, status = window_value(model, left, rel_gap, threads)
        # The Lagrangian's share of the window is a proven bound on M_i too (docstring); a
        # solver stopped before its root LP may prove less.
        share = lag * s.horizon if i == 0 else 0.0
        if value is None or value < share:
            value = share
            status += " (Lagrangian share used)"
        total += value
        rows.append({"frames": [t0, t1], "value": value / s.horizon, "status": status})
        if progress is not None:
            progress(i, m, total / s.horizon)
    return ReferenceResult.lower_bound(
        "window-bound",
        float(total / s.horizon),
        time.perf_counter() - start,
        bound="window-decomposition",
        lagrangian=lag,
        windows=rows,
        window=int(window),
    )
