"""Exact mixed-integer linear model of P1, solved by HiGHS, and its LP relaxation.

The model (every variable indexed by the frame ``t = 1..T`` of the decision it takes):

- **Movement as an aggregated integer flow.** UAVs are interchangeable in P1, so instead of
  one binary path per UAV the model has ``n[t, e]`` in ``{0..U}``, the number of UAVs that
  take the legal move ``e = (cell -> cell')`` at frame t, on the time-expanded graph of the
  allowed cells (no-fly cells and off-grid moves do not exist; hover is an edge). The
  source is the number of UAVs in each start cell. This removes the ``U!`` permutations
  of identical UAVs from the branch and bound.
- **Services.** ``y[t, c, k]`` in ``{0..U}`` UAVs in cell c serve cluster k at frame t; every
  UAV serves exactly one cluster, ``sum_k y[t, c, k] = occupancy of c at t``, and pays
  ``service_power[c, k]``: the power term is linear without big-M.
- **Ages as a flow over age states.** For each cluster, ``q[t, k, a]`` (age a at t-1,
  served at t) and ``r[t, k, a]`` (age a at t-1, not served) carry one unit of flow along
  the age chain: served -> 1, unserved -> ``min(a + 1, A_max)``. This is exact under the
  cap, and for a fixed service schedule its LP is integral (a network); the LP gap of the
  whole model (2.5-2.8% on the benchmark suite) lies in the power term, where the LP can
  split a UAV into fractions that each hover by one cluster. Age states that cannot occur at frame t (from the
  initial age ``a_0``: ``{1..min(t, A_max)}`` and ``min(a_0 + t, A_max)``) are pruned.
- **Serving resets.** The binary ``s[t, k] = sum_a q[t, k, a]`` satisfies
  ``s <= sum_c y[t, c, k] <= U s``: a cluster is reset exactly when some UAV serves it,
  at every feasible point (not only at the optimum). Once ``s`` is integral so are ``q``
  and ``r``; they are declared binary all the same, which HiGHS proves faster.
- **Objective.** ``(1/T) sum_t [sum_k w_k age_k(t) + (zeta/D) sum_{c,k} P[c, k] y[t, c, k]]``,
  with ``age_k(t) = sum_a (q[t, k, a] + min(a + 1, A_max) r[t, k, a])``.

The model is assembled as sparse matrices (:class:`MilpModel`), which :func:`build` wraps in
a cvxpy problem with one vector variable and :func:`solve_milp` passes to HiGHS directly
(``backend="highs"``, the default: warm starts, node counts, no canonicalisation) or through
cvxpy (``backend="cvxpy"``). Both report the dual bound with the objective's constant
added, and a time limit hit before any incumbent returns no plan. The plan decoded from the
solution is replayed in the simulator; its score is the objective reported.

Complexity: about ``T (|E| + n_cells C + 2 C A_max)`` variables, ``|E|`` the legal moves
between allowed cells; the branch and bound is exponential in the worst case.

Examples
--------
>>> from aoi_opt import Scenario, make_instance
>>> inst = make_instance(Scenario.preset("tiny", horizon=3), seed=0)
>>> res = solve_milp(inst)
>>> res.status, round(res.gap, 9)
('optimal', 0.0)
"""

from __future__ import annotations

import math
import os
import sys
import time
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import AoiOptError
from .geometry import N_MOVES
from .instance import Instance
from .plan import Plan, evaluate_plan
from .references import (
    INFEASIBLE,
    OPTIMAL,
    SOLVER_ERROR,
    TIME_LIMIT,
    TIME_LIMIT_NO_SOLUTION,
    ReferenceResult,
)

__all__ = [
    "FreeStart",
    "MAX_VARIABLES",
    "MilpModel",
    "MilpVariables",
    "estimate_size",
    "build_model",
    "build",
    "decode",
    "decode_values",
    "encode_plan",
    "solve_milp",
    "solve_lp_relaxation",
    "highs_model",
    "reset_highs_threads",
]

#: Default size limit (estimated variables) above which :func:`solve_milp` refuses.
MAX_VARIABLES = 60_000
#: Default size limit of :func:`solve_lp_relaxation` (a plain LP scales further).
MAX_LP_VARIABLES = 600_000
#: Tolerance for reading an integer variable from a solver's floating-point solution.
INT_TOL = 1e-4


@dataclass(frozen=True, eq=False)
class MilpModel:
    """``min c @ x + offset`` s.t. ``row_lo <= A x <= row_hi``, ``col_lo <= x <= col_hi``,
    ``x[integer]`` integer.

    Attributes
    ----------
    c : ndarray, shape (n,)
    offset : float
        Constant of the objective (P1 unit).
    A : scipy.sparse.csr_matrix, shape (m, n)
    row_lo, row_hi : ndarray, shape (m,)
    col_lo, col_hi : ndarray, shape (n,)
    integer : ndarray of bool, shape (n,)
    blocks : dict of str to slice
        Column range of each variable block: ``n``, ``y``, ``s``, ``q``, ``r``.
    n_index : ndarray of int64, shape (T + 1, n_cells, 5)
        Column of ``n[t, cell, move]`` (-1 where the edge does not exist); row 0 unused.
    y_index : ndarray of int64, shape (T + 1, n_cells, C)
        Column of ``y[t, cell, k]`` (-1 where the cell is unreachable at t).
    s_index : ndarray of int64, shape (T + 1, C)
    q_index, r_index : ndarray of int64, shape (T + 1, C, A_max + 1)
        Column of ``q[t, k, a]``, ``r[t, k, a]`` (-1 for pruned ages); ``a`` is the age at t-1.
    start_cells : ndarray of int64, shape (U,)
        Flat cell of each UAV at t = 0.
    ages0 : ndarray of int64, shape (C,)
        Age of each cluster at t = 0.
    horizon : int
        Frames T of the model.
    full : bool
        Whether the model is the instance's own P1 (its start, ages and horizon).
    relaxed : bool
        Whether integrality was dropped.
    """

    c: np.ndarray
    offset: float
    A: sp.csr_matrix
    row_lo: np.ndarray
    row_hi: np.ndarray
    col_lo: np.ndarray
    col_hi: np.ndarray
    integer: np.ndarray
    blocks: dict
    n_index: np.ndarray
    y_index: np.ndarray
    s_index: np.ndarray
    q_index: np.ndarray
    r_index: np.ndarray
    start_cells: np.ndarray
    ages0: np.ndarray
    horizon: int
    full: bool
    relaxed: bool

    @property
    def n_vars(self) -> int:
        return self.c.size

    @property
    def n_rows(self) -> int:
        return self.A.shape[0]

    @property
    def n_integer(self) -> int:
        return int(self.integer.sum())

    def objective_of(self, x: np.ndarray) -> float:
        """Model objective ``c @ x + offset`` of a point."""
        return float(self.c @ x + self.offset)

    def violation(self, x: np.ndarray) -> float:
        """Largest violation of a bound, a row or integrality at ``x`` (0 if feasible)."""
        ax = self.A @ x
        parts = [
            np.maximum(self.row_lo - ax, 0),
            np.maximum(ax - self.row_hi, 0),
            np.maximum(self.col_lo - x, 0),
            np.maximum(x - self.col_hi, 0),
        ]
        if not self.relaxed:
            xi = x[self.integer]
            parts.append(np.abs(xi - np.round(xi)))
        return float(max((p.max() if p.size else 0.0) for p in parts))


