"""Graph planner: each UAV flies a shortest path to the home cell of its group of clusters.

Rule
----
*Once, at construction* (every step deterministic):

1. The flight graph is the grid graph (``networkx.grid_2d_graph``) minus the no-fly cells;
   all-pairs shortest paths give, for every (cell, target) pair, the first move of a
   shortest path (:func:`shortest_path_moves`). No path enters a no-fly cell.
2. The clusters are split into ``min(U, C)`` groups of balanced size (sizes differ by at
   most one): a balanced geometric clustering of the clusters' best serving cells (the
   cell of least ``service_power``), then pairwise swaps of clusters between groups while
   they lower the group cost
   ``(|g| + 1) / 2 * sum_{k in g} w_k + (zeta / D) / |g| * min_c sum_{k in g} P[c, k]``,
   the per-frame AoI and power of a UAV that hovers at one cell and serves its group in turn.
3. A group's *home* is that minimising cell (for a group of one cluster: the cluster's best
   serving cell). Groups go to UAVs by a minimum-total-distance assignment from the start
   cells (``linear_sum_assignment``). With ``U > C`` every cluster is a group and each of
   the ``U - C`` spare UAVs goes home to the cell of least power over every cluster.

*Each frame*, every UAV takes the first move of a shortest path to its home (hover once
there). Then clusters are matched to UAVs greedily, served from the cells just reached: the
(UAV, cluster) pair of largest value ``w_k (min(A_k + 1, A_max) - 1) - (zeta/D) P[cell_u, k]``
(the weighted age saved this frame minus the power paid) is fixed first, its UAV and
cluster are removed, and so on. A UAV may also fall back to the cluster it serves most
cheaply, with no age credited (a duplicate pays its power and saves nothing); it does when
that beats every cluster still free. The UAVs therefore serve on the way out and, at home,
cycle through their group and help neighbours whose clusters go stale.

Complexity
----------
Construction: all-pairs shortest paths ``O(n_cells^2)`` (BFS from each cell) plus
``O(passes C^2 n_cells)`` for the swaps. Per frame: ``O(B U^2 C)`` for the greedy matching.
"""

from __future__ import annotations

import networkx as nx
import numpy as np
from scipy.optimize import linear_sum_assignment

from aoi_opt.clustering import balanced_clusters
from aoi_opt.errors import AoiOptError
from aoi_opt.geometry import HOVER, MOVES, Grid
from aoi_opt.instance import Instance
from aoi_opt.policy import Planner

__all__ = ["GraphPlanner", "shortest_path_moves", "flight_graph"]


def flight_graph(grid: Grid) -> nx.Graph:
    """The grid graph on cells ``(i, j)`` with the no-fly cells removed."""
    graph = nx.grid_2d_graph(grid.grid_x, grid.grid_y)
    graph.remove_nodes_from(
        tuple(int(x) for x in grid.coords[c]) for c in np.flatnonzero(~grid.allowed)
    )
    return graph


