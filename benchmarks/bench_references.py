"""Benchmark of the exact references: time to a proven optimum, LP-relaxation gap, nodes.

A script, not a test. The fixed suite (seed 0 each):

- ``small-T12``: the ``small`` preset, 5 x 5 cells, no-fly (3, 3), U = 2, 4 clusters,
  A_max = 6, T = 12 (goal: proven optimal in at most 10 s);
- ``small-T20``: the same at T = 20;
- ``7x7-U3``: 7 x 7 cells, no-fly (4, 4), U = 3, 150 devices (6 clusters), A_max = 6, T = 12;
- ``tiny-dp``: the ``tiny`` preset at U = 2, 3 clusters, T = 5, where the DP oracle runs too.

Columns: model variables (integer), rows, the LP relaxation's bound, the optimum, the LP gap
``(optimum - LP) / optimum``, seconds to the proven optimum (model build included), the
branch-and-bound nodes, and the status. ``--warm`` also solves each case warm-started from
the greedy planner's plan. Usage::

    python benchmarks/bench_references.py [--cases small-T12 ...] [--warm] [--time-limit 120]

``--certify U [U ...]`` prints, instead, the certified references at the paper's scale (the
``paper`` preset at U UAVs, seed 0): every plan and bound that ``aoi-opt certify`` computes
within ``--certify-time`` seconds (default 600), with its value and seconds, then the best
plan, the best bound and the certified gap ``(plan - bound) / plan``::

    python benchmarks/bench_references.py --certify 3 10 [--certify-time 600]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

from aoi_opt import Scenario, make_instance
from aoi_opt.dp import solve_dp
from aoi_opt.milp import solve_lp_relaxation, solve_milp

CASES = {
    "small-T12": Scenario.preset("small"),
    "small-T20": Scenario.preset("small", horizon=20),
    "7x7-U3": Scenario.preset(
        "small", grid_x=7, grid_y=7, uavs=3, devices=150, no_fly=[[4, 4]], horizon=12
    ),
    "tiny-dp": Scenario.preset("tiny", uavs=2, devices=75, horizon=5),
}


def greedy_plan(instance):
    """The greedy planner's plan, or None where it is not installed."""
    from aoi_opt.registry import make_policy, policy_names

    if "greedy" not in policy_names():
        return None
    return make_policy("greedy", instance).plan(instance)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--time-limit", type=float, default=300.0, help="seconds per MILP")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--backend", default="highs", choices=["highs", "cvxpy"])
    parser.add_argument("--warm", action="store_true", help="also warm-start from greedy")
    parser.add_argument("--no-paper", action="store_true", help="skip the paper-scale table")
    parser.add_argument(
        "--certify", type=int, nargs="+", metavar="U", help="certify the paper preset at U UAVs"
    )
    parser.add_argument("--certify-time", type=float, default=600.0, metavar="S")
    args = parser.parse_args(argv)
    if args.certify:
        certify_table(args.certify, args.certify_time, args.threads)
        return

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores,"
        f" load average {load:.2f}, backend {args.backend}, threads {args.threads}"
    )
    head = (
        f"{'case':<16} {'vars (int)':>12} {'rows':>6} {'LP bound':>10} {'optimum':>10}"
        f" {'LP gap':>7} {'time s':>7} {'nodes':>6}  status"
    )
    print(head)
    print("-" * len(head))
    optima = {}
    for name in args.cases:
        inst = make_instance(CASES[name], seed=0)
        lp = solve_lp_relaxation(inst)
        runs = [("", None)]
        if args.warm:
            plan = greedy_plan(inst)
            if plan is not None:
                runs.append((" +warm", plan))
        for tag, warm in runs:
            res = solve_milp(
                inst,
                time_limit=args.time_limit,
                threads=args.threads,
                backend=args.backend,
                warm_start=warm,
            )
            opt = res.objective
            lp_gap = (opt - lp.bound) / opt if opt else float("nan")
            print(
                f"{name + tag:<16} {res.extra['variables']:>6} ({res.extra['integer_variables']:>4})"
                f" {res.extra['rows']:>6} {lp.bound:>10.6f} {opt if opt is not None else float('nan'):>10.6f}"
                f" {100 * lp_gap:>6.2f}% {res.solve_time_s:>7.2f} {res.nodes:>6}  {res.status}"
                + (
                    f" (gap {res.gap:.2e})"
                    if res.status != "optimal" and res.gap is not None
                    else ""
                )
                + (f" warm {res.extra['warm_start_objective']:.4f}" if warm is not None else ""),
                flush=True,
            )
        optima[name] = (inst, res.objective if res.status == "optimal" else None)
        if name == "tiny-dp":
            t0 = time.perf_counter()
            dp = solve_dp(inst)
            print(
                f"{'  dp':<16} {'':>12} {'':>6} {'':>10} {dp.objective:>10.6f} {'':>7}"
                f" {time.perf_counter() - t0:>7.2f} {dp.nodes:>6}  {dp.status} (states)"
                f" |MILP - DP| = {abs(dp.objective - res.objective):.1e}"
            )

    gap_table(optima)
    if not args.no_paper:
        paper_table()