@dataclass(frozen=True, eq=False)
class MilpVariables:
    """The cvxpy side of a model: one vector variable ``x`` and views of its blocks.

    ``variables["y"]`` is the cvxpy expression of block ``y`` (see :attr:`MilpModel.blocks`).
    """

    x: object
    model: MilpModel

    def __getitem__(self, name: str):
        return self.x[self.model.blocks[name]]


@dataclass(frozen=True, eq=False)
class FreeStart:
    """A window start state left to the model: the states it may take and their prices.

    Attributes
    ----------
    cells : ndarray of bool, shape (n_cells,)
        Cells a UAV may start in (allowed cells only).
    ages : ndarray of bool, shape (C, A_max + 1)
        Ages each cluster may start at (column 0 False).
    age_cap : ndarray of int, shape (A_max + 1,)
        At most ``age_cap[a]`` clusters start at age a (0: no cap).
    cell_cost : ndarray of float, shape (n_cells,)
        Cost (summed units) of one UAV starting in each cell.
    age_cost : ndarray of float, shape (C, A_max + 1)
        Cost (summed units) of cluster k starting at age a.
    """

    cells: np.ndarray
    ages: np.ndarray
    age_cap: np.ndarray
    cell_cost: np.ndarray
    age_cost: np.ndarray


# ---------------------------------------------------------------------- size and data
def _check_window(instance: Instance, start_cells, ages0, horizon):
    s = instance.scenario
    grid = instance.grid
    cells = np.asarray(instance.start_flat if start_cells is None else start_cells, dtype=np.int64)
    if cells.shape != (s.uavs,):
        raise AoiOptError(f"start_cells: need {s.uavs} flat cells, got shape {cells.shape}")
    if cells.min() < 0 or cells.max() >= grid.n_cells or not grid.allowed[cells].all():
        raise AoiOptError(f"start_cells: every cell must be an allowed cell in [0, {grid.n_cells})")
    ages = np.full(s.n_clusters, s.a_init) if ages0 is None else ages0
    ages = np.asarray(ages, dtype=np.int64)
    if ages.shape != (s.n_clusters,) or ages.min() < 1 or ages.max() > s.a_max:
        raise AoiOptError(f"ages0: need {s.n_clusters} ages in [1, a_max = {s.a_max}]")
    horizon = s.horizon if horizon is None else int(horizon)
    if horizon < 1:
        raise AoiOptError(f"horizon: got {horizon}; must be >= 1")
    full = (
        horizon == s.horizon
        and np.array_equal(cells, instance.start_flat)
        and bool((ages == s.a_init).all())
    )
    return cells, ages, horizon, full


def _check_end(instance: Instance, end_cells, terminal_cost):
    """Validate the window's end conditions; the UAV count per cell at the end, or None."""
    s = instance.scenario
    grid = instance.grid
    if terminal_cost is not None:
        tc = np.asarray(terminal_cost, dtype=float)
        if tc.shape != (s.n_clusters, s.a_max + 1) or not np.isfinite(tc).all():
            raise AoiOptError(
                f"terminal_cost: need a finite ({s.n_clusters}, {s.a_max + 1}) array,"
                f" got shape {tc.shape}"
            )
    if end_cells is None:
        return None
    cells = np.asarray(end_cells, dtype=np.int64)
    if cells.shape != (s.uavs,):
        raise AoiOptError(f"end_cells: need {s.uavs} flat cells, got shape {cells.shape}")
    if cells.min() < 0 or cells.max() >= grid.n_cells or not grid.allowed[cells].all():
        raise AoiOptError(f"end_cells: every cell must be an allowed cell in [0, {grid.n_cells})")
    return np.bincount(cells, minlength=grid.n_cells).astype(float)


def estimate_size(instance: Instance, horizon: int | None = None) -> int:
    """Upper estimate of the number of model variables of ``instance`` (before pruning)."""
    s = instance.scenario
    grid = instance.grid
    horizon = s.horizon if horizon is None else horizon
    n_edges = int(grid.legal[grid.allowed].sum())
    n_free = int(grid.allowed.sum())
    return horizon * (n_edges + n_free * s.n_clusters + s.n_clusters * (2 * s.a_max + 1))


# ---------------------------------------------------------------------- build
class _Layout:
    """Where each block of variables lives: the index tables and, per column, its (t, ...)."""


def _age_support(T: int, C: int, A: int, ages0: np.ndarray, fs: FreeStart | None) -> np.ndarray:
    """``age_ok[t, k, a]``: age a possible for cluster k at frame t (after its update), t = 0..T."""
    tt = np.arange(T + 1)[:, None, None]
    aa = np.arange(A + 1)[None, None, :]
    if fs is None:
        never = np.minimum(ages0[None, :, None] + tt, A)
        return ((aa >= 1) & (aa <= np.minimum(tt, A))) | (aa == never)
    # from the allowed start ages: served -> 1, unserved -> min(a + 1, A)
    age_ok = np.zeros((T + 1, C, A + 1), dtype=bool)
    age_ok[0] = fs.ages
    for t in range(1, T + 1):
        age_ok[t, :, 1] = True
        age_ok[t, :, 2:] |= age_ok[t - 1, :, 1:A]
        age_ok[t, :, A] |= age_ok[t - 1, :, A]
    return age_ok


