r"""A window's least priced cost by its service sequences: a small MILP, much tighter than the
compact one.

Model
-----
A window of L frames starts in a state (UAV cells, cluster ages), fixed or free within a
:class:`~aoi_opt.milp.FreeStart`, and may price its end state (``end_cell_cost``,
``terminal_cost``). Its cost is separable into

- one term per UAV: the start cell's price, the power of its L services and the end cell's
  price. Given the UAV's **service sequence** ``(k_1..k_L)`` the least such term over its
  paths (each step a legal move or hover, from any start cell it may take) is a shortest
  path on the time-expanded grid, ``g(k_1..k_L)``, computed for all ``C^L`` sequences at
  once by a forward DP over the sequence's prefixes;
- one term per cluster: its start age's price, its AoI over the L frames and its end age's
  price, which depend only on its start age ``a0`` and the set ``S`` of frames at which
  some UAV serves it, ``f_k(a0, S)`` (P1's capped age update, exactly).

The coupling is that cluster k is reset at frame t only when some UAV's sequence serves k
at t. Hence the window's least cost is at least the optimum of

.. math::  \min \sum_j g_j x_j + \sum_{k, a_0, S} f_k(a_0, S)\,\lambda_{k a_0 S}
           \quad\text{s.t.}\quad \sum_{j \in J_g} x_j = U_g,\;
           \sum_{a_0, S} \lambda_{k a_0 S} = 1,\;
           \sum_{a_0, S \ni t} \lambda_{k a_0 S} \le \sum_{j:\,k_t(j) = k} x_j,\;
           \sum_{k, S} \lambda_{k a S} \le \text{cap}_a,

``x_j`` in ``{0..U}`` UAVs flying sequence j (one family ``J_g`` per start group: the UAVs
of one start cell, or all U for a free start), ``lambda`` binary. **Proof** that it is a
relaxation: any window decision gives a feasible point of equal value: each UAV counts
once on its own sequence (its path's cost is at least ``g`` of that sequence), each
cluster takes its start age and its set of served frames (covered by the UAVs serving it),
and the start state's age caps hold by the start set's own caps. So the optimum is at most
every window decision's cost, i.e. at most the compact model's
(:func:`aoi_opt.milp.build_model`) least value, and it is a valid term of the window
decomposition bounds. It is equal to it whenever ``f_k`` does not rise when frames are
added to ``S`` (true for the Lagrangian's prices, whose cost-to-go rises with the age).

Why: the compact model's LP lets a UAV in a cell split its service into fractions; here a
column is a whole UAV's window, so the LP is much tighter and HiGHS proves the window in
seconds where the compact model takes minutes (the paper instance at U = 3, L = 4).

Size: ``C^L`` sequence columns per start group (refused above ``max_columns``) and
``C |a_0| 2^L`` cluster columns; computing ``g`` costs ``O(C^L n_cells)`` time and
``O(C^{L-1} n_cells)`` memory.

Examples
--------
>>> from aoi_opt import Scenario, make_instance
>>> inst = make_instance(Scenario.preset("tiny", horizon=3), seed=0)
>>> value, status = sequence_window_value(sequence_window_model(inst, horizon=3))
>>> status
'kOptimal'
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from .errors import AoiOptError
from .instance import Instance
from .milp import FreeStart, MilpModel, highs_model, reset_highs_threads
from .window_bound import window_value

__all__ = [
    "MAX_COLUMNS",
    "sequence_costs",
    "cluster_patterns",
    "sequence_window_model",
    "sequence_window_value",
]

#: Most sequence columns (``C^L`` per start group) a window may have.
MAX_COLUMNS = 300_000


def sequence_costs(
    instance: Instance, horizon: int, start_cost: np.ndarray, end_cost
) -> np.ndarray:
    """Least cost ``g`` of one UAV per service sequence (module docstring), shape ``(C^L,)``.

    Parameters
    ----------
    horizon : int
        Frames L of the window.
    start_cost : array, shape (n_cells,)
        Cost (summed units) of starting in each cell; ``inf`` where the UAV may not start.
    end_cost : array, shape (n_cells,), or None
        Cost of ending in each cell.

    Sequence index ``j = sum_t k_t C^{L - t}`` (the first frame's cluster most significant).
    """
    s, grid = instance.scenario, instance.grid
    power = instance.flyable_service_cost  # (n_cells, C), inf on no-fly cells
    nxt, illegal = grid.next_cell, ~grid.legal
    f = np.where(grid.allowed, np.asarray(start_cost, dtype=float), np.inf)[None, :]
    end = np.zeros(grid.n_cells) if end_cost is None else np.asarray(end_cost, dtype=float)
    for t in range(horizon):
        # best cost of arriving in each cell: from a cell one legal move away (moves are
        # symmetric between allowed cells, hover included)
        moved = f[:, nxt]
        moved[:, illegal] = np.inf
        arrive = moved.min(axis=2)  # (P, n_cells)
        if t < horizon - 1:
            f = (
                (arrive[:, :, None] + power[None, :, :])
                .transpose(0, 2, 1)
                .reshape(-1, grid.n_cells)
            )
        else:
            out = np.empty((arrive.shape[0], s.n_clusters))
            for k in range(s.n_clusters):  # the last frame without the (P, n, C) array
                out[:, k] = (arrive + power[:, k][None, :] + end[None, :]).min(axis=1)
            return out.reshape(-1)
    return np.zeros(1)  # horizon 0: unreachable (checked by the caller)


def cluster_patterns(instance: Instance, horizon: int, start_ages, start_cost, terminal_cost):
    """Cluster columns: ``(k, a0, S mask, cost)`` arrays for every cluster, allowed start age
    and set of served frames (bit t-1 of the mask: served at frame t), cost ``f_k(a0, S)``
    (summed units): start price + AoI of the L frames + end price."""
    s = instance.scenario
    A, L = s.a_max, horizon
    w = instance.cluster_weights.astype(float)
    masks = np.arange(1 << L)
    served = (masks[:, None] >> np.arange(L)[None, :]) & 1  # (2^L, L)
    ks, a0s = np.nonzero(start_ages)
    age = np.broadcast_to(a0s[:, None], (a0s.size, masks.size)).copy()  # (n, 2^L)
    aoi = np.zeros(age.shape)
    for t in range(L):
        age = np.where(served[None, :, t] == 1, 1, np.minimum(age + 1, A))
        aoi += age
    cost = w[ks][:, None] * aoi + start_cost[ks, a0s][:, None]
    if terminal_cost is not None:
        cost += np.asarray(terminal_cost, dtype=float)[ks[:, None], age]
    n = ks.size
    return (
        np.repeat(ks, masks.size),
        np.repeat(a0s, masks.size),
        np.tile(masks, n),
        cost.reshape(-1),
    )


def _check(instance: Instance, horizon: int, groups: int, max_columns: int) -> None:
    C = instance.scenario.n_clusters
    if int(horizon) != horizon or horizon < 1:
        raise AoiOptError(f"horizon: got {horizon!r}; must be an integer >= 1")
    size = groups * C**horizon
    if size > max_columns:
        raise AoiOptError(
            f"horizon: {groups} x {C}^{horizon} = {size} sequence columns exceed max_columns"
            f" = {max_columns}; use a shorter window"
        )


def _start(instance: Instance, fs: FreeStart | None, start_cells, ages0):
    """The window's start: UAVs per start group and each group's start-cell costs, the
    allowed start ages (C, A + 1), their costs and the age caps."""
    s, grid = instance.scenario, instance.grid
    C, A = s.n_clusters, s.a_max
    if fs is not None:
        start_costs = [np.where(fs.cells, fs.cell_cost, np.inf)]
        return np.array([s.uavs]), start_costs, fs.ages, fs.age_cost, fs.age_cap
    cells0 = np.asarray(instance.start_flat if start_cells is None else start_cells)
    starts, counts = np.unique(cells0, return_counts=True)
    start_costs = [np.where(np.arange(grid.n_cells) == c, 0.0, np.inf) for c in starts]
    ages = np.full(C, s.a_init) if ages0 is None else np.asarray(ages0, dtype=np.int64)
    start_ages = np.zeros((C, A + 1), dtype=bool)
    start_ages[np.arange(C), ages] = True
    return counts, start_costs, start_ages, np.zeros((C, A + 1)), np.zeros(A + 1, dtype=np.int64)


def _cap_rows(parts, r: int, cap: np.ndarray, pa: np.ndarray, jp: np.ndarray) -> int:
    """(d) At most ``cap[a]`` clusters start at age a: rows appended to ``parts`` (rows,
    cols, vals, lo, hi) from row ``r``; returns the next row."""
    rows, cols, vals, lo, hi = parts
    capped = np.flatnonzero(cap > 0)
    if capped.size:
        pos = np.full(cap.size, -1)
        pos[capped] = np.arange(capped.size)
        hit = pos[pa] >= 0
        rows.append(r + pos[pa[hit]]), cols.append(jp[hit]), vals.append(np.ones(hit.sum()))
        lo.append(np.full(capped.size, -np.inf)), hi.append(cap[capped].astype(float))
    return r + capped.size


def sequence_window_model(
    instance: Instance,
    horizon: int,
    free_start: FreeStart | None = None,
    start_cells=None,
    ages0=None,
    terminal_cost=None,
    end_cell_cost=None,
    max_columns: int = MAX_COLUMNS,
) -> MilpModel:
    """The window MILP of the module docstring as a :class:`~aoi_opt.milp.MilpModel` (only its
    matrix fields are meaningful; the index tables are empty). Objective in summed units
    divided by ``horizon``, as the compact window model's."""
    s = instance.scenario
    C, L, U = s.n_clusters, int(horizon), s.uavs
    counts, start_costs, start_ages, age_cost, cap = _start(
        instance, free_start, start_cells, ages0
    )
    _check(instance, L, len(counts), max_columns)
    g_cols = [sequence_costs(instance, L, sc, end_cell_cost) for sc in start_costs]
    n_seq = C**L
    pk, pa, pmask, pcost = cluster_patterns(instance, L, start_ages, age_cost, terminal_cost)
    keep = np.isfinite(pcost)
    pk, pa, pmask, pcost = pk[keep], pa[keep], pmask[keep], pcost[keep]
    n_x = len(g_cols) * n_seq
    n_cols = n_x + pk.size
    # sequence digits: cluster served at frame t by sequence j
    digits = (np.arange(n_seq)[:, None] // C ** np.arange(L - 1, -1, -1)[None, :]) % C
    rows, cols, vals, lo, hi = [], [], [], [], []
    r = 0
    for g in range(len(g_cols)):  # (a) each start group's UAVs fly one sequence each
        rows.append(np.full(n_seq, r)), cols.append(g * n_seq + np.arange(n_seq))
        vals.append(np.ones(n_seq)), lo.append([counts[g]]), hi.append([counts[g]])
        r += 1
    jp = n_x + np.arange(pk.size)
    rows.append(r + pk), cols.append(jp), vals.append(np.ones(pk.size))  # (b) one pattern each
    lo.append(np.ones(C)), hi.append(np.ones(C))
    r += C
    for t in range(L):  # (c) a cluster reset at t is served at t by some UAV
        hit = (pmask >> t) & 1 == 1
        rows.append(r + t * C + pk[hit]), cols.append(jp[hit]), vals.append(np.ones(hit.sum()))
        for g in range(len(g_cols)):
            rows.append(r + t * C + digits[:, t]), cols.append(g * n_seq + np.arange(n_seq))
            vals.append(-np.ones(n_seq))
    lo.append(np.full(L * C, -np.inf)), hi.append(np.zeros(L * C))
    r += L * C
    r = _cap_rows((rows, cols, vals, lo, hi), r, cap, pa, jp)
    A_mat = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r, n_cols)
    )
    c = np.concatenate(g_cols + [pcost])
    finite = np.isfinite(c)
    col_hi = np.where(np.arange(n_cols) < n_x, float(U), 1.0)
    col_hi[~finite] = 0.0  # a sequence no path can fly (or a pattern no start allows)
    c = np.where(finite, c, 0.0) / L
    empty = np.zeros((0,), dtype=np.int64)
    return MilpModel(
        c=c,
        offset=0.0,
        A=A_mat,
        row_lo=np.concatenate([np.asarray(x, dtype=float) for x in lo]),
        row_hi=np.concatenate([np.asarray(x, dtype=float) for x in hi]),
        col_lo=np.zeros(n_cols),
        col_hi=col_hi,
        integer=np.ones(n_cols, dtype=bool),
        blocks={"x": slice(0, n_x), "patterns": slice(n_x, n_cols)},
        n_index=empty,
        y_index=empty,
        s_index=empty,
        q_index=empty,
        r_index=empty,
        start_cells=np.zeros(U, dtype=np.int64),
        ages0=np.zeros(C, dtype=np.int64),
        horizon=L,
        full=False,
        relaxed=False,
    )


