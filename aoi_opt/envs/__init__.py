"""Gymnasium and PettingZoo environments of the UAV swarm.

- ``aoi_opt/UAVSwarm-v0`` (:class:`~aoi_opt.envs.swarm_env.UAVSwarmEnv`): the centralised
  view, one learner choosing the joint (move, cluster) of all UAVs. Registered with gymnasium
  when :mod:`aoi_opt` is imported, so ``gymnasium.make("aoi_opt/UAVSwarm-v0", scenario="small")``
  works after ``import aoi_opt``.
- :func:`parallel_env` (:class:`~aoi_opt.envs.parallel.UAVSwarmParallelEnv`): a PettingZoo
  ParallelEnv with one agent per UAV.

Both wrap :class:`aoi_opt.simulator.SwarmSimulator` with batch 1; their module docstrings
are the environment cards.
"""

from __future__ import annotations

import gymnasium

from .parallel import UAVSwarmParallelEnv, decode_action, encode_action, parallel_env
from .swarm_env import AOI_RESOLUTIONS, EnvArgumentError, UAVSwarmEnv, build_instance

__all__ = [
    "ENV_ID",
    "register_envs",
    "UAVSwarmEnv",
    "UAVSwarmParallelEnv",
    "parallel_env",
    "encode_action",
    "decode_action",
    "EnvArgumentError",
    "build_instance",
    "AOI_RESOLUTIONS",
]

#: Gymnasium id of :class:`UAVSwarmEnv` (namespace ``aoi_opt``, version 0).
ENV_ID = "aoi_opt/UAVSwarm-v0"


def register_envs() -> None:
    """Register :data:`ENV_ID` with gymnasium (once; calling again does nothing).

    No ``max_episode_steps`` is given: the environment truncates itself after ``horizon``
    frames, which depends on the scenario passed to ``gymnasium.make``.
    """
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="aoi_opt.envs.swarm_env:UAVSwarmEnv")


register_envs()
