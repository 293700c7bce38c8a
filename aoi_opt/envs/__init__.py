"""Gymnasium and PettingZoo environments of the UAV swarm.

- ``aoi_opt/UAVSwarm-v1`` (:class:`~aoi_opt.envs.swarm_env.UAVSwarmEnv`): the centralised
  view, one learner choosing the joint (move, cluster) of all UAVs. Registered with gymnasium
  once :mod:`aoi_opt` and gymnasium are both imported (:mod:`aoi_opt.gym_registration`, in
  either order, neither importing the other), so ``gymnasium.make("aoi_opt/UAVSwarm-v1", scenario="small")``
  works after ``import aoi_opt``, and ``gymnasium.make_vec(..., num_envs=N)`` gives the native
  vector environment over the batched simulator
  (:class:`~aoi_opt.envs.vector.UAVSwarmVectorEnv`).
- :func:`parallel_env` (:class:`~aoi_opt.envs.parallel.UAVSwarmParallelEnv`): a PettingZoo
  ParallelEnv with one agent per UAV.
- :mod:`aoi_opt.envs.sb3` (imported on demand; needs stable-baselines3): the vector
  environment behind Stable-Baselines3's ``VecEnv`` interface.

All wrap :class:`aoi_opt.simulator.SwarmSimulator`; the module docstrings of ``swarm_env``,
``parallel`` and ``vector`` are the environment cards, and :mod:`aoi_opt.envs.views` builds
every observation.
"""

from __future__ import annotations

from ..gym_registration import ENV_ID, register_envs
from .parallel import UAVSwarmParallelEnv, decode_action, encode_action, parallel_env
from .swarm_env import AOI_RESOLUTIONS, UAVSwarmEnv, build_instance
from .vector import UAVSwarmVectorEnv
from .views import EnvArgumentError

__all__ = [
    "ENV_ID",
    "register_envs",
    "UAVSwarmEnv",
    "UAVSwarmVectorEnv",
    "UAVSwarmParallelEnv",
    "parallel_env",
    "encode_action",
    "decode_action",
    "EnvArgumentError",
    "build_instance",
    "AOI_RESOLUTIONS",
]

register_envs()
