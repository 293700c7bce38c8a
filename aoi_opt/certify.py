"""Certified references: within a time budget, the best plan found and the best bound proven.

The certificate of an instance is a pair: a legal plan, replayed in the simulator, and a
proven lower bound on the optimum of P1. The optimum lies between them, so every policy's
distance to optimal is bounded by ``(objective - bound) / objective`` (the certified gap).

Steps, each within its share of the budget (``time_limit``):

1. **Start plan**: the plan given, else the ``greedy`` planner's (through the policy
   registry, since :mod:`aoi_opt` never imports the planners), else round robin while
   hovering (always legal).
2. **Bounds that take seconds**: the scheduling bound (:mod:`aoi_opt.bounds`) and the
   trajectory Lagrangian (:mod:`aoi_opt.lagrangian`), aimed at the start plan's objective
   (and again after step 3, aimed at the best plan's, for the prices of step 5).
3. **Partition plans** (:mod:`aoi_opt.partition_dp`): each UAV plans a group of clusters
   exactly by DP, the groups improved by local search, for ``partition_share`` of the
   budget; then the **neighbourhood search** (:mod:`aoi_opt.lns`): sliding windows of
   ``lns_window`` frames re-solved exactly from the best plan so far, for ``plan_share`` of
   the budget (it stops early at a local optimum).
4. **Full MILP** (:mod:`aoi_opt.milp`), only where its estimated size is at most
   ``max_variables``: warm-started from the best plan, for the rest of the budget; it proves
   small instances optimal.
5. **Window decomposition bound**: exact MILPs on windows of frames priced by the
   Lagrangian's cost-to-go (written by service sequences, :mod:`aoi_opt.sequence_window`,
   where ``C^L`` columns fit, else compactly), for what is left: with one price for every inner cut
   (:mod:`aoi_opt.stationary_bound`, three MILPs, the default ``window_prices="stationary"``)
   or with each cut's own prices (:mod:`aoi_opt.window_bound`, one MILP per window,
   ``window_prices="per-cut"``). Window lengths are tried in the order of ``bound_windows``,
   each with all the time left, moving on to the next only while every MILP of the last
   one was solved to optimality (longer windows are stronger and harder); the best bound
   of those run is kept. Where the windows are written by service sequences they are
   also priced at the frames of :data:`PRICE_SHARES`, each a valid bound.

Every plan reported is replayed in the simulator (its objective is the replay); every bound
is one of the proven bounds above; the gap is computed from these two numbers only.
Stopping with Ctrl-C keeps what was proven and found so far (``extra["interrupted"]``).
"""

from __future__ import annotations

import time

import numpy as np

from .bounds import scheduling_bound
from .errors import AoiOptError
from .instance import Instance
from .lagrangian import trajectory_bound
from .lns import improve_plan
from .milp import MAX_VARIABLES, estimate_size, solve_milp
from .partition_dp import partition_search
from .plan import Plan, evaluate_plan
from .references import FEASIBLE, OPTIMAL, TIME_LIMIT, ReferenceResult, relative_gap
from .sequence_window import MAX_COLUMNS
from .start import start_plan
from .stationary_bound import stationary_window_bound
from .window_bound import window_bound

__all__ = ["certify", "start_plan"]

#: A certificate whose gap is at most this counts as a proven optimum.
OPTIMAL_GAP = 1e-6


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
    _check_options(time_limit, plan_share, partition_share, window_prices)
    cert = _Certificate(instance, time_limit, progress)
    t = time.perf_counter()
    plan, plan_method = (
        start_plan(instance) if plan is None else (plan, plan.meta.get("method", "given"))
    )
    cert.note_plan(plan_method, plan, time.perf_counter() - t, first=True)
    try:
        mu = _lagrangian_steps(cert, lagrangian_iterations)
        _plan_steps(cert, plan_share, partition_share, lns_window, lns_window_time, threads)
        mu = _reprice(cert, mu, lagrangian_iterations)
        if estimate_size(instance) <= max_variables and cert.left() > 1:
            _milp_step(cert, threads, max_variables)
        _window_steps(cert, mu, bound_windows, window_prices, threads)
    except KeyboardInterrupt:
        cert.interrupted = True
        cert.say("interrupted: reporting the best plan and bound so far")
    return cert.result()


