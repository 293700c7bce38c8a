"""Where a training run's TD loss took off: one line per run from its ``metrics.csv``, or
from a learner cell's record (its ``result.curve``).

A DQN run that diverges shows it in two columns of ``metrics.csv`` (:data:`rl.train_metrics.
METRIC_FIELDS`): the TD loss, after falling for most of the run, grows by orders of magnitude,
and the training average AoI rises with it. :func:`summarise` reads one run and reports the
lowest training average AoI, the loss's lowest value after the first quarter of the run
(before it the loss still falls from its start), the first row past that minimum where the
loss is more than ``factor`` times it (the onset; None if the loss never got there), the
training average over the last rows, and the greedy evaluations. With ``--from E`` each line
ends with the worst greedy average AoI and the best greedy P1 among the evaluations at E
training episodes or more (for example after epsilon's floor: ``--from 55000`` in a run of
100 000 episodes, whose epsilon reaches its floor at 50 000).

    python -m studies.divergence [--from EPISODES] RUN_DIR_OR_METRICS_CSV_OR_CELL_JSON [...]

A cell record's curve holds every ``len(rows) // 200``-th row, so its onset is the first kept
row past the threshold (up to that many rows later than in the full ``metrics.csv``).
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

from aoi_opt.cli import OneLineParser, nonnegative_int
from rl.train_metrics import read_metrics

__all__ = ["RunSummary", "summarise", "main"]

#: The loss's growth over its minimum taken as the onset of divergence.
ONSET_FACTOR = 3.0
#: Rows averaged for the final training average AoI (of 64 parallel episodes each, by default).
LAST_ROWS = 10


@dataclass(frozen=True)
class RunSummary:
    """One run's divergence summary; episodes are training episodes done at that row."""

    name: str
    episodes: int
    min_train_aoi: float
    min_train_aoi_at: int
    last_train_aoi: float  # mean of the last LAST_ROWS rows
    min_loss: float
    min_loss_at: int
    last_loss: float
    onset_at: int | None  # first row after min_loss_at with loss > factor * min_loss
    evaluations: tuple[tuple[int, float], ...]  # (episodes, greedy average AoI)
    evaluation_p1: tuple[tuple[int, float], ...] = ()  # (episodes, greedy P1)

    def extremes_from(self, start: int) -> tuple[tuple[int, float], tuple[int, float]] | None:
        """The worst greedy average AoI and the best greedy P1, each as (episodes, value),
        among the evaluations at ``start`` training episodes or more; None if there are none."""
        aoi = [ev for ev in self.evaluations if ev[0] >= start]
        p1 = [ev for ev in self.evaluation_p1 if ev[0] >= start]
        if not aoi or not p1:
            return None
        return max(aoi, key=lambda ev: ev[1]), min(p1, key=lambda ev: ev[1])

    def line(self, start: int | None = None) -> str:
        onset = "none" if self.onset_at is None else str(self.onset_at)
        evals = " ".join(f"{e}:{a:.3f}" for e, a in self.evaluations) or "none"
        text = (
            f"{self.name}: {self.episodes} episodes; training average AoI lowest "
            f"{self.min_train_aoi:.3f} at {self.min_train_aoi_at}, last {self.last_train_aoi:.3f}; "
            f"TD loss lowest {self.min_loss:.4f} at {self.min_loss_at}, last {self.last_loss:.4f}, "
            f"onset (> {ONSET_FACTOR:g}x lowest) {onset}; greedy AoI {evals}"
        )
        if start is None:
            return text
        extremes = self.extremes_from(start)
        if extremes is None:
            return f"{text}; from {start}: no evaluations"
        (worst_at, worst), (best_at, best) = extremes
        return (
            f"{text}; from {start}: worst greedy AoI {worst:.3f} at {worst_at}, "
            f"best greedy P1 {best:.3f} at {best_at}"
        )