def _layout(grid, reach: np.ndarray, age_ok: np.ndarray, T: int, fs: FreeStart | None) -> _Layout:
    """Columns of each block: n (moves), y (services per cell), s, q, r (ages), start state."""
    C, A = age_ok.shape[1], age_ok.shape[2] - 1
    n_cells = grid.n_cells
    lay = _Layout()
    src_all, mv_all = np.nonzero(grid.legal & grid.allowed[:, None])
    col = 0
    lay.n_index = np.full((T + 1, n_cells, N_MOVES), -1, dtype=np.int64)
    for t in range(1, T + 1):  # edges leaving cells reachable at t - 1
        keep = reach[src_all] <= t - 1
        lay.n_index[t, src_all[keep], mv_all[keep]] = col + np.arange(keep.sum())
        col += int(keep.sum())
    lay.n_block = slice(0, col)
    lay.y_index = np.full((T + 1, n_cells, C), -1, dtype=np.int64)
    lay.ty, lay.cy = np.nonzero(
        (np.arange(T + 1)[:, None] >= reach[None, :]) & (np.arange(T + 1) >= 1)[:, None]
    )
    size = lay.ty.size
    lay.y_index[lay.ty, lay.cy, :] = col + np.arange(size * C).reshape(size, C)
    lay.y_block = slice(col, col + size * C)
    col = lay.y_block.stop
    lay.s_index = np.full((T + 1, C), -1, dtype=np.int64)
    lay.s_index[1:] = col + np.arange(T * C).reshape(T, C)
    lay.s_block = slice(col, col + T * C)
    col = lay.s_block.stop
    # q[t, k, a], r[t, k, a] exist for ages a possible at t - 1
    tq, lay.kq, lay.aq = np.nonzero(age_ok[:-1])
    lay.tq = tq + 1
    lay.q_index = np.full((T + 1, C, A + 1), -1, dtype=np.int64)
    lay.r_index = np.full((T + 1, C, A + 1), -1, dtype=np.int64)
    lay.q_index[lay.tq, lay.kq, lay.aq] = col + np.arange(tq.size)
    lay.q_block = slice(col, col + tq.size)
    col = lay.q_block.stop
    lay.r_index[lay.tq, lay.kq, lay.aq] = col + np.arange(tq.size)
    lay.r_block = slice(col, col + tq.size)
    col = lay.r_block.stop
    if fs is not None:  # the start state's columns: UAVs per start cell, one age per cluster
        lay.v_cells = np.flatnonzero(fs.cells)
        lay.v_block = slice(col, col + lay.v_cells.size)
        col = lay.v_block.stop
        lay.xk, lay.xa = np.nonzero(fs.ages)
        lay.x_block = slice(col, col + lay.xk.size)
        col = lay.x_block.stop
    lay.n_vars = col
    _column_tables(lay, grid)
    return lay


def _column_tables(lay: _Layout, grid) -> None:
    """Per-column (t, cell, move) of the n block and (t, cell, cluster) of the y block."""
    tn, srcn, mvn = np.nonzero(lay.n_index >= 0)
    order = np.argsort(lay.n_index[tn, srcn, mvn])
    lay.tn, lay.srcn, mvn = tn[order], srcn[order], mvn[order]
    lay.dstn = grid.next_cell[lay.srcn, mvn]
    ty3, cy3, ky3 = np.nonzero(lay.y_index >= 0)
    order = np.argsort(lay.y_index[ty3, cy3, ky3])
    lay.ty3, lay.cy3, lay.ky3 = ty3[order], cy3[order], ky3[order]
    lay.jn = np.arange(lay.n_block.start, lay.n_block.stop)
    lay.jy = np.arange(lay.y_block.start, lay.y_block.stop)
    lay.jq = np.arange(lay.q_block.start, lay.q_block.stop)
    lay.jr = np.arange(lay.r_block.start, lay.r_block.stop)


class _Rows:
    """The constraint matrix, built a group of rows at a time in COO pieces."""

    def __init__(self):
        self.rows, self.cols, self.vals, self.lo, self.hi = [], [], [], [], []
        self.n_rows = 0

    def add(self, count, lower, upper) -> int:
        """``count`` new rows with bounds ``[lower, upper]``; returns the first row's index."""
        self.lo.append(np.broadcast_to(np.asarray(lower, dtype=float), (count,)))
        self.hi.append(np.broadcast_to(np.asarray(upper, dtype=float), (count,)))
        first = self.n_rows
        self.n_rows += count
        return first

    def put(self, r, c, v) -> None:
        """Coefficients ``v`` at rows ``r`` and columns ``c``."""
        self.rows.append(np.asarray(r, dtype=np.int64))
        self.cols.append(np.asarray(c, dtype=np.int64))
        self.vals.append(np.broadcast_to(np.asarray(v, dtype=float), np.shape(r)))

    def matrix(self, n_vars: int):
        """``(A, row_lo, row_hi)``, equality rows first, then the inequalities (the order cvxpy
        hands HiGHS: the branch and bound is sensitive to row order, and this one proved
        faster on the benchmark)."""
        rows_a, cols_a = np.concatenate(self.rows), np.concatenate(self.cols)
        if (rows_a < 0).any():  # pragma: no cover - a pruning bug, never an input error
            raise RuntimeError("internal error: a constraint refers to a pruned row")
        shape = (self.n_rows, n_vars)
        A_mat = sp.csr_matrix((np.concatenate(self.vals), (rows_a, cols_a)), shape=shape)
        row_lo, row_hi = np.concatenate(self.lo), np.concatenate(self.hi)
        order = np.argsort(row_lo != row_hi, kind="stable")
        return A_mat[order], row_lo[order], row_hi[order]


