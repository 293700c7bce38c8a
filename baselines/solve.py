"""Solve one instance with any reference or planner: the engine of ``aoi-opt solve``.

Exact methods (``milp``, ``dp``) return a proven optimum and its plan; lower bounds (``lp``,
the LP relaxation; ``bound``, the scheduling bound) return a bound and no plan; planners
(``greedy``, ``graph``, ``mpc``, ``round-robin``) return a plan scored on P1 by the simulator and no bound.
Every result is an :class:`aoi_opt.references.ReferenceResult`.
"""

from __future__ import annotations

import time

from aoi_opt.bounds import scheduling_bound
from aoi_opt.dp import solve_dp
from aoi_opt.errors import AoiOptError
from aoi_opt.instance import Instance
from aoi_opt.milp import MAX_VARIABLES, solve_lp_relaxation, solve_milp
from aoi_opt.plan import Plan, evaluate_plan
from aoi_opt.references import FEASIBLE, ReferenceResult

from .graph_planner import GraphPlanner
from .greedy import GreedyPlanner
from .mpc import RecedingHorizon
from .round_robin import RoundRobin

__all__ = ["METHODS", "solve", "planner_result"]

EXACT = ("milp", "dp")
BOUNDS = ("lp", "bound")
PLANNERS = ("greedy", "graph", "mpc", "round-robin")
METHODS = EXACT + BOUNDS + PLANNERS


def planner_result(method: str, instance: Instance, plan: Plan, seconds: float) -> ReferenceResult:
    """A planner's plan as a result: objective replayed in the simulator, no bound."""
    score = evaluate_plan(instance, plan)
    extra = {"average_aoi": score.average_aoi, "mean_power_term": score.mean_power_term}
    return ReferenceResult.solved(method, FEASIBLE, plan, score.objective, None, seconds, **extra)


def solve(
    instance: Instance,
    method: str,
    time_limit: float | None = None,
    rel_gap: float | None = None,
    threads: int = 1,
    max_variables: int = MAX_VARIABLES,
) -> ReferenceResult:
    """Run ``method`` (one of :data:`METHODS`) on ``instance``.

    ``time_limit`` (s) and ``rel_gap`` (the relative gap asked of the solver; the result's
    ``gap`` is the one achieved) apply to the MILP and, per window, to ``mpc``;
    the MILP is warm-started from the greedy plan and refuses models above ``max_variables``
    estimated variables.
    """
    if method not in METHODS:
        raise AoiOptError(f"method {method!r} unknown; allowed: {', '.join(METHODS)}")
    if method == "milp":
        return solve_milp(
            instance,
            time_limit=time_limit,
            rel_gap=1e-9 if rel_gap is None else rel_gap,
            threads=threads,
            warm_start="greedy",
            max_variables=max_variables,
        )
    if method == "dp":
        return solve_dp(instance)
    if method == "lp":
        return solve_lp_relaxation(instance, time_limit=time_limit)
    if method == "bound":
        return scheduling_bound(instance)
    start = time.perf_counter()
    if method == "greedy":
        planner = GreedyPlanner(instance)
    elif method == "graph":
        planner = GraphPlanner(instance)
    elif method == "round-robin":
        planner = RoundRobin(instance)
    else:
        options = {"threads": threads}
        if time_limit is not None:
            options["time_limit"] = time_limit
        if rel_gap is not None:
            options["rel_gap"] = rel_gap
        planner = RecedingHorizon(instance, **options)
    plan = planner.plan(instance)
    return planner_result(method, instance, plan, time.perf_counter() - start)
