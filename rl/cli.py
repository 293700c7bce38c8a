"""``aoi-opt train`` and ``aoi-opt evaluate``: the learning schemes on the command line.

``aoi-opt train --scheme co-marl|pco-marl|d-marl|c-rl --scenario paper --uavs U --episodes N``
trains one scheme with a progress bar (episodes, frames/s, recent average AoI) and writes the
run folder ``--out`` (``config.json``, ``metrics.csv``, ``checkpoint.pt``, ``policy.pt``);
``--resume`` continues from ``OUT/checkpoint.pt``. Every :class:`~rl.config.DQNConfig` field
is a flag generated from the dataclass (``--lr``, ``--double``, ``--replay-size``, ...).

``aoi-opt evaluate --checkpoint FILE --episodes N`` scores the greedy policy through
:func:`aoi_opt.policy.evaluate_policy`, beside any registered policies named with
``--compare`` (baselines, planners), in one table.

Wiring (``pyproject.toml``)::

    [project.entry-points."aoi_opt.commands"]
    train = "rl.cli:TRAIN"
    evaluate = "rl.cli:EVALUATE"
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from fractions import Fraction
from pathlib import Path

from aoi_opt.cli import (
    Command,
    add_instance_arguments,
    instance_from_args,
    nonnegative_int,
    output_path,
    positive_int,
    print_json,
)
from aoi_opt.errors import AoiOptError

from .config import SCHEMES, DQNConfig, TrainConfig

__all__ = [
    "add_train_parser",
    "run_train",
    "add_evaluate_parser",
    "run_evaluate",
    "add_train_arguments",
    "add_evaluate_arguments",
    "TRAIN",
    "EVALUATE",
]

_TRAIN_HELP = "train a learning scheme (C-RL, Co-MARL, PCo-MARL, D-MARL) with DQN"
_EVALUATE_HELP = "score a trained checkpoint's greedy policy on P1 (beside other policies)"


# ---------------------------------------------------------------------- train
def add_train_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``train`` subcommand to an argparse ``subparsers`` object."""
    p = subparsers.add_parser("train", help=_TRAIN_HELP, description=_TRAIN_HELP)
    add_train_arguments(p)
    p.set_defaults(_run=run_train)
    return p


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``aoi-opt train``."""
    docs = TrainConfig.field_docs()
    d = TrainConfig()
    g = p.add_argument_group("training run")
    g.add_argument(
        "--scheme", choices=SCHEMES, default=None, help="learning scheme (required unless --resume)"
    )
    g.add_argument(
        "--episodes",
        type=positive_int,
        default=None,
        metavar="N",
        help=f"{docs['episodes']} (default: {d.episodes})",
    )
    g.add_argument(
        "--envs",
        type=positive_int,
        default=d.envs,
        metavar="B",
        help=f"{docs['envs']} (default: {d.envs})",
    )
    g.add_argument(
        "--train-seed",
        type=nonnegative_int,
        default=d.seed,
        metavar="S",
        help=f"{docs['seed']} (default: {d.seed})",
    )
    g.add_argument(
        "--eval-every",
        type=nonnegative_int,
        default=d.eval_every,
        metavar="N",
        help=f"{docs['eval_every']} (default: {d.eval_every})",
    )
    g.add_argument(
        "--eval-episodes",
        type=positive_int,
        default=d.eval_episodes,
        metavar="N",
        help=f"{docs['eval_episodes']} (default: {d.eval_episodes})",
    )
    g.add_argument(
        "--eval-seed",
        type=nonnegative_int,
        default=d.eval_seed,
        metavar="S",
        help=f"{docs['eval_seed']} (default: {d.eval_seed})",
    )
    g.add_argument(
        "--checkpoint-every",
        type=nonnegative_int,
        default=d.checkpoint_every,
        metavar="N",
        help=f"{docs['checkpoint_every']} (default: {d.checkpoint_every})",
    )
    g.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        type=output_path,
        help="run folder (default: runs/SCHEME-uU-seedS)",
    )
    g.add_argument(
        "--resume",
        action="store_true",
        help="continue from DIR/checkpoint.pt (--episodes may raise the budget)",
    )
    g.add_argument(
        "--threads",
        type=positive_int,
        default=d.threads,
        metavar="N",
        help=f"{docs['threads']} (default: {d.threads})",
    )
    g.add_argument(
        "--max-joint-actions",
        type=positive_int,
        default=d.max_joint_actions,
        metavar="N",
        help=docs["max_joint_actions"],
    )
    g.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )
    g.add_argument("--json", action="store_true", help="print the final summary as JSON")
    _add_dqn_arguments(p)
    add_instance_arguments(p)


def _add_dqn_arguments(p: argparse.ArgumentParser) -> None:
    """One flag per DQNConfig field, generated from the dataclass."""
    docs = DQNConfig.field_docs()
    g = p.add_argument_group("DQN learner (defaults: the paper's values, then the project's)")
    for f in dataclasses.fields(DQNConfig):
        flag = "--" + f.name.replace("_", "-")
        default = f.default
        help_text = f"{docs[f.name]} (default: {default})"
        if isinstance(default, bool):
            g.add_argument(
                flag,
                dest=f"dqn_{f.name}",
                action=argparse.BooleanOptionalAction,
                default=None,
                help=help_text,
            )
        elif isinstance(default, tuple):
            g.add_argument(
                flag,
                dest=f"dqn_{f.name}",
                type=positive_int,
                nargs="+",
                default=None,
                metavar="W",
                help=help_text,
            )
        else:
            kind = type(default)
            g.add_argument(
                flag,
                dest=f"dqn_{f.name}",
                type=_fraction_float if kind is float else kind,
                default=None,
                metavar=kind.__name__.upper(),
                help=help_text,
            )


def _fraction_float(text: str) -> float:
    """argparse type: a float, also written as a fraction (``1/64``)."""
    try:
        return float(Fraction(text.strip()))
    except (ValueError, ZeroDivisionError, OverflowError):  # OverflowError: 1e400
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def _dqn_from_args(
    args: argparse.Namespace, base: DQNConfig | None = None
) -> tuple[DQNConfig, dict]:
    changes = {
        f.name: getattr(args, f"dqn_{f.name}")
        for f in dataclasses.fields(DQNConfig)
        if getattr(args, f"dqn_{f.name}", None) is not None
    }
    return (base or DQNConfig()).replace(**changes), changes


def run_train(args: argparse.Namespace) -> int:
    """Run ``aoi-opt train``; 0 when the budget is done, 130 when stopped by Ctrl-C."""
    from .trainer import Trainer

    progress = args.progress if args.progress is not None else sys.stderr.isatty()
    if args.resume:
        if args.out is None:
            raise AoiOptError("--resume needs --out DIR (the folder holding checkpoint.pt)")
        path = Path(args.out) / "checkpoint.pt"
        given = [
            flag
            for flag, used in (
                ("--scenario", args.scenario is not None),
                ("--instance", args.instance is not None),
                ("--seed", args.seed is not None),
                ("scenario field flags", bool(args.scenario_overrides)),
            )
            if used
        ]
        if given:
            raise AoiOptError(f"--resume keeps the checkpoint's instance; drop {', '.join(given)}")
        _, dqn_changes = _dqn_from_args(args)
        if dqn_changes:
            raise AoiOptError(
                f"--resume keeps the checkpoint's learner settings; drop --{next(iter(dqn_changes)).replace('_', '-')}"
            )
        overrides = {"out_dir": str(args.out), "threads": args.threads}
        if args.episodes is not None:
            overrides["episodes"] = args.episodes
        trainer = Trainer.resume(path, **overrides)
        if args.scheme is not None and args.scheme != trainer.config.scheme:
            raise AoiOptError(
                f"--scheme {args.scheme} differs from the checkpoint's {trainer.config.scheme}"
            )
    else:
        if args.scheme is None:
            raise AoiOptError("--scheme is required (one of: " + ", ".join(SCHEMES) + ")")
        instance = instance_from_args(args)
        out = args.out or f"runs/{args.scheme}-u{instance.scenario.uavs}-seed{args.train_seed}"
        if (Path(out) / "checkpoint.pt").exists():
            raise AoiOptError(
                f"{out} already holds a checkpoint: add --resume, or pick another --out"
            )
        dqn, _ = _dqn_from_args(args)
        config = TrainConfig(
            scheme=args.scheme,
            episodes=args.episodes if args.episodes is not None else TrainConfig().episodes,
            envs=args.envs,
            seed=args.train_seed,
            eval_every=args.eval_every,
            eval_episodes=args.eval_episodes,
            eval_seed=args.eval_seed,
            checkpoint_every=args.checkpoint_every,
            out_dir=out,
            threads=args.threads,
            max_joint_actions=args.max_joint_actions,
        )
        trainer = Trainer(instance, config, dqn)
    result = trainer.train(progress=progress)
    out_dir = trainer.config.out_dir
    summary = {
        "scheme": trainer.config.scheme,
        "episodes_done": result.episodes_done,
        "episodes": trainer.config.episodes,
        "frames_per_s": result.frames_per_s,
        "interrupted": result.interrupted,
        "out_dir": out_dir,
        "checkpoint": str(Path(out_dir) / "checkpoint.pt"),
        "final_eval": result.final_eval.to_dict() if result.final_eval is not None else None,
    }
    if args.json:
        print_json(summary)
    else:
        state = "stopped at" if result.interrupted else "done:"
        print(
            f"{trainer.config.scheme}: {state} {result.episodes_done}/{trainer.config.episodes} episodes, {result.frames_per_s:,.0f} frames/s; checkpoint {summary['checkpoint']}"
        )
        if result.final_eval is not None:
            s = result.final_eval
            print(
                f"greedy: P1 objective {s.objective:.6g} ± {s.objective_ci:.3g}, average AoI {s.average_aoi:.6g}, power term {s.power_term:.6g} ({s.episodes} episodes)"
            )
    return 130 if result.interrupted else 0


# ---------------------------------------------------------------------- evaluate
def add_evaluate_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``evaluate`` subcommand to an argparse ``subparsers`` object."""
    p = subparsers.add_parser("evaluate", help=_EVALUATE_HELP, description=_EVALUATE_HELP)
    add_evaluate_arguments(p)
    p.set_defaults(_run=run_evaluate)
    return p


