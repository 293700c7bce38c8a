"""Where a training run's TD loss took off: one line per run from its ``metrics.csv``.

A DQN run that diverges shows it in two columns of ``metrics.csv`` (:data:`rl.train_metrics.
METRIC_FIELDS`): the TD loss, after falling for most of the run, grows by orders of magnitude,
and the training average AoI rises with it. :func:`summarise` reads one run and reports the
lowest training average AoI, the loss's lowest value after the first quarter of the run
(before it the loss still falls from its start), the first row past that minimum where the
loss is more than ``factor`` times it (the onset; None if the loss never got there), the
training average over the last rows, and the greedy evaluations.

    python -m studies.divergence RUN_DIR_OR_METRICS_CSV [...]
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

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

    def line(self) -> str:
        onset = "none" if self.onset_at is None else str(self.onset_at)
        evals = " ".join(f"{e}:{a:.3f}" for e, a in self.evaluations) or "none"
        return (
            f"{self.name}: {self.episodes} episodes; training average AoI lowest "
            f"{self.min_train_aoi:.3f} at {self.min_train_aoi_at}, last {self.last_train_aoi:.3f}; "
            f"TD loss lowest {self.min_loss:.4f} at {self.min_loss_at}, last {self.last_loss:.4f}, "
            f"onset (> {ONSET_FACTOR:g}x lowest) {onset}; greedy AoI {evals}"
        )


def summarise(path: str | Path, factor: float = ONSET_FACTOR) -> RunSummary:
    """The summary of the run in ``path`` (a run folder or its ``metrics.csv``)."""
    path = Path(path)
    csv_path = path / "metrics.csv" if path.is_dir() else path
    every_row = read_metrics(csv_path)
    rows = [r for r in every_row if r["train_average_aoi"] != ""]
    if not rows:
        raise ValueError(f"{csv_path}: no training rows")
    name = csv_path.parent.name if csv_path.name == "metrics.csv" else csv_path.stem
    low = min(rows, key=lambda r: r["train_average_aoi"])
    settled = rows[len(rows) // 4 :]
    floor = min(settled, key=lambda r: r["loss"])
    after = [r for r in settled if r["episodes"] > floor["episodes"]]
    onset = next((r for r in after if r["loss"] > factor * floor["loss"]), None)
    last = rows[-LAST_ROWS:]
    evals = tuple(
        (int(r["episodes"]), r["eval_average_aoi"])
        for r in every_row
        if r["eval_average_aoi"] != ""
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
    )


def main(argv: list[str] | None = None) -> int:
    """Print one line per run given on the command line; exit 2 on a missing or empty file."""
    paths = list(sys.argv[1:] if argv is None else argv)
    if not paths:
        print("usage: python -m studies.divergence RUN_DIR_OR_METRICS_CSV [...]", file=sys.stderr)
        return 2
    for p in paths:
        try:
            print(summarise(p).line())
        except (OSError, ValueError, KeyError) as exc:
            print(f"error: {p}: {exc}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
