"""A training run's metrics and folder: ``metrics.csv`` rows, ``config.json``, the progress bar.

:class:`TrainerMetrics` is a part of :class:`rl.trainer.Trainer` (its attributes are the
trainer's), kept apart from the training loop.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from aoi_opt.io import atomic_write_bytes, write_json_atomic

from .config import TrainConfig

__all__ = ["METRIC_FIELDS", "TrainerMetrics", "read_metrics"]

#: Columns of ``metrics.csv``.
METRIC_FIELDS = (
    "episodes",
    "frames",
    "updates",
    "epsilon",
    "wall_s",
    "cpu_s",
    "frames_per_s",
    "train_average_aoi",
    "train_objective",
    "loss",
    "q_mean",
    "eval_objective",
    "eval_objective_ci95",
    "eval_average_aoi",
    "eval_power_term",
)


class TrainerMetrics:
    """Metric rows, the run folder's files and the progress display of a trainer."""

    def _row(self, stats: dict, wall: float, cpu: float, fps: float) -> dict:
        """One ``metrics.csv`` row; ``wall`` and ``cpu``: :meth:`elapsed`."""
        row = dict.fromkeys(METRIC_FIELDS, "")
        row.update(
            episodes=self.episodes_done,
            frames=self.frames,
            updates=self.learner.updates,
            epsilon=round(self.epsilon(), 6),
            wall_s=round(wall, 3),
            cpu_s=round(cpu, 3),
            frames_per_s=round(fps, 1),
            train_average_aoi=stats["average_aoi"],
            train_objective=stats["objective"],
            loss=stats["loss"],
            q_mean=stats["q"],
        )
        return row

    def _postfix(self, fps: float) -> str:
        recent = [a for run in self.runs for a in run.recent_aoi]
        aoi = float(np.mean(recent)) if recent else math.nan
        losses = [run.last_stats["loss"] for run in self.runs]
        seeds = f", {len(self.runs)} seeds" if len(self.runs) > 1 else ""
        return f"{fps:,.0f} frames/s{seeds}, avg AoI {aoi:.3f}, eps {self.epsilon():.3f}, loss {float(np.mean(losses)):.3g}"

    def _bar(self):
        from tqdm.auto import tqdm

        return tqdm(
            total=self.config.episodes,
            initial=self.episodes_done,
            desc=f"train {self.config.scheme}",
            unit="episode",
        )

    def _prepare_folder(self, run) -> None:
        """Write config.json, drop metric rows past the checkpoint, clear stale temp files."""
        out_dir = run.out_dir
        out_dir.mkdir(parents=True, exist_ok=True)
        for stale in out_dir.glob(".*.tmp"):  # left by a process killed while writing
            stale.unlink(missing_ok=True)
        self._write_config(out_dir, run.config)
        self._truncate_metrics(out_dir / "metrics.csv")

    def _write_config(self, out_dir: Path, config: TrainConfig) -> None:
        write_json_atomic(
            out_dir / "config.json",
            {
                "format": "aoi-opt/rl-run",
                "version": 1,
                "scheme": config.scheme,
                "train_config": config.to_dict(),
                "dqn_config": self.dqn.to_dict(),
                "instance_digest": self.instance.digest,
                "instance_seed": self.instance.seed,
                "scenario": self.instance.scenario.to_dict(),
            },
        )

    @staticmethod
    def _append_metrics(path: Path, row: dict) -> None:
        # The header is METRIC_FIELDS: _prepare_folder rewrote any file found, older ones too.
        new = not path.exists()
        with path.open("a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=METRIC_FIELDS)
            if new:
                writer.writeheader()
            writer.writerow(row)

    def _truncate_metrics(self, path: Path) -> None:
        """Drop rows beyond the current episode count (left by a run that outlived its
        checkpoint), rewriting the file atomically with the current columns (a column an
        older version did not write stays empty in its rows)."""
        if not path.exists():
            return
        with path.open(newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if _row_episodes(r) <= self.episodes_done]
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=METRIC_FIELDS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
        atomic_write_bytes(path, text.getvalue().encode())


def _row_episodes(row: dict) -> int:
    try:
        return int(row["episodes"])
    except (KeyError, TypeError, ValueError):
        return -1  # a torn or foreign line: dropped


def read_metrics(path: Path) -> list[dict]:
    """The rows of a run's ``metrics.csv``, numbers as floats (empty cells stay "")."""
    with Path(path).open(newline="") as fh:
        return [{k: (float(v) if v else "") for k, v in r.items()} for r in csv.DictReader(fh)]
