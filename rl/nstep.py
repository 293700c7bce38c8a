"""n-step transitions from the one-step frames of B episodes played in lockstep.

An n-step transition from frame t stores the discounted return of the next k frames and the
state k frames later,

    R_t = sum_{j < k} gamma^j r_{t+j},    s' = s_{t+k},    discount = gamma^k,

with k = n, or fewer where the episode ends first (the frames of an episode's last n - 1
frames bootstrap from its final next state: the horizon is a time limit, or terminal where
``done`` says so). Its TD target is ``R_t + discount * (1 - done) * max Q(s', .)``. All B
episodes of a batch start and end together, so k and the discount are the same for every
episode and learner of one emitted block.
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

import torch

__all__ = ["NStepWindow", "Transitions"]


class Transitions(NamedTuple):
    """A block of B transitions of G learners, in :meth:`rl.replay.Replay.add` order."""

    obs: torch.Tensor  # (G, B, R) raw observations at frame t
    action: torch.Tensor  # (G, B) int64
    reward: torch.Tensor  # (G, B) float32: the k-frame discounted return
    next_obs: torch.Tensor  # (G, B, R) raw observations k frames later
    next_legal: torch.Tensor  # (G, B, K, 5) bool: legal moves there
    done: torch.Tensor  # (B,) bool: whether that state is terminal
    discount: float  # gamma^k


class NStepWindow:
    """The last ``n - 1`` frames not yet written, and the returns that complete them.

    Parameters
    ----------
    n : int
        Return length (>= 1; 1 passes every frame through as it comes, discount gamma).
    gamma : float
        Discount factor per frame.
    """

    def __init__(self, n: int, gamma: float):
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        self.n, self.gamma = int(n), float(gamma)
        self._frames: deque = deque()  # (obs, action, reward) of the pending frames, oldest first

    def __len__(self) -> int:
        return len(self._frames)

    def push(self, obs, action, reward, next_obs, next_legal, done) -> list[Transitions]:
        """Add one frame; return the transition it completes (the frame ``n - 1`` back), if
        any, and every pending one when ``done`` ends the episodes here."""
        self._frames.append((obs, action, reward))
        if bool(done.any()):
            return self.flush(next_obs, next_legal, done)
        if len(self._frames) < self.n:
            return []
        return [self._emit(next_obs, next_legal, done)]

    def flush(self, next_obs, next_legal, done) -> list[Transitions]:
        """Every pending frame as a transition to ``next_obs`` (the episodes' end)."""
        out = []
        while self._frames:
            out.append(self._emit(next_obs, next_legal, done))
        return out

    def _emit(self, next_obs, next_legal, done) -> Transitions:
        k = len(self._frames)
        obs, action, ret = self._frames[0]
        ret = ret.clone()
        for j in range(1, k):
            ret += self.gamma**j * self._frames[j][2]
        self._frames.popleft()
        return Transitions(obs, action, ret, next_obs, next_legal, done, self.gamma**k)