def add_evaluate_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``aoi-opt evaluate``."""
    p.add_argument(
        "--checkpoint",
        required=True,
        metavar="FILE",
        action="append",
        help="checkpoint or policy file (repeatable)",
    )
    p.add_argument(
        "--episodes", type=positive_int, default=100, metavar="N", help="episodes (default: 100)"
    )
    p.add_argument(
        "--batch-size",
        type=positive_int,
        default=1024,
        metavar="B",
        help="episodes simulated at once (default: 1024)",
    )
    p.add_argument(
        "--policy-seed",
        type=nonnegative_int,
        default=0,
        metavar="S",
        help="seed of the evaluation episodes and of compared policies (default: 0)",
    )
    p.add_argument(
        "--compare",
        action="append",
        default=[],
        metavar="NAME",
        help="also score this registered policy (repeatable), e.g. round-robin",
    )
    p.add_argument(
        "--threads",
        type=positive_int,
        default=1,
        metavar="N",
        help="torch CPU threads (default: 1)",
    )
    p.add_argument("--json", action="store_true", help="print a JSON list of scores")


def run_evaluate(args: argparse.Namespace) -> int:
    """Run ``aoi-opt evaluate``: one row per checkpoint and compared policy."""
    import torch

    from aoi_opt.policy import evaluate_policy
    from aoi_opt.registry import make_policy

    from .policy import LearnedPolicy

    torch.set_num_threads(args.threads)
    policies = [LearnedPolicy.from_checkpoint(path) for path in args.checkpoint]
    names = [p.name for p in policies]
    for i, pol in enumerate(policies):  # two checkpoints of one scheme: tell them apart
        if names.count(pol.name) > 1:
            pol.name = f"{pol.name}:{Path(args.checkpoint[i]).parent.name or args.checkpoint[i]}"
    instance = policies[0].instance
    for path, pol in zip(args.checkpoint, policies, strict=True):
        if pol.instance.digest != instance.digest:
            raise AoiOptError(
                f"{path} was trained on instance {pol.instance.digest}, not {instance.digest} like {args.checkpoint[0]}"
            )
    policies += [make_policy(name, instance) for name in args.compare]
    scores = [
        evaluate_policy(
            p, instance, episodes=args.episodes, batch_size=args.batch_size, seed=args.policy_seed
        )
        for p in policies
    ]
    s = instance.scenario
    if args.json:
        print_json([{**sc.to_dict(), "instance_digest": instance.digest} for sc in scores])
        return 0
    print(
        f"instance: grid {s.grid_x}x{s.grid_y}, D={s.devices}, U={s.uavs}, C={s.n_clusters}, seed={instance.seed}, digest {instance.digest}; {args.episodes} episodes"
    )
    width = max(len(sc.name) for sc in scores)
    print(
        f"{'policy':<{width}}  {'P1 objective':>22}  {'average AoI':>22}  {'power term':>10}  {'illegal':>7}"
    )
    for sc in scores:
        obj = f"{sc.objective:.5f} ± {sc.objective_ci:.2g}"
        aoi = f"{sc.average_aoi:.5f} ± {sc.average_aoi_ci:.2g}"
        print(
            f"{sc.name:<{width}}  {obj:>22}  {aoi:>22}  {sc.power_term:>10.5f}  {sc.illegal_moves:>7d}"
        )
    return 0


TRAIN = Command("train", _TRAIN_HELP, add_train_arguments, run_train)
EVALUATE = Command("evaluate", _EVALUATE_HELP, add_evaluate_arguments, run_evaluate)
