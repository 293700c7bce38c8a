"""Training checkpoints: one ``torch.save`` file, written atomically, read with ``weights_only``.

File format (``format = "aoi-opt/rl-checkpoint"``, ``version = 1``), a dict of tensors and plain
Python values only::

    {"format", "version",
     "scheme": "pco-marl",
     "train_config": {...TrainConfig...}, "dqn_config": {...DQNConfig...},
     "instance": {...the instance file's JSON object...},
     "learner": {"online", "target", "optimizer", "updates"},
     "replay": {...Replay.state_dict()...} or None,      # None in a policy-only file
     "rng": {"numpy": bit-generator state, "torch": torch.get_rng_state(),
             "torch_init": state of the generator that drew the initial weights},
     "progress": {"episodes_done", "frames", "update_credit", "recent_aoi", ...},
     "exact": bool}   # False: written in the middle of a batch of episodes (hard interrupt)

A checkpoint written at a batch boundary (periodic, at the end, or after the first Ctrl-C)
resumes exactly: the resumed run equals the uninterrupted one.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import torch

from aoi_opt.instance import Instance
from aoi_opt.io import atomic_write_bytes
from aoi_opt.scenario import Scenario

from .config import TrainConfig, saved_dqn_config
from .dqn import DQNLearner
from .errors import CheckpointError
from .schemes import Scheme, make_scheme

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "CHECKPOINT_NAME",
    "PREVIOUS_NAME",
    "save_checkpoint",
    "load_checkpoint",
    "instance_from_dict",
    "restore_learner",
]

CHECKPOINT_FORMAT = "aoi-opt/rl-checkpoint"
CHECKPOINT_VERSION = 1
#: File names of the newest checkpoint of a run folder and of the generation before it.
CHECKPOINT_NAME = "checkpoint.pt"
PREVIOUS_NAME = "checkpoint-prev.pt"


def save_checkpoint(path: str | Path, payload: dict) -> None:
    """Write ``payload`` (without format tags) to ``path`` atomically."""
    body = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **payload}
    buf = io.BytesIO()
    torch.save(body, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: str | Path, with_replay: bool = True) -> dict:
    """Read a checkpoint and check its format tag and version.

    Raises
    ------
    CheckpointError
        If the file cannot be read, is not a checkpoint, or has another version.
    """
    path = Path(path)
    try:
        # map_location: a checkpoint written on a GPU loads on any machine.
        data = torch.load(io.BytesIO(path.read_bytes()), weights_only=True, map_location="cpu")
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc.strerror}") from None
    except Exception as exc:  # unpickling errors of every kind
        raise CheckpointError(f"{path} is not a readable checkpoint: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: field 'format' is not {CHECKPOINT_FORMAT!r}")
    if data.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{path}: field 'version' is {data.get('version')!r}; this aoi-opt reads [{CHECKPOINT_VERSION}]"
        )
    missing = [
        k for k in ("scheme", "train_config", "dqn_config", "instance", "learner") if k not in data
    ]
    if missing:
        raise CheckpointError(f"{path}: missing field(s) {', '.join(missing)}")
    problem = _part_problem(data, with_replay)
    if problem:
        raise CheckpointError(f"{path}: {problem}")
    if not with_replay:
        data["replay"] = None
    return data


#: The keys each part of a checkpoint must hold (a resumable one; a policy file has no replay).
_PARTS = {
    "learner": ("online", "target", "optimizer", "updates"),
    "rng": ("numpy", "torch", "torch_init"),
    "progress": ("episodes_done", "frames", "update_credit", "reward_mean", "recent_aoi"),
    "replay": ("obs", "next_obs", "action", "reward", "next_legal", "done", "pos", "size"),
}


def _part_problem(data: dict, with_replay: bool) -> str | None:
    """What is missing or malformed in a checkpoint's parts, or None."""
    for name in ("train_config", "dqn_config", "instance"):
        if not isinstance(data[name], dict):
            return f"part {name!r} is not a mapping"
    for part, keys in _PARTS.items():
        value = data.get(part)
        if part == "replay" and (value is None or not with_replay):
            continue
        if part in ("rng", "progress") and value is None and not with_replay:
            continue
        if not isinstance(value, dict):
            return f"part {part!r} is missing or not a mapping"
        absent = [k for k in keys if k not in value]
        if absent:
            return f"part {part!r} lacks {', '.join(absent)}"
    learner = data["learner"]
    for net in ("online", "target"):
        if not isinstance(learner[net], dict) or not all(
            isinstance(v, torch.Tensor) for v in learner[net].values()
        ):
            return f"part 'learner.{net}' is not a set of weight tensors"
    return None


def instance_from_dict(data: dict) -> Instance:
    """The instance stored in a checkpoint (same fields as an instance file)."""
    return Instance(
        scenario=Scenario.from_dict(data["scenario"]),
        seed=data.get("seed"),
        devices=np.asarray(data["devices"], dtype=float),
        cluster_of_device=np.asarray(data["cluster_of_device"], dtype=np.int64),
        start_cells=np.asarray(data["start_cells"], dtype=np.int64),
    )


def restore_learner(ckpt: dict) -> tuple[DQNLearner, Scheme, Instance]:
    """Learner (networks and optimiser), a fresh scheme and the instance of a checkpoint."""
    instance = instance_from_dict(ckpt["instance"])
    train_cfg = TrainConfig.from_dict(ckpt["train_config"])
    dqn_cfg = saved_dqn_config(ckpt["dqn_config"])
    scheme = make_scheme(
        ckpt["scheme"],
        instance,
        train_cfg.max_joint_actions,
        hidden_last=dqn_cfg.hidden[-1],
        reward=dqn_cfg.reward,
    )
    learner = DQNLearner(
        scheme.groups,
        scheme.in_dim,
        scheme.n_clusters,
        scheme.controlled,
        dqn_cfg,
        torch.Generator(),
    )
    try:
        learner.load_state_dict(ckpt["learner"])
    except (RuntimeError, KeyError, ValueError) as exc:
        raise CheckpointError(
            f"checkpoint networks do not fit scheme {scheme.name}: {exc}"
        ) from None
    return learner, scheme, instance
