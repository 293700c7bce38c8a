r"""Plans from a partition of the clusters: each UAV plans its own clusters exactly, by DP.

Rule
----
Give every UAV u a group ``G_u`` of clusters, the groups a partition of the C clusters. If
each UAV serves only its own group (plus, where nothing in its group is worth serving, the
cheapest cluster from its cell, whose reset P1 counts as a bonus), the AoI of group ``G_u``
depends on UAV u alone, so P1's summed objective is at most

.. math::  \sum_u J_u, \qquad J_u = \min_{\text{path and services of } u}
           \sum_t \Big(\sum_{k \in G_u} w_k A_k(t) + pc\,P[c_u(t), k_u(t)]\Big),

with equality unless a "cheapest cluster" service resets a cluster of another group (the
replay then counts that reset; it can only lower the ages). ``J_u`` is a finite-horizon
dynamic programme over the states (cell, ages of ``G_u``): arcs are the legal moves times
the services (one of ``G_u``, or the cheapest cluster), and the ages follow P1's capped
update exactly. The state space is ``n_cells * K^g`` for g clusters with ages kept in
``1..K``; ``K`` is ``A_max`` where that fits ``max_states``, else smaller, and then a plan
that would let an age pass ``K`` is not considered (the DP minimises over a subset of the
group's plans, so its plan is still legal and its replayed objective is what is reported).

The groups are chosen by local search: start from the better of two partitions, the groups
a given plan serves most (each cluster to the UAV that serves it most often) and the best
partition for a *periodic* surrogate (below), then move one cluster to another group or
swap two clusters between groups while ``sum_u J_u`` falls, each group's ``J`` cached.
Every plan is replayed in the simulator; the reported objective is the replay.

Periodic surrogate: in steady state a UAV that serves its g clusters in turn along a closed
walk of g cells (each step a legal move or hover) pays per frame ``sum_k w_k (g + 1) / 2``
in AoI (each age cycles through 1..g) plus ``1/g`` of the walk's least power, the least over
the walk's cells matched one to one with the clusters. Summed over the groups it ranks
partitions without a DP; the best partition into U groups of sizes in
``[floor(C / U) - 1, ceil(C / U) + 1]`` (at most ``max_periodic``) is found exactly by a DP over
subsets. It only chooses where the search starts: its value is never reported.

Complexity: one ``J_u`` costs ``O(T n_cells K^g (g + 6))`` time and ``O(T n_cells K^g)``
bytes for the argmins.

Examples
--------
>>> from aoi_opt import Scenario, make_instance
>>> inst = make_instance(Scenario.preset("tiny", horizon=6), seed=0)
>>> res = partition_search(inst, time_limit=20)
>>> res.objective <= res.extra["start_objective"] + 1e-12
True
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from .errors import AoiOptError
from .geometry import HOVER
from .instance import Instance
from .plan import Plan, evaluate_plan
from .references import FEASIBLE, ReferenceResult
from .start import start_plan

__all__ = [
    "group_dp",
    "partition_plan",
    "groups_of_plan",
    "periodic_costs",
    "best_periodic_partition",
    "partition_search",
]

#: Most DP states (cells times age tuples) per group.
MAX_STATES = 600_000


def _age_cap(instance: Instance, size: int, max_states: int) -> int:
    """Largest age kept (``K``): ``A_max`` if it fits ``max_states``, else the most that does."""
    s = instance.scenario
    if size == 0:
        return s.a_max
    k = int((max_states / instance.grid.n_cells) ** (1.0 / size))
    while (k + 1) ** size * instance.grid.n_cells <= max_states:
        k += 1
    while k > 1 and k**size * instance.grid.n_cells > max_states:
        k -= 1
    return max(1, min(s.a_max, k))


def group_dp(
    instance: Instance,
    group,
    start_cell: int,
    max_states: int = MAX_STATES,
) -> tuple[float, np.ndarray, np.ndarray]:
    """``J_u`` of the module docstring and one least plan of one UAV for its group.

    Parameters
    ----------
    instance : Instance
    group : sequence of int
        The group's clusters (distinct, in ``[0, C)``; may be empty).
    start_cell : int
        The UAV's start cell (flat index).
    max_states : int
        Most states (cells times age tuples); sets the age cap ``K``.

    Returns
    -------
    value : float
        ``J_u``, summed over frames (objective times T); ``inf`` if no plan keeps the ages
        within ``K`` (possible only when ``K < g`` and ``K < A_max``).
    moves, clusters : ndarray of int64, shape (T,)
        The UAV's moves and served clusters (hovering and cluster 0 where ``value`` is inf).
    """
    s = instance.scenario
    grid = instance.grid
    group = [int(k) for k in group]
    if len(set(group)) != len(group) or any(not 0 <= k < s.n_clusters for k in group):
        raise AoiOptError(f"group: got {group}; must be distinct clusters in [0, {s.n_clusters})")
    T, A, g = s.horizon, s.a_max, len(group)
    K = _age_cap(instance, g, max_states)
    if g > K and K < A and T >= K:
        # in the first K frames some cluster goes unserved and passes age K: no plan
        return np.inf, np.full(T, HOVER, np.int64), np.zeros(T, np.int64)
    options = _service_options(instance, group, K)
    value, pick_serve, pick_move = _backward_pass(instance, options, K**g)
    nxt_age, served, radix = options[0], options[3], options[4]
    start_ages = np.full(g, min(s.a_init, A), dtype=np.int64)
    if (start_ages > K).any():
        return np.inf, np.full(T, HOVER, np.int64), np.zeros(T, np.int64)
    i = int((start_ages - 1) @ radix) if g else 0
    c = int(start_cell)
    total = float(value[c, i])
    if not np.isfinite(total):  # no plan keeps the ages within K: a legal placeholder
        return np.inf, np.full(T, HOVER, np.int64), np.zeros(T, np.int64)
    moves, clusters = np.empty(T, np.int64), np.empty(T, np.int64)
    for t in range(T):
        m = int(pick_move[t, c, i])
        c = int(grid.next_cell[c, m])
        j = int(pick_serve[t, c, i])
        moves[t], clusters[t] = m, served[j][c]
        i = int(nxt_age[j][i])
    return total, moves, clusters


def _service_options(instance: Instance, group: list[int], K: int):
    """Per service option j (serve the group's j-th cluster, j < g, or the cheapest cluster
    from the cell, j = g): the next age tuple of each tuple (index; 0 where an age passes
    K), its age cost (inf there), the power per cell and the cluster served per cell; and
    the mixed radix of the age tuples (digit = age - 1)."""
    s, grid = instance.scenario, instance.grid
    power = instance.flyable_service_cost  # (n_cells, C), inf on no-fly cells
    w = instance.cluster_weights[group].astype(float)
    g, A = len(group), s.a_max
    digits = np.array(list(itertools.product(range(K), repeat=g)), dtype=np.int64).reshape(K**g, g)
    ages = digits + 1
    radix = K ** np.arange(g - 1, -1, -1, dtype=np.int64)
    older = np.minimum(ages + 1, A)  # every age one frame later, before the service
    nxt_age, age_cost, serve_power, served = [], [], [], []
    for j in range(g + 1):
        new = older.copy()
        if j < g:
            new[:, j] = 1
        ok = (new <= K).all(axis=1)
        nxt_age.append(np.where(ok, (np.minimum(new, K) - 1) @ radix, 0))
        age_cost.append(np.where(ok, new @ w, np.inf))
        if j < g:
            serve_power.append(power[:, group[j]])
            served.append(np.full(grid.n_cells, group[j]))
        else:
            serve_power.append(power.min(axis=1))
            served.append(power.argmin(axis=1))
    return nxt_age, age_cost, serve_power, served, radix


def _backward_pass(instance: Instance, options, n_ages: int):
    """The DP from the last frame back: the cost-to-go at the start ``(cells, n_ages)``
    and, per frame, the best service option after the move and the best move."""
    grid, T = instance.grid, instance.scenario.horizon
    nxt_age, age_cost, serve_power = options[0], options[1], options[2]
    value = np.zeros((grid.n_cells, n_ages))  # cost-to-go after the last frame
    pick_serve = np.empty((T, grid.n_cells, n_ages), dtype=np.int8)
    pick_move = np.empty((T, grid.n_cells, n_ages), dtype=np.int8)
    illegal = ~grid.legal
    for t in range(T - 1, -1, -1):
        # arrive[c', i]: best service at cell c' (after the move) from age tuple i
        arrive = np.full((grid.n_cells, n_ages), np.inf)
        choice = np.zeros((grid.n_cells, n_ages), dtype=np.int8)
        for j in range(len(nxt_age)):
            cand = age_cost[j][None, :] + serve_power[j][:, None] + value[:, nxt_age[j]]
            better = cand < arrive
            arrive = np.where(better, cand, arrive)
            choice[better] = j
        pick_serve[t] = choice
        best = np.full((grid.n_cells, n_ages), np.inf)
        move = np.zeros((grid.n_cells, n_ages), dtype=np.int8)
        for m in range(grid.next_cell.shape[1]):
            cand = arrive[grid.next_cell[:, m]]
            cand[illegal[:, m]] = np.inf
            better = cand < best
            best = np.where(better, cand, best)
            move[better] = m
        pick_move[t] = move
        value = best
    return value, pick_serve, pick_move


def partition_plan(instance: Instance, groups, max_states: int = MAX_STATES, cache=None):
    """The plan of a partition (one group per UAV) and its ``sum_u J_u`` (summed units).

    ``cache`` (a dict) keeps each (group, start cell)'s DP between calls.
    """
    s = instance.scenario
    if len(groups) != s.uavs:
        raise AoiOptError(f"groups: got {len(groups)}; need one per UAV ({s.uavs})")
    flat = sorted(k for grp in groups for k in grp)
    if flat != list(range(s.n_clusters)):
        raise AoiOptError("groups: must be a partition of the clusters 0..C-1")
    cache = {} if cache is None else cache
    moves = np.empty((s.horizon, s.uavs), np.int64)
    clusters = np.empty((s.horizon, s.uavs), np.int64)
    total = 0.0
    for u, grp in enumerate(groups):
        key = (tuple(sorted(grp)), int(instance.start_flat[u]), max_states)
        if key not in cache:
            cache[key] = group_dp(instance, key[0], key[1], max_states)
        value, moves[:, u], clusters[:, u] = cache[key]
        total += value
    return Plan(moves, clusters, instance.digest, {"method": "partition-dp"}), total


def groups_of_plan(instance: Instance, plan: Plan) -> list[list[int]]:
    """Each cluster to the UAV that serves it most often in ``plan`` (ties: lowest UAV;
    never served: the UAV that serves least), as a list of U groups."""
    s = instance.scenario
    counts = np.zeros((s.uavs, s.n_clusters), np.int64)
    for u in range(s.uavs):
        np.add.at(counts[u], plan.clusters[:, u], 1)
    groups = [[] for _ in range(s.uavs)]
    for k in range(s.n_clusters):
        if counts[:, k].any():
            groups[int(counts[:, k].argmax())].append(k)
        else:
            groups[int(np.argmin([len(grp) for grp in groups]))].append(k)
    return groups


def _closed_walk_cells(grid, length: int) -> np.ndarray:
    """Cell multisets of the closed walks of ``length`` frames (each step a legal move),
    shape (n, length), one row per distinct sorted multiset."""
    walks = np.flatnonzero(grid.allowed)[:, None]
    for _ in range(length - 1):
        ends = walks[:, -1]
        step = grid.next_cell[ends][:, :, None]  # (n, 5, 1)
        ok = grid.legal[ends]
        rows = np.repeat(walks, ok.sum(axis=1), axis=0)
        walks = np.concatenate([rows, step[ok]], axis=1)
    # closed: the first cell is one legal move from the last
    back = (grid.next_cell[walks[:, -1]] == walks[:, :1]) & grid.legal[walks[:, -1]]
    walks = walks[back.any(axis=1)]
    return np.unique(np.sort(walks, axis=1), axis=0)


def periodic_costs(instance: Instance, sizes) -> dict[tuple[int, ...], float]:
    """Periodic surrogate (module docstring) per frame of every group of each size in
    ``sizes`` (each in 1..5), keyed by the sorted group."""
    s = instance.scenario
    power = instance.flyable_service_cost  # (n_cells, C), inf on no-fly cells
    w = instance.cluster_weights.astype(float)
    out = {}
    for g in sizes:
        if not 1 <= g <= 5:
            raise AoiOptError(f"sizes: got {g}; each must be in 1..5")
        walks = _closed_walk_cells(instance.grid, g)
        perms = np.array(list(itertools.permutations(range(g))))
        for group in itertools.combinations(range(s.n_clusters), g):
            sub = power[:, group]  # (n_cells, g)
            # least over walks and one-to-one matchings of the walk's cells with the group
            cost = np.full(len(walks), np.inf)
            for perm in perms:
                cost = np.minimum(cost, sub[walks, perm[None, :]].sum(axis=1))
            out[group] = float(w[list(group)].sum() * (g + 1) / 2 + cost.min() / g)
    return out


def best_periodic_partition(instance: Instance, max_periodic: int = 5) -> list[list[int]] | None:
    """The partition into U groups least in the periodic surrogate (module docstring), by a DP
    over subsets; None when C > 16 or no partition fits the sizes."""
    s = instance.scenario
    C, U = s.n_clusters, s.uavs
    if C > 16:
        return None
    low = max(1, C // U)
    high = min(max_periodic, -(-C // U))
    if low > high:
        return None
    costs = periodic_costs(instance, range(low, high + 1))
    cost = np.full(1 << C, np.inf)
    for group, value in costs.items():
        cost[sum(1 << k for k in group)] = value
    # best[j][mask]: least cost of covering mask by j groups; the group holding mask's
    # lowest cluster is chosen first so each partition is counted once
    full = (1 << C) - 1
    best = [dict() for _ in range(U + 1)]
    best[0][0] = (0.0, None)

    def solve(j: int, mask: int):
        if mask in best[j]:
            return best[j][mask][0]
        value, pick = np.inf, None
        if j > 0 and mask:
            low_bit = mask & -mask
            sub = mask
            while sub:
                if sub & low_bit and np.isfinite(cost[sub]):
                    v = cost[sub] + solve(j - 1, mask ^ sub)
                    if v < value:
                        value, pick = v, sub
                sub = (sub - 1) & mask
        best[j][mask] = (value, pick)
        return value

    if not np.isfinite(solve(U, full)):
        return None
    groups, mask = [], full
    for j in range(U, 0, -1):
        pick = best[j][mask][1]
        groups.append([k for k in range(C) if pick >> k & 1])
        mask ^= pick
    return groups


def partition_search(
    instance: Instance,
    plan: Plan | None = None,
    time_limit: float | None = 120.0,
    max_states: int = MAX_STATES,
    progress=None,
) -> ReferenceResult:
    """Best partition plan found by local search on the groups (module docstring).

    Parameters
    ----------
    instance : Instance
    plan : Plan, optional
        Plan whose groups start the search (default: the greedy planner's, through
        :func:`aoi_opt.start.start_plan`).
    time_limit : float or None
        Seconds; the search stops after the group DP that passes it (None: at a local
        optimum).
    max_states : int
        Most DP states per group.
    progress : callable, optional
        Called with one line of text at each improvement.

    Returns
    -------
    ReferenceResult
        ``method="partition-dp"``, ``status="feasible"``, the best plan and its replayed
        objective; ``extra``: ``start_objective`` (the start plan's replay), ``groups``,
        ``dp_value`` (``sum_u J_u / T``), ``evaluated`` (group DPs run).
    """
    if time_limit is not None and not time_limit > 0:
        raise AoiOptError(f"time_limit: got {time_limit}; must be > 0 seconds or None")
    start = time.perf_counter()
    s = instance.scenario
    if plan is None:
        plan = start_plan(instance)[0]
    start_obj = evaluate_plan(instance, plan).objective
    cache: dict = {}
    groups = [sorted(grp) for grp in groups_of_plan(instance, plan)]
    best_plan, best_value = partition_plan(instance, groups, max_states, cache)
    periodic = best_periodic_partition(instance)
    if periodic is not None:
        p, value = partition_plan(instance, periodic, max_states, cache)
        if value < best_value:
            groups, best_plan, best_value = periodic, p, value

    def out_of_time() -> bool:
        return time_limit is not None and time.perf_counter() - start >= time_limit

    best = (groups, best_plan, best_value)
    groups, best_plan, best_value = _local_search(
        instance, best, max_states, cache, out_of_time, progress
    )
    objective = evaluate_plan(instance, best_plan).objective
    if objective > start_obj:  # the DP restricts plans; never report worse than the start
        best_plan, objective = plan, start_obj
    meta = dict(best_plan.meta)
    meta.update(method="partition-dp", objective=objective, status=FEASIBLE)
    final = Plan(best_plan.moves, best_plan.clusters, instance.digest, meta)
    return ReferenceResult(
        method="partition-dp",
        status=FEASIBLE,
        objective=objective,
        bound=None,
        gap=None,
        plan=final,
        solve_time_s=time.perf_counter() - start,
        nodes=None,
        extra={
            "start_objective": start_obj,
            "groups": groups,
            "dp_value": best_value / s.horizon,
            "evaluated": len(cache),
        },
    )


def _local_search(instance, best, max_states, cache, out_of_time, progress):
    """First-improvement search over :func:`_neighbours` of the groups, from ``best`` =
    (groups, plan, DP value), until no neighbour improves or ``out_of_time()``."""
    groups, best_plan, best_value = best
    improved = True
    while improved and not out_of_time():
        improved = False
        for cand in _neighbours(groups):
            if out_of_time():
                break
            p, value = partition_plan(instance, cand, max_states, cache)
            if value < best_value - 1e-9:
                groups, best_plan, best_value, improved = cand, p, value, True
                if progress is not None:
                    progress(f"partition {groups}: {value / instance.scenario.horizon:.6f}")
                break
    return groups, best_plan, best_value


def _neighbours(groups):
    """Partitions one change away: one cluster moved to another group, or two swapped."""
    n = len(groups)
    for a in range(n):
        for k in groups[a]:
            for b in range(n):
                if b != a:
                    new = [list(grp) for grp in groups]
                    new[a].remove(k)
                    new[b] = sorted(new[b] + [k])
                    yield new
    for a, b in itertools.combinations(range(n), 2):
        for k in groups[a]:
            for q in groups[b]:
                new = [list(grp) for grp in groups]
                new[a] = sorted([x for x in new[a] if x != k] + [q])
                new[b] = sorted([x for x in new[b] if x != q] + [k])
                yield new