def _flow_rows(rb: _Rows, lay: _Layout, reach, cells0, T, U, n_cells, fs) -> None:
    """(1) Flow conservation: UAVs leaving cell c at frame t+1 = UAVs that arrived at t
    (at t = 0: the UAVs that start there), for every cell reachable at t, t = 0..T-1."""
    flow_row = np.full((T + 1, n_cells), -1, dtype=np.int64)
    tf, cf = np.nonzero(np.arange(T)[:, None] >= reach[None, :])
    supply = np.where(tf == 0, np.bincount(cells0, minlength=n_cells)[cf], 0)
    if fs is not None:
        supply = np.zeros(tf.size)
    first = rb.add(tf.size, supply, supply)
    flow_row[tf, cf] = first + np.arange(tf.size)
    if fs is not None:  # the UAVs that start in c leave it at frame 1; U of them in all
        jv = np.arange(lay.v_block.start, lay.v_block.stop)
        rb.put(flow_row[0, lay.v_cells], jv, -1.0)
        first = rb.add(1, float(U), float(U))
        rb.put(np.full(lay.v_cells.size, first), jv, 1.0)
    rb.put(flow_row[lay.tn - 1, lay.srcn], lay.jn, 1.0)
    arrive = lay.tn <= T - 1
    rb.put(flow_row[lay.tn[arrive], lay.dstn[arrive]], lay.jn[arrive], -1.0)


def _service_rows(rb: _Rows, lay: _Layout, T, U, C, n_cells) -> None:
    """(2) The UAVs in cell c at frame t serve one cluster each; (3) a cluster is reset iff
    some UAV serves it, ``s <= sum_c y <= U s``; (4) ``s[t, k] = sum_a q[t, k, a]``."""
    serve_row = np.full((T + 1, n_cells), -1, dtype=np.int64)
    first = rb.add(lay.ty.size, 0.0, 0.0)
    serve_row[lay.ty, lay.cy] = first + np.arange(lay.ty.size)
    rb.put(serve_row[lay.ty3, lay.cy3], lay.jy, 1.0)
    rb.put(serve_row[lay.tn, lay.dstn], lay.jn, -1.0)
    ts, ks = np.nonzero(lay.s_index >= 0)
    jsv = lay.s_index[ts, ks]
    first = rb.add(ts.size, -np.inf, 0.0)  # s - sum_c y <= 0
    rb.put(first + np.arange(ts.size), jsv, 1.0)
    rb.put(first + (lay.ty3 - 1) * C + lay.ky3, lay.jy, -1.0)
    first = rb.add(ts.size, 0.0, np.inf)  # U s - sum_c y >= 0
    rb.put(first + np.arange(ts.size), jsv, float(U))
    rb.put(first + (lay.ty3 - 1) * C + lay.ky3, lay.jy, -1.0)
    first = rb.add(ts.size, 0.0, 0.0)
    rb.put(first + np.arange(ts.size), jsv, 1.0)
    rb.put(first + (lay.tq - 1) * C + lay.kq, lay.jq, -1.0)


def _age_rows(rb: _Rows, lay: _Layout, T, C, A, fs) -> None:
    """(5) Age flow: the unit of age a at t-1 leaves by q[t, k, a] + r[t, k, a]; it arrived at
    t-1 by a service (a = 1) or an unserved transition (min(a' + 1, A) = a); at t = 1 it is
    the initial age (or, with a free start, the start age the model picks)."""
    tq, kq, aq, jq, jr = lay.tq, lay.kq, lay.aq, lay.jq, lay.jr
    age_row = np.full((T + 1, C, A + 1), -1, dtype=np.int64)
    rhs = (tq == 1).astype(float) if fs is None else np.zeros(tq.size)
    first = rb.add(tq.size, rhs, rhs)
    age_row[tq, kq, aq] = first + np.arange(tq.size)
    if fs is not None:  # the start age of each cluster feeds its age flow at frame 1
        jx = np.arange(lay.x_block.start, lay.x_block.stop)
        rb.put(age_row[1, lay.xk, lay.xa], jx, -1.0)
        first = rb.add(C, 1.0, 1.0)  # one start age per cluster
        rb.put(first + lay.xk, jx, 1.0)
        capped = np.flatnonzero(fs.age_cap > 0)
        if capped.size:  # at most age_cap[a] clusters start at age a
            first = rb.add(capped.size, -np.inf, fs.age_cap[capped].astype(float))
            pos = np.full(A + 1, -1)
            pos[capped] = np.arange(capped.size)
            keep = pos[lay.xa] >= 0
            rb.put(first + pos[lay.xa[keep]], jx[keep], 1.0)
    rb.put(age_row[tq, kq, aq], jq, 1.0)
    rb.put(age_row[tq, kq, aq], jr, 1.0)
    inner = tq <= T - 1
    rb.put(age_row[tq[inner] + 1, kq[inner], 1], jq[inner], -1.0)
    rb.put(age_row[tq[inner] + 1, kq[inner], np.minimum(aq[inner] + 1, A)], jr[inner], -1.0)


def _end_rows(rb: _Rows, lay: _Layout, end_count: np.ndarray, T: int) -> None:
    """(6) Terminal cells: ``end_count[c]`` UAVs arrive in cell c at frame T."""
    last = lay.tn == T
    first = rb.add(end_count.size, end_count, end_count)
    rb.put(first + lay.dstn[last], lay.jn[last], 1.0)


def _objective(instance, lay: _Layout, T, terminal_cost, end_cell_cost, fs) -> np.ndarray:
    """Costs of the columns: mean over frames of AoI term + power term (+ window costs)."""
    s = instance.scenario
    A = s.a_max
    w = instance.cluster_weights
    power = instance.service_cost  # (n_cells, C): cost of one service
    tq, kq, aq = lay.tq, lay.kq, lay.aq
    c = np.zeros(lay.n_vars)
    c[lay.y_block] = power[lay.cy3, lay.ky3] / T
    c[lay.q_block] = w[kq] * 1.0 / T
    c[lay.r_block] = w[kq] * np.minimum(aq + 1, A) / T
    if terminal_cost is not None:  # the age after frame T: 1 if served, else min(a + 1, A)
        tc = np.asarray(terminal_cost, dtype=float)
        at_end = tq == T
        c[lay.jq[at_end]] += tc[kq[at_end], 1] / T
        c[lay.jr[at_end]] += tc[kq[at_end], np.minimum(aq[at_end] + 1, A)] / T
    if end_cell_cost is not None:
        last = lay.tn == T
        c[lay.jn[last]] += np.asarray(end_cell_cost, dtype=float)[lay.dstn[last]] / T
    if fs is not None:
        c[lay.v_block] = fs.cell_cost[lay.v_cells] / T
        c[lay.x_block] = fs.age_cost[lay.xk, lay.xa] / T
    return c


