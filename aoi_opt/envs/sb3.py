"""UAVSwarm-v1's native vector environment behind Stable-Baselines3's ``VecEnv`` interface.

SB3 (2.x) does not take gymnasium vector environments: it steps its own ``VecEnv``, whose
finished sub-environments reset within the same step (the last observation goes to
``info["terminal_observation"]``, a time-limit end sets ``info["TimeLimit.truncated"]``).
:class:`SB3VecEnv` runs :class:`~aoi_opt.envs.vector.UAVSwarmVectorEnv` with autoreset
disabled and resets the finished rows itself, so SB3's PPO, A2C and sb3-contrib's
MaskablePPO (through ``env_method("action_masks")``) step N episodes in one batched
simulator. Finished episodes report ``info["episode"] = {"r", "l", "t"}`` as SB3's
``VecMonitor`` does, so SB3 logs ``ep_rew_mean`` without a wrapper.

Importing this module needs ``stable-baselines3`` (``pip install 'aoi-opt[clients]'``);
``import aoi_opt`` never imports it.

>>> from stable_baselines3 import PPO                              # doctest: +SKIP
>>> from aoi_opt.envs.sb3 import make_sb3_vec_env                  # doctest: +SKIP
>>> PPO("MultiInputPolicy", make_sb3_vec_env(64, scenario="small")).learn(10_000)  # doctest: +SKIP
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env import VecEnv
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError(
        "aoi_opt.envs.sb3 needs stable-baselines3: pip install 'aoi-opt[clients]'"
    ) from exc

from .vector import UAVSwarmVectorEnv

__all__ = ["SB3VecEnv", "make_sb3_vec_env"]


class SB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` over one :class:`~aoi_opt.envs.vector.UAVSwarmVectorEnv`.

    Parameters
    ----------
    num_envs : int
        Number of episodes stepped together, N >= 1.
    **env_kwargs
        Keyword arguments of :class:`~aoi_opt.envs.swarm_env.UAVSwarmEnv` (``scenario``,
        ``instance``, ``instance_seed``, ``aoi_resolution``, scenario fields).

    Attributes
    ----------
    venv : UAVSwarmVectorEnv
        The gymnasium vector environment stepped underneath.
    """

    def __init__(self, num_envs: int = 8, **env_kwargs: Any):
        self.venv = UAVSwarmVectorEnv(num_envs, autoreset_mode="disabled", **env_kwargs)
        super().__init__(
            self.venv.num_envs, self.venv.single_observation_space, self.venv.single_action_space
        )
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(self.num_envs)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._start = time.time()

    # ------------------------------------------------------------------ VecEnv
    def reset(self) -> dict[str, np.ndarray]:
        """Reset every episode; seeds set by :meth:`seed` go to the spaces (first one used)."""
        obs, _ = self.venv.reset(seed=self._seeds[0])
        self._reset_seeds()
        self._returns[:] = 0.0
        self._lengths[:] = 0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, rewards, terminated, truncated, _ = self.venv.step(self._actions)
        dones = terminated | truncated
        self._returns += rewards
        self._lengths += 1
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            elapsed = round(time.time() - self._start, 6)
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = {k: v[i] for k, v in obs.items()}
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                infos[i]["episode"] = {
                    "r": float(self._returns[i]),
                    "l": int(self._lengths[i]),
                    "t": elapsed,
                }
            self._returns[dones] = 0.0
            self._lengths[dones] = 0
            obs, _ = self.venv.reset(options={"reset_mask": dones})
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The vector environment's attribute, once per selected sub-environment."""
        return [getattr(self.venv, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        """Only ``action_masks`` is per sub-environment (MaskablePPO asks for it)."""
        rows = self._indices(indices)
        if method_name == "action_masks":
            masks = self.venv.action_masks()
            return [masks[i] for i in rows]
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result] * len(rows)

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def action_masks(self) -> np.ndarray:
        """Masks of every sub-environment, bool, shape (N, U (5 + C))."""
        return self.venv.action_masks()

    def _indices(self, indices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices


def make_sb3_vec_env(num_envs: int = 8, **env_kwargs: Any) -> SB3VecEnv:
    """``num_envs`` episodes of ``aoi_opt/UAVSwarm-v1`` for SB3 (arguments as :class:`SB3VecEnv`)."""
    return SB3VecEnv(num_envs, **env_kwargs)