def shortest_path_moves(grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """Shortest-path tables of the flight graph.

    Returns
    -------
    steps : ndarray of float, shape (n_cells, n_cells)
        Fewest moves from cell a to cell b through allowed cells (inf if either is no-fly).
    first_move : ndarray of int64, shape (n_cells, n_cells)
        Move index (0..4) of the first step of one shortest path from a to b; hover when
        ``a == b`` or b cannot be reached.
    """
    n = grid.n_cells
    steps = np.full((n, n), np.inf)
    first = np.full((n, n), HOVER, dtype=np.int64)
    offset = {tuple(int(x) for x in d): m for m, d in enumerate(MOVES) if m != HOVER}
    for src, paths in nx.all_pairs_shortest_path(flight_graph(grid)):
        a = grid.flat(src)
        for dst, path in paths.items():
            b = grid.flat(dst)
            steps[a, b] = len(path) - 1
            if len(path) > 1:
                first[a, b] = offset[(path[1][0] - src[0], path[1][1] - src[1])]
    return steps, first


def _group_cost(members, w, power, coef):
    size = len(members)
    cell_cost = power[:, members].sum(axis=1)  # (n_allowed,)
    best = int(np.argmin(cell_cost))
    return (size + 1) / 2 * w[members].sum() + coef / size * cell_cost[best], best


def _improve_groups(labels, n_groups, w, power, coef, max_passes=20):
    """Pairwise swaps of clusters between groups while the total group cost falls."""
    labels = labels.copy()
    members = [list(np.flatnonzero(labels == g)) for g in range(n_groups)]
    cost = [_group_cost(m, w, power, coef)[0] for m in members]
    for _ in range(max_passes):
        improved = False
        for g1 in range(n_groups):
            for g2 in range(g1 + 1, n_groups):
                for i1, k1 in enumerate(members[g1]):
                    for i2, k2 in enumerate(members[g2]):
                        m1 = members[g1][:i1] + [k2] + members[g1][i1 + 1 :]
                        m2 = members[g2][:i2] + [k1] + members[g2][i2 + 1 :]
                        c1 = _group_cost(m1, w, power, coef)[0]
                        c2 = _group_cost(m2, w, power, coef)[0]
                        if c1 + c2 < cost[g1] + cost[g2] - 1e-12:
                            members[g1], members[g2] = m1, m2
                            cost[g1], cost[g2] = c1, c2
                            improved = True
                            break
                    else:
                        continue
                    break
        if not improved:
            break
    for g, m in enumerate(members):
        labels[m] = g
    return labels


class GraphPlanner(Planner):
    """Shortest paths to group homes, then greedy (UAV, cluster) matching (module docstring).

    Parameters
    ----------
    instance : Instance
    seed : int
        Seed of the balanced clustering that starts the grouping (default 0).

    Attributes
    ----------
    groups : ndarray of int64, shape (C,)
        UAV in charge of each cluster.
    homes : ndarray of int64, shape (U,)
        Flat home cell of each UAV.
    """

    name = "graph"

    def __init__(self, instance: Instance, seed: int = 0):
        instance = self._planned_instance(instance)
        if int(seed) != seed:
            raise AoiOptError(f"seed must be an integer, got {seed!r}")
        self.seed = int(seed)
        self.fit(instance)

    def fit(self, instance: Instance) -> None:
        """Build the flight tables, groups and homes of ``instance``."""
        s = instance.scenario
        grid = instance.grid
        self.instance = instance
        self.steps, self.first_move = shortest_path_moves(grid)
        self.coef = s.zeta / s.devices
        self.power = instance.service_power  # (n_cells, C)
        self.weights = instance.cluster_weights
        n_uavs, n_clusters = s.uavs, s.n_clusters
        allowed = np.flatnonzero(grid.allowed)
        power = self.power[allowed]  # (n_allowed, C)
        w = self.weights

        n_groups = min(n_uavs, n_clusters)
        if n_groups == n_clusters:
            labels = np.arange(n_clusters)
        else:
            best = allowed[power.argmin(axis=0)]
            labels = balanced_clusters(
                grid.centres[best], n_groups, np.random.default_rng(self.seed)
            )
            labels = _improve_groups(labels, n_groups, w, power, self.coef)
        group_home = np.array(
            [
                allowed[_group_cost(np.flatnonzero(labels == g), w, power, self.coef)[1]]
                for g in range(n_groups)
            ]
        )
        dist = self.steps[instance.start_flat][:, group_home]  # (U, n_groups)
        uav_of, group_of = linear_sum_assignment(dist)
        spare_home = allowed[int(np.argmin(power.min(axis=1)))]
        self.homes = np.full(n_uavs, spare_home, dtype=np.int64)
        self.homes[uav_of] = group_home[group_of]
        owner = np.empty(n_groups, dtype=np.int64)
        owner[group_of] = uav_of
        self.groups = owner[labels]

    def act(self, state):
        cells = state.cells  # (B, U)
        moves = self.first_move[cells, self.homes[None, :]]
        new = self.sim.next_cell[cells, moves]
        power = self.coef * self.power[new]  # (B, U, C)
        gain = self.weights * (np.minimum(state.ages + 1, self.sim.a_max) - 1)  # (B, C)
        clusters = greedy_match(gain[:, None, :] - power, -power.min(axis=-1), power.argmin(-1))
        return moves.astype(np.int64), clusters


def greedy_match(value: np.ndarray, fallback: np.ndarray, fallback_cluster: np.ndarray):
    """Greedy matching of UAVs to distinct clusters, with a per-UAV fallback.

    Parameters
    ----------
    value : ndarray, shape (B, U, C)
        Value of UAV u serving cluster k.
    fallback : ndarray, shape (B, U)
        Value of UAV u taking its fallback cluster (which may duplicate a matched one).
    fallback_cluster : ndarray of int, shape (B, U)

    Returns
    -------
    clusters : ndarray of int64, shape (B, U)
        The pair of largest value is fixed first, then the next among free UAVs and
        clusters, and so on; ties go to the lower UAV, then the lower cluster.
    """
    batch, n_uavs, n_clusters = value.shape
    cand = np.concatenate([value, fallback[..., None]], axis=-1).astype(float)  # (B, U, C+1)
    clusters = np.empty((batch, n_uavs), dtype=np.int64)
    rows = np.arange(batch)
    for _ in range(n_uavs):
        pick = cand.reshape(batch, -1).argmax(axis=1)
        u, k = np.divmod(pick, n_clusters + 1)
        use_fb = k == n_clusters
        clusters[rows, u] = np.where(use_fb, fallback_cluster[rows, u], k)
        cand[rows, u, :] = -np.inf
        taken = np.flatnonzero(~use_fb)
        cand[taken, :, k[taken]] = -np.inf
    return clusters
