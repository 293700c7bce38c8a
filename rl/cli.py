"""``aoi-opt train`` and ``aoi-opt evaluate``: the learning schemes on the command line.

``aoi-opt train --scheme co-marl|pco-marl|d-marl|c-rl --scenario paper --uavs U --episodes N``
trains one scheme with a progress bar (episodes, frames/s, recent average AoI) and writes the
run folder ``--out`` (``config.json``, ``metrics.csv``, ``checkpoint.pt``, ``policy.pt``);
``--resume`` continues from ``OUT/checkpoint.pt``. Every :class:`~rl.config.DQNConfig` field
is a flag generated from the dataclass (``--lr``, ``--double``, ``--replay-size``, ...).

``aoi-opt evaluate --checkpoint FILE --episodes N`` scores the greedy policy (``--epsilon E``:
epsilon-greedy) through :func:`aoi_opt.policy.evaluate_policy`, beside any registered policies
named with ``--compare`` (baselines, planners), in one table.

Wiring (``pyproject.toml``)::

    [project.entry-points."aoi_opt.commands"]
    train = "rl.cli:TRAIN"
    evaluate = "rl.cli:EVALUATE"
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from fractions import Fraction
from pathlib import Path

from aoi_opt.cli import (
    Command,
    add_episode_arguments,
    add_instance_arguments,
    instance_from_args,
    nonnegative_int,
    output_path,
    positive_int,
    print_json,
)
from aoi_opt.errors import AoiOptError

from .config import SCHEMES, SIMULATORS, DQNConfig, TrainConfig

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


def _config_flags(g, rows, docs: dict, defaults) -> None:
    """One flag per row ``(flag, TrainConfig field, type, metavar, default)``; the help is the
    field's doc and its default (none shown for a field left to the budget)."""
    for flag, name, kind, metavar, default in rows:
        shown = getattr(defaults, name)
        help_text = docs[name] + ("" if shown is None else f" (default: {shown})")
        g.add_argument(flag, type=kind, default=default, metavar=metavar, help=help_text)


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``aoi-opt train``."""
    docs = TrainConfig.field_docs()
    d = TrainConfig()
    g = p.add_argument_group("training run")
    g.add_argument(
        "--scheme", choices=SCHEMES, default=None, help="learning scheme (required unless --resume)"
    )
    rows = [
        ("--episodes", "episodes", positive_int, "N", None),  # None: the checkpoint's on resume
        ("--envs", "envs", positive_int, "B", d.envs),
        ("--train-seed", "seed", nonnegative_int, "S", d.seed),
        ("--eval-every", "eval_every", nonnegative_int, "N", d.eval_every),
        ("--eval-episodes", "eval_episodes", positive_int, "N", d.eval_episodes),
        ("--eval-seed", "eval_seed", nonnegative_int, "S", d.eval_seed),
        ("--checkpoint-every", "checkpoint_every", nonnegative_int, "N", d.checkpoint_every),
        ("--threads", "threads", positive_int, "N", d.threads),
    ]
    _config_flags(g, rows, docs, d)
    g.add_argument(
        "--train-seeds",
        type=_seed_list,
        default=None,
        metavar="S,S,...",
        help="train these seeds together in one process, as one stack of networks, each "
        "with its own replay, streams, metrics and checkpoints under OUT/seed-S "
        "(replaces --train-seed)",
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
    _add_device_arguments(g, docs, d)
    _add_dqn_arguments(p)
    add_instance_arguments(p)


def _add_device_arguments(g, docs: dict, d) -> None:
    """Device, action-space limit, progress and output format of ``aoi-opt train``."""
    g.add_argument(
        "--device",
        default=d.device,
        metavar="DEV",
        help=f"{docs['device']} (default: {d.device})",
    )
    g.add_argument(
        "--simulator",
        choices=SIMULATORS,
        default=None,
        help=f"{docs['simulator']} (default: {d.simulator}; both train the same run)",
    )
    g.add_argument(
        "--max-joint-actions",
        type=positive_int,
        default=d.max_joint_actions,
        metavar="N",
        help=docs["max_joint_actions"],
    )
    g.add_argument(
        "--compile",
        action=argparse.BooleanOptionalAction,
        default=None,
        help=f"{docs['compile']} (default: off; about 15 s to compile, a few %% faster steps)",
    )
    g.add_argument(
        "--flush-denormals",
        action=argparse.BooleanOptionalAction,
        default=None,
        help=f"{docs['flush_denormals']} (default: on)",
    )
    g.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )
    g.add_argument("--json", action="store_true", help="print the final summary as JSON")


def _add_dqn_arguments(p: argparse.ArgumentParser) -> None:
    """One flag per DQNConfig field, generated from the dataclass."""
    docs = DQNConfig.field_docs()
    g = p.add_argument_group("DQN learner (defaults: the paper's values, then the project's)")
    for f in dataclasses.fields(DQNConfig):
        flag = "--" + f.name.replace("_", "-")
        default = f.default
        help_text = docs[f.name] + ("" if default is None else f" (default: {default})")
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
            kind = f.metadata["kind"]
            g.add_argument(
                flag,
                dest=f"dqn_{f.name}",
                type=_fraction_float if kind is float else kind,
                default=None,
                metavar=kind.__name__.upper(),
                help=help_text,
            )


def _seed_list(text: str) -> tuple[int, ...]:
    """argparse type: distinct non-negative integers separated by commas (``0,1,2``)."""
    try:
        seeds = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of integers like 0,1,2") from None
    if min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"{text!r}: need distinct integers >= 0")
    return seeds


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


def _flushes_denormals(args: argparse.Namespace) -> bool:
    """Whether the run flushes denormals: the flag given, else a resumed run's own setting (from
    its ``config.json``, or its first seed's), else on."""
    if args.flush_denormals is not None:
        return bool(args.flush_denormals)
    if args.resume and args.out:
        folder = Path(args.out)
        for config in [folder / "config.json", *sorted(folder.glob("seed-*/config.json"))]:
            try:
                return bool(json.loads(config.read_text())["train_config"]["flush_denormals"])
            except (OSError, ValueError, KeyError, TypeError):
                continue
    return True


