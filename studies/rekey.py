"""Move learner records made before cells wrote out their budget-following settings to their keys.

Learner cells once held ``updates_per_frame`` and ``learning_starts`` as None where the budget
set them (the trainer filled them in when the cell ran, :func:`rl.config.budget_defaults`), and
the ``learner-settings`` candidate of the defaults of that time was called ``defaults``. Cells
now write those settings out (:func:`studies.base.learner_cell_params`), so such a record
matches no cell. This fills in the values the record was trained with, by the rule in force
when it was made (at least 1/64 gradient step per frame), adds the settings introduced since
with the value that reproduces the behaviour before them (:data:`rl.config.ADDED_SINCE_SAVED`:
``reward`` 'paper', ``lr_decay_to`` 1, a constant step), renames the candidate ``defaults`` to
``1/64`` (the same settings, :data:`studies.learner_settings.CANDIDATES`), and moves the record
to the file of its new key, noting the old file in ``rekeyed_from``. Nothing else in the
record changes: it is the result the cell with the written-out settings gives, since the
trainer keeps a setting given explicitly.

    python -m studies.rekey OUT/cells [OUT/cells ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from aoi_opt.io import write_json_atomic
from rl.config import ADDED_SINCE_SAVED, KEY_NEUTRAL

from .cells import Cell
from .tasks import spec_scenario

__all__ = ["legacy_budget_settings", "rekeyed", "rekey_folder"]

#: The budget rule of the records being moved (rl/config.py before Double DQN and 1/16 became
#: the defaults): at least 1/64 step per frame, 10 000 steps in a short run, at most one per
#: frame; learning after a tenth of the frames, at most 2 000; B = episodes // 25 in [1, 64].
_LEGACY_FLOOR = 1 / 64
_SHORT_RUN_STEPS = 10_000
_MAX_LEARNING_STARTS = 2_000
_MIN_BATCHES, _MAX_ENVS = 25, 64

#: DQN settings added after records were made, with the value that gives the behaviour from
#: before they existed (a record without the field was trained so); a key leaves those of
#: KEY_NEUTRAL out.
_ADDED_SETTINGS = {k: v for k, v in ADDED_SINCE_SAVED.items() if k not in KEY_NEUTRAL}

#: Renamed ``learner-settings`` candidates: old name -> (new name, old and new key prefix).
_RENAMED_CANDIDATES = {"defaults": ("1/64", "defaults/", "1-64/")}


def legacy_budget_settings(episodes: int, horizon: int) -> dict[str, Any]:
    """The budget-following settings a legacy record of ``episodes`` x ``horizon`` frames had."""
    frames = episodes * horizon
    return {
        "envs": max(1, min(_MAX_ENVS, episodes // _MIN_BATCHES)),
        "updates_per_frame": min(1.0, max(_LEGACY_FLOOR, _SHORT_RUN_STEPS / frames)),
        "learning_starts": max(1, min(_MAX_LEARNING_STARTS, frames // 10)),
    }


def rekeyed(record: dict[str, Any]) -> dict[str, Any] | None:
    """The record under its written-out key, or None if it needs no move."""
    params = record.get("params", {})
    dqn, train = params.get("dqn"), params.get("train", {})
    if record.get("task") != "learner" or not isinstance(dqn, dict):
        return None
    names = ("updates_per_frame", "learning_starts")
    candidate = params.get("tags", {}).get("candidate")
    if (
        all(dqn.get(n) is not None for n in names)
        and "envs" in train
        and (candidate not in _RENAMED_CANDIDATES)
        and all(n in dqn for n in _ADDED_SETTINGS)
    ):
        return None
    spec = params["instance"]
    horizon = spec_scenario(spec).horizon
    legacy = legacy_budget_settings(int(train["episodes"]), int(horizon))
    params = json.loads(json.dumps(params))
    params["train"] = {"envs": legacy["envs"], **params["train"]}
    for name in names:
        if params["dqn"].get(name) is None:
            params["dqn"][name] = legacy[name]
    params["dqn"] = {**_ADDED_SETTINGS, **params["dqn"]}
    key = record["key"]
    if candidate in _RENAMED_CANDIDATES:
        new, old_prefix, new_prefix = _RENAMED_CANDIDATES[candidate]
        params["tags"]["candidate"] = new
        if key.startswith(old_prefix):
            key = new_prefix + key[len(old_prefix) :]
    cell = Cell.make(record["study"], key, record["task"], **params)
    old_cell = Cell(record["study"], record["key"], record["task"], json.dumps(record["params"]))
    return {
        **record,
        "key": cell.key,
        "params": cell.params,
        "digest": cell.digest,
        "rekeyed_from": record.get("rekeyed_from", old_cell.filename),
    }


def rekey_folder(folder: str | Path) -> list[tuple[str, str]]:
    """Move every legacy learner record in ``folder`` (a study's ``cells/``) to its new file.

    Returns (old name, new name) pairs. A record already at its new file is overwritten by
    the same content; the old file is removed only after the new one is written.
    """
    moved = []
    for path in sorted(Path(folder).glob("*.json")):
        new = rekeyed(json.loads(path.read_text()))
        if new is None:
            continue
        target = path.with_name(
            Cell(new["study"], new["key"], new["task"], json.dumps(new["params"])).filename
        )
        write_json_atomic(target, new)
        if target != path:
            path.unlink()
        moved.append((path.name, target.name))
    return moved


def main(argv: list[str] | None = None) -> int:
    folders = sys.argv[1:] if argv is None else argv
    if not folders:
        print("usage: python -m studies.rekey OUT/cells [OUT/cells ...]", file=sys.stderr)
        return 2
    for folder in folders:
        if not Path(folder).is_dir():
            print(f"studies.rekey: {folder}: not a folder", file=sys.stderr)
            return 2
        moved = rekey_folder(folder)
        print(f"{folder}: {len(moved)} records moved to their written-out keys")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