def _column_bounds(lay: _Layout, U: int, relax: bool, binary_ages: bool, fs):
    """``(col_lo, col_hi, integer, blocks)`` of the columns."""
    col_lo = np.zeros(lay.n_vars)
    col_hi = np.ones(lay.n_vars)
    col_hi[lay.n_block] = U
    col_hi[lay.y_block] = U
    integer = np.zeros(lay.n_vars, dtype=bool)
    blocks = {"n": lay.n_block, "y": lay.y_block, "s": lay.s_block}
    blocks.update(q=lay.q_block, r=lay.r_block)
    if fs is not None:
        col_hi[lay.v_block] = U
        blocks.update(start_cells=lay.v_block, start_ages=lay.x_block)
    if not relax:
        integer[lay.n_block] = integer[lay.y_block] = integer[lay.s_block] = True
        if fs is not None:
            integer[lay.v_block] = integer[lay.x_block] = True
        if binary_ages:
            integer[lay.q_block] = integer[lay.r_block] = True
    return col_lo, col_hi, integer, blocks


def build_model(
    instance: Instance,
    relax: bool = False,
    start_cells: np.ndarray | None = None,
    ages0: np.ndarray | None = None,
    horizon: int | None = None,
    binary_ages: bool = True,
    end_cells: np.ndarray | None = None,
    terminal_cost: np.ndarray | None = None,
    end_cell_cost: np.ndarray | None = None,
    free_start: FreeStart | None = None,
) -> MilpModel:
    """Assemble the sparse model of P1 (or of a window of it, for receding-horizon use).

    Parameters
    ----------
    instance : Instance
    relax : bool
        Drop integrality (the LP relaxation).
    start_cells : array of int, shape (U,), optional
        Flat cell of each UAV at the window's start (default: the instance's start cells).
    ages0 : array of int, shape (C,), optional
        Cluster ages at the window's start, in ``[1, A_max]`` (default: ``a_init``).
    horizon : int, optional
        Frames in the window (default: the scenario's T).
    binary_ages : bool
        Declare the age transitions ``q, r`` binary too. They are integral anyway once the
        services ``s`` are, but HiGHS proves optimality faster with them declared (on the
        ``small`` preset, 2.4 s instead of 3.4 s at T = 12 and 5.4 s instead of 20 s at
        T = 20, on a shared 2-core machine). Without it only ``n``, ``y``, ``s`` are integer.
    end_cells : array of int, shape (U,), optional
        Flat cells the UAVs must occupy after the window's last move, as a multiset (UAVs
        are interchangeable): the window then joins a fixed rest of a plan
        (:mod:`aoi_opt.lns`).
    terminal_cost : array of float, shape (C, A_max + 1), optional
        Cost (summed-objective units, i.e. not divided by the horizon) of cluster k ending
        the window at age a, added to the objective: the age cost a fixed rest of a plan
        pays for that terminal age. Column 0 is unused.
    end_cell_cost : array of float, shape (n_cells,), optional
        Cost (summed units) of one UAV ending the window in each cell.
    free_start : FreeStart, optional
        Let the model choose the window's start state (UAV cells and cluster ages) among the
        states it allows, at its prices (:class:`FreeStart`); ``start_cells`` and ``ages0``
        are then ignored. Used by the window decomposition bound (:mod:`aoi_opt.window_bound`).
    """
    s = instance.scenario
    grid = instance.grid
    cells0, ages0, T, full = _check_window(instance, start_cells, ages0, horizon)
    end_count = _check_end(instance, end_cells, terminal_cost)
    full = full and all(x is None for x in (end_count, terminal_cost, end_cell_cost, free_start))
    U, C, A, fs = s.uavs, s.n_clusters, s.a_max, free_start
    # the frame each cell becomes reachable, the ages possible at each frame, the columns
    reach = grid.steps_from(cells0 if fs is None else np.flatnonzero(fs.cells))
    lay = _layout(grid, reach, _age_support(T, C, A, ages0, fs), T, fs)
    rb = _Rows()
    _flow_rows(rb, lay, reach, cells0, T, U, grid.n_cells, fs)
    _service_rows(rb, lay, T, U, C, grid.n_cells)
    _age_rows(rb, lay, T, C, A, fs)
    if end_count is not None:  # (6) terminal cells: the UAVs arriving in each cell at frame T
        _end_rows(rb, lay, end_count, T)
    A_mat, row_lo, row_hi = rb.matrix(lay.n_vars)
    col_lo, col_hi, integer, blocks = _column_bounds(lay, U, relax, binary_ages, fs)
    return MilpModel(
        c=_objective(instance, lay, T, terminal_cost, end_cell_cost, fs),
        offset=0.0,
        A=A_mat,
        row_lo=row_lo,
        row_hi=row_hi,
        col_lo=col_lo,
        col_hi=col_hi,
        integer=integer,
        blocks=blocks,
        **{f"{block}_index": getattr(lay, f"{block}_index") for block in "nysqr"},
        start_cells=cells0,
        ages0=ages0,
        horizon=T,
        full=full,
        relaxed=relax,
    )


def build(instance: Instance, relax: bool = False, **window):
    """The model of P1 as a cvxpy problem: ``(problem, variables)``.

    One vector variable ``x`` (name ``"x"``) carries every block; ``variables["n"]`` etc.
    are views of it (:class:`MilpVariables`). ``window`` takes the keyword arguments
    ``start_cells``, ``ages0``, ``horizon`` of :func:`build_model`.
    """
    import cvxpy as cp

    model = build_model(instance, relax=relax, **window)
    kw = {"bounds": [model.col_lo, model.col_hi]}
    int_idx = np.flatnonzero(model.integer)
    if int_idx.size:
        kw["integer"] = (int_idx,)  # index arrays, as np.unravel_index gives
    x = cp.Variable(model.n_vars, name="x", **kw)
    eq = model.row_lo == model.row_hi
    constraints = []
    if eq.any():
        constraints.append(model.A[eq] @ x == model.row_lo[eq])  # equality rows
    up = ~eq & np.isfinite(model.row_hi)
    if up.any():
        constraints.append(model.A[up] @ x <= model.row_hi[up])  # rows with an upper side
    down = ~eq & np.isfinite(model.row_lo)
    if down.any():
        constraints.append(model.A[down] @ x >= model.row_lo[down])  # rows with a lower side
    problem = cp.Problem(cp.Minimize(model.c @ x + model.offset), constraints)
    return problem, MilpVariables(x, model)