def run_train(args: argparse.Namespace) -> int:
    """Run ``aoi-opt train``; 0 when the budget is done, 130 when stopped by Ctrl-C."""
    from .denormals import denormals_flushed

    # Flushing from here on, before torch starts its worker threads, which then inherit it.
    with denormals_flushed(_flushes_denormals(args)):
        progress = args.progress if args.progress is not None else sys.stderr.isatty()
        trainer = _resumed_trainer(args) if args.resume else _new_trainer(args)
        try:
            result = trainer.train(progress=progress)
        except KeyboardInterrupt:  # a Ctrl-C after the training loop (final save, evaluation)
            print("interrupted", file=sys.stderr)
            return 130
    out_dir = trainer.config.out_dir
    several = len(trainer.seeds) > 1
    runs = [
        {
            "seed": run.seed,
            "out_dir": cfg_run.config.out_dir,
            "checkpoint": str(Path(cfg_run.config.out_dir) / "checkpoint.pt"),
            "final_eval": run.final_eval.to_dict() if run.final_eval is not None else None,
        }
        for run, cfg_run in zip(result.runs, trainer.runs, strict=True)
    ]
    summary = {
        "scheme": trainer.config.scheme,
        "seeds": list(trainer.seeds),
        "episodes_done": result.episodes_done,
        "episodes": trainer.config.episodes,
        "frames_per_s": result.frames_per_s,
        "interrupted": result.interrupted,
        "out_dir": out_dir,
        "checkpoint": runs[0]["checkpoint"],
        "final_eval": runs[0]["final_eval"],
        "runs": runs,
    }
    if args.json:
        print_json(summary)
    else:
        state = "stopped at" if result.interrupted else "done:"
        seeds = f" x {len(trainer.seeds)} seeds" if several else ""
        print(
            f"{trainer.config.scheme}: {state} {result.episodes_done}/{trainer.config.episodes} episodes{seeds}, {result.frames_per_s:,.0f} frames/s"
        )
        for run in runs:
            label = f"seed {run['seed']}: " if several else ""
            print(f"{label}checkpoint {run['checkpoint']}")
            s = run["final_eval"]
            if s is not None:
                print(
                    f"{label}greedy: P1 objective {s['objective']:.9g} ± {s['objective_ci95']:.3g}, average AoI {s['average_aoi']:.9g}, power term {s['power_term']:.9g} ({s['episodes']} episodes)"
                )
    return 130 if result.interrupted else 0


