"""``aoi-opt solve INSTANCE --method ...`` (exact optima, lower bounds and planners on P1) and
``aoi-opt certify INSTANCE`` (the best plan and the best proven bound within a budget)."""

from __future__ import annotations

import argparse
import math
import sys

from aoi_opt.cli import Command, check_not_an_input, output_path, positive_int, print_json
from aoi_opt.errors import AoiOptError
from aoi_opt.instance import Instance
from aoi_opt.milp import MAX_VARIABLES
from aoi_opt.results import fmt, make_record

from .solve import METHODS, solve

__all__ = ["SOLVE", "CERTIFY"]


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _gap(text: str) -> float:
    value = _positive_float(text) if text not in ("0", "0.0") else 0.0
    if value >= 1:
        raise argparse.ArgumentTypeError(f"a relative gap in [0, 1), got {text!r}")
    return value


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("instance", help="instance file (aoi-opt instance --out FILE)")
    p.add_argument("--method", choices=METHODS, required=True, help="reference or planner")
    p.add_argument(
        "--time-limit", type=_positive_float, metavar="S", help="seconds (milp, lp, mpc per window)"
    )
    p.add_argument(
        "--gap", type=_gap, metavar="G", help="relative optimality gap (milp default 1e-9)"
    )
    p.add_argument("--threads", type=positive_int, default=1, help="HiGHS threads (default 1)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument(
        "--plan-out",
        metavar="FILE",
        type=output_path,
        help="write the plan found (if any) as a plan file",
    )
    p.add_argument(
        "--max-variables",
        type=positive_int,
        metavar="N",
        help=f"milp: refuse models above N estimated variables (default {MAX_VARIABLES})",
    )


def _save_plan(instance: Instance, result, path: str) -> None:
    """Write ``result.plan`` with its provenance, as ``solve --plan-out`` does."""
    plan = result.plan
    meta = {
        **plan.meta,
        "method": result.method,
        "status": result.status,
        "objective": result.objective,
        "bound": result.bound,
    }
    type(plan)(plan.moves, plan.clusters, instance.digest, meta).save(path)


def _fmt(x) -> str:
    return fmt(x)


def _run(args: argparse.Namespace) -> int:
    if args.plan_out:
        check_not_an_input(args.plan_out, "--plan-out", args.instance)
    instance = Instance.load(args.instance)
    if args.plan_out and args.method in ("lp", "bound"):
        raise AoiOptError(f"--plan-out: method {args.method} proves a bound and has no plan")
    if args.max_variables is not None and args.method != "milp":
        raise AoiOptError("--max-variables: only --method milp has a variable cap")
    result = solve(
        instance,
        args.method,
        args.time_limit,
        args.gap,
        args.threads,
        max_variables=args.max_variables or MAX_VARIABLES,
    )
    if args.plan_out and result.plan is not None:
        _save_plan(instance, result, args.plan_out)
    if args.json:
        print_json(make_record("solve", **result.to_dict(), instance_digest=instance.digest))
    else:
        rows = [
            ("method", result.method),
            ("status", result.status),
            ("objective", _fmt(result.objective)),
            ("bound", _fmt(result.bound)),
            ("gap", "-" if result.gap is None else f"{100 * result.gap:.4g}%"),
            ("nodes", "-" if result.nodes is None else str(result.nodes)),
            ("time", f"{result.solve_time_s:.3f} s"),
        ]
        width = max(len(k) for k, _ in rows)
        print("\n".join(f"{k:<{width}}  {v}" for k, v in rows))
    if args.plan_out and result.plan is None:
        print(
            f"aoi-opt: no plan found ({result.status}); nothing written to {args.plan_out}",
            file=sys.stderr,
        )
        return 1
    return 0


SOLVE = Command(
    name="solve",
    help="exact optimum (milp, dp), lower bound (lp, bound) or planner (greedy, graph, mpc)",
    add_arguments=_arguments,
    run=_run,
)


# ---------------------------------------------------------------------- certify
def _certify_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("instance", help="instance file (aoi-opt instance --out FILE)")
    p.add_argument(
        "--time-limit",
        type=_positive_float,
        default=600.0,
        metavar="S",
        help="seconds for the whole certificate (default 600)",
    )
    p.add_argument("--plan-out", metavar="FILE", help="write the best plan as a plan file")
    p.add_argument("--plan-in", metavar="FILE", help="start the search from this plan file")
    p.add_argument("--threads", type=positive_int, default=1, help="HiGHS threads (default 1)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")


def _certify_run(args: argparse.Namespace) -> int:
    from aoi_opt.certify import certify
    from aoi_opt.plan import Plan

    instance = Instance.load(args.instance)
    start = Plan.load(args.plan_in) if args.plan_in else None
    say = None if args.no_progress else (lambda line: print(line, file=sys.stderr, flush=True))
    result = certify(
        instance, time_limit=args.time_limit, plan=start, threads=args.threads, progress=say
    )
    if args.plan_out:
        _save_plan(instance, result, args.plan_out)
    if args.json:
        out = make_record(
            "certify",
            **result.to_dict(),
            instance_digest=instance.digest,
            plan_method=result.extra["plan_method"],
            bound_method=result.extra["bound_method"],
        )
        print_json(out)
    else:
        rows = [
            ("status", result.status),
            ("objective", f"{_fmt(result.objective)}  ({result.extra['plan_method']})"),
            ("bound", f"{_fmt(result.bound)}  ({result.extra['bound_method']})"),
            ("gap", "-" if result.gap is None else f"{100 * result.gap:.4g}%"),
            ("time", f"{result.solve_time_s:.1f} s"),
        ]
        width = max(len(k) for k, _ in rows)
        print("\n".join(f"{k:<{width}}  {v}" for k, v in rows))
    return 0


CERTIFY = Command(
    name="certify",
    help="best plan and best proven lower bound within a time budget, and their gap",
    add_arguments=_certify_arguments,
    run=_certify_run,
)
