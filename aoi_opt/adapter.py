"""External learners as :class:`~aoi_opt.policy.Policy`: a callable on env observations.

A model trained by an RL library on ``aoi_opt/UAVSwarm-v1`` (joint view) or on
``uav_swarm_v1`` with parameter sharing (agent view) maps observations to actions.
:class:`ObservationPolicy` rebuilds, from each batched simulator state, exactly the
observations the environment gave the model (:mod:`aoi_opt.envs.views`), calls the model
once per frame on the whole batch, and decodes its actions into moves and clusters, so
:func:`~aoi_opt.policy.evaluate_policy` scores it beside the built-in policies.
:func:`sb3_policy` does this for a Stable-Baselines3 / sb3-contrib model (MaskablePPO gets
the masks) without importing either library.

Illegal moves the model asks for are played as hover, as in the environments, and counted
in ``PolicyScore.illegal_moves``. A model that samples (``deterministic=False``) draws from
its library's own generator, outside the policy's ``rng``.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable

import numpy as np
from gymnasium import spaces

from .envs.parallel import decode_action
from .envs.swarm_env import check_aoi_resolution
from .envs.views import (
    EnvArgumentError,
    agent_observation,
    agent_observation_space,
    joint_observation,
    joint_observation_space,
    split_joint_action,
)
from .policy import BasePolicy
from .simulator import SwarmState

__all__ = ["ObservationPolicy", "sb3_policy", "VIEWS"]

#: ``"joint"``: observations of ``aoi_opt/UAVSwarm-v1``; ``"agent"``: of ``uav_swarm_v1``.
VIEWS = ("joint", "agent")


class ObservationPolicy(BasePolicy):
    """Runs ``act_fn`` on environment observations.

    Parameters
    ----------
    act_fn : callable
        ``view="joint"``: takes a dict of batched joint observations (``cells`` (B, 2U),
        ``aoi`` (B, C|D), ``action_mask`` (B, U (5 + C))) and returns actions of shape
        (B, 2U) (``[move_0, cluster_0, ...]``). ``view="agent"``: takes a dict of per-agent
        observations stacked episode by episode, agent by agent (``cell`` (B U, 2), ``agent``
        (B U, U), ``aoi`` (B U, C|D), ``action_mask`` (B U, 5C)) and returns (B U,) actions
        ``move * C + cluster``.
    view : {"joint", "agent"}, default "joint"
    aoi_resolution : {"cluster", "device"}, default "cluster"
        As the environment the model was trained on.
    observation_space : gymnasium Space, optional
        The space the model was trained on; checked against the instance at ``reset`` so
        that a model of another scenario is refused with a clear error.
    name : str, default "external"
    """

    def __init__(
        self,
        act_fn: Callable[[dict], np.ndarray],
        view: str = "joint",
        aoi_resolution: str = "cluster",
        observation_space: spaces.Space | None = None,
        name: str = "external",
    ):
        if not callable(act_fn):
            raise EnvArgumentError("act_fn", f"got {type(act_fn).__name__}; need a callable")
        if view not in VIEWS:
            raise EnvArgumentError("view", f"got {view!r}; allowed: 'joint', 'agent'")
        self.act_fn = act_fn
        self.view = view
        self.aoi_resolution = check_aoi_resolution(aoi_resolution)
        self.observation_space = observation_space
        self.name = name

    def reset(self, sim, batch, rng):
        super().reset(sim, batch, rng)
        if self.observation_space is not None:
            build = joint_observation_space if self.view == "joint" else agent_observation_space
            expect = build(sim.instance, self.aoi_resolution)
            if self.observation_space != expect:
                raise EnvArgumentError(
                    "observation_space",
                    f"the model was trained on {self.observation_space}, but this instance"
                    f" ({self.view} view, aoi_resolution={self.aoi_resolution!r}) gives"
                    f" {expect}",
                )

    def act(self, state: SwarmState) -> tuple[np.ndarray, np.ndarray]:
        b, u = state.cells.shape
        if self.view == "joint":
            obs = joint_observation(self.sim, state, self.aoi_resolution)
            return split_joint_action(self.act_fn(obs), u, self.sim.n_clusters)
        per_agent = agent_observation(self.sim, state, self.aoi_resolution)
        obs = {k: v.reshape((b * u,) + v.shape[2:]) for k, v in per_agent.items()}
        actions = np.asarray(self.act_fn(obs))
        if actions.shape != (b * u,):
            raise EnvArgumentError(
                "act_fn", f"returned shape {actions.shape}; need ({b * u},), one per agent"
            )
        moves, clusters = decode_action(actions.astype(np.int64), self.sim.n_clusters)
        return moves.reshape(b, u), clusters.reshape(b, u)


def sb3_policy(
    model,
    deterministic: bool = True,
    aoi_resolution: str = "cluster",
    name: str | None = None,
) -> ObservationPolicy:
    """An SB3 / sb3-contrib model as an aoi_opt policy.

    The view is read from the model's observation space (``"cells"`` for the joint view,
    ``"cell"`` for the agent view). A model whose ``predict`` takes ``action_masks``
    (MaskablePPO) gets ``obs["action_mask"]``.

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
        Trained on ``aoi_opt/UAVSwarm-v1`` or on ``uav_swarm_v1`` (SuperSuit).
    deterministic : bool, default True
        Passed to ``model.predict``; True gives the same actions for the same states.
    aoi_resolution : {"cluster", "device"}, default "cluster"
    name : str, optional
        Default: the model's class name.
    """
    space = model.observation_space
    keys = set(space.spaces) if isinstance(space, spaces.Dict) else set()
    if "cells" in keys:
        view = "joint"
    elif "cell" in keys:
        view = "agent"
    else:
        raise EnvArgumentError(
            "model",
            f"observation space {space} is neither aoi_opt/UAVSwarm-v1's nor uav_swarm_v1's",
        )
    masked = "action_masks" in inspect.signature(model.predict).parameters

    def act(obs: dict) -> np.ndarray:
        if masked:
            mask = obs["action_mask"].astype(bool)
            action, _ = model.predict(obs, action_masks=mask, deterministic=deterministic)
        else:
            action, _ = model.predict(obs, deterministic=deterministic)
        return action

    return ObservationPolicy(
        act,
        view=view,
        aoi_resolution=aoi_resolution,
        observation_space=space,
        name=name or type(model).__name__,
    )