def _resumed_trainer(args: argparse.Namespace):
    """The trainer continuing ``--out`` (one run, or the seeds of one batch)."""
    from .trainer import Trainer

    if args.out is None:
        raise AoiOptError("--resume needs --out DIR (the folder holding checkpoint.pt)")
    given = [
        flag
        for flag, used in (
            ("--scenario", args.scenario is not None),
            ("--instance", args.instance is not None),
            ("--seed", args.seed is not None),
            ("--train-seeds", args.train_seeds is not None),
            ("scenario field flags", bool(args.scenario_overrides)),
        )
        if used
    ]
    if given:
        raise AoiOptError(
            f"--resume keeps the checkpoint's instance and seeds; drop {', '.join(given)}"
        )
    _, dqn_changes = _dqn_from_args(args)
    if dqn_changes:
        raise AoiOptError(
            f"--resume keeps the checkpoint's learner settings; drop --{next(iter(dqn_changes)).replace('_', '-')}"
        )
    if not Path(args.out).is_dir():
        raise AoiOptError(f"--out {args.out}: no such run folder to resume")
    overrides = {"threads": args.threads, "device": args.device}
    for name in ("simulator", "compile", "flush_denormals"):
        if getattr(args, name) is not None:
            overrides[name] = getattr(args, name)
    if args.episodes is not None:
        overrides["episodes"] = args.episodes
    trainer = Trainer.resume(Path(args.out), **overrides)
    if args.scheme is not None and args.scheme != trainer.config.scheme:
        raise AoiOptError(
            f"--scheme {args.scheme} differs from the checkpoint's {trainer.config.scheme}"
        )
    return trainer


def _new_trainer(args: argparse.Namespace):
    """A fresh trainer from the command line's scheme, instance, seeds and settings."""
    from .trainer import Trainer, seed_folder

    if args.scheme is None:
        raise AoiOptError("--scheme is required (one of: " + ", ".join(SCHEMES) + ")")
    instance = instance_from_args(args)
    seeds = args.train_seeds or (args.train_seed,)
    label = f"seed{seeds[0]}" if len(seeds) == 1 else "seeds" + "-".join(map(str, seeds))
    out = args.out or f"runs/{args.scheme}-u{instance.scenario.uavs}-{label}"
    folders = [Path(out)] if len(seeds) == 1 else [seed_folder(out, x) for x in seeds]
    for folder in folders:
        if (folder / "checkpoint.pt").exists():
            raise AoiOptError(
                f"{folder} already holds a checkpoint: add --resume, or pick another --out"
            )
    dqn, _ = _dqn_from_args(args)
    config = TrainConfig(
        scheme=args.scheme,
        episodes=args.episodes if args.episodes is not None else TrainConfig().episodes,
        envs=args.envs,
        seed=seeds[0],
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        eval_seed=args.eval_seed,
        checkpoint_every=args.checkpoint_every,
        out_dir=out,
        threads=args.threads,
        device=args.device,
        simulator=args.simulator or TrainConfig().simulator,
        max_joint_actions=args.max_joint_actions,
        compile=bool(args.compile),
        flush_denormals=_flushes_denormals(args),
    )
    return Trainer(instance, config, dqn, seeds=seeds if len(seeds) > 1 else None)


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
    add_episode_arguments(p, seed="seed of the evaluation episodes and of compared policies")
    p.add_argument(
        "--epsilon",
        type=float,
        default=0.0,
        metavar="E",
        help="score each checkpoint epsilon-greedy: a uniform random legal action with"
        " probability E in [0, 1], drawn from --policy-seed (default: 0, greedy)",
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
    policies = [LearnedPolicy.from_checkpoint(p, epsilon=args.epsilon) for p in args.checkpoint]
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
        from aoi_opt.results import make_record, policy_score_fields

        print_json(
            [
                make_record("evaluate", **policy_score_fields(sc), instance_digest=instance.digest)
                for sc in scores
            ]
        )
        return 0
    print(
        f"instance: grid {s.grid_x}x{s.grid_y}, D={s.devices}, U={s.uavs}, C={s.n_clusters}, seed={instance.seed}, digest {instance.digest}; {args.episodes} episodes"
    )
    width = max(len(sc.name) for sc in scores)
    print(
        f"{'policy':<{width}}  {'P1 objective':>22}  {'average AoI':>22}  {'mean power term':>15}  {'illegal':>7}"
    )
    from aoi_opt.results import fmt

    for sc in scores:
        obj = f"{fmt(sc.objective)} ± {sc.objective_ci:.2g}"
        aoi = f"{fmt(sc.average_aoi)} ± {sc.average_aoi_ci:.2g}"
        print(
            f"{sc.name:<{width}}  {obj:>22}  {aoi:>22}  {fmt(sc.power_term):>15}  {sc.illegal_moves:>7d}"
        )
    return 0


TRAIN = Command("train", _TRAIN_HELP, add_train_arguments, run_train)
EVALUATE = Command("evaluate", _EVALUATE_HELP, add_evaluate_arguments, run_evaluate)
