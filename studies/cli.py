"""``aoi-opt study NAME``: run one study of :mod:`studies` and write its outputs.

Entry point (group ``aoi_opt.commands`` in ``pyproject.toml``)::

    study = "studies.cli:STUDY"

Exit status: 0 when every cell finished and every sanity check held; 1 when some cell failed
or a check did not hold (the outputs are written all the same; rerun the command to retry the
failed cells); 2 on bad input; 130 on Ctrl-C (finished cells are kept: rerun to resume).
"""

from __future__ import annotations

import argparse
import sys

from aoi_opt.cli import Command, key_values, output_path, positive_int
from aoi_opt.errors import AoiOptError

from .base import STUDY_MODULES, StudyOptions, run_study
from .runner import EXECUTORS

__all__ = ["STUDY", "add_arguments", "run"]

_DESCRIPTION = """\
Run a study: a grid of independent cells (method x setting x seed), each written to
OUT/cells/ as soon as it finishes, so that a stopped sweep resumes where it stopped and a
failing cell is recorded with its error. Then write OUT/cells.csv, OUT/cells.json, the
figures (PNG and PDF) and OUT/results.md, and print the main table.

studies:
  optimality-gap    every scheme, planner and bound against the proven MILP optimum
  trajectories      UAV paths and service timelines: learned schemes beside the optimum
  fig-rate          average AoI against the rate, half and full duplex (paper Fig. Rate)
  fig-uavs          average AoI against the number of UAVs (paper Fig. Number_UAVs)
  table-complexity  time per episode, computations, signalling at U = 3 (paper Table II)
  learner-settings  DQN settings of the schemes at U = 3 and 10: learning curves, wall time

The defaults are the paper's budgets (100 000 training episodes per learner: hours);
--quick runs the whole study in minutes at reduced budgets and says so in every output.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``aoi-opt study``."""
    p.add_argument("name", metavar="NAME", help=f"study: {', '.join(STUDY_MODULES)}")
    p.add_argument("--quick", action="store_true", help="reduced budgets: minutes, not hours")
    p.add_argument("--seeds", type=positive_int, metavar="N", help="number of seeds")
    p.add_argument(
        "--episodes", type=positive_int, metavar="N", help="training episodes of every learner"
    )
    p.add_argument(
        "--budget",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set any budget field (VALUE read as JSON, else text), e.g. uavs=[2,3]",
    )
    p.add_argument(
        "--executor", default="local", metavar="|".join(EXECUTORS), help="where cells run"
    )
    p.add_argument("--address", metavar="A", help="Ray cluster address (with --executor ray)")
    p.add_argument(
        "--jobs", type=positive_int, metavar="J", help="parallel cells (default: every core)"
    )
    p.add_argument(
        "--out", metavar="DIR", type=output_path, help="output folder (default: runs/NAME)"
    )
    p.add_argument(
        "--report-only", action="store_true", help="run no cell; report on the finished ones"
    )
    p.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="PATTERN",
        help="run only the cells whose key matches (shell pattern, repeatable), e.g."
        " 'co-marl/half-R15/s1' or '*/s0'; the report covers every finished cell",
    )
    p.add_argument(
        "--keep-policies",
        action="store_true",
        help="keep each learner cell's trained networks as OUT/policies/<cell record name>.pt"
        " (for aoi-opt evaluate --checkpoint); keys and records unchanged",
    )
    p.add_argument(
        "--no-retry-failed",
        dest="retry_failed",
        action="store_false",
        help="keep failed cells' records instead of rerunning them",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar over cells (default: when stderr is a terminal)",
    )


def run(args: argparse.Namespace) -> int:
    """Run the study that ``args`` name; print its table and where the outputs are."""
    if args.name not in STUDY_MODULES:
        raise AoiOptError(f"unknown study {args.name!r}; allowed: {', '.join(STUDY_MODULES)}")
    if args.executor not in EXECUTORS:
        raise AoiOptError(f"--executor: got {args.executor!r}; allowed: {', '.join(EXECUTORS)}")
    options = StudyOptions(
        quick=args.quick,
        seeds=args.seeds,
        episodes=args.episodes,
        budget=tuple(
            (key.replace("-", "_"), value) for key, value in key_values(args.budget, "--budget")
        ),
    )
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    outcome = run_study(
        args.name,
        options,
        out_dir=args.out,
        executor=args.executor,
        jobs=args.jobs,
        address=args.address,
        progress=progress,
        retry_failed=args.retry_failed,
        report_only=args.report_only,
        keep_policies=args.keep_policies,
        only=args.only,
    )
    s = outcome.summary
    if args.quick:
        print(f"QUICK RUN (reduced budgets: {outcome.budget.describe()}); not the paper's budgets")
    print(outcome.report.table)
    print()
    print(
        f"{args.name}: {len(s.records)} cells ({s.ran} run, {s.reused} reused,"
        f" {len(s.failed)} failed) in {outcome.wall_s:.1f} s; outputs in {outcome.out_dir}/"
    )
    if s.missing:
        print(
            f"{args.name}: {s.missing} of the study's {len(s.records) + s.missing} cells have no"
            " record yet and are left out of the report (run the study without --report-only"
            " or --only to make them)"
        )
    status = 0
    if s.failed:
        print(
            f"aoi-opt: {len(s.failed)} cell(s) failed, e.g. {s.failed[0]}; see"
            f" {outcome.out_dir}/results.md (rerun to retry them)",
            file=sys.stderr,
        )
        status = 1
    for check in outcome.report.checks:
        print(f"aoi-opt: sanity check failed: {check}", file=sys.stderr)
        status = 1
    return status


STUDY = Command(
    "study",
    "run a study (paper figures and tables, optimality gap) and write its outputs",
    add_arguments,
    run,
    description=_DESCRIPTION,
)
