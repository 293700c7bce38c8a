r"""P1 as a readable algebraic cvxpy model, in the paper's notation, to edit and re-solve.

The fast path (:mod:`aoi_opt.milp`) aggregates the interchangeable UAVs into one integer
flow and writes the ages as flows over age states: fast, but its matrices are hard to
change. This model states P1 per UAV and per frame as the paper does, so a researcher can
add a constraint or change the objective in a line and re-solve (any cvxpy MILP solver;
HiGHS by default). It is exact: on the small suite its optimum equals the fast path's
(tests/test_p1_model.py). It is for small instances: it has about ``U T n_cells C``
binaries and its big-M age rows make its LP relaxation weak.

Variables (frames ``t = 1..T``; position 0 is the start):

- ``l[u]`` boolean, shape (T + 1, N): UAV u's position ``l_u(t)`` as a one-hot row over the
  N allowed cells (the set X of P1's constraint; no-fly cells have no column);
- ``k[u]`` boolean, shape (T, C): UAV u's scheduling ``k_u(t)``, one cluster per frame;
- ``z[u]`` shape (T, N, C), in [0, 1]: ``l_u(t) AND k_u(t)`` (UAV u at cell c serves cluster
  k), which prices the transmit power P;
- ``served`` boolean, shape (T, C): cluster k's AoI is reset at frame t;
- ``capped`` boolean, shape (T, C): cluster k's AoI was already at ``A_max`` before frame t;
- ``A`` shape (T, C): the AoI ``A_k(t)`` after frame t (``A_k(0) = A_0``).

Constraints (each a named entry of :attr:`P1Model.constraints`):

- ``start``: ``l_u(0)`` is the UAV's start cell;
- ``one_cell``: ``sum_c l_u(t)[c] = 1``;
- ``movement``: ``l_u(t) <= Adj^T l_u(t - 1)`` (W(t): N, S, E, W or hover, inside X);
- ``one_cluster``: ``sum_k k_u(t)[k] = 1``;
- ``service_and``: ``z >= l + k - 1`` (z is the AND; the objective pushes it down);
- ``reset_needs_service``: ``served[t, k] <= sum_u k_u(t)[k]``;
- ``aoi_reset``: ``A_k(t) >= 1``;
- ``aoi_grows``: ``A_k(t) >= A_k(t - 1) + 1 - M (served + capped)``, ``M = A_max``;
- ``aoi_cap``: ``A_k(t) >= A_max capped[t, k] - A_max served[t, k]``, and
  ``capped_needs_cap``: ``A_max capped[t, k] <= A_k(t - 1)``;
- ``aoi_range``: ``A_k(t) <= A_max``.

Objective: ``(1/T) sum_t [sum_k w_k A_k(t) + (zeta / D) sum_u sum_{c,k} P[c, k] z_u(t)[c, k]]``,
with ``w_k`` the summed weights theta of cluster k and P the summed device powers
(``Instance.service_power``). At an optimum each ``A_k(t)`` sits at its lower bound, which is
the paper's capped update (if ``w_k = 0`` the age is free but costs nothing). The plan read
from the solution is replayed in the simulator; :func:`solve_p1_model` reports that replay.

Examples
--------
>>> from aoi_opt import Scenario, make_instance
>>> inst = make_instance(Scenario.preset("tiny", horizon=3), seed=0)
>>> m = build_p1_model(inst)
>>> sorted(m.constraints)[:3]
['aoi_cap', 'aoi_grows', 'aoi_range']
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .errors import AoiOptError
from .instance import Instance
from .plan import Plan, evaluate_plan
from .references import OPTIMAL, TIME_LIMIT, ReferenceResult

__all__ = ["P1Model", "build_p1_model", "solve_p1_model", "MAX_BINARIES"]

#: Default size limit (binaries) of :func:`build_p1_model`: the model is for small instances.
MAX_BINARIES = 20_000


@dataclass(eq=False)
class P1Model:
    """The cvxpy model of P1 and its parts.

    Attributes
    ----------
    problem : cvxpy.Problem
        ``Minimize(objective)`` subject to every constraint listed in ``constraints``; build a
        new ``cvxpy.Problem(problem.objective, [...])`` to add or drop constraints.
    variables : dict of str to cvxpy objects
        ``l``, ``k``, ``z`` (lists over UAVs), ``served``, ``capped``, ``A``.
    constraints : dict of str to list of cvxpy constraints
        By the names of the module docstring.
    objective : cvxpy expression
        The P1 objective (mean per frame).
    cells : ndarray of int64, shape (N,)
        The flat grid cell of each column of ``l``.
    """

    problem: object
    variables: dict
    constraints: dict
    objective: object
    cells: np.ndarray

    def plan(self, instance: Instance) -> Plan:
        """The plan of the solved model (moves from consecutive positions)."""
        grid = instance.grid
        T = self.variables["A"].shape[0]
        U = len(self.variables["l"])
        moves = np.empty((T, U), dtype=np.int64)
        clusters = np.empty((T, U), dtype=np.int64)
        for u in range(U):
            pos = self.cells[np.argmax(self.variables["l"][u].value, axis=1)]
            for t in range(T):
                options = np.flatnonzero(
                    (grid.next_cell[pos[t]] == pos[t + 1]) & grid.legal[pos[t]]
                )
                if options.size == 0:  # pragma: no cover - the movement rows forbid it
                    raise ValueError(f"UAV {u} jumps at frame {t}")
                moves[t, u] = options[-1] if pos[t] == pos[t + 1] else options[0]
            clusters[:, u] = np.argmax(self.variables["k"][u].value, axis=1)
        return Plan(moves, clusters, instance_digest=instance.digest, meta={"method": "p1-model"})


def build_p1_model(instance: Instance, max_binaries: int = MAX_BINARIES) -> P1Model:
    """The cvxpy model of P1 (module docstring); refuses more than ``max_binaries`` binaries."""
    import cvxpy as cp

    s = instance.scenario
    grid = instance.grid
    T, U, C, a_max = s.horizon, s.uavs, s.n_clusters, s.a_max
    cells = np.flatnonzero(grid.allowed)
    N = cells.size
    binaries = U * ((T + 1) * N + T * C) + 2 * T * C
    if binaries > max_binaries:
        raise AoiOptError(
            f"instance too large for the readable P1 model: {binaries} binaries"
            f" (limit {max_binaries}); use aoi_opt.milp.solve_milp"
        )
    column = np.full(grid.n_cells, -1)
    column[cells] = np.arange(N)
    adj = np.zeros((N, N))  # adj[i, j] = 1: a legal move (or hover) from cell i to cell j
    for i, c in enumerate(cells):
        adj[i, column[grid.next_cell[c][grid.legal[c]]]] = 1.0
    w = instance.cluster_weights
    power = instance.service_cost[cells]  # (N, C)

    l = [cp.Variable((T + 1, N), boolean=True, name=f"l_{u}") for u in range(U)]  # noqa: E741
    k = [cp.Variable((T, C), boolean=True, name=f"k_{u}") for u in range(U)]
    z = [[cp.Variable((N, C), nonneg=True, name=f"z_{u}_{t}") for t in range(T)] for u in range(U)]
    served = cp.Variable((T, C), boolean=True, name="served")
    capped = cp.Variable((T, C), boolean=True, name="capped")
    A = cp.Variable((T, C), name="A")

    con: dict[str, list] = {
        name: []
        for name in (
            "start",
            "one_cell",
            "movement",
            "one_cluster",
            "service_and",
            "reset_needs_service",
            "aoi_reset",
            "aoi_grows",
            "aoi_cap",
            "capped_needs_cap",
            "aoi_range",
        )
    }
    start = np.zeros((U, N))
    start[np.arange(U), column[instance.start_flat]] = 1.0
    for u in range(U):
        con["start"].append(l[u][0] == start[u])
        con["one_cell"].append(cp.sum(l[u], axis=1) == 1)
        con["movement"].append(l[u][1:] <= l[u][:-1] @ adj)
        con["one_cluster"].append(cp.sum(k[u], axis=1) == 1)
        for t in range(T):
            both = cp.reshape(l[u][t + 1], (N, 1), order="C") + cp.reshape(
                k[u][t], (1, C), order="C"
            )
            con["service_and"].append(z[u][t] >= both - 1)
    con["reset_needs_service"].append(served <= sum(k))
    previous = cp.vstack([np.full((1, C), float(s.a_init)), A[:-1]])
    con["aoi_reset"].append(A >= 1)
    con["aoi_grows"].append(A >= previous + 1 - a_max * (served + capped))
    con["aoi_cap"].append(A >= a_max * capped - a_max * served)
    con["capped_needs_cap"].append(a_max * capped <= previous)
    con["aoi_range"].append(A <= a_max)

    aoi = cp.sum(A @ w)
    power_term = sum(cp.sum(cp.multiply(power, z[u][t])) for u in range(U) for t in range(T))
    objective = (aoi + power_term) / T
    problem = cp.Problem(cp.Minimize(objective), [c for group in con.values() for c in group])
    variables = {"l": l, "k": k, "z": z, "served": served, "capped": capped, "A": A}
    return P1Model(problem, variables, con, objective, cells)


def solve_p1_model(
    instance: Instance,
    model: P1Model | None = None,
    solver: str = "HIGHS",
    time_limit: float | None = None,
    **solver_options,
) -> ReferenceResult:
    """Solve the readable model (built here unless given, e.g. after an edit) with ``solver``.

    Returns a :class:`ReferenceResult` (``method="p1-model"``) whose objective is the plan's
    replay in the simulator; ``extra["model_objective"]`` is cvxpy's value. No bound is
    reported (cvxpy does not hand back every solver's dual bound).
    """
    import cvxpy as cp

    t0 = time.perf_counter()
    model = build_p1_model(instance) if model is None else model
    opts = dict(solver_options)
    if time_limit is not None:
        if not time_limit > 0:
            raise AoiOptError(f"time_limit: got {time_limit}; must be > 0 seconds")
        if solver == "HIGHS":
            opts["time_limit"] = float(time_limit)
    if solver == "HIGHS":
        opts.setdefault("mip_rel_gap", 1e-9)
        opts.setdefault("threads", 1)
    model.problem.solve(solver=solver, **opts)
    if model.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE, cp.USER_LIMIT):
        raise AoiOptError(f"the P1 model was not solved: cvxpy status {model.problem.status}")
    plan = model.plan(instance)
    objective = evaluate_plan(instance, plan).objective
    status = OPTIMAL if model.problem.status == cp.OPTIMAL else TIME_LIMIT
    seconds = time.perf_counter() - t0
    extra = {"model_objective": float(model.problem.value), "solver": solver}
    return ReferenceResult.solved("p1-model", status, plan, objective, None, seconds, **extra)