# ---------------------------------------------------------------------- encode / decode
def _integral(values: np.ndarray, what: str) -> np.ndarray:
    r = np.round(values)
    if values.size and np.abs(values - r).max() > INT_TOL:
        raise ValueError(f"{what} is not integral (off by {np.abs(values - r).max():.2e})")
    return r.astype(np.int64)


def _take_units(units: np.ndarray, cells: np.ndarray, short: str) -> np.ndarray:
    """For each UAV in turn, the first index with a unit left in its cell's row of ``units``
    (taken away); ``short`` (with ``{}`` for the cell) is the error where none is left."""
    picked = np.empty(cells.size, dtype=np.int64)
    for u, cell in enumerate(cells):
        options = np.flatnonzero(units[cell] > 0)
        if options.size == 0:
            raise ValueError(short.format(cell))
        picked[u] = int(options[0])
        units[cell, picked[u]] -= 1
    return picked


def decode_values(instance: Instance, model: MilpModel, x: np.ndarray) -> Plan:
    """Turn a solution vector of ``model`` into a plan of ``model.horizon`` frames.

    The integer flow is split into U paths frame by frame (any split is valid since UAVs
    are interchangeable); the UAVs in a cell then take the clusters that ``y`` counts there.

    Raises
    ------
    ValueError
        If ``x`` is not an integral, consistent point of the model.
    """
    grid = instance.grid
    x = np.asarray(x, dtype=float)
    if x.shape != (model.n_vars,):
        raise ValueError(f"solution has shape {x.shape}, the model needs ({model.n_vars},)")
    U = model.start_cells.size
    T = model.horizon
    n_val = np.zeros(model.n_index.shape, dtype=np.int64)
    ok = model.n_index >= 0
    n_val[ok] = _integral(x[model.n_index[ok]], "the movement flow n")
    y_val = np.zeros(model.y_index.shape, dtype=np.int64)
    ok = model.y_index >= 0
    y_val[ok] = _integral(x[model.y_index[ok]], "the services y")
    cells = model.start_cells.copy()
    moves = np.empty((T, U), dtype=np.int64)
    clusters = np.empty((T, U), dtype=np.int64)
    for t in range(1, T + 1):
        # each UAV takes one unit of flow leaving its cell, then one service in its new cell
        moves[t - 1] = _take_units(
            n_val[t], cells, f"flow at frame {t} leaves cell {{}} with no UAV left"
        )
        if n_val[t].any():
            raise ValueError(f"flow at frame {t} moves more UAVs than there are")
        cells = grid.next_cell[cells, moves[t - 1]]
        clusters[t - 1] = _take_units(
            y_val[t], cells, f"services at frame {t} in cell {{}} fall short"
        )
        if y_val[t].any():
            raise ValueError(f"services at frame {t} exceed the UAVs in their cells")
    meta = {"method": "milp", "horizon": T}
    digest = instance.digest if model.full else None
    return Plan(moves, clusters, instance_digest=digest, meta=meta)


def decode(instance: Instance, variables: MilpVariables, values: np.ndarray | None = None) -> Plan:
    """Plan of a solved cvxpy model (``values`` default: ``variables.x.value``)."""
    x = variables.x.value if values is None else values
    if x is None:
        raise ValueError("the model has no solution values to decode")
    return decode_values(instance, variables.model, np.asarray(x).ravel())


def encode_plan(instance: Instance, model: MilpModel, plan: Plan) -> np.ndarray:
    """The model point of a legal plan (the inverse of :func:`decode_values`).

    Used to warm-start HiGHS and, in the tests, to check that the model scores a plan as
    the simulator does.
    """
    grid = instance.grid
    T, U = model.horizon, model.start_cells.size
    if plan.moves.shape != (T, U):
        raise AoiOptError(f"plan has shape {plan.moves.shape}; the model needs ({T}, {U})")
    A = instance.scenario.a_max
    x = np.zeros(model.n_vars)
    cells = model.start_cells.copy()
    ages = model.ages0.copy()
    for t in range(1, T + 1):
        m, k = plan.moves[t - 1], plan.clusters[t - 1]
        if not grid.legal[cells, m].all():
            u = int(np.flatnonzero(~grid.legal[cells, m])[0])
            raise AoiOptError(f"plan frame {t - 1}, UAV {u}: illegal move")
        np.add.at(x, model.n_index[t, cells, m], 1.0)
        cells = grid.next_cell[cells, m]
        np.add.at(x, model.y_index[t, cells, k], 1.0)
        served = np.zeros(ages.size, dtype=bool)
        served[k] = True
        kk = np.arange(ages.size)
        x[model.s_index[t]] = served
        x[model.q_index[t, kk[served], ages[served]]] = 1.0
        x[model.r_index[t, kk[~served], ages[~served]]] = 1.0
        ages = np.where(served, 1, np.minimum(ages + 1, A))
    return x


# ---------------------------------------------------------------------- solve
def _refuse(instance: Instance, limit: int, what: str, horizon: int | None = None) -> None:
    size = estimate_size(instance, horizon)
    if size > limit:
        raise AoiOptError(
            f"instance too large for the exact {what}: about {size} variables (limit {limit});"
            " plan it with a receding-horizon planner (mpc) or bound it (aoi_opt.bounds),"
            " or raise max_variables"
        )


