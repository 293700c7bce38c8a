"""Replay a training run from one of its checkpoints with some learner settings changed, and
print what each batch of episodes did: a cheap test bench for what happens later in a run.

A run of 100 000 episodes takes hours; a collapse that comes 1 500 episodes after a
checkpoint can be watched again, under another step size or loss, in minutes. The replay
resumes the checkpoint exactly (:meth:`rl.trainer.Trainer.resume`: with no change, its rows
equal the run's own ``metrics.csv`` rows), changes the settings given with ``--set``
(:meth:`rl.trainer.Trainer.change_settings`: the schedules, loss, targets, steps per frame,
reward centering), then plays ``--batches`` batches of parallel episodes, learning as the run
would. Nothing is written into the run's folder.

    python -m studies.checkpoint_replay CHECKPOINT --batches N [--set lr=1e-5 ...]
        [--greedy-every K] [--csv OUT.csv]

``--set`` is repeatable: each item ``KEY=VALUE`` (VALUE read as JSON, else text, as the other
commands' ``KEY=VALUE`` options) or a JSON object of several settings; later items win.

Each line: training episodes done after the batch, epsilon and the step size it was played
at, the batch's training average AoI (epsilon-greedy), the last TD loss and mean Q of the
batch (scaled, centred reward units), the reward centre (mean over the learners), and every
K-th batch the greedy evaluation's average AoI and P1 (the run's own evaluation episodes).
``--csv`` keeps the same rows, rewritten atomically after every batch.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import torch

from aoi_opt.cli import OneLineParser, key_values, nonnegative_int, output_path, positive_int
from aoi_opt.errors import AoiOptError
from aoi_opt.io import write_csv_atomic
from rl.trainer import Trainer

__all__ = ["FIELDS", "replay", "main"]

#: The columns of each row (one row per seed per batch).
FIELDS = (
    "seed",
    "episodes",
    "epsilon",
    "step_size",
    "train_average_aoi",
    "loss",
    "q_mean",
    "reward_centre",
    "greedy_average_aoi",
    "greedy_objective",
)


def replay(
    trainer: Trainer,
    batches: int,
    greedy_every: int = 0,
    on_row=None,
) -> list[dict]:
    """Play ``batches`` batches of ``trainer.config.envs`` episodes per seed and return one row
    (:data:`FIELDS`) per seed per batch; ``on_row(row)`` is called as each row is made.
    ``greedy_every`` > 0 evaluates greedily after every that many batches (0: never)."""
    rows: list[dict] = []
    for i in range(batches):
        eps, step = trainer.epsilon(), trainer.step_size()
        stats = trainer.play_batch(trainer.config.envs)
        trainer.episodes_done += trainer.config.envs
        for s, st in enumerate(stats):
            row = {
                "seed": trainer.seeds[s],
                "episodes": trainer.episodes_done,
                "epsilon": eps,
                "step_size": step,
                "train_average_aoi": float(st["average_aoi"]),
                "loss": float(st["loss"]),
                "q_mean": float(st["q"]),
                "reward_centre": _centre(trainer, s),
                "greedy_average_aoi": math.nan,
                "greedy_objective": math.nan,
            }
            if greedy_every and (i + 1) % greedy_every == 0:
                score = trainer.evaluate(index=s)
                row["greedy_average_aoi"] = score.average_aoi
                row["greedy_objective"] = score.objective
            rows.append(row)
            if on_row is not None:
                on_row(row)
    return rows


def _centre(trainer: Trainer, index: int) -> float:
    """Seed number ``index``'s reward centre, the mean over its learners (NaN before
    learning starts)."""
    if trainer.reward_mean is None:
        return math.nan
    return float(trainer.reward_mean[trainer.learner.seed_block(index)].mean())


def _line(row: dict) -> str:
    text = (
        f"{row['episodes']} eps {row['epsilon']:.3f} lr {row['step_size']:.2e} "
        f"train {row['train_average_aoi']:.3f} loss {row['loss']:.5f} q {row['q_mean']:.4f} "
        f"centre {row['reward_centre']:.5f}"
    )
    if not math.isnan(row["greedy_average_aoi"]):
        text += f" greedy AoI {row['greedy_average_aoi']:.3f} P1 {row['greedy_objective']:.3f}"
    return text


def _settings(text: str) -> dict:
    """argparse type of one ``--set`` item: ``KEY=VALUE`` (:func:`aoi_opt.cli.key_values`) or
    a JSON object of learner settings."""
    if not text.lstrip().startswith("{"):
        try:
            return dict(key_values([text], "--set"))
        except AoiOptError as exc:
            raise argparse.ArgumentTypeError(f"{exc}, or a JSON object") from None
    try:  # text from "{" that parses is a JSON object: nothing else to check
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not JSON ({exc.msg}): {text!r}") from None


def main(argv: list[str] | None = None) -> int:
    """Replay a checkpoint; print one line per batch (per seed). A usage error is one line and
    SystemExit(2); an unreadable checkpoint or a setting that cannot change is one line and
    exit status 2."""
    p = OneLineParser(
        prog="python -m studies.checkpoint_replay",
        tool="studies.checkpoint_replay",
        description=" ".join(__doc__.split("\n\n")[0].split()),
    )
    p.add_argument("checkpoint", metavar="CHECKPOINT", help="a checkpoint file or run folder")
    p.add_argument("--batches", type=positive_int, required=True, help="batches to play")
    p.add_argument(
        "--set",
        dest="changes",
        type=_settings,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a learner setting to change (repeatable; rl.trainer.CHANGEABLE_SETTINGS), "
        "KEY=VALUE with VALUE read as JSON, or a JSON object of several",
    )
    p.add_argument(
        "--greedy-every",
        type=nonnegative_int,
        default=8,
        metavar="K",
        help="evaluate greedily every K batches (0: never; default 8)",
    )
    p.add_argument("--csv", type=output_path, default=None, help="also write the rows here")
    args = p.parse_args(argv)
    changes = {k: v for item in args.changes for k, v in item.items()}
    try:
        trainer = Trainer.resume(args.checkpoint, out_dir=None)
        if changes:
            trainer.change_settings(**changes)
    except (OSError, AoiOptError) as exc:
        print(f"studies.checkpoint_replay: error: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(trainer.config.threads)
    print(f"from {trainer.episodes_done} episodes; changed: {json.dumps(changes)}", flush=True)
    rows: list[dict] = []

    def show(row: dict) -> None:
        rows.append(row)
        print(_line(row), flush=True)
        if args.csv is not None:
            write_csv_atomic(Path(args.csv), FIELDS, rows)

    replay(trainer, args.batches, args.greedy_every, on_row=show)
    return 0


if __name__ == "__main__":
    sys.exit(main())
