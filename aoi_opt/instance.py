"""An instance: a scenario realised with a seed, plus the tables the simulator looks up.

An instance fixes device positions (uniform over the area), balanced clusters and the UAV
start cells. It precomputes, for every (cell, cluster) pair, the summed transmit power of the
cluster's devices when served from that cell, so that a frame of the simulator is a handful
of array lookups.

File format (``format = "aoi-opt/instance"``, ``version = 1``)::

    {"format": "aoi-opt/instance", "version": 1, "seed": 0,
     "scenario": {...every Scenario field...},
     "devices": [[x, y], ...],            # D positions, metres, BS at (0, 0)
     "cluster_of_device": [k, ...],       # D cluster indices in [0, C)
     "start_cells": [[i, j], ...]}        # U start cells
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import channel
from .clustering import balanced_clusters
from .errors import InstanceFileError, ScenarioError
from .geometry import Grid
from .io import VersionedFile, integer_array
from .resources import require_instance_memory
from .scenario import Scenario

__all__ = [
    "Instance",
    "make_instance",
    "start_cells_of",
    "default_clusters",
    "INSTANCE_FORMAT",
    "INSTANCE_VERSION",
]

INSTANCE_FORMAT = "aoi-opt/instance"
INSTANCE_VERSION = 1


@dataclass(frozen=True, eq=False)
class Instance(VersionedFile):
    """A realised scenario.

    Attributes
    ----------
    scenario : Scenario
    seed : int or None
        Seed it was made with (None for a hand-made instance).
    devices : ndarray, shape (D, 2)
        Device positions, metres.
    cluster_of_device : ndarray of int64, shape (D,)
    start_cells : ndarray of int64, shape (U, 2)
        Start cell ``(i, j)`` of each UAV.
    """

    file_format = INSTANCE_FORMAT
    file_version = INSTANCE_VERSION

    scenario: Scenario
    seed: int | None
    devices: np.ndarray
    cluster_of_device: np.ndarray
    start_cells: np.ndarray

    def __post_init__(self):
        s = self.scenario
        require_instance_memory(s, clustering=False)
        devices = np.asarray(self.devices, dtype=float)
        labels = _indices(self.cluster_of_device, "cluster_of_device")
        starts = _indices(self.start_cells, "start_cells").reshape(-1, 2)
        if devices.shape != (s.devices, 2) or not np.isfinite(devices).all():
            raise ScenarioError("devices", f"need {s.devices} finite [x, y] positions")
        if labels.shape != (s.devices,):
            raise ScenarioError("cluster_of_device", f"need {s.devices} cluster indices")
        if labels.min() < 0 or labels.max() >= s.n_clusters:
            raise ScenarioError("cluster_of_device", f"indices must lie in [0, {s.n_clusters - 1}]")
        sizes = np.bincount(labels, minlength=s.n_clusters)
        if s.clusters is None and (sizes.max() > s.cluster_size or sizes.min() < 1):
            raise ScenarioError(
                "cluster_of_device",
                f"cluster sizes {sizes.min()}..{sizes.max()}; each must be in [1, D_c = {s.cluster_size}]"
                " (set scenario field 'clusters' to free the number and sizes of clusters)",
            )
        if len(starts) != s.uavs:
            raise ScenarioError("start_cells", f"need one cell per UAV ({s.uavs})")
        grid = s.grid()
        for c in starts:
            if not grid.contains(c) or not grid.allowed[grid.flat(c)]:
                raise ScenarioError("start_cells", f"cell {tuple(c)} is off the grid or no-fly")
        _check_start_rule(s, starts)
        for name, arr in (
            ("devices", devices),
            ("cluster_of_device", labels),
            ("start_cells", starts),
        ):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    # ------------------------------------------------------------------ derived tables
    @cached_property
    def grid(self) -> Grid:
        return self.scenario.grid()

    @property
    def n_clusters(self) -> int:
        return self.scenario.n_clusters

    @cached_property
    def cluster_sizes(self) -> np.ndarray:
        """Devices per cluster, shape (C,)."""
        return np.bincount(self.cluster_of_device, minlength=self.n_clusters)

    @cached_property
    def device_weights(self) -> np.ndarray:
        """``theta_d``, shape (D,)."""
        s = self.scenario
        if s.weights is None:
            return np.full(s.devices, 1.0 / s.devices)
        return np.asarray(s.weights, dtype=float)

    @cached_property
    def cluster_weights(self) -> np.ndarray:
        """Summed ``theta_d`` of each cluster, shape (C,): AoI term = ``cluster_weights @ ages``."""
        return np.bincount(
            self.cluster_of_device, weights=self.device_weights, minlength=self.n_clusters
        )

    @cached_property
    def device_power_w(self) -> np.ndarray:
        """Transmit power of each device when served from each cell, W, shape (n_cells, D)."""
        return channel.device_power(
            self.scenario, self.grid.centres[:, None, :], self.devices[None]
        )

    @cached_property
    def service_power_w(self) -> np.ndarray:
        """Summed device power of serving cluster k from cell c, W, shape (n_cells, C)."""
        one_hot = np.eye(self.n_clusters)[self.cluster_of_device]  # (D, C)
        return self.device_power_w @ one_hot

    @cached_property
    def service_power(self) -> np.ndarray:
        """:attr:`service_power_w` in the objective's power unit, shape (n_cells, C)."""
        return self.service_power_w * channel.power_scale(self.scenario)

    @cached_property
    def service_cost(self) -> np.ndarray:
        """Power term one service adds to a frame's cost, ``(zeta / D) * service_power``,
        objective unit, shape (n_cells, C); read-only (shared by the solvers and bounds)."""
        s = self.scenario
        cost = self.service_power * (s.zeta / s.devices)
        cost.setflags(write=False)
        return cost

    @cached_property
    def flyable_service_cost(self) -> np.ndarray:
        """:attr:`service_cost` with ``inf`` on no-fly cells, so that a least cost over cells
        never picks one; shape (n_cells, C), read-only."""
        cost = np.where(self.grid.allowed[:, None], self.service_cost, np.inf)
        cost.setflags(write=False)
        return cost

    @cached_property
    def bs_gain(self) -> np.ndarray:
        """UAV-BS channel gain from each cell, linear, shape (n_cells,)."""
        return channel.bs_gain(self.scenario, self.grid.centres)

    @cached_property
    def start_flat(self) -> np.ndarray:
        """Flat start cell of each UAV, shape (U,)."""
        return self.start_cells[:, 0] * self.scenario.grid_y + self.start_cells[:, 1]

    @cached_property
    def digest(self) -> str:
        """SHA-256 of the canonical JSON of the instance (seed excluded), 16 hex digits."""
        body = self.to_dict()
        body.pop("seed")
        if _all_at_bs(self.scenario, self.scenario.start):  # same instance as start = "bs"
            body["scenario"]["start"] = "bs"
        text = json.dumps(body, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        return {
            "format": INSTANCE_FORMAT,
            "version": INSTANCE_VERSION,
            "seed": self.seed,
            "scenario": self.scenario.to_dict(),
            "devices": self.devices.tolist(),
            "cluster_of_device": self.cluster_of_device.tolist(),
            "start_cells": self.start_cells.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict, source: str = "instance") -> Instance:
        """Build from an instance file body (:meth:`to_dict`); ``source`` names it in errors."""
        path = source
        if not isinstance(data, dict):
            raise InstanceFileError(f"{path}: an instance must be a JSON object")
        if data.get("format", INSTANCE_FORMAT) != INSTANCE_FORMAT or data.get(
            "version", INSTANCE_VERSION
        ) not in (INSTANCE_VERSION,):
            raise InstanceFileError(
                f"{path}: not an {INSTANCE_FORMAT} version {INSTANCE_VERSION} body"
            )
        missing = [
            k for k in ("scenario", "devices", "cluster_of_device", "start_cells") if k not in data
        ]
        if missing:
            raise InstanceFileError(f"{path}: missing field(s) {', '.join(missing)}")
        seed = data.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise InstanceFileError(
                f"{path}: field 'seed' must be an integer or null, got {seed!r}"
            )
        if not isinstance(data["scenario"], dict):
            raise InstanceFileError(f"{path}: field 'scenario' must be an object")
        try:
            return cls(
                scenario=Scenario.from_dict(data["scenario"]),
                seed=data.get("seed"),
                devices=np.asarray(data["devices"], dtype=float),
                cluster_of_device=data["cluster_of_device"],
                start_cells=data["start_cells"],
            )
        except ScenarioError as exc:
            raise InstanceFileError(f"{path}: {exc}") from None
        except (TypeError, ValueError, OverflowError) as exc:
            raise InstanceFileError(f"{path}: malformed arrays ({exc})") from None


def _indices(value, name: str) -> np.ndarray:
    try:
        return integer_array(value, name)
    except ValueError as exc:
        raise ScenarioError(name, str(exc)) from None


def _all_at_bs(s: Scenario, cells) -> bool:
    if isinstance(cells, str):
        return False
    bs = tuple(int(x) for x in s.grid().bs_cell())
    return len(cells) == s.uavs and all(tuple(int(x) for x in c) == bs for c in cells)


def _check_start_rule(s: Scenario, starts: np.ndarray) -> None:
    """The scenario's ``start`` is the one source of the start cells: refuse others.

    ``"bs"`` and a list of cells fix them; ``"random"`` accepts any allowed cells (they are
    that instance's draw).
    """
    if s.start == "random":
        return
    expected = np.tile(s.grid().bs_cell(), (s.uavs, 1)) if s.start == "bs" else np.array(s.start)
    if not np.array_equal(starts, expected):
        raise ScenarioError(
            "start_cells",
            f"{starts.tolist()} disagree with scenario field 'start' = {_start_text(s.start)}"
            " (the scenario's start is the one source: set start to these cells or to 'random')",
        )


def _start_text(start) -> str:
    return repr(start) if isinstance(start, str) else json.dumps([list(c) for c in start])


def start_cells_of(s: Scenario, seed: int | None) -> np.ndarray:
    """Start cells by the scenario's ``start`` rule, shape (U, 2); ``"random"`` draws them
    from the third child stream of ``SeedSequence(seed)``, as :func:`make_instance` does."""
    grid = s.grid()
    if s.start == "bs":
        return np.tile(grid.bs_cell(), (s.uavs, 1))
    if s.start == "random":
        free = np.flatnonzero(grid.allowed)
        start_ss = np.random.SeedSequence(0 if seed is None else seed).spawn(3)[2]
        return grid.coords[np.random.default_rng(start_ss).choice(free, size=s.uavs)]
    return np.array(s.start)


def default_clusters(s: Scenario, devices: np.ndarray, seed: int | None) -> np.ndarray:
    """Balanced clusters of ``devices`` (the D_c rule, or ``clusters`` of them if set), from
    the second child stream of ``SeedSequence(seed)``, as :func:`make_instance` does."""
    if s.n_clusters > len(devices):
        raise ScenarioError(
            "clusters",
            f"{s.n_clusters} balanced clusters of {len(devices)} devices; need clusters <= devices"
            " (give a cluster assignment to leave clusters empty)",
        )
    clu_ss = np.random.SeedSequence(0 if seed is None else seed).spawn(3)[1]
    return balanced_clusters(devices, s.n_clusters, np.random.default_rng(clu_ss))


def make_instance(scenario: Scenario | None = None, seed: int = 0) -> Instance:
    """Realise ``scenario`` (default: the paper's) with ``seed``.

    Devices, clusters and start cells draw from independent child streams of
    ``numpy.random.SeedSequence(seed)``, so changing the start rule leaves the devices alone.
    """
    s = scenario if scenario is not None else Scenario()
    require_instance_memory(s)  # refuse a size that cannot fit, before drawing anything
    dev_ss = np.random.SeedSequence(seed).spawn(3)[0]
    half = np.array([s.grid_x, s.grid_y]) * s.cell_side / 2
    devices = np.random.default_rng(dev_ss).uniform(-half, half, size=(s.devices, 2))
    labels = default_clusters(s, devices, seed)
    return Instance(s, int(seed), devices, labels, start_cells_of(s, seed))