GAP_METHODS = ("bound", "lp", "greedy", "graph", "mpc", "round-robin", "random-walk")


def _value(inst, method: str, mpc_options: dict | None = None) -> float:
    """P1 of a planner or policy, or the value of a bound, on ``inst``."""
    from aoi_opt.policy import evaluate_policy
    from aoi_opt.registry import make_policy
    from baselines.solve import solve

    if method in ("round-robin", "random-walk"):
        episodes = 200 if method == "random-walk" else 1
        return evaluate_policy(make_policy(method, inst), inst, episodes, seed=0).objective
    if method == "mpc" and mpc_options:
        from aoi_opt.plan import evaluate_plan
        from aoi_opt.policy import rollout_plan
        from baselines.mpc import RecedingHorizon

        plan = rollout_plan(RecedingHorizon(inst, **mpc_options), inst)
        return evaluate_plan(inst, plan).objective
    res = solve(inst, method)
    return res.bound if method in ("bound", "lp") else res.objective


def gap_table(optima: dict) -> None:
    """Each planner's and bound's gap to the proven optimum, per case."""
    print()
    head = f"{'case':<12} {'optimum':>9}" + "".join(f" {m:>12}" for m in GAP_METHODS)
    print("gap to the proven optimum, (value - optimum) / optimum")
    print(head)
    print("-" * len(head))
    for name, (inst, opt) in optima.items():
        if opt is None:
            print(f"{name:<12} {'(not proven)':>9}")
            continue
        cells = "".join(f" {100 * (_value(inst, m) - opt) / opt:>+11.2f}%" for m in GAP_METHODS)
        print(f"{name:<12} {opt:>9.5f}{cells}", flush=True)


def paper_table() -> None:
    """Planners at paper scale (U = 10, D = 300, T = 60) beside the scheduling bound."""
    inst = make_instance(Scenario.preset("paper"), seed=0)
    print()
    print("paper scenario (seed 0): P1 objective, and its excess over the scheduling bound")
    bound = _value(inst, "bound")
    print(f"{'scheduling bound':<18} {bound:>9.5f}")
    mpc = {"window": 4, "replan_every": 2, "time_limit": 10.0}
    for method in ("greedy", "graph", "mpc", "round-robin", "random-walk"):
        t0 = time.perf_counter()
        value = _value(inst, method, mpc if method == "mpc" else None)
        print(
            f"{method:<18} {value:>9.5f}  {100 * (value - bound) / bound:>+7.2f}%"
            f"  ({time.perf_counter() - t0:.1f} s)",
            flush=True,
        )


def certify_table(uavs: list[int], seconds: float, threads: int) -> None:
    """Certified references at paper scale: each step's plan or bound, then the certificate."""
    from aoi_opt.certify import certify

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"# certify, paper preset, seed 0, budget {seconds:.0f} s, HiGHS threads {threads},"
        f" {os.cpu_count()} cores, load average {load:.2f} (shared machine)"
    )
    print(f"{'U':>3} {'method':<30} {'plan':>9} {'bound':>9} {'time s':>7}")
    for u in uavs:
        inst = make_instance(Scenario.preset("paper", uavs=u), seed=0)
        res = certify(inst, time_limit=seconds, threads=threads)
        for step in res.extra["steps"]:
            plan = f"{step['objective']:.5f}" if "objective" in step else ""
            bound = f"{step['bound']:.5f}" if "bound" in step else ""
            print(f"{u:>3} {step['method']:<30} {plan:>9} {bound:>9} {step['seconds']:>7.1f}")
        print(
            f"{u:>3} {'certificate':<30} {res.objective:>9.5f} {res.bound:>9.5f}"
            f" {res.solve_time_s:>7.1f}  gap {100 * res.gap:.2f}%"
            f" (plan: {res.extra['plan_method']}; bound: {res.extra['bound_method']})",
            flush=True,
        )


if __name__ == "__main__":
    main()
