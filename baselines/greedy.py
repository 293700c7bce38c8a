"""Greedy planner: each frame, an optimal assignment of UAVs to clusters, age gain against power.

Rule
----
At a frame with ``r`` frames left (this one included), let ``H = min(lookahead, r)`` and, for
every cell c and cluster k, ``W_H[c, k]`` be the mean of ``service_power[., k]`` over the H
cells that a UAV occupies when it starts at c and keeps flying a shortest path (through
allowed cells, :func:`~baselines.graph_planner.shortest_path_moves`) to k's best serving cell,
hovering there once arrived. ``W_1`` is the power from c itself.

For UAV u, legal move m (new cell ``c' = next_cell(u, m)``) and cluster k::

    value(u, m, k) = w_k (min(A_k + 1, A_max) - 1)  -  (zeta / D) W_H[c', k]

the weighted age this frame's service saves, minus the power of serving k from c' averaged
over the look-ahead (which pulls a UAV towards the clusters it is worth serving and stops at
the horizon). ``V[u, k] = max_m value(u, m, k)`` over legal moves only. A UAV may also take
a *spare* column, worth ``max_m max_k -(zeta / D) W_H[c', k]``: it serves without any age
credited (the move of that best pair is taken, and it serves the cluster cheapest from c'
now, which may duplicate another UAV's).

The UAVs are assigned to the C clusters and U spare columns by
``scipy.optimize.linear_sum_assignment`` on the ``U x (C + U)`` value matrix (maximised), so
no two UAVs are credited for one cluster; each then takes its arg-max move. On the last frame
(``H = 1``) this is the exact optimum of that frame's stage cost, so for ``T = 1`` with a
common start the planner is optimal. Ages grow until the weighted gain of a stale cluster
outweighs its distance, which is how far clusters get visited.

Complexity
----------
Construction: all-pairs shortest paths plus ``O(lookahead n_cells C)`` for the W tables.
Per frame: ``O(B' U (5 C + U))`` values and ``B'`` assignments of ``U x (C + U)``
(``O(U^2 (C + U))`` each), where ``B'`` is the number of *distinct* states in the batch:
the planner is deterministic, so identical episodes are solved once.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from aoi_opt.instance import Instance
from aoi_opt.policy import Planner
from aoi_opt.validate import as_int

from .graph_planner import shortest_path_moves

__all__ = ["GreedyPlanner", "lookahead_power"]


def lookahead_power(instance: Instance, lookahead: int) -> np.ndarray:
    """``W_H`` for H = 1..lookahead, shape (lookahead, n_cells, C), objective unit before zeta/D.

    ``W_H[c, k]``: mean of ``service_power[., k]`` over the first H cells of a shortest path
    from c to the best serving cell of k (hovering on arrival). No-fly rows are inf.
    """
    grid = instance.grid
    power = instance.service_power  # (n_cells, C)
    allowed = np.flatnonzero(grid.allowed)
    best = allowed[power[allowed].argmin(axis=0)]  # (C,)
    _, first = shortest_path_moves(grid)
    n_cells, n_clusters = power.shape
    cols = np.arange(n_clusters)
    cell = np.broadcast_to(np.arange(n_cells)[:, None], (n_cells, n_clusters)).copy()
    total = np.zeros((n_cells, n_clusters))
    out = np.empty((lookahead, n_cells, n_clusters))
    for h in range(lookahead):
        total += power[cell, cols[None, :]]
        out[h] = total / (h + 1)
        cell = grid.next_cell[cell, first[cell, best[None, :]]]
    out[:, ~grid.allowed, :] = np.inf
    return out


class GreedyPlanner(Planner):
    """Per-frame optimal assignment of UAVs to clusters (module docstring).

    Parameters
    ----------
    instance : Instance
    lookahead : int
        Frames over which a move's power is averaged, >= 1 (1: purely myopic). Default 6.
    """

    name = "greedy"

    def __init__(self, instance: Instance, lookahead: int = 6):
        instance = self._planned_instance(instance)
        self.lookahead = as_int(lookahead, "lookahead", lo=1)
        self.fit(instance)

    def fit(self, instance: Instance) -> None:
        """Build the look-ahead tables of ``instance``."""
        s = instance.scenario
        self.instance = instance
        self.coef = s.zeta / s.devices
        self.weights = instance.cluster_weights
        self.power = instance.service_power
        # No frame looks further than the horizon, so neither does the table (nor its memory).
        depth = min(self.lookahead, s.horizon)
        self.table = lookahead_power(instance, depth)  # (L, n_cells, C), inf at no-fly cells
        # Only the finite entries are scaled: with zeta = 0, 0 * inf would turn no-fly cells nan.
        self.table[np.isfinite(self.table)] *= self.coef

    def act(self, state):
        key = np.concatenate([state.cells, state.ages, state.frame[:, None]], axis=1)
        uniq, inverse = np.unique(key, axis=0, return_inverse=True)
        n_uavs = state.cells.shape[1]
        moves = np.empty((len(uniq), n_uavs), dtype=np.int64)
        clusters = np.empty((len(uniq), n_uavs), dtype=np.int64)
        for i, row in enumerate(uniq):
            moves[i], clusters[i] = self._decide(row[:n_uavs], row[n_uavs:-1], int(row[-1]))
        inverse = inverse.reshape(-1)
        return moves[inverse], clusters[inverse]

    def _decide(self, cells: np.ndarray, ages: np.ndarray, frame: int):
        """Moves and clusters of one episode, each shape (U,)."""
        sim = self.sim
        n_uavs, n_clusters = cells.size, ages.size
        h = min(self.lookahead, sim.horizon - frame)
        table = self.table[h - 1]  # (n_cells, C)
        new = sim.next_cell[cells]  # (U, 5)
        legal = sim.legal_table[cells]  # (U, 5)
        gain = self.weights * (np.minimum(ages + 1, sim.a_max) - 1)  # (C,)
        value = np.where(legal[..., None], gain - table[new], -np.inf)  # (U, 5, C)
        best_move = value.argmax(axis=1)  # (U, C)
        best_value = value.max(axis=1)  # (U, C)
        spare = np.where(legal, -table[new].min(axis=-1), -np.inf)  # (U, 5)
        spare_move = spare.argmax(axis=1)
        matrix = np.concatenate([best_value, np.repeat(spare.max(axis=1)[:, None], n_uavs, 1)], 1)
        rows, cols = linear_sum_assignment(matrix, maximize=True)
        moves = np.empty(n_uavs, dtype=np.int64)
        clusters = np.empty(n_uavs, dtype=np.int64)
        for u, c in zip(rows, cols, strict=True):
            if c < n_clusters:
                moves[u], clusters[u] = best_move[u, c], c
            else:
                moves[u] = spare_move[u]
                clusters[u] = int(np.argmin(self.power[new[u, moves[u]]]))
        return moves, clusters
