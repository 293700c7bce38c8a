"""Replay memory of G learners held as preallocated tensors, group first.

One slot holds one frame of one episode: for every learner g its raw observation, action,
reward and next raw observation, the legal moves at the next state of the K UAVs its action
controls (K = 1 for the MARL schemes, U for C-RL) and whether the next state is terminal.
Observations are stored raw and compact (small integers: cells, ages, chosen actions; see
:mod:`rl.schemes`), and turned into network inputs only when sampled.

Sampling draws, independently for each learner, ``batch`` slots uniformly from the filled
part with the numpy generator it is given, so the same generator state gives the same batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["Replay", "Batch"]


@dataclass(frozen=True)
class Batch:
    """Sampled transitions, learner first.

    Attributes
    ----------
    obs, next_obs : Tensor, shape (G, N, R)
        Raw observations (integer dtype).
    action : Tensor of int64, shape (G, N)
    reward : Tensor of float32, shape (G, N)
    next_legal : Tensor of bool, shape (G, N, K, 5)
    done : Tensor of bool, shape (G, N)
    """

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    next_legal: torch.Tensor
    done: torch.Tensor


class Replay:
    """Ring buffer of ``capacity`` slots for ``groups`` learners.

    Parameters
    ----------
    capacity : int
        Slots (frames) kept per learner; the oldest are overwritten first.
    groups : int
        Number G of learners.
    raw_dim : int
        Width R of a raw observation.
    controlled : int
        Number K of UAVs one action moves.
    obs_dtype : torch.dtype
        Integer dtype of the raw observations.
    """

    def __init__(
        self,
        capacity: int,
        groups: int,
        raw_dim: int,
        controlled: int = 1,
        obs_dtype: torch.dtype = torch.int16,
    ):
        if capacity < 1 or groups < 1 or raw_dim < 1 or controlled < 1:
            raise ValueError("capacity, groups, raw_dim and controlled must be >= 1")
        self.capacity = int(capacity)
        self.groups = int(groups)
        g, n = self.groups, self.capacity
        self.obs = torch.zeros(g, n, raw_dim, dtype=obs_dtype)
        self.next_obs = torch.zeros(g, n, raw_dim, dtype=obs_dtype)
        self.action = torch.zeros(g, n, dtype=torch.int64)
        self.reward = torch.zeros(g, n, dtype=torch.float32)
        self.next_legal = torch.zeros(g, n, controlled, 5, dtype=torch.bool)
        self.done = torch.zeros(n, dtype=torch.bool)
        self.pos = 0
        self.size = 0
        self._group_index = torch.arange(g)[:, None]

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward, next_obs, next_legal, done) -> None:
        """Store B frames.

        Parameters
        ----------
        obs, next_obs : Tensor, shape (G, B, R)
        action : Tensor of int64, shape (G, B)
        reward : Tensor, shape (G, B)
        next_legal : Tensor of bool, shape (G, B, K, 5)
        done : Tensor of bool, shape (B,)
        """
        b = obs.shape[1]
        if b > self.capacity:  # keep only the newest frames
            keep = slice(b - self.capacity, b)
            obs, action, reward, next_obs = (
                obs[:, keep],
                action[:, keep],
                reward[:, keep],
                next_obs[:, keep],
            )
            next_legal, done = next_legal[:, keep], done[keep]
            b = self.capacity
        idx = (self.pos + torch.arange(b)) % self.capacity
        self.obs[:, idx] = obs.to(self.obs.dtype)
        self.next_obs[:, idx] = next_obs.to(self.obs.dtype)
        self.action[:, idx] = action
        self.reward[:, idx] = reward.to(torch.float32)
        self.next_legal[:, idx] = next_legal
        self.done[idx] = done
        self.pos = int((self.pos + b) % self.capacity)
        self.size = min(self.size + b, self.capacity)

    def sample(self, batch: int, rng: np.random.Generator) -> Batch:
        """``batch`` transitions per learner, drawn uniformly with replacement."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay")
        idx = torch.from_numpy(rng.integers(0, self.size, size=(self.groups, batch)))
        flat = (self._group_index * self.capacity + idx).reshape(-1)  # rows of the (G * N) view
        g, n = self.groups, self.capacity

        def take(t: torch.Tensor) -> torch.Tensor:
            rows = t.reshape(g * n, *t.shape[2:]).index_select(0, flat)
            return rows.reshape(g, batch, *t.shape[2:])

        return Batch(
            obs=take(self.obs),
            action=take(self.action),
            reward=take(self.reward),
            next_obs=take(self.next_obs),
            next_legal=take(self.next_legal),
            done=self.done.index_select(0, idx.reshape(-1)).reshape(g, batch),
        )

    # ------------------------------------------------------------------ checkpoints
    _FIELDS = ("obs", "next_obs", "action", "reward", "next_legal")

    def state_dict(self) -> dict:
        """The filled part of the buffer and its write position (tensors and ints only)."""
        n = self.size
        out = {name: getattr(self, name)[:, :n].clone() for name in self._FIELDS}
        out.update(done=self.done[:n].clone(), pos=self.pos, size=n, capacity=self.capacity)
        return out

    def load_state_dict(self, state: dict) -> None:
        """Restore a buffer written by :meth:`state_dict` into one of the same shape."""
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"replay capacity {state['capacity']} != {self.capacity}")
        n = int(state["size"])
        for name in self._FIELDS:
            dst = getattr(self, name)
            src = state[name]
            if src.shape[0] != dst.shape[0] or src.shape[2:] != dst.shape[2:]:
                raise ValueError(
                    f"replay field {name} has shape {tuple(src.shape)}, need {tuple(dst.shape)}"
                )
            dst.zero_()
            dst[:, :n] = src
        self.done.zero_()
        self.done[:n] = state["done"]
        self.pos = int(state["pos"])
        self.size = n
