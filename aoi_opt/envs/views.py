"""What a learner sees and does: the spaces and the batched observations of both views.

One piece of code builds every observation, so the single environments (batch 1), the
vector environment (batch B) and :mod:`aoi_opt.adapter` (which feeds an external model from
a simulator state) can never disagree.

- The **joint view** (``aoi_opt/UAVSwarm-v1``, the centralised learner at the BS): every
  UAV's cell, the ages and a mask over the whole flattened action; the action is
  ``[move_0, cluster_0, move_1, cluster_1, ...]`` (``MultiDiscrete([5, C] * U)``).
- The **agent view** (``uav_swarm_v1``, one agent per UAV): the agent's own cell, a one-hot
  agent index (so one shared network can tell the agents apart), the ages and a mask over the
  agent's ``Discrete(5 C)`` action ``a = move * C + cluster``.

All builders are batch first: states of B episodes give arrays of shape ``(B, ...)``
(joint) or ``(B, U, ...)`` (agent).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from .. import actions as codec
from ..errors import FieldError
from ..geometry import N_MOVES
from ..instance import Instance
from ..simulator import StepResult, SwarmSimulator, SwarmState

__all__ = [
    "EnvArgumentError",
    "aoi_box",
    "aoi_view",
    "joint_action_space",
    "joint_observation_space",
    "joint_mask",
    "joint_observation",
    "split_joint_action",
    "agent_observation_space",
    "agent_observation",
    "null_result",
    "joint_info",
    "agent_infos",
]


class EnvArgumentError(FieldError):
    """An environment argument (not a scenario field) or an action is out of range."""

    kind = "environment argument"


# ---------------------------------------------------------------------- ages
def aoi_box(instance: Instance, resolution: str) -> spaces.Box:
    """Observation space of the ages: ``Box(1, A_max)`` of shape (C,) or (D,), float32."""
    s = instance.scenario
    size = s.n_clusters if resolution == "cluster" else s.devices
    return spaces.Box(low=1.0, high=float(s.a_max), shape=(size,), dtype=np.float32)


def aoi_view(instance: Instance, ages: np.ndarray, resolution: str) -> np.ndarray:
    """Ages as observed, float32: per cluster, shape (..., C), or per device, shape (..., D)."""
    ages = np.asarray(ages)
    if resolution == "device":
        ages = ages[..., instance.cluster_of_device]
    return ages.astype(np.float32)  # always a fresh array


# ---------------------------------------------------------------------- joint view
def joint_action_space(instance: Instance) -> spaces.MultiDiscrete:
    """``MultiDiscrete([5, C] * U)``: entry ``2u`` is UAV u's move, ``2u + 1`` its cluster."""
    s = instance.scenario
    return spaces.MultiDiscrete(np.tile(np.array([N_MOVES, s.n_clusters], dtype=np.int64), s.uavs))


def joint_observation_space(instance: Instance, resolution: str) -> spaces.Dict:
    """``Dict(cells: MultiDiscrete([gx, gy] * U), aoi: Box, action_mask: MultiBinary(U (5 + C)))``."""
    s = instance.scenario
    return spaces.Dict(
        {
            "cells": spaces.MultiDiscrete(
                np.tile(np.array([s.grid_x, s.grid_y], dtype=np.int64), s.uavs)
            ),
            "aoi": aoi_box(instance, resolution),
            "action_mask": spaces.MultiBinary(s.uavs * (N_MOVES + s.n_clusters)),
        }
    )


def joint_mask(legal: np.ndarray, n_clusters: int) -> np.ndarray:
    """Mask over the flattened joint action, the layout sb3-contrib's MaskablePPO expects.

    Parameters
    ----------
    legal : array of bool, shape (B, U, 5)
        Legal moves of each UAV.
    n_clusters : int
        ``C``; every cluster may always be served.

    Returns
    -------
    ndarray of bool, shape (B, U * (5 + C)): per UAV its 5 move entries then its C cluster
    entries, UAV by UAV (the concatenation of the masks of the ``MultiDiscrete`` entries).
    """
    legal = np.asarray(legal, dtype=bool)
    b, u, _ = legal.shape
    clusters = np.ones((b, u, n_clusters), dtype=bool)
    return np.concatenate([legal, clusters], axis=2).reshape(b, u * (N_MOVES + n_clusters))


def joint_observation(sim: SwarmSimulator, state: SwarmState, resolution: str) -> dict:
    """Joint observations of B episodes: ``cells`` (B, 2U) int64, ``aoi`` (B, C|D) float32,
    ``action_mask`` (B, U (5 + C)) int8."""
    inst = sim.instance
    cells = inst.grid.coords[state.cells]  # (B, U, 2)
    return {
        "cells": cells.reshape(state.batch, -1).astype(np.int64),
        "aoi": aoi_view(inst, state.ages, resolution),
        "action_mask": joint_mask(sim.legal_moves(state), sim.n_clusters).astype(np.int8),
    }


