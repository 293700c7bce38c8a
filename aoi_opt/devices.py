"""Instances from given device positions and, optionally, a given cluster assignment.

:func:`instance_from_devices` builds an :class:`~aoi_opt.instance.Instance` from positions
(metres, BS at (0, 0)); :func:`read_device_file` reads them from a CSV or JSON file and
:func:`instance_from_device_file` does both (``aoi-opt instance --device-file FILE``).

Rules
-----
- **Devices.** D is the number of positions given; the scenario's ``devices`` becomes D.
- **Clusters.** Without an assignment, the default: balanced clusters by the D_c rule (or
  ``clusters`` of them when that scenario field is set), drawn from the seed exactly as
  :func:`~aoi_opt.instance.make_instance` draws them. With one, its number and sizes are
  free: C is the scenario's ``clusters`` if set, else the file's ``n_clusters``, else the
  largest index + 1; clusters may be empty. An assignment that the D_c rule would give
  anyway (C = ceil(D / D_c), every size in [1, D_c]) leaves ``clusters`` unset, so the
  instance has the digest of the generated one.
- **Start cells.** The scenario's ``start`` is their one source. A file's ``start_cells``
  become the scenario's ``start``; if the scenario already lists other cells, it is refused.
- **Channel constants.** A JSON file's ``scenario`` object may give any scenario field, and
  the channel constants in linear units too: ``beta0`` (channel gain at 1 m, linear) for
  ``beta0_db`` and ``noise_w`` (noise power, W) for ``noise_dbm``. Giving both forms of one
  constant is refused unless they agree to 1e-9.

File formats
------------
CSV: a header row with columns ``x``, ``y`` and optionally ``cluster`` (0-based), one row
per device. JSON::

    {"devices": [[x, y], ...]  or  [{"x": .., "y": .., "cluster": ..}, ...],
     "clusters": [k, ...],             # optional, one per device (or in the device objects)
     "n_clusters": C,                  # optional: C when trailing clusters are empty
     "start_cells": [[i, j], ...],     # optional, one per UAV
     "scenario": {"uavs": 2, "beta0": 1e-3, "noise_w": 1e-13, ...}}   # optional
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InstanceFileError, ScenarioError
from .instance import Instance, default_clusters, start_cells_of
from .scenario import Scenario

__all__ = [
    "DeviceFile",
    "read_device_file",
    "instance_from_devices",
    "instance_from_device_file",
    "linear_channel_fields",
]

_JSON_KEYS = ("devices", "clusters", "n_clusters", "start_cells", "scenario")


@dataclass(frozen=True, eq=False)
class DeviceFile:
    """What a device file gives: positions (D, 2), optional clusters (D,), C, start cells
    (U, 2) and scenario fields (channel constants already in the scenario's dB units)."""

    devices: np.ndarray
    clusters: np.ndarray | None = None
    n_clusters: int | None = None
    start_cells: np.ndarray | None = None
    scenario_fields: dict = field(default_factory=dict)


def linear_channel_fields(fields: dict, source: str = "scenario") -> dict:
    """``fields`` with ``beta0`` (linear) and ``noise_w`` (W) turned into ``beta0_db`` and
    ``noise_dbm``; both forms of one constant must agree to 1e-9 (relative, in dB)."""
    out = dict(fields)
    for linear, db, to_db in (
        ("beta0", "beta0_db", lambda v: 10.0 * math.log10(v)),
        ("noise_w", "noise_dbm", lambda v: 10.0 * math.log10(v) + 30.0),
    ):
        if linear not in out:
            continue
        value = out.pop(linear)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise InstanceFileError(
                f"{source}: field '{linear}' must be a number > 0, got {value!r}"
            )
        if not math.isfinite(value):
            raise InstanceFileError(f"{source}: field '{linear}' must be finite, got {value!r}")
        converted = to_db(float(value))
        if db in out and not math.isclose(float(out[db]), converted, rel_tol=1e-9, abs_tol=1e-9):
            raise InstanceFileError(
                f"{source}: '{linear}' = {value!r} is {converted!r} in {db}, but '{db}' = {out[db]!r}; give one"
            )
        out[db] = converted
    return out


def read_device_file(path: str | Path) -> DeviceFile:
    """Read a CSV (by suffix ``.csv``) or JSON device file; malformed input raises
    :class:`~aoi_opt.errors.InstanceFileError` naming the file and the field."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise InstanceFileError(f"cannot read {path}: {exc.strerror}") from None
    if path.suffix.lower() == ".csv":
        return _read_csv(text, path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InstanceFileError(f"{path} is neither CSV (.csv) nor valid JSON: {exc}") from None
    return _read_json(data, path)


def _read_csv(text: str, path: Path) -> DeviceFile:
    rows = list(csv.reader(line for line in text.splitlines() if line.strip()))
    if not rows:
        raise InstanceFileError(
            f"{path}: empty; need a header x,y[,cluster] and one row per device"
        )
    header = [h.strip().lower() for h in rows[0]]
    unknown = [h for h in header if h not in ("x", "y", "cluster")]
    if unknown or "x" not in header or "y" not in header or len(set(header)) != len(header):
        raise InstanceFileError(
            f"{path}: header {rows[0]}; need columns x, y and optionally cluster"
        )
    col = {h: i for i, h in enumerate(header)}
    xy, labels = [], []
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise InstanceFileError(
                f"{path}: line {n} has {len(row)} values, the header {len(header)}"
            )
        try:
            xy.append([float(row[col["x"]]), float(row[col["y"]])])
            if "cluster" in col:
                labels.append(_label(row[col["cluster"]]))
        except ValueError:
            raise InstanceFileError(
                f"{path}: line {n}: x, y must be numbers and cluster an integer >= 0"
            ) from None
    if not xy:
        raise InstanceFileError(f"{path}: no device rows")
    return DeviceFile(devices=_positions(xy, path), clusters=np.array(labels) if labels else None)


def _label(text) -> int:
    value = float(text)
    if not value.is_integer() or value < 0:
        raise ValueError
    return int(value)


def _positions(xy, path) -> np.ndarray:
    arr = np.asarray(xy, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2 or not np.isfinite(arr).all():
        raise InstanceFileError(f"{path}: field 'devices' must be finite [x, y] pairs")
    return arr


def _read_json(data, path: Path) -> DeviceFile:
    if not isinstance(data, dict) or "devices" not in data:
        raise InstanceFileError(f"{path}: need a JSON object with field 'devices'")
    unknown = [k for k in data if k not in _JSON_KEYS]
    if unknown:
        raise InstanceFileError(
            f"{path}: unknown field(s) {', '.join(unknown)}; known: {', '.join(_JSON_KEYS)}"
        )
    devices = data["devices"]
    labels = data.get("clusters")
    try:
        if devices and all(isinstance(d, dict) for d in devices):
            xy = [[float(d["x"]), float(d["y"])] for d in devices]
            given = [d.get("cluster") for d in devices]
            if any(g is not None for g in given):
                if labels is not None:
                    raise InstanceFileError(
                        f"{path}: clusters given twice (per device and in 'clusters')"
                    )
                if any(g is None for g in given):
                    raise InstanceFileError(f"{path}: every device needs a 'cluster', or none")
                labels = given
        else:
            xy = devices
        positions = _positions(xy, path)
        if labels is not None:
            labels = np.array([_label(k) for k in labels])
    except (KeyError, TypeError, ValueError):
        raise InstanceFileError(
            f"{path}: field 'devices' must hold [x, y] pairs or {{x, y[, cluster]}} objects,"
            " and clusters integers >= 0"
        ) from None
    fields = data.get("scenario") or {}
    if not isinstance(fields, dict):
        raise InstanceFileError(f"{path}: field 'scenario' must be an object")
    n_clusters = data.get("n_clusters")
    if n_clusters is not None and (
        isinstance(n_clusters, bool) or not isinstance(n_clusters, int) or n_clusters < 1
    ):
        raise InstanceFileError(
            f"{path}: field 'n_clusters' must be an integer >= 1, got {n_clusters!r}"
        )
    starts = data.get("start_cells")
    return DeviceFile(
        devices=positions,
        clusters=labels,
        n_clusters=n_clusters,
        start_cells=None if starts is None else np.asarray(starts),
        scenario_fields=linear_channel_fields(fields, f"{path}: scenario"),
    )


def instance_from_devices(
    scenario: Scenario,
    devices,
    clusters=None,
    start_cells=None,
    seed: int | None = None,
    n_clusters: int | None = None,
) -> Instance:
    """An instance of ``scenario`` with the given devices (and clusters, start cells).

    Parameters
    ----------
    scenario : Scenario
        Its ``devices`` becomes ``len(devices)``; see the module docstring for the rest.
    devices : array-like, shape (D, 2)
        Positions, metres, BS at (0, 0).
    clusters : array-like of int, shape (D,), optional
        Cluster of each device (0-based); default the balanced D_c rule, drawn from ``seed``.
    start_cells : array-like of int, shape (U, 2), optional
        Start cells; they become the scenario's ``start``.
    seed : int, optional
        Seed of the default clustering and of ``start = "random"`` (as make_instance).
    n_clusters : int, optional
        C of a given assignment when its last clusters are empty.

    Raises
    ------
    ScenarioError
        Naming the field that is inconsistent (start cells, cluster count, weights, ...).
    """
    positions = np.asarray(devices, dtype=float)
    if positions.ndim != 2 or positions.shape[1:] != (2,) or len(positions) < 1:
        raise ScenarioError(
            "devices", f"need [x, y] positions, shape (D, 2); got {positions.shape}"
        )
    s = scenario
    if s.devices != len(positions):
        s = s.replace(devices=len(positions))
    if start_cells is not None:
        cells = [[int(i), int(j)] for i, j in np.asarray(start_cells).reshape(-1, 2)]
        if not isinstance(s.start, str) and [list(c) for c in s.start] != cells:
            raise ScenarioError(
                "start_cells",
                f"{cells} disagree with scenario field 'start' = {[list(c) for c in s.start]}; give one",
            )
        s = s.replace(start=cells)
    if clusters is None:
        labels = default_clusters(s, positions, seed)
    else:
        labels = np.asarray(clusters)
        if labels.shape != (len(positions),):
            raise ScenarioError("clusters", f"need one cluster per device ({len(positions)})")
        if labels.size and labels.min() < 0:
            raise ScenarioError("clusters", "cluster indices must be >= 0")
        count = s.clusters or n_clusters or int(labels.max()) + 1
        if n_clusters is not None and s.clusters is not None and n_clusters != s.clusters:
            raise ScenarioError(
                "clusters", f"the file says n_clusters = {n_clusters}, the scenario {s.clusters}"
            )
        if labels.max() >= count:
            raise ScenarioError(
                "clusters", f"index {int(labels.max())} not in [0, {count - 1}] (C = {count})"
            )
        if s.clusters is None:
            s = s.replace(clusters=None if _by_default_rule(s, labels, count) else count)
    return Instance(s, seed, positions, labels, start_cells_of(s, seed))


def _by_default_rule(s: Scenario, labels: np.ndarray, count: int) -> bool:
    """True if the D_c rule allows this assignment: C = ceil(D / D_c), sizes in [1, D_c]."""
    sizes = np.bincount(labels, minlength=count)
    return count == s.n_clusters and sizes.min() >= 1 and sizes.max() <= s.cluster_size


def instance_from_device_file(
    path: str | Path, scenario: Scenario | None = None, seed: int | None = None
) -> Instance:
    """:func:`read_device_file` then :func:`instance_from_devices`; the file's scenario
    fields apply over ``scenario`` (default: the paper's)."""
    got = read_device_file(path)
    base = scenario if scenario is not None else Scenario()
    try:
        s = base.replace(devices=len(got.devices), **got.scenario_fields)
        return instance_from_devices(
            s, got.devices, got.clusters, got.start_cells, seed=seed, n_clusters=got.n_clusters
        )
    except ScenarioError as exc:
        raise InstanceFileError(f"{path}: {exc}") from None