def _columns(model: MilpModel, keep: np.ndarray) -> MilpModel:
    """The model restricted to the columns ``keep`` (bool mask)."""
    return replace(
        model,
        c=model.c[keep],
        A=model.A.tocsc()[:, keep].tocsr(),
        col_lo=model.col_lo[keep],
        col_hi=model.col_hi[keep],
        integer=model.integer[keep],
        blocks={},
        full=False,
        relaxed=False,
    )


def _run(model: MilpModel, options: dict):
    """HiGHS on ``model`` (presolve off: it finds nothing to remove here and, with many
    columns, takes longer than the solve): ``(status, dual bound, incumbent)`` in the
    model's units."""
    h = highs_model(model, {**options, "presolve": "off"}, False)
    reset_highs_threads()
    h.run()
    info = h.getInfo()
    return h.getModelStatus().name, info.mip_dual_bound, info.objective_function_value


def _reduced_costs(model: MilpModel, threads: int):
    """The LP relaxation's value and reduced costs (model units), or None if it fails."""
    relaxed = replace(model, integer=np.zeros(model.n_vars, dtype=bool), relaxed=True)
    h = highs_model(relaxed, {"threads": threads, "output_flag": False}, False)
    reset_highs_threads()
    h.run()
    if h.getModelStatus().name != "kOptimal":
        return None
    return h.getInfo().objective_function_value, np.asarray(h.getSolution().col_dual)