def split_joint_action(action, n_uavs: int, n_clusters: int) -> tuple[np.ndarray, np.ndarray]:
    """Moves and clusters, each (B, U) int64, of joint actions of shape (B, 2U).

    Integer-valued floats are accepted (some learners return them); anything else outside
    ``MultiDiscrete([5, C] * U)`` raises :class:`EnvArgumentError` naming the bad entries.
    """
    try:
        a = np.asarray(action)
        if a.dtype.kind not in "iu" and not (
            a.dtype.kind == "f" and np.array_equal(a, np.round(a))
        ):
            raise ValueError
        a = a.astype(np.int64)
    except (TypeError, ValueError):
        raise EnvArgumentError(
            "action", f"got {action!r}; need integers of shape ({2 * n_uavs},)"
        ) from None
    if a.ndim != 2 or a.shape[1] != 2 * n_uavs:
        raise EnvArgumentError(
            "action",
            f"has shape {a.shape[1:]}; need ({2 * n_uavs},) = [move_0, cluster_0, move_1, ...]",
        )
    moves, clusters = a[:, 0::2], a[:, 1::2]
    if moves.min() < 0 or moves.max() >= N_MOVES:
        raise EnvArgumentError("action", f"moves {moves.tolist()} must lie in [0, 4]")
    if clusters.min() < 0 or clusters.max() >= n_clusters:
        raise EnvArgumentError(
            "action", f"clusters {clusters.tolist()} must lie in [0, {n_clusters - 1}]"
        )
    return moves, clusters


# ---------------------------------------------------------------------- agent view
def agent_observation_space(instance: Instance, resolution: str) -> spaces.Dict:
    """``Dict(cell: MultiDiscrete([gx, gy]), agent: Box one-hot (U,), aoi: Box,
    action_mask: MultiBinary(5 C))``."""
    s = instance.scenario
    return spaces.Dict(
        {
            "cell": spaces.MultiDiscrete(np.array([s.grid_x, s.grid_y], dtype=np.int64)),
            "agent": spaces.Box(low=0.0, high=1.0, shape=(s.uavs,), dtype=np.float32),
            "aoi": aoi_box(instance, resolution),
            "action_mask": spaces.MultiBinary(codec.n_actions(s.n_clusters)),
        }
    )


def agent_observation(sim: SwarmSimulator, state: SwarmState, resolution: str) -> dict:
    """Per-agent observations of B episodes, agent axis second: ``cell`` (B, U, 2) int64,
    ``agent`` (B, U, U) float32 one-hot, ``aoi`` (B, U, C|D) float32 and ``action_mask``
    (B, U, 5C) int8 (entry ``move * C + cluster`` is 1 where the move is legal)."""
    inst = sim.instance
    b, u = state.cells.shape
    ages = aoi_view(inst, state.ages, resolution)
    return {
        "cell": inst.grid.coords[state.cells].astype(np.int64),
        "agent": np.broadcast_to(np.eye(u, dtype=np.float32), (b, u, u)).copy(),
        "aoi": np.broadcast_to(ages[:, None, :], (b, u, ages.shape[1])).copy(),
        "action_mask": codec.action_mask(sim.legal_moves(state), sim.n_clusters).astype(np.int8),
    }


# ---------------------------------------------------------------------- infos
def null_result(sim: SwarmSimulator, state: SwarmState) -> StepResult:
    """The :class:`StepResult` of "no frame played yet" at ``state``, for reset infos.

    Costs, rewards and powers are 0, nothing is served or illegal, ``legal`` and ``bs_gain``
    are those of the current cells. Reset infos built from it hold the keys of step infos,
    which TorchRL's PettingZoo wrapper needs (it takes its info spec from the reset).
    """
    b, u = state.cells.shape
    zeros = np.zeros(b)
    return StepResult(
        state=state,
        aoi_term=zeros,
        power_term=zeros.copy(),
        cost=zeros.copy(),
        rewards=np.zeros((b, u)),
        uav_power=np.zeros((b, u)),
        served=np.zeros((b, sim.n_clusters), dtype=bool),
        illegal=np.zeros((b, u), dtype=bool),
        legal=sim.legal_moves(state),
        bs_gain=sim.bs_gain_table[state.cells],
        done=state.frame >= sim.horizon,
    )


def joint_info(result: StepResult, row: int = 0) -> dict:
    """Info of episode ``row`` of ``result`` in the joint view (keys in the env card)."""
    return {
        "aoi_term": float(result.aoi_term[row]),
        "power_term": float(result.power_term[row]),
        "cost": float(result.cost[row]),
        "rewards": result.rewards[row].copy(),
        "illegal": result.illegal[row].copy(),
        "uav_power": result.uav_power[row].copy(),
        "bs_gain": result.bs_gain[row].copy(),
        "served": result.served[row].copy(),
        "frame": int(result.state.frame[row]),
    }


def agent_infos(result: StepResult, agents: list[str], row: int = 0) -> dict[str, dict]:
    """Per-agent infos of episode ``row`` (agent ``agents[u]`` is UAV u; keys in the card)."""
    glob = {
        "aoi_term": float(result.aoi_term[row]),
        "power_term": float(result.power_term[row]),
        "cost": float(result.cost[row]),
        "frame": int(result.state.frame[row]),
    }
    return {
        a: {
            "illegal": bool(result.illegal[row, u]),
            "uav_power": float(result.uav_power[row, u]),
            "bs_gain": float(result.bs_gain[row, u]),
            **glob,
        }
        for u, a in enumerate(agents)
    }