def highs_model(model: MilpModel, options: dict, verbose: bool):
    """A ``highspy.Highs`` holding ``model`` with the HiGHS ``options`` set (quiet unless
    ``verbose``); run it after :func:`reset_highs_threads`."""
    import highspy

    h = highspy.Highs() if verbose else _silent_highs()
    h.setOptionValue("output_flag", bool(verbose))
    for name, value in options.items():
        if h.setOptionValue(name, value) == highspy.HighsStatus.kError:
            raise AoiOptError(f"HiGHS refused option {name} = {value!r}")
    lp = highspy.HighsLp()
    lp.num_col_ = model.n_vars
    lp.num_row_ = model.n_rows
    lp.col_cost_ = model.c
    lp.offset_ = 0.0  # added by us, to the objective and to the bound alike
    lp.col_lower_ = model.col_lo
    lp.col_upper_ = model.col_hi
    lp.row_lower_ = np.where(np.isfinite(model.row_lo), model.row_lo, -highspy.kHighsInf)
    lp.row_upper_ = np.where(np.isfinite(model.row_hi), model.row_hi, highspy.kHighsInf)
    A = model.A.tocsc()
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = A.indptr
    lp.a_matrix_.index_ = A.indices
    lp.a_matrix_.value_ = A.data
    if model.integer.any():
        lp.integrality_ = [
            highspy.HighsVarType.kInteger if i else highspy.HighsVarType.kContinuous
            for i in model.integer
        ]
    h.passModel(lp)
    return h


def reset_highs_threads() -> None:
    """Let the next HiGHS run start its thread pool anew.

    HiGHS keeps one global scheduler per process, sized by the first run; a later run asking
    for another ``threads`` fails (status kNotset) unless the scheduler is reset first.
    """
    import highspy

    highspy.Highs.resetGlobalScheduler(True)


def _silent_highs():
    """A ``highspy.Highs`` built with the C-level stdout pointed at /dev/null.

    Its constructor prints a banner on the process's file descriptor 1 before ``output_flag``
    can be set; that line would corrupt a caller's ``--json`` output.
    """
    import highspy

    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no descriptor 1 at all: nothing to protect
        return highspy.Highs()
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        return highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


def _finish(
    instance: Instance,
    model: MilpModel,
    method: str,
    solver_status: str,
    x: np.ndarray | None,
    dual_bound: float | None,
    nodes: int | None,
    t0: float,
    extra: dict,
) -> ReferenceResult:
    """Common end of both backends: decode, replay, and report only what is proven."""
    extra = {
        "solver_status": solver_status,
        "variables": model.n_vars,
        "integer_variables": model.n_integer,
        "rows": model.n_rows,
        **extra,
    }
    plan = objective = None
    if x is not None:
        extra["model_objective"] = model.objective_of(x)
        extra["max_violation"] = model.violation(x)
        try:
            plan = decode_values(instance, model, x)
        except ValueError as exc:
            extra["decode_error"] = str(exc)
        else:
            if model.full:
                objective = evaluate_plan(instance, plan).objective
                plan.meta.update(objective=objective, status=solver_status)
                extra["replay_error"] = abs(objective - extra["model_objective"])
                if extra["replay_error"] > 1e-6 * max(1.0, abs(objective)):  # pragma: no cover
                    warnings.warn(
                        f"internal error: the MILP scores its plan {extra['model_objective']!r},"
                        f" the simulator {objective!r}; the replayed value is reported",
                        RuntimeWarning,
                        stacklevel=3,
                    )
            else:
                objective = extra["model_objective"]
    bound = None
    if dual_bound is not None and math.isfinite(dual_bound):
        bound = float(dual_bound) + model.offset
        if objective is not None and bound > objective:  # solver tolerance, never a gap
            extra["bound_clipped_by"] = bound - objective
            bound = objective
    if solver_status == "kOptimal":
        status = OPTIMAL if plan is not None else SOLVER_ERROR
    elif solver_status == "kInfeasible":
        status = INFEASIBLE
    elif solver_status in (
        "kTimeLimit",
        "kIterationLimit",
        "kSolutionLimit",
        "kInterrupt",
        "kObjectiveBound",
        "kObjectiveTarget",
    ):
        status = TIME_LIMIT if plan is not None else TIME_LIMIT_NO_SOLUTION
    else:
        status = SOLVER_ERROR
    if status == SOLVER_ERROR:
        plan = objective = bound = None
    seconds = time.perf_counter() - t0
    return ReferenceResult.solved(method, status, plan, objective, bound, seconds, nodes, **extra)


def solve_milp(
    instance: Instance,
    time_limit: float | None = None,
    rel_gap: float = 1e-9,
    abs_gap: float = 1e-9,
    threads: int = 1,
    warm_start: Plan | str | None = "greedy",
    verbose: bool = False,
    backend: str = "highs",
    max_variables: int = MAX_VARIABLES,
    **window,
) -> ReferenceResult:
    """Solve P1 exactly (to ``rel_gap`` / ``abs_gap``) with HiGHS.

    Parameters
    ----------
    instance : Instance
    time_limit : float, optional
        Seconds of solver time; on hitting it the best plan so far (if any) is returned
        with status ``"time_limit"``, or none with ``"time_limit_no_solution"``.
    rel_gap, abs_gap : float
        Stop when ``(objective - bound) <= rel_gap |objective|`` or ``<= abs_gap``. HiGHS's
        own defaults (1e-4, 1e-6) are not "exact"; these are.
    threads : int
        HiGHS threads.
    warm_start : Plan, str or None
        A legal plan handed to HiGHS as the first incumbent (``backend="highs"`` only), or
        the name of a registered policy whose one-episode plan is (default ``"greedy"``, as
        ``aoi-opt solve`` does; a name is skipped for a window or the cvxpy backend), or None.
    verbose : bool
        Print the solver log.
    backend : {"highs", "cvxpy"}
        Pass the sparse model to highspy directly, or go through :func:`build` and cvxpy.
    max_variables : int
        Refuse instances whose estimated model is larger.
    **window
        ``start_cells``, ``ages0``, ``horizon``, ``end_cells``, ``terminal_cost`` of
        :func:`build_model` (receding horizon, neighbourhood search); the objective of a
        window result is the model's, not a replay.

    Returns
    -------
    ReferenceResult
        ``method="milp"``; ``nodes`` is the branch-and-bound node count.

    Raises
    ------
    AoiOptError
        If the instance is too large, an option is out of range, or the warm start is not a
        legal plan of the instance.
    """
    t0 = time.perf_counter()
    options = _milp_options(time_limit, rel_gap, abs_gap, threads, backend)
    _refuse(instance, max_variables, "MILP", window.get("horizon"))
    warm_start = _warm_start_plan(instance, warm_start, backend, window)
    if backend == "cvxpy":
        if warm_start is not None:
            raise AoiOptError("warm_start: only backend='highs' accepts a warm start plan")
        return _solve_cvxpy(instance, options, verbose, t0, window)

    model = build_model(instance, **window)
    h = highs_model(model, options, verbose)
    extra = {"backend": "highs", "warm_start": warm_start is not None}
    if warm_start is not None:
        extra["warm_start_objective"] = _set_incumbent(h, instance, model, warm_start)
    return _finish(instance, model, "milp", *_run_highs(h, extra), t0, extra)