def summarise(path: str | Path, factor: float = ONSET_FACTOR) -> RunSummary:
    """The summary of the run in ``path``: a run folder, its ``metrics.csv``, or a learner
    cell's record (``.json``)."""
    path = Path(path)
    if path.suffix == ".json":
        every_row, name = _record_rows(path), path.stem
    else:
        csv_path = path / "metrics.csv" if path.is_dir() else path
        every_row = read_metrics(csv_path)
        name = csv_path.parent.name if csv_path.name == "metrics.csv" else csv_path.stem
    rows = [r for r in every_row if r["train_average_aoi"] != ""]
    if not rows:
        raise ValueError("no training rows")
    low = min(rows, key=lambda r: r["train_average_aoi"])
    settled = rows[len(rows) // 4 :]
    floor = min(settled, key=lambda r: r["loss"])
    after = [r for r in settled if r["episodes"] > floor["episodes"]]
    onset = next((r for r in after if r["loss"] > factor * floor["loss"]), None)
    last = rows[-LAST_ROWS:]
    evaluated = [r for r in every_row if r["eval_average_aoi"] != ""]
    evals = tuple((int(r["episodes"]), r["eval_average_aoi"]) for r in evaluated)
    p1 = tuple(
        (int(r["episodes"]), r["eval_objective"]) for r in evaluated if r["eval_objective"] != ""
    )
    return RunSummary(
        name=name,
        episodes=int(rows[-1]["episodes"]),
        min_train_aoi=low["train_average_aoi"],
        min_train_aoi_at=int(low["episodes"]),
        last_train_aoi=sum(r["train_average_aoi"] for r in last) / len(last),
        min_loss=floor["loss"],
        min_loss_at=int(floor["episodes"]),
        last_loss=rows[-1]["loss"],
        onset_at=None if onset is None else int(onset["episodes"]),
        evaluations=evals,
        evaluation_p1=p1,
    )


def _record_rows(path: Path) -> list[dict]:
    """``metrics.csv``-like rows from a cell record's curve: its kept training rows, then one
    row per greedy evaluation (a loss of None, before the first update, reads as NaN)."""
    curve = (json.loads(path.read_text()).get("result") or {}).get("curve") or {}
    if "loss" not in curve:
        raise ValueError(
            "its curve has no loss (not a learner cell, or made before the curve kept it)"
        )
    nan_if_none = [math.nan if x is None else x for x in curve["loss"]]
    rows = [
        {
            "episodes": e,
            "train_average_aoi": a,
            "loss": loss,
            "eval_average_aoi": "",
            "eval_objective": "",
        }
        for e, a, loss in zip(
            curve["episodes"], curve["train_average_aoi"], nan_if_none, strict=True
        )
    ]
    evals = zip(
        curve.get("eval_episodes", []),
        curve.get("eval_average_aoi", []),
        curve.get("eval_objective", []),
        strict=True,
    )
    rows += [
        {"episodes": e, "train_average_aoi": "", "eval_average_aoi": a, "eval_objective": p1}
        for e, a, p1 in evals
    ]
    return rows


def main(argv: list[str] | None = None) -> int:
    """Print one line per run given on the command line; exit 2 on a missing or empty file.
    A usage error (no run, a bad ``--from``) is one line and SystemExit(2), as in every CLI
    here (:class:`aoi_opt.cli.OneLineParser`)."""
    p = OneLineParser(
        prog="python -m studies.divergence",
        tool="studies.divergence",
        description=" ".join(__doc__.split("\n\n")[0].split()),
    )
    p.add_argument(
        "runs",
        nargs="+",
        metavar="RUN_DIR_OR_METRICS_CSV_OR_CELL_JSON",
        help="a training run's folder or metrics.csv, or a learner cell's record",
    )
    p.add_argument(
        "--from",
        dest="start",
        type=nonnegative_int,
        default=None,
        metavar="EPISODES",
        help="also give the worst greedy AoI and best greedy P1 from this many episodes on",
    )
    args = p.parse_args(argv)
    for path in args.runs:
        try:
            print(summarise(path).line(args.start))
        except (OSError, ValueError, KeyError) as exc:
            print(f"error: {path}: {exc}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
