"""Versioned JSON files, written atomically.

Every file aoi-opt writes is one JSON object with a ``format`` tag (``"aoi-opt/instance"``,
``"aoi-opt/plan"``, ...) and an integer ``version``. A file is written to a temporary name
in the same folder and renamed into place, so a crash never leaves half a file behind.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np

from .errors import InstanceFileError

__all__ = [
    "write_json_atomic",
    "write_csv_atomic",
    "read_versioned_json",
    "atomic_write_bytes",
    "integer_array",
    "VersionedFile",
]

_F = TypeVar("_F", bound="VersionedFile")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and an atomic rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes the file owner-only; give it the mode a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: str | Path, obj: dict[str, Any]) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    atomic_write_bytes(path, (json.dumps(obj, indent=1) + "\n").encode())


def write_csv_atomic(path: str | Path, columns: Sequence[str], rows: Iterable[dict]) -> None:
    """Write ``rows`` as CSV with a header of ``columns`` to ``path`` atomically (a missing or
    None value is an empty field)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if row.get(k) is None else row.get(k) for k in columns})
    atomic_write_bytes(path, buf.getvalue().encode())


def read_versioned_json(path: str | Path, fmt: str, versions: tuple[int, ...]) -> dict[str, Any]:
    """Read a JSON object and check its ``format`` tag and ``version``.

    Raises
    ------
    InstanceFileError
        If the file cannot be read, is not JSON, or has another format or version.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise InstanceFileError(f"cannot read {path}: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InstanceFileError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != fmt:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise InstanceFileError(f"{path}: field 'format' is {got!r}; expected {fmt!r}")
    if data.get("version") not in versions:
        raise InstanceFileError(
            f"{path}: field 'version' is {data.get('version')!r}; this aoi-opt reads {list(versions)}"
        )
    return data


class VersionedFile:
    """``save`` and ``load`` of a class kept as one versioned JSON file (instances, plans).

    A subclass sets ``file_format`` and ``file_version`` and defines ``to_dict()``, the file
    body, and the classmethod ``from_dict(data, source)``, its inverse (``source`` names the
    file in errors).
    """

    file_format: ClassVar[str]
    file_version: ClassVar[int]

    def save(self, path: str | Path) -> None:
        """Write the file (atomically)."""
        write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls: type[_F], path: str | Path) -> _F:
        """Read a file; a malformed one raises :class:`InstanceFileError`."""
        data = read_versioned_json(path, cls.file_format, (cls.file_version,))
        return cls.from_dict(data, source=str(path))


def integer_array(value, name: str) -> np.ndarray:
    """``value`` as an int64 array, refusing non-integral numbers instead of truncating them.

    Raises
    ------
    ValueError
        Naming ``name``, if any entry is not a whole number.
    """
    arr = np.asarray(value)
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.bool_)
    ):
        try:
            as_float = arr.astype(float)
        except (TypeError, ValueError, OverflowError):
            raise ValueError(f"{name} must hold integers") from None
        if not np.all(np.isfinite(as_float)) or np.any(as_float != np.round(as_float)):
            raise ValueError(f"{name} must hold whole numbers, got a fractional value")
        if np.any(np.abs(as_float) >= 2.0**63):
            raise ValueError(f"{name} must hold integers of at most 63 bits")
        arr = as_float
    return arr.astype(np.int64)
