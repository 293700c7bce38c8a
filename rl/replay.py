"""Replay memory of G learners held as preallocated tensors, group first.

One slot holds one frame of one episode: for every learner g its raw observation, action,
reward and next raw observation, the legal moves at the next state of the K UAVs its action
controls (K = 1 for the MARL schemes, U for C-RL) and whether the next state is terminal; with
n-step returns (:mod:`rl.nstep`) also the discount ``gamma^k`` of the slot's next state.
Observations are stored raw and compact (small integers: cells, ages, chosen actions; see
:mod:`rl.schemes`), and turned into network inputs only when sampled.

Sampling draws, independently for each learner, ``batch`` slots uniformly from the filled
part with the numpy generator it is given, so the same generator state gives the same batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from aoi_opt.geometry import N_MOVES

__all__ = ["Replay", "Batch", "replay_bytes"]


@dataclass(frozen=True)
class Batch:
    """Sampled transitions, learner first.

    Attributes
    ----------
    observations : Tensor, shape (G, 2N, R)
        Raw observations (integer dtype), both ends of each transition in one tensor so that
        they are encoded, and (Double DQN) run through the online network, in one pass:
        rows ``[:N]`` are the states, rows ``[N:]`` the next states.
    action : Tensor of int64, shape (G, N)
    reward : Tensor of float32, shape (G, N)
    next_legal : Tensor of bool, shape (G, N, K, 5)
    done : Tensor of bool, shape (G, N)
    discount : Tensor of float32, shape (G, N), or None
        ``gamma^k`` of each transition's next state (n-step returns); None: gamma (one step).
    """

    observations: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_legal: torch.Tensor
    done: torch.Tensor
    discount: torch.Tensor | None = None

    @classmethod
    def of(cls, obs, action, reward, next_obs, next_legal, done) -> Batch:
        """A batch from separate state and next-state tensors ``(G, N, R)``."""
        return cls(torch.cat([obs, next_obs], dim=1), action, reward, next_legal, done)

    @property
    def size(self) -> int:
        """Transitions per learner, N."""
        return self.action.shape[1]

    @property
    def obs(self) -> torch.Tensor:
        """States ``(G, N, R)`` (a view)."""
        return self.observations[:, : self.size]

    @property
    def next_obs(self) -> torch.Tensor:
        """Next states ``(G, N, R)`` (a view)."""
        return self.observations[:, self.size :]


def replay_bytes(
    capacity: int,
    groups: int,
    raw_dim: int,
    controlled: int = 1,
    obs_itemsize: int = 2,
    discounted: bool = False,
) -> int:
    """Bytes a :class:`Replay` of these sizes allocates: per slot and learner a state and a
    next state (``2 R`` integers), an int64 action, a float32 reward and ``5 K`` legal flags,
    plus one done flag (and, ``discounted``, a float32 discount) per slot."""
    per_slot = groups * (2 * raw_dim * obs_itemsize + 8 + 4 + N_MOVES * controlled) + 1
    return int(capacity) * (per_slot + 4 * bool(discounted))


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
    device : str or torch.device
        Where the buffer lives (sampled batches come out there).
    discounted : bool
        Keep a discount per slot (n-step returns); :meth:`add` then takes one per block.
    """

    def __init__(
        self,
        capacity: int,
        groups: int,
        raw_dim: int,
        controlled: int = 1,
        obs_dtype: torch.dtype = torch.int16,
        device: str | torch.device = "cpu",
        discounted: bool = False,
    ):
        if capacity < 1 or groups < 1 or raw_dim < 1 or controlled < 1:
            raise ValueError("capacity, groups, raw_dim and controlled must be >= 1")
        self.capacity = int(capacity)
        self.groups = int(groups)
        g, n = self.groups, self.capacity
        self.device = dev = torch.device(device)
        # State and next state of a slot side by side: pairs[g, 0, i] and pairs[g, 1, i].
        self.pairs = torch.zeros(g, 2, n, raw_dim, dtype=obs_dtype, device=dev)
        self.action = torch.zeros(g, n, dtype=torch.int64, device=dev)
        self.reward = torch.zeros(g, n, dtype=torch.float32, device=dev)
        self.next_legal = torch.zeros(g, n, controlled, N_MOVES, dtype=torch.bool, device=dev)
        self.done = torch.zeros(n, dtype=torch.bool, device=dev)
        self.discount = torch.zeros(n, dtype=torch.float32, device=dev) if discounted else None
        self.pos = 0
        self.size = 0
        self._group_index = torch.arange(g, device=dev)[:, None]
        # Row of pairs[g, p, 0] in the (G * 2 * capacity, R) view, shape (G, 2, 1).
        rows = (
            torch.arange(g, device=dev)[:, None, None] * 2
            + torch.arange(2, device=dev)[None, :, None]
        )
        self._pair_rows = rows * n

    @property
    def obs(self) -> torch.Tensor:
        """Stored states ``(G, capacity, R)`` (a view)."""
        return self.pairs[:, 0]

    @property
    def next_obs(self) -> torch.Tensor:
        """Stored next states ``(G, capacity, R)`` (a view)."""
        return self.pairs[:, 1]

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward, next_obs, next_legal, done, discount=None) -> None:
        """Store B frames.

        Parameters
        ----------
        obs, next_obs : Tensor, shape (G, B, R)
        action : Tensor of int64, shape (G, B)
        reward : Tensor, shape (G, B)
        next_legal : Tensor of bool, shape (G, B, K, 5)
        done : Tensor of bool, shape (B,)
        discount : float
            ``gamma^k`` of the B next states (a discounted replay only).
        """
        if (discount is None) != (self.discount is None):
            raise ValueError("a discount is given exactly when the replay keeps discounts")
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
        if self.pos + b <= self.capacity:  # one contiguous block: slices, no index tensor
            idx = slice(self.pos, self.pos + b)
        else:
            idx = (self.pos + torch.arange(b, device=self.device)) % self.capacity
        self.pairs[:, 0, idx] = obs.to(self.device, self.pairs.dtype)
        self.pairs[:, 1, idx] = next_obs.to(self.device, self.pairs.dtype)
        self.action[:, idx] = action.to(self.device)
        self.reward[:, idx] = reward.to(self.device, torch.float32)
        self.next_legal[:, idx] = next_legal.to(self.device)
        self.done[idx] = done.to(self.device)
        if self.discount is not None:
            self.discount[idx] = float(discount)
        self.pos = int((self.pos + b) % self.capacity)
        self.size = min(self.size + b, self.capacity)

    def draw_indices(self, batch: int, rngs) -> torch.Tensor:
        """Slots ``(G, batch)`` drawn uniformly with replacement from the filled part.

        ``rngs`` is one numpy Generator for all G learners, or a sequence of S generators
        for S equal blocks of G / S learners (S seeds trained together): block s draws its
        ``(G / S, batch)`` slots from generator s, exactly the draw a run of that seed alone
        makes.
        """
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay")
        if isinstance(rngs, np.random.Generator):
            idx = rngs.integers(0, self.size, size=(self.groups, batch))
        else:
            per = self.groups // len(rngs)
            idx = np.concatenate([r.integers(0, self.size, size=(per, batch)) for r in rngs])
        return torch.from_numpy(idx).to(self.device)

    def sample(self, batch: int, rngs) -> Batch:
        """``batch`` transitions per learner, drawn by :meth:`draw_indices`."""
        idx = self.draw_indices(batch, rngs)
        g, n = self.groups, self.capacity
        flat = (self._group_index * n + idx).reshape(-1)  # rows of the (G * N) views

        def take(t: torch.Tensor) -> torch.Tensor:
            rows = t.reshape(g * n, *t.shape[2:]).index_select(0, flat)
            return rows.reshape(g, batch, *t.shape[2:])

        pair_rows = (self._pair_rows + idx[:, None, :]).reshape(-1)
        observations = self.pairs.reshape(g * 2 * n, -1).index_select(0, pair_rows)
        slots = idx.reshape(-1)
        discount = None
        if self.discount is not None:
            discount = self.discount.index_select(0, slots).reshape(g, batch)
        return Batch(
            observations=observations.reshape(g, 2 * batch, -1),
            action=take(self.action),
            reward=take(self.reward),
            next_legal=take(self.next_legal),
            done=self.done.index_select(0, slots).reshape(g, batch),
            discount=discount,
        )

    # ------------------------------------------------------------------ checkpoints
    _FIELDS = ("obs", "next_obs", "action", "reward", "next_legal")

    def state_dict(self, groups: slice | None = None) -> dict:
        """The filled part of the buffer and its write position (tensors and ints only).

        ``groups`` keeps only those learners (one seed's block of a multi-seed run); the
        result is then the state of a replay of that many groups.
        """
        n = self.size
        keep = slice(None) if groups is None else groups
        out = {name: getattr(self, name)[keep, :n].clone() for name in self._FIELDS}
        out.update(done=self.done[:n].clone(), pos=self.pos, size=n, capacity=self.capacity)
        if self.discount is not None:
            out["discount"] = self.discount[:n].clone()
        return out

    def load_state_dict(self, state: dict, groups: slice | None = None) -> None:
        """Restore a buffer written by :meth:`state_dict` into one of the same shape.

        ``groups`` loads it into those learners only (one seed's block); the write position
        and fill level must then agree with what the other blocks hold.
        """
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"replay capacity {state['capacity']} != {self.capacity}")
        keep = slice(None) if groups is None else groups
        n = int(state["size"])
        for name in self._FIELDS:
            dst = getattr(self, name)[keep]
            src = state[name]
            if src.shape[0] != dst.shape[0] or src.shape[2:] != dst.shape[2:]:
                raise ValueError(
                    f"replay field {name} has shape {tuple(src.shape)}, need {tuple(dst.shape)}"
                )
            dst.zero_()
            dst[:, :n] = src
        if ("discount" in state) != (self.discount is not None):
            raise ValueError("replay discounts (n-step returns) do not match this replay's")
        self.done.zero_()
        self.done[:n] = state["done"]
        if self.discount is not None:
            self.discount.zero_()
            self.discount[:n] = state["discount"]
        self.pos = int(state["pos"])
        self.size = n
