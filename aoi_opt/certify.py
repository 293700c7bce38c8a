"""Certified references: within a time budget, the best plan found and the best bound proven.

The certificate of an instance is a pair: a legal plan, replayed in the simulator, and a
proven lower bound on the optimum of P1. The optimum lies between them, so every policy's
distance to optimal is bounded by ``(objective - bound) / objective`` (the certified gap).

Steps, each within its share of the budget (``time_limit``):

1. **Start plan**: the plan given, else the ``greedy`` planner's (through the policy
   registry, since :mod:`aoi_opt` never imports the planners), else round robin while
   hovering (always legal).
2. **Bounds that take seconds**: the scheduling bound (:mod:`aoi_opt.bounds`) and the
   trajectory Lagrangian (:mod:`aoi_opt.lagrangian`), aimed at the start plan's objective.
3. **Partition plans** (:mod:`aoi_opt.partition_dp`): each UAV plans a group of clusters
   exactly by DP, the groups improved by local search, for ``partition_share`` of the
   budget; then the **neighbourhood search** (:mod:`aoi_opt.lns`): sliding windows of
   ``lns_window`` frames re-solved exactly from the best plan so far, for ``plan_share`` of
   the budget (it stops early at a local optimum).
4. **Full MILP** (:mod:`aoi_opt.milp`), only where its estimated size is at most
   ``max_variables``: warm-started from the best plan, for the rest of the budget; it proves
   small instances optimal.
5. **Window decomposition bound**: exact MILPs on windows of frames priced by the
   Lagrangian's cost-to-go, for what is left: with one price for every inner cut
   (:mod:`aoi_opt.stationary_bound`, three MILPs, the default ``window_prices="stationary"``)
   or with each cut's own prices (:mod:`aoi_opt.window_bound`, one MILP per window,
   ``window_prices="per-cut"``). Window lengths are tried in the order of ``bound_windows``,
   each with all the time left, moving on to the next only while every MILP of the last
   one was solved to optimality (longer windows are stronger and harder); the best bound
   of those run is kept.

Every plan reported is replayed in the simulator (its objective is the replay); every bound
is one of the proven bounds above; the gap is computed from these two numbers only.
Stopping with Ctrl-C keeps what was proven and found so far (``extra["interrupted"]``).
"""

from __future__ import annotations

import time

import numpy as np

from .bounds import scheduling_bound
from .errors import AoiOptError
from .geometry import HOVER
from .instance import Instance
from .lagrangian import trajectory_bound
from .lns import improve_plan
from .milp import MAX_VARIABLES, estimate_size, solve_milp
from .partition_dp import partition_search
from .plan import Plan, evaluate_plan
from .references import FEASIBLE, OPTIMAL, TIME_LIMIT, ReferenceResult, relative_gap
from .stationary_bound import stationary_window_bound
from .window_bound import window_bound

__all__ = ["certify", "start_plan"]

#: A certificate whose gap is at most this counts as a proven optimum.
OPTIMAL_GAP = 1e-6


def start_plan(instance: Instance) -> tuple[Plan, str]:
    """The greedy planner's plan if it is registered, else round robin while hovering."""
    from .registry import make_policy, policy_names

    if "greedy" in policy_names():
        policy = make_policy("greedy", instance)
        if hasattr(policy, "plan"):
            return policy.plan(instance), "greedy"
    s = instance.scenario
    t = np.arange(s.horizon)[:, None]
    u = np.arange(s.uavs)[None, :]
    clusters = (t * s.uavs + u) % s.n_clusters
    return Plan(np.full((s.horizon, s.uavs), HOVER), clusters, instance.digest), "round-robin"


