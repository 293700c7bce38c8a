"""The batched simulator in torch: :class:`~aoi_opt.simulator.SwarmSimulator`'s frames on a
torch device, so that a learner on a GPU steps its episodes without a host round trip.

:class:`TorchSwarmSimulator` mirrors the numpy simulator field for field: the same state
layout (:class:`TorchSwarmState`: cells (B, U), ages (B, C), frame (B,), int64), the same
:class:`TorchStepResult` fields, the same frame of SPEC (illegal moves taken as hover and
reported, every (UAV, cluster) service paying its own power, ages capped at A_max). Every
table is made once per instance, as device tensors, in ``__init__``; one :meth:`step` is a
couple of dozen tensor operations over the whole batch, with no Python loop over episodes or UAVs.

Equality with numpy (``tests/test_torch_simulator.py``):

- states (cells, ages, frame) and the integer and boolean results (served, illegal, legal,
  done) are equal, on every device and in either dtype;
- in float64 the looked-up results (``uav_power``, ``bs_gain``) are equal too;
- the summed results (``aoi_term`` = a C-term dot product, ``power_term`` = a U-term sum, and
  ``cost`` and ``rewards`` built on them) are sums whose order numpy's BLAS and torch choose
  apart, so they may differ in the last bits: every term is non-negative, so each side is
  within ``n eps`` of the exact sum, and :attr:`TorchSwarmSimulator.rtol` (``(2 n + 4) eps`` of
  the dtype, n = max(C, U)) bounds the relative difference of every float field. Float64
  gives 6.2e-15 at the paper's scale (C = 12, U = 10), float32 3.3e-6.

Validation: shapes, dtypes and devices of the actions are checked without touching their
values; the range check (moves in [0, 5), clusters in [0, C)) reads one boolean back from
the device, which is a host sync. A trainer that makes its actions from masks on the device
passes ``check=False`` to :meth:`step` and syncs never.

Importing this module imports torch; ``import aoi_opt`` does not.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

from .geometry import N_MOVES
from .instance import Instance
from .io import integer_array
from .simulator import FrameRules, StepResult, SwarmState

__all__ = ["TorchSwarmState", "TorchStepResult", "TorchSwarmSimulator", "usable_device"]

#: Float dtypes the simulator computes in.
DTYPES = (torch.float64, torch.float32)


@dataclass(frozen=True)
class TorchSwarmState(SwarmState):
    """State of B episodes on a torch device: the fields of :class:`SwarmState` (cells (B, U),
    ages (B, C), frame (B,)) as int64 tensors."""

    def numpy(self) -> SwarmState:
        """The same state as numpy arrays (a copy to the host)."""
        return SwarmState(*(_host(getattr(self, f.name)) for f in fields(self)))


@dataclass(frozen=True)
class TorchStepResult(StepResult):
    """What one frame returns, batch first: the fields, shapes and meaning of
    :class:`StepResult` as tensors (``state`` a :class:`TorchSwarmState`).

    Float fields are in the simulator's dtype, indices int64, masks bool.
    """

    def numpy(self) -> StepResult:
        """The same result as numpy arrays (a copy to the host)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values = {k: v.numpy() if k == "state" else _host(v) for k, v in values.items()}
        return StepResult(**values)


def _host(x: torch.Tensor) -> np.ndarray:
    return x.detach().cpu().numpy()


def usable_device(device: str | torch.device) -> torch.device:
    """``torch.device(device)`` with its index filled in, refused where this machine lacks it.

    Raises
    ------
    ValueError
        Naming ``device``: an unknown name, CUDA or MPS where there is none, an index beyond
        the devices present.
    """
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(
            f"device {device!r} is not a torch device ({exc}); e.g. cpu, cuda"
        ) from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"device {device!r}: CUDA is not available here (torch {torch.__version__}); use cpu"
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(
                f"device {device!r}: this machine has {torch.cuda.device_count()} CUDA device(s),"
                f" indices 0..{torch.cuda.device_count() - 1}"
            )
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"device {device!r}: MPS is not available here; use cpu")
    try:
        return torch.empty(0, device=dev).device  # "cuda" -> "cuda:0", so devices compare equal
    except (RuntimeError, AssertionError) as exc:
        raise ValueError(f"device {device!r} cannot be used here: {exc}") from None


