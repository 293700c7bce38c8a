"""Exact dynamic programming over (UAV cells, cluster ages) for tiny instances.

The independent oracle of the exact MILP: it shares no model code with
:mod:`aoi_opt.milp` and takes every transition and stage cost from the simulator itself
(:meth:`~aoi_opt.simulator.SwarmSimulator.step`), so it scores exactly what the simulator
scores.

State at frame t: the sorted tuple of UAV cells (UAVs are interchangeable in P1, so the
order does not matter) and the tuple of cluster ages. A joint action is one (legal move,
cluster) per UAV, ``(5 C)^U`` of them; for UAVs that share a cell only one order of their
actions is kept. The reachable states are enumerated forward layer by layer, then the
values by backward induction, ``V_t(x) = min_a [cost(x, a) + V_{t+1}(x')]``, ``V_T = 0``;
the optimum of P1 is ``V_0 / T``.

Complexity: ``sum_t |X_t| (5 C)^U`` simulator transitions, ``|X_t|`` the reachable states
at frame t (at most ``binom(n_cells + U - 1, U) A_max^C``); refused above a budget.

Examples
--------
>>> from aoi_opt import Scenario, make_instance
>>> res = solve_dp(make_instance(Scenario.preset("tiny", horizon=3), seed=0))
>>> res.status, res.gap
('optimal', 0.0)
"""

from __future__ import annotations

import math
import time

import numpy as np

from . import actions as codec
from .errors import AoiOptError
from .instance import Instance
from .plan import Plan, evaluate_plan
from .references import OPTIMAL, ReferenceResult
from .simulator import SwarmSimulator, SwarmState

__all__ = ["solve_dp", "MAX_TRANSITIONS"]

#: Default budget of simulator transitions (states x joint actions, summed over frames).
MAX_TRANSITIONS = 4_000_000


