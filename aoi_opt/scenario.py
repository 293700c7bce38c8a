"""The scenario: every constant of the system model, typed, validated and immutable.

Defaults are the paper's Table I as fixed by SPEC (``beta0_db = -30``, power in mW). A
scenario is pure configuration; :func:`aoi_opt.instance.make_instance` realises it with a
seed into device positions, clusters and start cells.

Examples
--------
>>> s = Scenario()
>>> s.cluster_size, s.n_clusters
(25, 12)
>>> Scenario.preset("small", uavs=3).uavs
3
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

from .errors import ScenarioError
from .geometry import Grid
from .validate import as_cell, as_float, as_int, as_list

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Scenario", "PRESETS"]


def _f(default, doc: str):
    return field(default=default, metadata={"doc": doc})


@dataclass(frozen=True)
class Scenario:
    """Constants of one system model. Units are SI unless a field's name says otherwise."""

    grid_x: int = _f(11, "cells along x (east); the paper's area is 11 x 11 cells")
    grid_y: int = _f(11, "cells along y (north)")
    cell_side: float = _f(100.0, "cell side L_c, m")
    devices: int = _f(300, "number of IoT devices D, uniform over the area")
    uavs: int = _f(10, "number of UAVs U")
    uav_height: float = _f(100.0, "UAV flight height h_u, m")
    uav_speed: float = _f(25.0, "UAV speed v_u, m/s")
    bs_height: float = _f(15.0, "BS antenna height h_BS, m; the BS stands at (0, 0)")
    beta0_db: float = _f(-30.0, "channel gain beta_0 at 1 m, dB (Table I's '30 dB' read as -30)")
    noise_dbm: float = _f(-100.0, "noise power sigma^2, dBm")
    bandwidth: float = _f(1e6, "bandwidth B, Hz")
    packet_bits: float = _f(5e6, "packet size M, bits")
    a_max: int = _f(30, "AoI cap A_max, frames")
    a_init: int = _f(1, "initial AoI A_0 of every device, frames")
    horizon: int = _f(60, "episode length T, frames")
    weights: tuple[float, ...] | None = _f(
        None, "AoI weights theta_d, one per device (non-negative); none means 1/D each"
    )
    zeta: float = _f(5.0, "transmit power penalty zeta")
    power_unit: str = _f("mW", "unit of power in the objective: 'mW' or 'W'")
    rate: float = _f(31.25e6, "transmission rate R_T, bit/s")
    duplex: str = _f("full", "UAV duplex mode: 'full' or 'half'")
    no_fly: tuple[tuple[int, int], ...] = _f(
        ((7, 7), (7, 8), (8, 7), (8, 8)), "no-fly cells (i, j)"
    )
    start: str | tuple[tuple[int, int], ...] = _f(
        "bs",
        "UAV start cells: 'bs' (all in the BS cell), 'random' (drawn per instance), or U cells",
    )
    clusters: int | None = _f(
        None,
        "number of clusters C; none means C = ceil(D / D_c) of at most D_c devices (SPEC);"
        " when set, cluster sizes are free (an explicit assignment may even leave one empty)",
    )

    # ------------------------------------------------------------------ validation
    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _coerce(f.name, getattr(self, f.name)))
        self._validate()

    def _validate(self):
        _require_int(self, "grid_x", 1, 1000)
        _require_int(self, "grid_y", 1, 1000)
        _require_pos(self, "cell_side")
        _require_int(self, "devices", 1, 10**6)
        _require_int(self, "uavs", 1, 10**4)
        _require_pos(self, "uav_height")
        _require_pos(self, "uav_speed")
        _require_finite(self, "bs_height", lo=0.0)
        _require_finite(self, "beta0_db")
        _require_finite(self, "noise_dbm")
        _require_pos(self, "bandwidth")
        _require_pos(self, "packet_bits")
        _require_int(self, "a_max", 1, 10**6)
        _require_int(self, "a_init", 1, self.a_max, hi_name="a_max")
        _require_int(self, "horizon", 1, 10**7)
        _require_finite(self, "zeta", lo=0.0)
        _require_pos(self, "rate")
        if self.power_unit not in ("mW", "W"):
            raise ScenarioError("power_unit", f"got {self.power_unit!r}; allowed: 'mW', 'W'")
        if self.duplex not in ("full", "half"):
            raise ScenarioError("duplex", f"got {self.duplex!r}; allowed: 'full', 'half'")
        if self.weights is not None:
            if len(self.weights) != self.devices:
                raise ScenarioError(
                    "weights",
                    f"has {len(self.weights)} entries; need one per device ({self.devices})",
                )
            if not all(math.isfinite(w) and w >= 0 for w in self.weights):
                raise ScenarioError("weights", "every weight must be finite and >= 0")
        if self.clusters is not None:
            _require_int(self, "clusters", 1, 10**6)
        if self.cluster_size < 1:
            raise ScenarioError(
                "rate",
                f"gives D_c = floor(R_T L_c / (k M v_u)) = {self.cluster_size} devices per cluster;"
                " need D_c >= 1 (raise rate or cell_side, or lower packet_bits or uav_speed)",
            )
        for cell in self.no_fly:
            if not (0 <= cell[0] < self.grid_x and 0 <= cell[1] < self.grid_y):
                raise ScenarioError(
                    "no_fly",
                    f"cell {cell} is off the grid; allowed i in [0, {self.grid_x - 1}],"
                    f" j in [0, {self.grid_y - 1}]",
                )
        grid = self.grid()
        if not grid.allowed.any():
            raise ScenarioError("no_fly", "covers every cell of the grid")
        if not grid.is_connected():
            raise ScenarioError("no_fly", "cuts the grid in two; the free cells must be connected")
        if isinstance(self.start, str):
            if self.start not in ("bs", "random"):
                raise ScenarioError(
                    "start", f"got {self.start!r}; allowed: 'bs', 'random', or a list of U cells"
                )
            if self.start == "bs" and not grid.allowed[grid.flat(grid.bs_cell())]:
                raise ScenarioError("no_fly", f"covers the BS start cell {grid.bs_cell()}")
        else:
            if len(self.start) != self.uavs:
                raise ScenarioError(
                    "start", f"lists {len(self.start)} cells; need one per UAV ({self.uavs})"
                )
            for cell in self.start:
                if not grid.contains(cell):
                    raise ScenarioError("start", f"cell {cell} is off the grid")
                if not grid.allowed[grid.flat(cell)]:
                    raise ScenarioError("no_fly", f"covers the start cell {cell}")

    # ------------------------------------------------------------------ derived
    @property
    def duplex_factor(self) -> int:
        """``k`` of eq. (rate_2): 2 in half duplex, 1 in full duplex."""
        return 2 if self.duplex == "half" else 1

    @property
    def cluster_size(self) -> int:
        """``D_c = floor(R_T L_c / (k M v_u))``, computed in exact decimal arithmetic.

        Each float is read as the decimal it prints as, so 31.25e6 * 100 / (5e6 * 25) is
        exactly 25, never 24.999... floored to 24.
        """
        num = _exact(self.rate) * _exact(self.cell_side)
        den = self.duplex_factor * _exact(self.packet_bits) * _exact(self.uav_speed)
        return math.floor(num / den)

    @property
    def n_clusters(self) -> int:
        """``C``: the field ``clusters`` when set, else ``ceil(D / D_c)``."""
        if self.clusters is not None:
            return self.clusters
        return -(-self.devices // self.cluster_size)

    @property
    def least_aoi_term(self) -> float:
        """The smallest AoI term a frame can have, every device at age 1: ``sum_d theta_d``
        (1 for the default weights 1/D). Average AoI and P1 are never below it."""
        return 1.0 if self.weights is None else float(math.fsum(self.weights))

    @property
    def n_cells(self) -> int:
        return self.grid_x * self.grid_y

    def grid(self) -> Grid:
        """The :class:`~aoi_opt.geometry.Grid` of this scenario."""
        return Grid(self.grid_x, self.grid_y, self.cell_side, self.no_fly)

    # ------------------------------------------------------------------ construction
    @classmethod
    def preset(cls, name: str = "paper", **overrides) -> Scenario:
        """A named preset (see :data:`PRESETS`) with field overrides applied."""
        if not isinstance(name, str) or name not in PRESETS:
            raise ScenarioError("preset", f"unknown preset {name!r}; allowed: {', '.join(PRESETS)}")
        return cls.from_dict({**PRESETS[name], **overrides})

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        """Build from a mapping of field names; an unknown name is an error."""
        known = {f.name for f in dataclasses.fields(cls)}
        for key in data:
            if key not in known:
                raise ScenarioError(key, f"unknown field; known fields: {', '.join(sorted(known))}")
        return cls(**data)

    @classmethod
    def from_toml(cls, path: str | Path, **overrides) -> Scenario:
        """Read a TOML file of field values; an optional key ``preset`` names the base preset."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except OSError as exc:
            raise ScenarioError("scenario", f"cannot read {path}: {exc.strerror}") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ScenarioError("scenario", f"{path} is not valid TOML: {exc}") from None
        if not data:
            raise ScenarioError(
                "scenario",
                f"{path} sets no field; an empty file is no scenario (for the paper's, use --scenario paper)",
            )
        preset = data.pop("preset", "paper")
        return cls.preset(preset, **{**data, **overrides})

    @classmethod
    def resolve(cls, spec: str = "paper", **overrides) -> Scenario:
        """A preset name or a path to a TOML file, with overrides."""
        if spec in PRESETS:
            return cls.preset(spec, **overrides)
        if spec.endswith(".toml") or Path(spec).exists():
            return cls.from_toml(spec, **overrides)
        raise ScenarioError(
            "scenario", f"{spec!r} is neither a preset ({', '.join(PRESETS)}) nor a TOML file"
        )

    def replace(self, **overrides) -> Scenario:
        """A copy with some fields changed (validated again)."""
        return self.from_dict({**self.to_dict(), **overrides})

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready mapping of every field (tuples become lists).

        ``clusters`` is left out when unset, so files and digests made before the field
        existed stay as they were.
        """
        data = json.loads(json.dumps(dataclasses.asdict(self)))
        if data["clusters"] is None:
            del data["clusters"]
        return data

    @staticmethod
    def field_docs() -> dict[str, str]:
        """One-line description of each field, for help texts."""
        return {f.name: f.metadata["doc"] for f in dataclasses.fields(Scenario)}

    @staticmethod
    def parse_field(name: str, text: str) -> Any:
        """Parse a command-line string into a value of field ``name``."""
        kinds = {f.name: f.type for f in dataclasses.fields(Scenario)}
        if name not in kinds:
            raise ScenarioError(name, f"unknown field; known fields: {', '.join(sorted(kinds))}")
        kind = kinds[name]
        try:
            if kind == "int":
                try:
                    return int(text)
                except ValueError:  # "1e3" is 1000; "inf" (and "1e400") fail the range check
                    value = float(text)
                    if not (value.is_integer() or math.isinf(value)):
                        raise
                    return value if math.isinf(value) else int(value)
            if kind == "float":
                return float(text)
            if kind == "str":
                return text
            if name == "start" and text in ("bs", "random"):
                return text
            if name == "weights" and text.lower() in ("none", "uniform"):
                return None
            if name == "clusters" and text.lower() == "none":
                return None
            return json.loads(text)
        except (ValueError, json.JSONDecodeError):
            raise ScenarioError(name, f"cannot parse {text!r} as {kind}") from None


PRESETS: dict[str, dict[str, Any]] = {
    # The paper's Table I (SPEC): 11 x 11 cells, 300 devices, 10 UAVs, 60 frames.
    "paper": {},
    # Small enough to solve exactly: 5 x 5 cells, one no-fly cell, 4 clusters of 25.
    "small": {
        "grid_x": 5,
        "grid_y": 5,
        "devices": 100,
        "uavs": 2,
        "a_max": 6,
        "horizon": 12,
        "no_fly": [[3, 3]],
    },
    # Tiny, for exhaustive dynamic programming: 3 x 3 cells, 2 clusters, 1 UAV.
    "tiny": {
        "grid_x": 3,
        "grid_y": 3,
        "devices": 50,
        "uavs": 1,
        "a_max": 4,
        "horizon": 6,
        "no_fly": [[2, 2]],
    },
}


# ---------------------------------------------------------------------- helpers
def _exact(x: float) -> Fraction:
    return Fraction(repr(float(x)))


def _coerce(name: str, value):
    """Normalise containers to tuples so the dataclass stays hashable and immutable.

    A scalar or a string where a list belongs (``no_fly = 5``) is refused, never iterated.
    """
    cells = "a list of cells [i, j]"
    if name == "no_fly":
        return tuple(
            as_cell(c, name, ScenarioError) for c in as_list(value, name, cells, ScenarioError)
        )
    if name == "start" and not isinstance(value, str):
        what = f"'bs', 'random' or {cells}, one per UAV"
        return tuple(
            as_cell(c, name, ScenarioError) for c in as_list(value, name, what, ScenarioError)
        )
    if name == "weights" and value is not None:
        what = "a list of non-negative numbers, one per device"
        return tuple(
            as_float(w, name, lo=0.0, error=ScenarioError)
            for w in as_list(value, name, what, ScenarioError)
        )
    return value


def _require_int(s, name, lo, hi, hi_name=None):
    bound = f"{hi_name} = {hi}" if hi_name else str(hi)
    try:
        v = as_int(getattr(s, name), name, error=ScenarioError)  # refuses inf, 1e400, 2.5, "3"
    except ScenarioError:
        got = getattr(s, name)
        raise ScenarioError(name, f"got {got!r}; must be an integer in [{lo}, {bound}]") from None
    object.__setattr__(s, name, v)
    if not lo <= v <= hi:
        raise ScenarioError(name, f"got {v}; allowed range [{lo}, {bound}]")


def _require_finite(s, name, lo=None):
    object.__setattr__(s, name, as_float(getattr(s, name), name, lo=lo, error=ScenarioError))


def _require_pos(s, name):
    _require_finite(s, name)
    if getattr(s, name) <= 0:
        raise ScenarioError(name, f"got {getattr(s, name)}; must be > 0")