def _fixed_columns(model, threads, deadline, direct_columns):
    """Columns that any solution better than a known one may use: those whose LP reduced
    cost ``d_j`` is at most ``incumbent - LP`` (a solution with ``x_j >= 1`` costs at least
    ``LP + d_j``, by LP duality with the column bounds), the incumbent from the MILP on the
    ``direct_columns`` columns of least reduced cost. None: keep all."""
    lp = _reduced_costs(model, threads)
    if lp is None:
        return None
    value, d = lp
    seq = model.blocks["x"]
    cheap = np.zeros(model.n_vars, dtype=bool)
    cheap[seq.stop :] = True  # every cluster column
    cheap[np.argsort(d[seq])[:direct_columns]] = True
    left = max(deadline - time.perf_counter(), 0.1)
    status, _, incumbent = _run(
        _columns(model, cheap), {"threads": threads, "output_flag": False, "time_limit": left / 3}
    )
    if not math.isfinite(incumbent) or status not in ("kOptimal", "kTimeLimit"):
        return None
    slack = incumbent - value + 1e-7 * max(1.0, abs(incumbent))
    return (d <= slack) | (np.arange(model.n_vars) >= seq.stop)


def sequence_window_value(
    model: MilpModel,
    time_limit: float | None = None,
    rel_gap: float = 1e-6,
    threads: int = 1,
    direct_columns: int = 30_000,
):
    """Proven lower bound (summed units) on the window's least priced cost, and HiGHS's status
    text; ``(None, status)`` when the solver stops without a finite dual bound: what
    :func:`aoi_opt.window_bound.window_value` gives for the compact model, for the
    :func:`sequence_window_model` ``model``. ``time_limit``: seconds from this call.

    Above ``direct_columns`` sequence columns the MILP keeps only the columns that reduced-
    cost fixing cannot rule out (:func:`_fixed_columns`): the optimum over them is the
    optimum over all, so its proven dual bound is a proven bound of the window."""
    start = time.perf_counter()
    deadline = math.inf if time_limit is None else start + time_limit
    seq = model.blocks["x"]
    if seq.stop > direct_columns:
        keep = _fixed_columns(model, threads, deadline, direct_columns)
        if keep is not None:
            model = _columns(model, keep)
    left = None if time_limit is None else deadline - time.perf_counter()
    return window_value(model, left, rel_gap, threads, {"presolve": "off"})
