"""A training run's checkpoints: its state, atomic saves in two generations, and resuming.

:class:`TrainerCheckpoints` is a part of :class:`rl.trainer.Trainer` (its attributes are the
trainer's), kept apart from the training loop; :mod:`rl.checkpoint` is the file format.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import torch

from .checkpoint import (
    CHECKPOINT_NAME,
    PREVIOUS_NAME,
    instance_from_dict,
    load_checkpoint,
    save_checkpoint,
)
from .config import TrainConfig, saved_dqn_config
from .errors import CheckpointError

__all__ = ["TrainerCheckpoints"]


class TrainerCheckpoints:
    """Save and resume a trainer, seed by seed."""

    def state_dict(self, include_replay: bool = True, exact: bool = True, index: int = 0) -> dict:
        """Everything needed to continue seed number ``index`` (the state of that run alone):
        configs, instance, networks, optimiser, replay, RNGs."""
        run = self.runs[index]
        single = len(self.runs) == 1
        block = self.learner.seed_block(index)
        return {
            "scheme": run.config.scheme,
            "train_config": run.config.to_dict(),
            "dqn_config": self.dqn.to_dict(),
            "instance": self.instance.to_dict(),
            "learner": self.learner.state_dict(None if single else index),
            "replay": (
                self.replay.state_dict(None if single else block) if include_replay else None
            ),
            "rng": {
                "numpy": run.rng.bit_generator.state,
                "torch": torch.get_rng_state(),
                "torch_init": run.init_generator.get_state(),
            },
            "progress": {
                "episodes_done": self.episodes_done,
                "wall_s": self.elapsed()[0],
                "cpu_s": self.elapsed()[1],
                "frames": self.frames,
                "update_credit": self.update_credit,
                "reward_mean": None
                if self.reward_mean is None
                else self.reward_mean[block].clone(),
                "best_objective": run.best_objective,
                "best_episodes": run.best_episodes,
                "recent_aoi": list(run.recent_aoi),
                "last_stats": dict(run.last_stats),
            },
            "exact": exact,
        }

    def save_seed(
        self,
        index: int,
        path: str | Path | None = None,
        include_replay: bool = True,
        exact: bool = True,
    ) -> None:
        """Write seed number ``index``'s state atomically. Without ``path``: its folder's
        ``checkpoint.pt``, the one there before kept as ``checkpoint-prev.pt``."""
        payload = self.state_dict(include_replay=include_replay, exact=exact, index=index)
        if path is None:
            run = self.runs[index]
            path = run.out_dir / CHECKPOINT_NAME
            # A new generation pushes the newest to -prev; a rewrite at the same episode count
            # (a stop right after a periodic checkpoint) keeps the older generation there.
            if path.exists() and run.saved_episodes != self.episodes_done:
                os.replace(path, path.with_name(PREVIOUS_NAME))
            save_checkpoint(path, payload)
            run.saved_episodes = self.episodes_done
            return
        save_checkpoint(path, payload)

    def save(self, path: str | Path, include_replay: bool = True, exact: bool = True) -> None:
        """Write the (single) seed's checkpoint to ``path`` atomically (see :mod:`rl.checkpoint`)."""
        self.save_seed(0, path, include_replay=include_replay, exact=exact)

    @classmethod
    def resume(cls, path: str | Path, exact_only: bool = False, **overrides):
        """A trainer continuing a checkpoint, a run folder, or a folder of seeds.

        ``path`` is a checkpoint file; or a run folder, whose newest readable generation
        (``checkpoint.pt``, else ``checkpoint-prev.pt``) is taken; or the folder of several
        seeds trained together (``seed-<s>`` subfolders), which resume together from the
        newest generation that every seed holds. With ``exact_only``, a folder's generations
        written in the middle of a batch (a second Ctrl-C) are passed over, so that the
        resumed run equals an uninterrupted one (a study's job must; CheckpointError when no
        exact generation is left). ``overrides`` replace :class:`TrainConfig` fields (for
        example ``episodes`` to train longer, which stretches the epsilon schedule, or
        ``out_dir``); the scheme, seed and learner settings stay those of the checkpoint.
        """
        path = Path(path)
        seed_dirs = sorted(path.glob("seed-*")) if path.is_dir() else []
        if path.is_dir() and not seed_dirs:
            newest = _newest_generation(path, exact_only)
            return cls._resume_from([newest], overrides, out_dir=None)
        if seed_dirs:
            common = _common_generation(seed_dirs, exact_only)
            return cls._resume_from(common, overrides, out_dir=path)
        return cls._resume_from([(path, load_checkpoint(path))], overrides, out_dir=None)

    @classmethod
    def _resume_from(cls, loaded: list, overrides: dict, out_dir: Path | None):
        for path, ckpt in loaded:
            if not ckpt.get("exact", True):
                warnings.warn(
                    f"{path} was written in the middle of a batch of episodes (second Ctrl-C): "
                    "the resumed run will not equal an uninterrupted one",
                    stacklevel=3,
                )
            if ckpt.get("replay") is None:
                raise CheckpointError(
                    f"{path} holds no replay (a policy file); cannot resume from it"
                )
        fixed = {"scheme", "seed", "envs", "max_joint_actions"} & set(overrides)
        if fixed:
            raise CheckpointError(f"cannot change {', '.join(sorted(fixed))} when resuming")
        first_path, first = loaded[0]
        done = int(first["progress"]["episodes_done"])
        if "episodes" in overrides and overrides["episodes"] < done:
            raise CheckpointError(
                f"--episodes {overrides['episodes']} is below the {done} episodes {first_path} "
                "has already done; give at least that many"
            )
        for path, ckpt in loaded[1:]:
            for key in ("scheme", "dqn_config"):
                if ckpt[key] != first[key]:
                    raise CheckpointError(f"{path}: field {key!r} differs from {first_path}")
            if ckpt["instance"] != first["instance"]:
                raise CheckpointError(f"{path}: trained on another instance than {first_path}")
        seeds = [int(ckpt["train_config"]["seed"]) for _, ckpt in loaded]
        base = {**first["train_config"], **overrides}
        if out_dir is not None:
            base["out_dir"] = str(overrides.get("out_dir", out_dir))
        try:
            config = TrainConfig.from_dict(base)
            trainer = cls(
                instance_from_dict(first["instance"]),
                config,
                saved_dqn_config(first["dqn_config"]),
                seeds=seeds if len(seeds) > 1 else None,
            )
            single = len(seeds) == 1
            for i, (_, ckpt) in enumerate(loaded):
                trainer._load_seed(i, ckpt, single)
        except (KeyError, TypeError, ValueError, RuntimeError, IndexError) as exc:
            raise CheckpointError(f"{first_path}: a part is missing or malformed: {exc}") from None
        return trainer

    def _load_seed(self, index: int, ckpt: dict, single: bool) -> None:
        run = self.runs[index]
        block = self.learner.seed_block(index)
        self.learner.load_state_dict(ckpt["learner"], None if single else index)
        self.replay.load_state_dict(ckpt["replay"], None if single else block)
        run.rng.bit_generator.state = ckpt["rng"]["numpy"]
        torch.set_rng_state(ckpt["rng"]["torch"])
        run.init_generator.set_state(ckpt["rng"]["torch_init"])
        p = ckpt["progress"]
        self.episodes_done = int(p["episodes_done"])
        self._elapsed = (float(p.get("wall_s", 0.0)), float(p.get("cpu_s", 0.0)))
        self.frames = int(p["frames"])
        self.update_credit = float(p["update_credit"])
        if p["reward_mean"] is not None:
            if self.reward_mean is None:
                self.reward_mean = torch.zeros(self.learner.groups, device=self.device)
            self.reward_mean[block] = p["reward_mean"]
        run.best_objective = p.get("best_objective")
        run.best_episodes = int(p.get("best_episodes", 0))
        run.recent_aoi.extend(p["recent_aoi"])
        run.last_stats = dict(p["last_stats"])


