"""uav_swarm_v1: the swarm as a PettingZoo ParallelEnv, one agent per UAV.

Description
-----------
The same system as ``aoi_opt/UAVSwarm-v1`` (:mod:`aoi_opt.envs.swarm_env`): U UAVs over a
grid of cells, each serving one cluster of IoT devices per frame, to keep the weighted Age
of Information (AoI) low at a small transmit-power cost (P1, made exact by SPEC). Here each
UAV is its own agent, as in the paper's multi-agent schemes; all agents act at once and the
frame is played by :class:`aoi_opt.simulator.SwarmSimulator` with batch 1. Each agent sees
its own cell and the true AoI held at the BS (the PCo-MARL information; Co-MARL's
chosen-before-me actions and D-MARL's private estimates are built on top by the learners).
Agents are ``"uav_0"`` .. ``"uav_{U-1}"``. Each observation carries a one-hot agent index, so
one network shared by all agents (SuperSuit's vector conversion, parameter sharing) can act
differently per UAV; TorchRL's ``PettingZooWrapper`` finds the action mask by itself.

Action space
------------
``Discrete(5 * C)`` per agent, with ``a = move * C + cluster`` (:func:`encode_action`,
:func:`decode_action`, or the methods of the same names): moves 0..4 are N (+j), S (-j),
E (+i), W (-i), H (hover), clusters ``0..C-1``. An illegal move (off the grid or into a
no-fly cell) is taken as hover and reported in the agent's ``info["illegal"]``; an action
outside ``[0, 5C)`` or a live agent without an action raises :class:`EnvArgumentError`.

Observation space
-----------------
Per agent, ``Dict`` of

- ``"cell"``: ``MultiDiscrete([grid_x, grid_y])``, the agent's cell ``(i, j)``;
- ``"agent"``: ``Box(0, 1, (U,), float32)``, one-hot: 1 at the agent's index ``u``;
- ``"aoi"``: ``Box(1, A_max, float32)`` of shape ``(C,)`` (``aoi_resolution="cluster"``) or
  ``(D,)`` (``"device"``: each device carries its cluster's age), the true AoI in frames;
- ``"action_mask"``: ``MultiBinary(5 * C)``, 1 where action ``a`` is legal, that is where its
  move is legal from the agent's cell (any cluster may be served).

``state()`` is the global state, a flat float32 vector in ``state_space``: the ``(i, j)`` of
every UAV (``2U`` values, UAV by UAV) followed by the ages as in ``"aoi"``.

Starting state
--------------
Every UAV at its start cell of the instance, every age ``A_0``. The dynamics are
deterministic given the instance; ``reset(seed=s)`` seeds ``np_random`` and the action space
of agent ``i`` with ``s + i`` (the seeding ``parallel_seed_test`` uses).

Reward
------
Agent ``u`` receives eq. (Reward) of SPEC, ``r_u = -AoI term - (zeta / D_c) * (power of the
devices u served)`` (``StepResult.rewards``). The global P1 stage cost and its two terms are
in every agent's ``info``.

Episode end
-----------
After ``T = horizon`` frames every agent is truncated (``truncations`` all True,
``terminations`` all False: the observation has no clock, so the cut is a time limit, see
:mod:`aoi_opt.envs.swarm_env`) and ``agents`` empties (PettingZoo convention). Stepping with
no agents left raises ``gymnasium.error.ResetNeeded``.

Info
----
Per agent after a step and after reset, the same keys: ``illegal`` (bool), ``uav_power``
(power of the agent's service, objective unit), ``bs_gain`` (UAV-BS gain, linear), and the
global ``aoi_term``, ``power_term``, ``cost`` and ``frame``. After reset no frame has been
played: costs and powers are 0, nothing is illegal, ``bs_gain`` is from the start cell.

Arguments
---------
``aoi_opt.envs.parallel_env(**kwargs)`` takes the keyword arguments of
:class:`~aoi_opt.envs.swarm_env.UAVSwarmEnv`: ``scenario`` (default ``"paper"``),
``instance``, ``instance_seed`` (default 0), ``aoi_resolution`` (``"cluster"`` or
``"device"``), ``render_mode`` (None or ``"ansi"``) and any Scenario field as an override.

References
----------
The paper, ``age-minimization-uav-swarm.tex`` (Section III-B), as fixed by SPEC.md.

Version history
---------------
- v1: the same dynamics, rewards and actions as v0; the observation gains the one-hot
  ``"agent"`` index (parameter sharing could not tell the agents apart), and ``reset`` infos
  hold the keys of ``step`` infos (TorchRL's ``PettingZooWrapper`` builds its info spec from
  them and failed at the first step on v0).
- v0: first version (SPEC model, per-UAV reward of eq. (Reward), ``a = move * C + cluster``).

Examples
--------
>>> from aoi_opt.envs import parallel_env
>>> env = parallel_env(scenario="small", uavs=3)
>>> obs, infos = env.reset(seed=0)
>>> env.agents
['uav_0', 'uav_1', 'uav_2']
>>> int(env.action_space("uav_0").n), env.decode_action(env.encode_action(2, 3))
(20, (2, 3))
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .. import actions as codec
from ..geometry import N_MOVES
from ..simulator import SwarmState
from .swarm_env import RENDER_MODES, SwarmCore
from .views import (
    EnvArgumentError,
    agent_infos,
    agent_observation,
    agent_observation_space,
    aoi_box,
    aoi_view,
    null_result,
)

__all__ = ["UAVSwarmParallelEnv", "parallel_env", "encode_action", "decode_action"]


def encode_action(move, cluster, n_clusters: int):
    """Per-agent action index ``a = move * C + cluster``.

    Parameters
    ----------
    move : int or array of int
        Move in ``[0, 5)``: N, S, E, W, H.
    cluster : int or array of int
        Cluster in ``[0, C)``.
    n_clusters : int
        ``C``.

    Returns
    -------
    int, or ndarray of int64 of the broadcast shape of ``move`` and ``cluster``.
    """
    m, k = np.asarray(move), np.asarray(cluster)
    if m.dtype.kind not in "iu" or k.dtype.kind not in "iu":
        raise EnvArgumentError("move, cluster", "must be integers")
    if m.size and (m.min() < 0 or m.max() >= N_MOVES):
        raise EnvArgumentError("move", f"got {m.tolist()}; allowed range [0, 4]")
    if k.size and (k.min() < 0 or k.max() >= n_clusters):
        raise EnvArgumentError("cluster", f"got {k.tolist()}; allowed range [0, {n_clusters - 1}]")
    a = codec.encode(m.astype(np.int64), k.astype(np.int64), n_clusters)
    return int(a) if a.ndim == 0 else a


def decode_action(a, n_clusters: int):
    """``(move, cluster) = divmod(a, C)``, the inverse of :func:`encode_action`.

    Returns
    -------
    (int, int), or two ndarrays of int64 of the shape of ``a``.
    """
    arr = np.asarray(a)
    if arr.dtype.kind not in "iu":
        raise EnvArgumentError("action", f"got {a!r}; must be integer")
    n = codec.n_actions(n_clusters)
    if arr.size and (arr.min() < 0 or arr.max() >= n):
        raise EnvArgumentError("action", f"got {arr.tolist()}; allowed range [0, {n - 1}]")
    move, cluster = codec.decode(arr.astype(np.int64), n_clusters)
    if arr.ndim == 0:
        return int(move), int(cluster)
    return move, cluster


class UAVSwarmParallelEnv(SwarmCore, ParallelEnv):
    """One agent per UAV (see the module docstring, the environment card).

    Parameters
    ----------
    scenario, instance, instance_seed, aoi_resolution, render_mode, **overrides
        As :class:`~aoi_opt.envs.swarm_env.UAVSwarmEnv`.

    Attributes
    ----------
    instance : Instance
    sim : SwarmSimulator
    sim_state : SwarmState or None
        Current simulator state (batch 1); None before the first reset.
    state_space : gymnasium.spaces.Box
        Space of :meth:`state`.
    """

    metadata = {"name": "uav_swarm_v1", "render_modes": list(RENDER_MODES), "render_fps": 4}

    def _build(self) -> None:
        s = self.instance.scenario
        self.n_actions = codec.n_actions(self.n_clusters)

        self.possible_agents = [f"uav_{u}" for u in range(self.n_uavs)]
        self.agents: list[str] = []
        self._index = {a: u for u, a in enumerate(self.possible_agents)}
        self.observation_spaces = {
            a: agent_observation_space(self.instance, self.aoi_resolution)
            for a in self.possible_agents
        }
        self.action_spaces = {a: spaces.Discrete(self.n_actions) for a in self.possible_agents}
        cell_hi = np.tile([s.grid_x - 1, s.grid_y - 1], self.n_uavs)
        age_box = aoi_box(self.instance, self.aoi_resolution)
        self.state_space = spaces.Box(
            low=np.concatenate([np.zeros(2 * self.n_uavs), age_box.low]).astype(np.float32),
            high=np.concatenate([cell_hi, age_box.high]).astype(np.float32),
            dtype=np.float32,
        )
        self.sim_state: SwarmState | None = None
        self.np_random, _ = seeding.np_random(None)

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Dict:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    def encode_action(self, move, cluster):
        """``a = move * C + cluster``."""
        return encode_action(move, cluster, self.n_clusters)

    def decode_action(self, a):
        """``(move, cluster)`` of action ``a``."""
        return decode_action(a, self.n_clusters)

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``options`` is accepted and unused."""
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
            for u, a in enumerate(self.possible_agents):
                self.action_spaces[a].seed(seed + u)
        self.sim_state = self.sim.reset(1)
        self.agents = list(self.possible_agents)
        return self._observations(), agent_infos(null_result(self.sim, self.sim_state), self.agents)

    def step(self, actions: dict[str, int]):
        """Play one frame; ``actions`` maps every live agent to an index in ``[0, 5C)``."""
        if self.sim_state is None or not self.agents:
            raise gym.error.ResetNeeded(
                "call reset() before step(): the episode has not started or has ended"
            )
        moves, clusters = self._split(actions)
        out = self.sim.step(self.sim_state, moves[None], clusters[None])
        self.sim_state = out.state
        done = bool(out.done[0])
        agents = self.agents
        obs = self._observations()
        rewards = {a: float(out.rewards[0, u]) for u, a in enumerate(agents)}
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, done)
        infos = agent_infos(out, agents)
        if done:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Global state: ``(i, j)`` of every UAV then the ages, float32, in :attr:`state_space`."""
        if self.sim_state is None:
            raise gym.error.ResetNeeded("call reset() first")
        cells = self._coords[self.sim_state.cells[0]].ravel()
        ages = aoi_view(self.instance, self.sim_state.ages[0], self.aoi_resolution)
        return np.concatenate([cells.astype(np.float32), ages])

    def _current(self) -> SwarmState | None:
        return self.sim_state

    def close(self) -> None:
        pass

    # ------------------------------------------------------------------ helpers
    def _observations(self) -> dict[str, dict[str, np.ndarray]]:
        batched = agent_observation(self.sim, self.sim_state, self.aoi_resolution)
        return {
            a: {k: v[0, self._index[a]] for k, v in batched.items()}
            for a in self.possible_agents
            if a in self.agents
        }

    def _split(self, actions: dict[str, int]) -> tuple[np.ndarray, np.ndarray]:
        if not isinstance(actions, dict):
            raise EnvArgumentError(
                "actions", f"got {type(actions).__name__}; need a dict agent -> action"
            )
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise EnvArgumentError("actions", f"no action for live agent(s) {missing}")
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise EnvArgumentError(
                "actions", f"unknown agent(s) {unknown}; agents are {self.possible_agents}"
            )
        flat = np.empty(self.n_uavs, dtype=np.int64)
        for a in self.agents:
            v = actions[a]
            if isinstance(v, (bool, np.bool_)) or not (
                isinstance(v, (int, np.integer))
                or (isinstance(v, np.ndarray) and v.shape == () and v.dtype.kind in "iu")
            ):
                raise EnvArgumentError(
                    "actions", f"{a}: got {v!r}; need an int in [0, {self.n_actions})"
                )
            if not 0 <= int(v) < self.n_actions:
                raise EnvArgumentError(
                    "actions", f"{a}: got {int(v)}; need an int in [0, {self.n_actions})"
                )
            flat[self._index[a]] = int(v)
        moves, clusters = codec.decode(flat, self.n_clusters)
        return moves, clusters


def parallel_env(**kwargs: Any) -> UAVSwarmParallelEnv:
    """Make the PettingZoo parallel environment (keyword arguments as :class:`UAVSwarmParallelEnv`)."""
    return UAVSwarmParallelEnv(**kwargs)
