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
3. **Neighbourhood search** (:mod:`aoi_opt.lns`): sliding windows of ``lns_window`` frames
   re-solved exactly, for ``plan_share`` of the budget (it stops early at a local optimum).
4. **Full MILP** (:mod:`aoi_opt.milp`), only where its estimated size is at most
   ``max_variables``: warm-started from the best plan, for the rest of the budget; it proves
   small instances optimal.
5. **Window decomposition bound** (:mod:`aoi_opt.window_bound`): exact MILPs on windows
   of ``bound_window`` frames priced by the Lagrangian's multipliers, for what is left.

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
from .plan import Plan, evaluate_plan
from .references import FEASIBLE, OPTIMAL, TIME_LIMIT, ReferenceResult, relative_gap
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
    plan_share: float = 0.4,
    lns_window: int = 6,
    lns_window_time: float = 20.0,
    bound_window: int = 4,
    lagrangian_iterations: int = 2000,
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
    plan_share : float
        Share of the budget for the neighbourhood search, in [0, 1]; the window bound gets
        the rest.
    lns_window, lns_window_time : int, float
        Frames and seconds per neighbourhood-search window.
    bound_window : int
        Frames per window of the decomposition bound.
    lagrangian_iterations : int
        Subgradient iterations of the trajectory Lagrangian.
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
    _check_options(time_limit, plan_share)
    cert = _Certificate(instance, time_limit, progress)
    t = time.perf_counter()
    plan, plan_method = (
        start_plan(instance) if plan is None else (plan, plan.meta.get("method", "given"))
    )
    cert.note_plan(plan_method, plan, time.perf_counter() - t, first=True)
    try:
        mu = _lagrangian_steps(cert, lagrangian_iterations)
        budget = cert.left() * plan_share
        if budget > 1:
            res = improve_plan(
                instance,
                cert.plan,
                window=lns_window,
                time_limit=budget,
                window_time=lns_window_time,
                threads=threads,
            )
            cert.note_plan(f"lns from {cert.plan_method}", res.plan, res.solve_time_s, "lns")
        if estimate_size(instance) <= max_variables and cert.left() > 1:
            _milp_step(cert, threads, max_variables)
        if cert.left() > 1 and relative_gap(cert.objective, cert.bound) > OPTIMAL_GAP:
            res = window_bound(instance, bound_window, mu, time_limit=cert.left(), threads=threads)
            cert.note_bound("window-bound", res.bound, res.solve_time_s)
    except KeyboardInterrupt:
        cert.interrupted = True
        cert.say("interrupted: reporting the best plan and bound so far")
    return cert.result()


def _check_options(time_limit: float, plan_share: float) -> None:
    if not time_limit > 0:
        raise AoiOptError(f"time_limit: got {time_limit}; must be > 0 seconds")
    if not 0 <= plan_share <= 1:
        raise AoiOptError(f"plan_share: got {plan_share}; must be in [0, 1]")


class _Certificate:
    """The best plan and the best bound so far, the steps that made them, the time left."""

    def __init__(self, instance: Instance, time_limit: float, progress):
        self.instance = instance
        self.time_limit = time_limit
        self.start = time.perf_counter()
        self.say = progress or (lambda line: None)
        self.steps: list[dict] = []
        self.plan, self.objective, self.plan_method = None, np.inf, None
        self.bound, self.bound_method = -np.inf, None
        self.interrupted = False

    def left(self) -> float:
        return self.time_limit - (time.perf_counter() - self.start)

    def note_plan(self, method, plan, seconds, step=None, first=False) -> None:
        """Record a plan made by ``step`` (default ``method``); keep it if it is better."""
        value = evaluate_plan(self.instance, plan).objective
        step = method if step is None else step
        self.steps.append({"method": step, "objective": value, "seconds": seconds})
        self.say(f"plan  {step:<18} {value:.6f}  ({seconds:.1f} s)")
        if first or value < self.objective:
            self.plan, self.objective, self.plan_method = plan, value, method

    def note_bound(self, method, value, seconds, first=False) -> None:
        """Record a bound; keep it if it is higher."""
        self.steps.append({"method": method, "bound": value, "seconds": seconds})
        self.say(f"bound {method:<18} {value:.6f}  ({seconds:.1f} s)")
        if first or value > self.bound:
            self.bound, self.bound_method = value, method

    def result(self) -> ReferenceResult:
        """The certificate as a result (status by the gap and the time used)."""
        best_bound = min(self.bound, self.objective)  # a bound above a replayed plan is noise
        gap = relative_gap(self.objective, best_bound)
        if gap is not None and gap <= OPTIMAL_GAP:
            status = OPTIMAL
        elif self.interrupted or self.left() <= 0.05 * self.time_limit:
            status = TIME_LIMIT
        else:
            status = FEASIBLE
        meta = dict(self.plan.meta)
        meta.update(method=self.plan_method, objective=self.objective, bound=best_bound)
        final = Plan(self.plan.moves, self.plan.clusters, self.instance.digest, meta)
        return ReferenceResult.solved(
            "certify",
            status,
            final,
            self.objective,
            float(best_bound),
            time.perf_counter() - self.start,
            plan_method=self.plan_method,
            bound_method=self.bound_method,
            steps=self.steps,
            interrupted=self.interrupted,
            time_limit=float(self.time_limit),
        )


def _lagrangian_steps(cert: _Certificate, iterations: int) -> np.ndarray:
    """The scheduling bound, then the trajectory Lagrangian; returns its multipliers."""
    sched = scheduling_bound(cert.instance)
    cert.note_bound("scheduling-bound", sched.bound, sched.solve_time_s, first=True)
    lag = trajectory_bound(
        cert.instance,
        iterations=iterations,
        target=cert.objective,
        time_limit=max(cert.left() * 0.05, 1.0),
    )
    cert.note_bound("trajectory-bound", lag.bound, lag.solve_time_s)
    return np.asarray(lag.extra["multipliers"])


def _milp_step(cert: _Certificate, threads: int, max_variables: int) -> None:
    """The full MILP, warm-started from the best plan, for the time left."""
    res = solve_milp(
        cert.instance,
        time_limit=cert.left(),
        threads=threads,
        warm_start=cert.plan,
        max_variables=max_variables,
    )
    if res.plan is not None:
        cert.note_plan("milp", res.plan, res.solve_time_s)
    if res.bound is not None:
        cert.note_bound("milp", res.bound, res.solve_time_s)
