"""The unit of every study: a :class:`Cell`, a frozen JSON spec of one independent computation.

A study is a grid of cells (method x setting x seed). A cell names a *task* (a function of
:mod:`studies.tasks`, or any importable ``"module:function"``) and holds the task's parameters
as canonical JSON, so a cell is immutable, hashable, picklable (for process pools and Ray) and
written verbatim into its result record. Running a cell is a pure function of the spec
(:func:`studies.runner.run_cell`): the same spec always names the same result file, and a
changed spec (another budget, say) names another one, so ``--quick`` and full runs can share a
folder without mixing.

Examples
--------
>>> c = Cell.make("demo", "rw/i0/s0", "policy", method="random-walk", seed=0)
>>> c.params["method"], c.filename.startswith("rw__i0__s0-")
('random-walk', True)
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Cell", "jsonable", "canonical_json", "INTERRUPTED_STATUS"]

#: Exit status of a worker (:mod:`studies.worker`) whose cell was stopped by Ctrl-C.
INTERRUPTED_STATUS = 130

_KEY = re.compile(r"^[A-Za-z0-9_.=+\-/]+$")


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy scalars and arrays turned into Python values; non-finite floats -> None.

    Tuples become lists and mapping keys become strings, as JSON has them.
    """
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable: {obj!r}")


def canonical_json(obj: Any) -> str:
    """Sorted, compact JSON text of ``obj`` (after :func:`jsonable`): equal specs, equal text."""
    return json.dumps(jsonable(obj), sort_keys=True, separators=(",", ":"))


@dataclass(frozen=True)
class Cell:
    """One independent computation of a study.

    Attributes
    ----------
    study : str
        Name of the study the cell belongs to.
    key : str
        Readable id, unique within the study (letters, digits and ``_ . = + - /``), e.g.
        ``"co-marl/U2-T8/i0/s1"``.
    task : str
        A name in :data:`studies.tasks.TASKS`, or ``"module:function"`` for any importable
        function ``f(params: dict) -> dict``.
    config : str
        The task's parameters as canonical JSON (see :attr:`params`).
    """

    study: str
    key: str
    task: str
    config: str

    def __post_init__(self):
        if not _KEY.match(self.key) or ".." in self.key:
            raise ValueError(f"cell key {self.key!r}: use letters, digits and _ . = + - / only")
        if not self.task:
            raise ValueError("cell task must be non-empty")
        params = json.loads(self.config)
        if not isinstance(params, dict):
            raise ValueError("cell config must be a JSON object")
        object.__setattr__(self, "config", canonical_json(params))

    @classmethod
    def make(cls, study: str, key: str, task: str, **params: Any) -> Cell:
        """A cell of ``task`` with keyword ``params`` (anything :func:`jsonable` accepts)."""
        return cls(study, key, task, canonical_json(params))

    @property
    def params(self) -> dict[str, Any]:
        """A fresh copy of the task's parameters."""
        return json.loads(self.config)

    @property
    def digest(self) -> str:
        """First 10 hex digits of the SHA-256 of (study, key, task, config)."""
        text = canonical_json([self.study, self.key, self.task, self.config])
        return hashlib.sha256(text.encode()).hexdigest()[:10]

    @property
    def filename(self) -> str:
        """Result file name under ``OUT/cells/``: the key with ``/`` as ``__``, then the digest."""
        return f"{self.key.replace('/', '__')}-{self.digest}.json"

    def to_dict(self) -> dict[str, Any]:
        return {"study": self.study, "key": self.key, "task": self.task, "params": self.params}
