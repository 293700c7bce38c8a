"""The batched simulator: B episodes of U UAVs advanced one frame at a time by array operations.

The state is a plain batched structure (:class:`SwarmState`, batch first) and
:meth:`SwarmSimulator.step` is a pure function of (state, moves, clusters): it returns a new
state and never mutates its input. One frame follows SPEC, in order:

1. each UAV picks a move in ``{N, S, E, W, H}`` and a cluster ``k``; a move off the grid or
   into a no-fly cell is taken as hover and reported in ``illegal``;
2. navigation: the UAV moves one cell;
3. service from the new cell: every device of cluster k transmits with eq. (Tx_P) power;
   each (UAV, cluster) service pays its own power, two UAVs on one cluster both pay;
4. relay always succeeds; the UAV-BS gain is reported but enters no cost;
5. AoI: a served cluster's devices get A = 1, every other A = min(A_max, A + 1).

Costs of the frame: AoI term ``sum_d theta_d A_d``, power term ``(zeta / D) sum`` of the powers
of all services, P1 stage cost = their sum, and per-UAV reward
``r_u = -AoI term - (zeta / D_c) * (power of u's own service)``.
Because all devices of a cluster share one AoI, ages are held per cluster, shape (B, C).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import N_MOVES
from .instance import Instance
from .io import integer_array

__all__ = ["SwarmState", "StepResult", "FrameRules", "SwarmSimulator"]


@dataclass(frozen=True)
class SwarmState:
    """State of B episodes (numpy arrays; :class:`~aoi_opt.torch_simulator.TorchSwarmState` holds
    the same fields as torch tensors).

    Attributes
    ----------
    cells : ndarray of int64, shape (B, U)
        Flat cell of each UAV (``i * grid_y + j``).
    ages : ndarray of int64, shape (B, C)
        AoI of each cluster's devices, frames, in ``[1, A_max]``.
    frame : ndarray of int64, shape (B,)
        Frames played so far.
    """

    cells: np.ndarray
    ages: np.ndarray
    frame: np.ndarray

    @property
    def batch(self) -> int:
        return self.cells.shape[0]


@dataclass(frozen=True)
class StepResult:
    """What one frame returns; every array is batch first (torch tensors in
    :class:`~aoi_opt.torch_simulator.TorchStepResult`).

    Attributes
    ----------
    state : SwarmState
        State after the frame.
    aoi_term : ndarray, shape (B,)
        ``sum_d theta_d A_d(t)``.
    power_term : ndarray, shape (B,)
        ``(zeta / D) * sum`` of the powers of every service this frame, objective unit.
    cost : ndarray, shape (B,)
        P1 stage cost, ``aoi_term + power_term``.
    rewards : ndarray, shape (B, U)
        Per-UAV reward of eq. (Reward).
    uav_power : ndarray, shape (B, U)
        Summed device power of each UAV's service, objective unit.
    served : ndarray of bool, shape (B, C)
        Clusters served this frame.
    illegal : ndarray of bool, shape (B, U)
        Moves that were illegal and taken as hover.
    legal : ndarray of bool, shape (B, U, 5)
        Legal moves from the new cells (mask for the next frame).
    bs_gain : ndarray, shape (B, U)
        UAV-BS channel gain from the new cells, linear.
    done : ndarray of bool, shape (B,)
        Whether the horizon T has been reached.
    """

    state: SwarmState
    aoi_term: np.ndarray
    power_term: np.ndarray
    cost: np.ndarray
    rewards: np.ndarray
    uav_power: np.ndarray
    served: np.ndarray
    illegal: np.ndarray
    legal: np.ndarray
    bs_gain: np.ndarray
    done: np.ndarray


class FrameRules:
    """What the numpy and the torch simulator share: an instance's scalars, and the costs and
    result of a frame once its new cells, ages and served clusters are known (SPEC's cost
    terms, written once).

    Subclasses set ``legal_table`` (n_cells, 5) and ``bs_gain_table`` (n_cells,), indexed by
    flat cell, in their own array type.
    """

    def __init__(self, instance: Instance):
        s = instance.scenario
        self.instance = instance
        self.scenario = s
        self.n_uavs = s.uavs
        self.n_clusters = s.n_clusters
        self.horizon = s.horizon
        self.a_max = s.a_max
        self.power_coef = s.zeta / s.devices
        self.reward_power_coef = s.zeta / s.cluster_size

    def _result(self, result_type, state, served, illegal, aoi_term, uav_power):
        """The frame's ``result_type`` (:class:`StepResult` or its torch twin) from the new
        ``state``, ``served`` (B, C), ``illegal`` (B, U), ``aoi_term`` (B,) and ``uav_power``
        (B, U), all batch first in one array type."""
        cells = state.cells
        power_term = self.power_coef * uav_power.sum(axis=1)
        rewards = -aoi_term[:, None] - self.reward_power_coef * uav_power
        return result_type(
            state=state,
            aoi_term=aoi_term,
            power_term=power_term,
            cost=aoi_term + power_term,
            rewards=rewards,
            uav_power=uav_power,
            served=served,
            illegal=illegal,
            legal=self.legal_table[cells],
            bs_gain=self.bs_gain_table[cells],
            done=state.frame >= self.horizon,
        )


class SwarmSimulator(FrameRules):
    """Batched, vectorised frames of one instance.

    Parameters
    ----------
    instance : Instance

    Examples
    --------
    >>> from aoi_opt import Scenario, make_instance
    >>> sim = SwarmSimulator(make_instance(Scenario.preset("small"), seed=0))
    >>> state = sim.reset(batch=4)
    >>> moves = np.full((4, 2), 4); clusters = np.array([[0, 1]] * 4)
    >>> out = sim.step(state, moves, clusters)
    >>> out.state.ages[0].tolist()
    [1, 1, 2, 2]
    """

    def __init__(self, instance: Instance):
        super().__init__(instance)
        grid = instance.grid
        self.next_cell = grid.next_cell
        self.legal_table = grid.legal
        self.service_power = instance.service_power  # (n_cells, C), objective unit
        self.cluster_weights = instance.cluster_weights  # (C,)
        self.bs_gain_table = instance.bs_gain

    def reset(self, batch: int = 1) -> SwarmState:
        """B fresh episodes: every UAV at its start cell, every age ``A_0``."""
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        inst = self.instance
        cells = np.tile(inst.start_flat, (batch, 1))
        ages = np.full((batch, self.n_clusters), self.scenario.a_init, dtype=np.int64)
        return SwarmState(cells, ages, np.zeros(batch, dtype=np.int64))

    def legal_moves(self, state: SwarmState) -> np.ndarray:
        """Legal-move mask of every UAV, shape (B, U, 5)."""
        return self.legal_table[state.cells]

    def step(self, state: SwarmState, moves: np.ndarray, clusters: np.ndarray) -> StepResult:
        """Advance every episode one frame.

        Parameters
        ----------
        state : SwarmState
        moves : array of int, shape (B, U)
            Move indices in ``[0, 5)``: N, S, E, W, H.
        clusters : array of int, shape (B, U)
            Cluster indices in ``[0, C)``.
        """
        moves = integer_array(moves, "moves")
        clusters = integer_array(clusters, "clusters")
        shape = state.cells.shape
        if moves.shape != shape or clusters.shape != shape:
            raise ValueError(f"moves and clusters must have shape {shape}")
        if moves.size and (moves.min() < 0 or moves.max() >= N_MOVES):
            raise ValueError("moves must lie in [0, 5): N, S, E, W, H")
        if clusters.size and (clusters.min() < 0 or clusters.max() >= self.n_clusters):
            raise ValueError(f"clusters must lie in [0, {self.n_clusters})")

        illegal = ~self.legal_table[state.cells, moves]
        cells = self.next_cell[state.cells, moves]  # illegal moves map to the same cell

        batch = shape[0]
        served = np.zeros((batch, self.n_clusters), dtype=bool)
        served[np.arange(batch)[:, None], clusters] = True
        ages = np.where(served, 1, np.minimum(state.ages + 1, self.a_max))

        aoi_term = ages @ self.cluster_weights
        uav_power = self.service_power[cells, clusters]
        new_state = SwarmState(cells, ages, state.frame + 1)
        return self._result(StepResult, new_state, served, illegal, aoi_term, uav_power)