def _check_options(time_limit, plan_share, partition_share, window_prices) -> None:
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
    return _trajectory_prices(cert, iterations)


def _trajectory_prices(cert: _Certificate, iterations: int) -> np.ndarray:
    """The trajectory Lagrangian aimed at the best plan's objective, noted as a bound; returns
    its multipliers (the prices of the window bounds)."""
    lag = trajectory_bound(
        cert.instance,
        iterations=iterations,
        target=cert.objective,
        time_limit=max(cert.left() * 0.05, 1.0),
    )
    cert.note_bound("trajectory-bound", lag.bound, lag.solve_time_s)
    return np.asarray(lag.extra["multipliers"])


def _reprice(cert: _Certificate, mu: np.ndarray, iterations: int) -> np.ndarray:
    """The trajectory Lagrangian again, aimed at the best plan's objective when the plan steps
    improved on the start plan: its multipliers price the window bound (aimed at a closer
    target they price it better: at U = 3 on the paper instance 2.698 instead of 2.695 with
    4-frame windows, shared machine). Any multipliers give a valid window bound; returns the
    new ones (``mu`` unchanged where the plans did not improve or no time is left)."""
    first = cert.steps[0]["objective"]
    if not cert.objective < first - 1e-9 or cert.left() <= 2:
        return mu
    return _trajectory_prices(cert, iterations)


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


def _plan_steps(cert, plan_share, partition_share, lns_window, lns_window_time, threads) -> None:
    """Partition plans for ``partition_share`` of the time left, then the neighbourhood
    search from the best plan so far for ``plan_share`` of it (never eating into the share
    the window bound keeps)."""
    shares = cert.left()
    budget = shares * partition_share
    if budget > 1:
        res = partition_search(cert.instance, cert.plan, time_limit=budget)
        cert.note_plan("partition-dp", res.plan, res.solve_time_s)
    budget = min(shares * plan_share, cert.left() - shares * (1 - plan_share - partition_share))
    if budget > 1:
        res = improve_plan(
            cert.instance,
            cert.plan,
            window=lns_window,
            time_limit=budget,
            window_time=lns_window_time,
            threads=threads,
        )
        cert.note_plan(f"lns from {cert.plan_method}", res.plan, res.solve_time_s, "lns")


#: Frames (as shares of T) whose cost-to-go also prices the sequence-formulated windows,
#: after the middle cut: each is a valid bound, the best is kept (at U = 3 on the paper
#: instance a quarter of T gave 2.6989, the middle 2.6981, with 4-frame windows).
PRICE_SHARES = (0.25, 0.75)


def _window_steps(cert, mu, bound_windows, window_prices, threads) -> None:
    """The window bound at each length in turn, while the last one's MILPs all solved; where
    the windows are written by sequences (fast), also priced at the frames of
    :data:`PRICE_SHARES`."""
    run = stationary_window_bound if window_prices == "stationary" else window_bound
    T = cert.instance.scenario.horizon
    for window in bound_windows:
        # the sequence windows solve in minutes: to 1e-6, not 1e-4 (worth 2e-4 at U = 3)
        tight = cert.instance.scenario.n_clusters**window <= MAX_COLUMNS
        frames = [None]
        if tight and window_prices == "stationary":
            frames += [min(window * round(T * f / window), T - 1) for f in PRICE_SHARES]
        for at in frames:
            if cert.left() <= 1 or relative_gap(cert.objective, cert.bound) <= OPTIMAL_GAP:
                return
            kw = {} if at is None else {"at": at}
            res = run(
                cert.instance,
                window=window,
                multipliers=mu,
                time_limit=cert.left(),
                threads=threads,
                rel_gap=1e-6 if tight else 1e-4,
                **kw,
            )
            tag = "" if at is None else f" at={at}"
            cert.note_bound(f"{res.method} L={window}{tag}", res.bound, res.solve_time_s)
            if any(row["status"] != "kOptimal" for row in res.extra["windows"]):
                return  # a longer window (or the next prices) would be no easier