def _generations(folder: Path, exact_only: bool = False) -> list[tuple[Path, dict]]:
    """The readable checkpoints of a run folder, newest generation first (only those written
    at a batch boundary, with ``exact_only``)."""
    found, errors = [], []
    for name in (CHECKPOINT_NAME, PREVIOUS_NAME):
        path = folder / name
        if not path.exists():
            continue
        try:
            ckpt = load_checkpoint(path)
        except CheckpointError as exc:
            errors.append(str(exc))
            continue
        if exact_only and not ckpt.get("exact", True):
            errors.append(f"{path}: written in the middle of a batch (not exact)")
            continue
        found.append((path, ckpt))
    if not found:
        why = "; ".join(errors) if errors else f"no {CHECKPOINT_NAME} or {PREVIOUS_NAME}"
        raise CheckpointError(f"{folder}: nothing to resume from ({why})")
    if errors:
        warnings.warn(f"skipping checkpoint: {errors[0]}", stacklevel=4)
    return found


def _newest_generation(folder: Path, exact_only: bool = False) -> tuple[Path, dict]:
    return max(
        _generations(folder, exact_only), key=lambda pc: int(pc[1]["progress"]["episodes_done"])
    )


def _common_generation(seed_dirs: list[Path], exact_only: bool = False) -> list[tuple[Path, dict]]:
    """For every seed folder, its checkpoint at the newest episode count that all of them hold
    (a crash between two seeds' writes leaves them one generation apart)."""
    per_seed = [
        {int(c["progress"]["episodes_done"]): (p, c) for p, c in _generations(d, exact_only)}
        for d in seed_dirs
    ]
    common = set.intersection(*(set(g) for g in per_seed))
    if not common:
        raise CheckpointError(
            f"the seeds under {seed_dirs[0].parent} hold no common generation: "
            + ", ".join(f"{d.name}: {sorted(g)}" for d, g in zip(seed_dirs, per_seed, strict=True))
        )
    newest = max(common)
    return [g[newest] for g in per_seed]
