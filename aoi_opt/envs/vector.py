"""The native vector environment of UAVSwarm-v1: N episodes in one batched simulator.

``gymnasium.make_vec("aoi_opt/UAVSwarm-v1", num_envs=N, scenario="small")`` returns a
:class:`UAVSwarmVectorEnv`: one :class:`~aoi_opt.simulator.SwarmSimulator` state of batch N
advanced by array operations, instead of N copies of the one-episode environment stepped in
a Python loop. Each sub-environment is exactly ``aoi_opt/UAVSwarm-v1`` (its card is
:mod:`aoi_opt.envs.swarm_env`): same spaces per sub-environment, batch first, same
observations, rewards, truncation and infos as gymnasium's ``SyncVectorEnv`` over that
environment (costs to floating-point rounding), which the tests check step by step.

Autoreset
---------
``autoreset_mode="next_step"`` (default, gymnasium's default): the step that ends an
episode returns its last observation with ``truncated=True``; the *next* step ignores that
sub-environment's action and returns its reset observation, reward 0, ``terminated`` and
``truncated`` False, and the reset infos. ``autoreset_mode="disabled"``: the caller resets
finished sub-environments with ``reset(options={"reset_mask": mask})``; stepping one that
has finished raises ``gymnasium.error.ResetNeeded``. ``reset_mask`` (bool, shape (N,)) works
in both modes and resets only the marked sub-environments.

Infos
-----
Gymnasium's vector layout: each key of the single environment's infos as an array with the
sub-environment first (``info["cost"]`` shape (N,), ``info["illegal"]`` shape (N, U), ...),
with its ``"_key"`` mask (all True: every sub-environment reports every key every step).

Stable-Baselines3 steps vector environments through its own ``VecEnv`` interface, with
same-step resets: :func:`aoi_opt.envs.sb3.make_sb3_vec_env` wraps this class for it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..instance import Instance
from ..scenario import Scenario
from ..simulator import StepResult, SwarmState
from .swarm_env import RENDER_MODES, render_ansi, setup_core
from .views import (
    EnvArgumentError,
    joint_action_space,
    joint_mask,
    joint_observation,
    joint_observation_space,
    null_result,
    split_joint_action,
)

__all__ = ["UAVSwarmVectorEnv", "AUTORESET_MODES"]

#: Autoreset modes the vector environment supports.
AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED)
_MODE_NAMES = {"next_step": AutoresetMode.NEXT_STEP, "disabled": AutoresetMode.DISABLED}


def _where(mask: np.ndarray, a, b):
    """Row by row, ``a`` where ``mask`` (shape (N,)) else ``b``: arrays, states or results."""
    if isinstance(a, (SwarmState, StepResult)):
        return type(a)(
            **{
                f.name: _where(mask, getattr(a, f.name), getattr(b, f.name))
                for f in dataclasses.fields(a)
            }
        )
    m = mask.reshape((-1,) + (1,) * (np.ndim(a) - 1))
    return np.where(m, a, b)


class UAVSwarmVectorEnv(VectorEnv):
    """``num_envs`` episodes of UAVSwarm-v1 in one batched simulator (see the module docstring).

    Parameters
    ----------
    num_envs : int
        Number of sub-environments N, >= 1.
    scenario, instance, instance_seed, aoi_resolution, render_mode, **overrides
        As :class:`~aoi_opt.envs.swarm_env.UAVSwarmEnv`.
    autoreset_mode : {"next_step", "disabled"} or AutoresetMode, default "next_step"

    Attributes
    ----------
    instance : Instance
    sim : SwarmSimulator
    state : SwarmState or None
        Current state (batch N); None before the first reset.
    """

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | Path | Scenario = "paper",
        instance: Instance | None = None,
        instance_seed: int = 0,
        aoi_resolution: str = "cluster",
        render_mode: str | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        **overrides: Any,
    ):
        if (
            isinstance(num_envs, bool)
            or not isinstance(num_envs, (int, np.integer))
            or num_envs < 1
        ):
            raise EnvArgumentError("num_envs", f"got {num_envs!r}; need an integer >= 1")
        mode = _MODE_NAMES.get(autoreset_mode, autoreset_mode)
        if mode not in AUTORESET_MODES:
            raise EnvArgumentError(
                "autoreset_mode", f"got {autoreset_mode!r}; allowed: 'next_step', 'disabled'"
            )
        setup_core(self, scenario, instance, instance_seed, aoi_resolution, render_mode, overrides)
        self.num_envs = int(num_envs)
        self.metadata = {
            "autoreset_mode": mode,
            "render_modes": list(RENDER_MODES),
            "render_fps": 4,
        }
        self.single_action_space = joint_action_space(self.instance)
        self.single_observation_space = joint_observation_space(self.instance, self.aoi_resolution)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.state: SwarmState | None = None
        self._needs_reset = np.ones(self.num_envs, dtype=bool)

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Reset every sub-environment, or those of ``options["reset_mask"]`` (bool, (N,)).

        ``seed`` (an int, or a list whose first entry is used) seeds ``np_random`` and the
        batched spaces; the start state does not depend on it (the dynamics are deterministic).
        """
        if isinstance(seed, (list, tuple)):
            seed = seed[0] if seed else None
        super().reset(seed=seed)
        if seed is not None:
            self.action_space.seed(seed)
            self.observation_space.seed(seed)
        mask = self._reset_mask(options)
        fresh = self.sim.reset(self.num_envs)
        if self.state is None:
            if not mask.all():
                raise gym.error.ResetNeeded("the first reset must reset every sub-environment")
            self.state = fresh
        else:
            self.state = _where(mask, fresh, self.state)
        self._needs_reset &= ~mask
        return self._observation(), self._infos(null_result(self.sim, self.state))

    def step(self, actions):
        """Play one frame in every sub-environment; ``actions`` of shape (N, 2U)."""
        if self.state is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        moves, clusters = split_joint_action(actions, self.n_uavs, self.n_clusters)
        restart = self._needs_reset.copy()
        if restart.any() and self.metadata["autoreset_mode"] is AutoresetMode.DISABLED:
            raise gym.error.ResetNeeded(
                f"sub-environments {np.flatnonzero(restart).tolist()} have ended; call"
                " reset(options={'reset_mask': mask}) first (autoreset_mode='disabled')"
            )
        out = self.sim.step(self.state, moves, clusters)
        if restart.any():  # next-step autoreset: these rows ignore their action and restart
            fresh = self.sim.reset(self.num_envs)
            out = _where(restart, null_result(self.sim, fresh), out)
        self.state = out.state
        truncated = out.done.copy()
        terminated = np.zeros(self.num_envs, dtype=bool)
        self._needs_reset = truncated | terminated
        rewards = -out.cost  # 0 on restarted rows: their null result costs nothing
        return self._observation(), rewards, terminated, truncated, self._infos(out)

    def render(self) -> tuple[str, ...] | None:
        """The ``"ansi"`` picture of every sub-environment (None if ``render_mode`` is None)."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='ansi'")
            return None
        st = self.state if self.state is not None else self.sim.reset(self.num_envs)
        return tuple(
            render_ansi(self.instance, st.cells[b], st.ages[b], int(st.frame[b]))
            for b in range(self.num_envs)
        )

    def action_masks(self) -> np.ndarray:
        """Mask over the whole action of every sub-environment, bool, (N, U (5 + C))."""
        if self.state is None:
            raise gym.error.ResetNeeded("call reset() first")
        return joint_mask(self.sim.legal_moves(self.state), self.n_clusters)

    # ------------------------------------------------------------------ helpers
    def _reset_mask(self, options: dict | None) -> np.ndarray:
        if not options or "reset_mask" not in options:
            return np.ones(self.num_envs, dtype=bool)
        mask = np.asarray(options["reset_mask"])
        if mask.dtype != bool or mask.shape != (self.num_envs,):
            raise EnvArgumentError(
                "reset_mask",
                f"got {mask.dtype} of shape {mask.shape}; need bool ({self.num_envs},)",
            )
        return mask

    def _observation(self) -> dict[str, np.ndarray]:
        return joint_observation(self.sim, self.state, self.aoi_resolution)

    def _infos(self, result: StepResult) -> dict[str, np.ndarray]:
        """Vector infos: the keys of the single environment's infos, sub-environment first."""
        info = {
            "aoi_term": result.aoi_term.astype(np.float64),
            "power_term": result.power_term.astype(np.float64),
            "cost": result.cost.astype(np.float64),
            "rewards": result.rewards.copy(),
            "illegal": result.illegal.copy(),
            "uav_power": result.uav_power.copy(),
            "bs_gain": result.bs_gain.copy(),
            "served": result.served.copy(),
            "frame": result.state.frame.copy(),
        }
        every = np.ones(self.num_envs, dtype=bool)
        return {**info, **{f"_{k}": every.copy() for k in info}}