class TorchSwarmSimulator(FrameRules):
    """Batched frames of one instance on a torch device, equal to :class:`SwarmSimulator`'s.

    Parameters
    ----------
    instance : Instance
    device : str or torch.device
        Where the tables, states and results live (``cpu``, ``cuda``, ``cuda:N``, ``mps``).
    dtype : torch.float64 or torch.float32
        Dtype of the float results; float64 (default) equals numpy up to :attr:`rtol`.

    Attributes
    ----------
    rtol : float
        Bound on ``|torch - numpy| / |numpy|`` of every float result of this instance.

    Examples
    --------
    >>> from aoi_opt import Scenario, make_instance
    >>> sim = TorchSwarmSimulator(make_instance(Scenario.preset("small"), seed=0))
    >>> state = sim.reset(batch=4)
    >>> moves = torch.full((4, 2), 4); clusters = torch.tensor([[0, 1]] * 4)
    >>> out = sim.step(state, moves, clusters)
    >>> out.state.ages[0].tolist()
    [1, 1, 2, 2]
    """

    def __init__(
        self,
        instance: Instance,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float64,
    ):
        if dtype not in DTYPES:
            raise ValueError(f"dtype must be torch.float64 or torch.float32, got {dtype}")
        super().__init__(instance)
        s = instance.scenario
        self.device = usable_device(device)
        self.dtype = dtype
        self.rtol = (2 * max(s.n_clusters, s.uavs) + 4) * torch.finfo(dtype).eps
        self._make_tables(instance)

    def _make_tables(self, instance: Instance) -> None:
        """Every lookup of a frame, flattened to one axis so that each is one gather."""
        grid = instance.grid

        def put(array, dtype):
            return torch.as_tensor(np.ascontiguousarray(array), dtype=dtype, device=self.device)

        self.legal_table = put(grid.legal, torch.bool)  # (n_cells, 5)
        self._legal_flat = self.legal_table.reshape(-1)  # [cell * 5 + move]
        self._next_flat = put(grid.next_cell, torch.int64).reshape(-1)  # [cell * 5 + move]
        self._power_flat = put(instance.service_power, self.dtype).reshape(-1)  # [cell * C + k]
        self.cluster_weights = put(instance.cluster_weights, self.dtype)  # (C,)
        self.bs_gain_table = put(instance.bs_gain, self.dtype)  # (n_cells,)
        self.start_cells = put(instance.start_flat, torch.int64)  # (U,)

    # ------------------------------------------------------------------ states
    def reset(self, batch: int = 1) -> TorchSwarmState:
        """B fresh episodes: every UAV at its start cell, every age ``A_0``."""
        if isinstance(batch, bool) or not isinstance(batch, int | np.integer) or batch < 1:
            raise ValueError(f"batch must be an integer >= 1, got {batch!r}")
        cells = self.start_cells.expand(int(batch), -1).clone()
        ages = torch.full(
            (int(batch), self.n_clusters),
            self.scenario.a_init,
            dtype=torch.int64,
            device=self.device,
        )
        return TorchSwarmState(
            cells, ages, torch.zeros(int(batch), dtype=torch.int64, device=self.device)
        )

    def state_from_numpy(self, state: SwarmState) -> TorchSwarmState:
        """A numpy :class:`SwarmState` as a state on this simulator's device (a copy)."""
        return TorchSwarmState(
            *(
                torch.as_tensor(
                    np.asarray(getattr(state, f.name), dtype=np.int64), device=self.device
                )
                for f in fields(TorchSwarmState)
            )
        )

    def legal_moves(self, state: TorchSwarmState) -> torch.Tensor:
        """Legal-move mask of every UAV, bool, shape (B, U, 5)."""
        return self.legal_table[self._check_state(state).cells]

    # ------------------------------------------------------------------ one frame
    def step(self, state: TorchSwarmState, moves, clusters, check: bool = True) -> TorchStepResult:
        """Advance every episode one frame; a pure function, ``state`` is not changed.

        Parameters
        ----------
        state : TorchSwarmState
        moves : integer Tensor on this device (or array-like), shape (B, U)
            Move indices in ``[0, 5)``: N, S, E, W, H.
        clusters : integer Tensor on this device (or array-like), shape (B, U)
            Cluster indices in ``[0, C)``.
        check : bool
            Check that moves and clusters lie in range (one host sync); shapes, dtypes and
            devices are checked either way.
        """
        self._check_state(state)
        shape = tuple(state.cells.shape)
        moves = self._actions(moves, "moves", shape, N_MOVES, check)
        clusters = self._actions(clusters, "clusters", shape, self.n_clusters, check)

        at = state.cells * N_MOVES + moves
        illegal = ~self._legal_flat[at]
        cells = self._next_flat[at]  # illegal moves map to the same cell

        served = torch.zeros((shape[0], self.n_clusters), dtype=torch.bool, device=self.device)
        served.scatter_(1, clusters, True)
        ages = torch.where(served, 1, torch.clamp_max(state.ages + 1, self.a_max))

        aoi_term = ages.to(self.dtype) @ self.cluster_weights
        uav_power = self._power_flat[cells * self.n_clusters + clusters]
        new_state = TorchSwarmState(cells, ages, state.frame + 1)
        return self._result(TorchStepResult, new_state, served, illegal, aoi_term, uav_power)

    # ------------------------------------------------------------------ input checks
    def _check_state(self, state) -> TorchSwarmState:
        if not isinstance(state, TorchSwarmState):
            raise ValueError(
                f"state must be a TorchSwarmState, got {type(state).__name__}"
                " (convert a numpy SwarmState with state_from_numpy)"
            )
        if state.cells.device != self.device:
            raise ValueError(
                f"state is on {state.cells.device}; this simulator runs on {self.device}"
            )
        return state

    def _actions(self, value, name: str, shape: tuple, high: int, check: bool) -> torch.Tensor:
        """``value`` as an int64 tensor of ``shape`` on this device, with ``name`` in errors."""
        if isinstance(value, torch.Tensor):
            if value.dtype.is_floating_point or value.dtype.is_complex or value.dtype == torch.bool:
                raise ValueError(f"{name} must be an integer tensor, got {value.dtype}")
            if value.device != self.device:
                raise ValueError(
                    f"{name} are on {value.device}; this simulator runs on {self.device}"
                )
            value = value.to(torch.int64)
        else:  # array-likes go through the numpy simulator's check, then to the device
            value = torch.as_tensor(integer_array(value, name), device=self.device)
        if tuple(value.shape) != shape:
            raise ValueError(f"{name} must have shape (B, U) = {shape}, got {tuple(value.shape)}")
        if check and value.numel() and bool(((value < 0) | (value >= high)).any()):
            allowed = "[0, 5): N, S, E, W, H" if name == "moves" else f"[0, {high})"
            bad = value[(value < 0) | (value >= high)][0].item()
            raise ValueError(f"{name} must lie in {allowed}, got {bad}")
        return value