def _run_highs(h, extra: dict):
    """Run HiGHS: ``(status text, solution or None, dual bound, nodes)``; the time in ``extra``."""
    reset_highs_threads()
    t_solve = time.perf_counter()
    h.run()
    extra["solver_time_s"] = time.perf_counter() - t_solve
    info = h.getInfo()
    has_x = info.primal_solution_status == 2  # kSolutionStatusFeasible
    x = np.asarray(h.getSolution().col_value) if has_x else None
    return h.getModelStatus().name, x, info.mip_dual_bound, int(info.mip_node_count)


def _milp_options(time_limit, rel_gap, abs_gap, threads, backend) -> dict:
    """HiGHS options of :func:`solve_milp`'s arguments, each checked."""
    if backend not in ("highs", "cvxpy"):
        raise AoiOptError(f"backend: got {backend!r}; allowed: 'highs', 'cvxpy'")
    if time_limit is not None and not time_limit > 0:
        raise AoiOptError(f"time_limit: got {time_limit}; must be > 0 seconds")
    if not (rel_gap >= 0 and abs_gap >= 0):
        raise AoiOptError("rel_gap and abs_gap must be >= 0")
    if int(threads) < 1:
        raise AoiOptError(f"threads: got {threads}; must be >= 1")
    options = {"mip_rel_gap": float(rel_gap), "mip_abs_gap": float(abs_gap)}
    options["threads"] = int(threads)
    if time_limit is not None:
        options["time_limit"] = float(time_limit)
    return options


def _set_incumbent(h, instance: Instance, model: MilpModel, plan: Plan) -> float:
    """Hand ``plan`` to HiGHS as its first incumbent; returns its model objective."""
    import highspy

    x0 = encode_plan(instance, model, plan)
    sol = highspy.HighsSolution()
    sol.col_value = list(x0)
    sol.value_valid = True
    h.setSolution(sol)
    return model.objective_of(x0)


def _warm_start_plan(instance: Instance, warm_start, backend: str, window: dict) -> Plan | None:
    """The warm-start plan: a Plan as given, a registered policy's rollout, or None."""
    if not isinstance(warm_start, str):
        return warm_start
    if backend != "highs" or any(v is not None for v in window.values()):
        return None  # the policy plans the full episode, not a window
    from .policy import rollout_plan
    from .registry import make_policy

    return rollout_plan(make_policy(warm_start, instance), instance)


def _solve_cvxpy(instance, options, verbose, t0, window) -> ReferenceResult:
    import cvxpy as cp

    problem, variables = build(instance, **window)
    model = variables.model
    # cvxpy's HIGHS interface passes these straight to highspy. On a time limit it warns
    # "solution may be inaccurate"; the status handling below covers that case.
    reset_highs_threads()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Solution may be inaccurate")
        problem.solve(solver=cp.HIGHS, verbose=verbose, **options)
    info = problem.solver_stats.extra_stats
    status_text = {
        cp.OPTIMAL: "kOptimal",
        cp.INFEASIBLE: "kInfeasible",
        cp.USER_LIMIT: "kTimeLimit",
    }.get(problem.status, str(problem.status))
    # A time limit without an incumbent still comes back as USER_LIMIT with zeros in x:
    # trust x only when HiGHS says its primal solution is feasible.
    has_x = info is not None and info.primal_solution_status == 2
    x = np.asarray(variables.x.value).ravel() if has_x and variables.x.value is not None else None
    # HiGHS's dual bound leaves out the objective's constant; _finish adds model.offset.
    bound = None if info is None else info.mip_dual_bound
    nodes = None if info is None else int(info.mip_node_count)
    return _finish(
        instance,
        model,
        "milp",
        status_text,
        x,
        bound,
        nodes,
        t0,
        {"backend": "cvxpy"},
    )


def solve_lp_relaxation(
    instance: Instance,
    time_limit: float | None = None,
    verbose: bool = False,
    max_variables: int = MAX_LP_VARIABLES,
    **window,
) -> ReferenceResult:
    """Lower bound on P1: the LP relaxation of the MILP, solved by HiGHS.

    Returns a :class:`ReferenceResult` with ``method="lp"``, ``bound`` the LP optimum and no
    plan (status ``"optimal"`` when the LP was solved to optimality).
    """
    t0 = time.perf_counter()
    _refuse(instance, max_variables, "LP relaxation", window.get("horizon"))
    model = build_model(instance, relax=True, **window)
    options = {"threads": 1}
    if time_limit is not None:
        options["time_limit"] = float(time_limit)
    h = highs_model(model, options, verbose)
    reset_highs_threads()
    h.run()
    status_text = h.getModelStatus().name
    info = h.getInfo()
    bound = info.objective_function_value if status_text == "kOptimal" else None
    # An LP stopped early has no proven bound (a primal simplex value is an upper value).
    status = {"kOptimal": OPTIMAL, "kInfeasible": INFEASIBLE}.get(
        status_text, TIME_LIMIT_NO_SOLUTION if status_text == "kTimeLimit" else SOLVER_ERROR
    )
    return ReferenceResult.solved(
        "lp",
        status,
        None,
        None,
        None if bound is None else float(bound) + model.offset,
        time.perf_counter() - t0,
        solver_status=status_text,
        variables=model.n_vars,
        rows=model.n_rows,
        iterations=int(info.simplex_iteration_count),
    )