def certify(
    instance: Instance,
    time_limit: float = 600.0,
    plan: Plan | None = None,
    plan_share: float = 0.2,
    partition_share: float = 0.05,
    lns_window: int = 6,
    lns_window_time: float = 20.0,
    bound_windows: tuple[int, ...] = (4, 6, 8, 10, 12),
    lagrangian_iterations: int = 2000,
    window_prices: str = "stationary",
    threads: int = 1,
    max_variables: int = MAX_VARIABLES,
    progress=None,
) -> ReferenceResult:
    """Best plan and best proven bound on P1 within ``time_limit`` seconds (module docstring).

    Parameters
    ----------
    instance : Instance
    time_limit : float
        Seconds for the whole certificate, > 0 (the steps of seconds may overrun a tiny
        budget; the MILP steps keep to it).
    plan : Plan, optional
        Start plan (default: :func:`start_plan`).
    plan_share, partition_share : float
        Shares of the budget for the neighbourhood search and the partition plans, each in
        [0, 1], summing to at most 1; the window bound gets the rest.
    lns_window, lns_window_time : int, float
        Frames and seconds per neighbourhood-search window.
    bound_windows : sequence of int
        Frames per window of the decomposition bound, in the order tried (step 5).
    lagrangian_iterations : int
        Subgradient iterations of the trajectory Lagrangian.
    window_prices : str
        ``"stationary"`` or ``"per-cut"``: which window bound (step 5).
    threads : int
        HiGHS threads.
    max_variables : int
        Run the full MILP only when its estimated size is at most this.
    progress : callable, optional
        Called with one line of text after each step.

    Returns
    -------
    ReferenceResult
        ``method="certify"``; ``objective`` (replayed), ``plan``, ``bound``, ``gap``;
        ``status`` ``"optimal"`` when the gap is at most 1e-6, else ``"time_limit"`` when the
        budget ran out, else ``"feasible"`` (every step stopped on its own).
        ``extra``: ``plan_method``, ``bound_method`` (which method made each), ``steps`` (one
        row per method: ``method``, ``objective`` or ``bound``, ``seconds``), ``interrupted``.
    """
    if not time_limit > 0:
        raise AoiOptError(f"time_limit: got {time_limit}; must be > 0 seconds")
    for name, share in (("plan_share", plan_share), ("partition_share", partition_share)):
        if not 0 <= share <= 1:
            raise AoiOptError(f"{name}: got {share}; must be in [0, 1]")
    if plan_share + partition_share > 1:
        raise AoiOptError(
            f"plan_share + partition_share: got {plan_share + partition_share}; must be <= 1"
        )
    if window_prices not in ("stationary", "per-cut"):
        raise AoiOptError(f"window_prices: got {window_prices!r}; allowed: 'stationary', 'per-cut'")
    start = time.perf_counter()
    say = progress or (lambda line: None)
    steps: list[dict] = []

    def left() -> float:
        return time_limit - (time.perf_counter() - start)

    def note_plan(method, p, seconds):
        value = evaluate_plan(instance, p).objective
        steps.append({"method": method, "objective": value, "seconds": seconds})
        say(f"plan  {method:<18} {value:.6f}  ({seconds:.1f} s)")
        return value

    def note_bound(method, value, seconds):
        steps.append({"method": method, "bound": value, "seconds": seconds})
        say(f"bound {method:<18} {value:.6f}  ({seconds:.1f} s)")

    t = time.perf_counter()
    if plan is None:
        plan, plan_method = start_plan(instance)
    else:
        plan_method = plan.meta.get("method", "given")
    best_plan = plan
    best_obj = note_plan(plan_method, plan, time.perf_counter() - t)
    best_bound, bound_method = -np.inf, None
    interrupted = False
    try:
        sched = scheduling_bound(instance)
        note_bound("scheduling-bound", sched.bound, sched.solve_time_s)
        best_bound, bound_method = sched.bound, "scheduling-bound"
        lag = trajectory_bound(
            instance,
            iterations=lagrangian_iterations,
            target=best_obj,
            time_limit=max(left() * 0.05, 1.0),
        )
        note_bound("trajectory-bound", lag.bound, lag.solve_time_s)
        if lag.bound > best_bound:
            best_bound, bound_method = lag.bound, "trajectory-bound"
        mu = np.asarray(lag.extra["multipliers"])

        shares = left()
        budget = shares * partition_share
        if budget > 1:
            res = partition_search(instance, best_plan, time_limit=budget)
            value = note_plan("partition-dp", res.plan, res.solve_time_s)
            if value < best_obj:
                best_plan, best_obj, plan_method = res.plan, value, "partition-dp"
        budget = min(shares * plan_share, left() - shares * (1 - plan_share - partition_share))
        if budget > 1:
            res = improve_plan(
                instance,
                best_plan,
                window=lns_window,
                time_limit=budget,
                window_time=lns_window_time,
                threads=threads,
            )
            value = note_plan("lns", res.plan, res.solve_time_s)
            if value < best_obj:
                best_plan, best_obj, plan_method = res.plan, value, f"lns from {plan_method}"
        if estimate_size(instance) <= max_variables and left() > 1:
            res = solve_milp(
                instance,
                time_limit=left(),
                threads=threads,
                warm_start=best_plan,
                max_variables=max_variables,
            )
            if res.plan is not None:
                value = note_plan("milp", res.plan, res.solve_time_s)
                if value < best_obj:
                    best_plan, best_obj, plan_method = res.plan, value, "milp"
            if res.bound is not None:
                note_bound("milp", res.bound, res.solve_time_s)
                if res.bound > best_bound:
                    best_bound, bound_method = res.bound, "milp"
        run = stationary_window_bound if window_prices == "stationary" else window_bound
        for window in bound_windows:
            if left() <= 1 or relative_gap(best_obj, best_bound) <= OPTIMAL_GAP:
                break
            res = run(
                instance,
                window=window,
                multipliers=mu,
                time_limit=left(),
                threads=threads,
            )
            note_bound(f"{res.method} L={window}", res.bound, res.solve_time_s)
            if res.bound > best_bound:
                best_bound, bound_method = res.bound, f"{res.method} L={window}"
            if any(row["status"] != "kOptimal" for row in res.extra["windows"]):
                break  # a longer window would be harder still
    except KeyboardInterrupt:
        interrupted = True
        say("interrupted: reporting the best plan and bound so far")
    best_bound = min(best_bound, best_obj)  # a bound above a replayed plan is solver noise
    gap = relative_gap(best_obj, best_bound)
    if gap is not None and gap <= OPTIMAL_GAP:
        status = OPTIMAL
    elif interrupted or left() <= 0.05 * time_limit:
        status = TIME_LIMIT
    else:
        status = FEASIBLE
    meta = dict(best_plan.meta)
    meta.update(method=plan_method, objective=best_obj, bound=best_bound)
    final = Plan(best_plan.moves, best_plan.clusters, instance.digest, meta)
    return ReferenceResult(
        method="certify",
        status=status,
        objective=best_obj,
        bound=float(best_bound),
        gap=gap,
        plan=final,
        solve_time_s=time.perf_counter() - start,
        nodes=None,
        extra={
            "plan_method": plan_method,
            "bound_method": bound_method,
            "steps": steps,
            "interrupted": interrupted,
            "time_limit": float(time_limit),
        },
    )