def _joint_actions(n_uavs: int, n_clusters: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every joint action: moves (nA, U), clusters (nA, U) and per-UAV action codes (nA, U)."""
    codes = np.indices((codec.n_actions(n_clusters),) * n_uavs).reshape(n_uavs, -1).T  # (nA, U)
    return (*codec.decode(codes, n_clusters), codes)


def _keys(cells: np.ndarray, ages: np.ndarray, n_cells: int, a_max: int) -> np.ndarray:
    """Rows of (sorted cells, ages) as comparable keys: int64 if they fit, else void rows."""
    digits = cells.shape[1] * math.log2(n_cells) + ages.shape[1] * math.log2(a_max + 1)
    if digits < 62:
        key = np.zeros(cells.shape[0], dtype=np.int64)
        for col in cells.T:
            key = key * n_cells + col
        for col in ages.T:
            key = key * (a_max + 1) + col
        return key
    rows = np.ascontiguousarray(np.concatenate([cells, ages], axis=1))
    return rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel()


def solve_dp(instance: Instance, max_transitions: int = MAX_TRANSITIONS) -> ReferenceResult:
    """Solve P1 exactly by backward induction over the reachable states.

    Parameters
    ----------
    instance : Instance
        A tiny instance (a few cells, U <= 2 or 3, a few clusters, short horizon).
    max_transitions : int
        Budget of states x joint actions over all frames.

    Returns
    -------
    ReferenceResult
        ``method="dp"``, status ``"optimal"``, the optimal plan, ``objective`` its replayed
        score and ``bound`` the DP value (equal up to rounding); ``nodes`` is the number of
        states.

    Raises
    ------
    AoiOptError
        If the instance exceeds the budget.
    """
    t0 = time.perf_counter()
    s = instance.scenario
    U, C, T = s.uavs, s.n_clusters, s.horizon
    n_actions = codec.n_actions(C, U)
    if n_actions > max_transitions:
        raise AoiOptError(
            f"instance too large for exact DP: (5 C)^U = {n_actions} joint actions per state"
            f" (budget {max_transitions} transitions); solve it with the MILP (aoi_opt.milp)"
        )
    sim = SwarmSimulator(instance)
    joint = _joint_actions(U, C)
    layers, n_last = _forward(sim, joint, max_transitions)
    n_states = sum(layer[0].shape[0] for layer in layers) + n_last
    total, best = _backward(layers, n_last)
    plan = _decode(sim, joint, layers, best)
    objective = evaluate_plan(instance, plan).objective
    plan.meta["objective"] = objective
    bound = min(total / T, objective)
    seconds = time.perf_counter() - t0
    extra = {"dp_value": total / T, "states": n_states, "joint_actions": n_actions}
    return ReferenceResult.solved("dp", OPTIMAL, plan, objective, bound, seconds, n_states, **extra)


def _valid_actions(grid, cells: np.ndarray, joint) -> np.ndarray:
    """Legal joint actions of N states ``(N, nA)``, one order only among UAVs sharing a cell."""
    moves_j, _, codes_j = joint
    n_uavs = cells.shape[1]
    valid = np.ones((cells.shape[0], moves_j.shape[0]), dtype=bool)
    for u in range(n_uavs):
        valid &= grid.legal[cells[:, u][:, None], moves_j[None, :, u]]
        if u + 1 < n_uavs:
            same = cells[:, u] == cells[:, u + 1]
            valid &= ~same[:, None] | (codes_j[None, :, u] <= codes_j[None, :, u + 1])
    return valid


def _forward(sim: SwarmSimulator, joint, max_transitions: int):
    """Reachable states of each frame and their transitions.

    Returns the layers, per frame t ``(cells, ages, cost (N, nA), next index (N, nA))``
    (states with their cells sorted: UAVs are interchangeable), and the number of states
    after the last frame.
    """
    moves_j, clusters_j, _ = joint
    n_actions = moves_j.shape[0]
    grid, a_max = sim.instance.grid, sim.a_max
    start = sim.reset(1)
    cells = np.sort(start.cells, axis=1)
    ages = start.ages
    layers = []
    used = 0
    for t in range(sim.horizon):
        n = cells.shape[0]
        used += n * n_actions
        if used > max_transitions:
            raise AoiOptError(
                f"instance too large for exact DP: over {max_transitions} transitions by"
                f" frame {t} ({n} states x {n_actions} joint actions); solve it with the MILP (aoi_opt.milp)"
            )
        state_i, action_i = np.nonzero(_valid_actions(grid, cells, joint))
        batch = SwarmState(cells[state_i], ages[state_i], np.full(state_i.size, t, dtype=np.int64))
        out = sim.step(batch, moves_j[action_i], clusters_j[action_i])
        next_cells = np.sort(out.state.cells, axis=1)
        keys = _keys(next_cells, out.state.ages, grid.n_cells, a_max)
        _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        cost = np.full((n, n_actions), np.inf)
        cost[state_i, action_i] = out.cost
        nxt = np.full((n, n_actions), -1, dtype=np.int64)
        nxt[state_i, action_i] = inverse.ravel()
        layers.append((cells, ages, cost, nxt))
        cells, ages = next_cells[first], out.state.ages[first]
    return layers, cells.shape[0]


def _backward(layers, n_last: int) -> tuple[float, list[np.ndarray]]:
    """Backward induction: the optimal summed cost, and each frame's best action per state."""
    value = np.zeros(n_last)
    best = []
    for _cells, _ages, cost, nxt in reversed(layers):
        q = cost + np.where(nxt >= 0, value[np.maximum(nxt, 0)], np.inf)
        a_star = q.argmin(axis=1)
        value = q[np.arange(q.shape[0]), a_star]
        best.append(a_star)
    best.reverse()
    return float(value[0]), best


def _decode(sim: SwarmSimulator, joint, layers, best) -> Plan:
    """Follow the optimal actions, giving the sorted positions back to the UAVs."""
    moves_j, clusters_j, _ = joint
    instance = sim.instance
    actual = sim.reset(1).cells[0].copy()
    index = 0
    T, U = sim.horizon, sim.n_uavs
    moves = np.empty((T, U), dtype=np.int64)
    clusters = np.empty((T, U), dtype=np.int64)
    for t in range(T):
        perm = np.argsort(actual, kind="stable")  # actual[perm] == the sorted cells
        a = best[t][index]
        moves[t, perm] = moves_j[a]
        clusters[t, perm] = clusters_j[a]
        actual = instance.grid.next_cell[actual, moves[t]]
        index = layers[t][3][index, a]
    return Plan(moves, clusters, instance_digest=instance.digest, meta={"method": "dp"})
