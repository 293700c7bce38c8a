"""The DQN learner shared by every scheme: masked epsilon-greedy, TD targets, loss, target network.

A learner set holds G Q-networks as one :class:`~rl.networks.StackedMLP` (online) and a copy
(target). An action of group g is an index into ``(5C)^K`` joint choices of the K UAVs it
controls: UAV k's own choice is ``move * C + cluster`` and the joint index is
``sum_k a_k (5C)^(K-1-k)`` (K = 1 for the MARL schemes, U for C-RL).

Exploration never picks an illegal move: a random action draws, per UAV, a move uniformly among
its legal moves and a cluster uniformly among all C; a greedy action is the arg-max of Q over
the legal actions only. TD targets take the same masked maximum at the next state:

    y = scale * r + gamma * (1 - done) * max_{a' legal} Q_target(s', a')

(Double DQN: the online network picks a', the target network values it). The loss is the mean
over a batch of ``(Q(s, a) - y)^2`` (or Huber) per network, summed over the G networks so that
each network gets exactly the gradient it would get alone; Adam is elementwise, so one Adam over
the stack equals G independent Adams.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F

from .config import DQNConfig
from .networks import StackedMLP
from .replay import Batch

__all__ = [
    "DQNLearner",
    "legal_action_mask",
    "select_actions",
    "mask_illegal",
    "exploration",
    "random_legal_actions",
]


def legal_action_mask(legal: torch.Tensor, n_clusters: int) -> torch.Tensor:
    """Legal joint actions ``(..., (5C)^K)`` from the legal moves ``(..., K, 5)`` of K UAVs."""
    per_uav = legal.repeat_interleave(n_clusters, dim=-1)  # (..., K, 5C): action a -> move a // C
    k = per_uav.shape[-2]
    mask = per_uav[..., 0, :]
    for i in range(1, k):
        mask = (mask[..., :, None] & per_uav[..., i, None, :]).flatten(-2)
    return mask


def mask_illegal(q: torch.Tensor, legal: torch.Tensor, n_clusters: int) -> torch.Tensor:
    """``q`` ``(..., (5C)^K)`` with every illegal action set to -inf (a new tensor).

    K = 1: one masked fill. K > 1: the per-UAV penalties (0 or -inf) are added by
    broadcasting over the K action axes, never building the joint mask.
    """
    k = legal.shape[-2]
    per_uav = legal.repeat_interleave(n_clusters, dim=-1)  # (..., K, 5C)
    if k == 1:
        return q.masked_fill(~per_uav[..., 0, :], -torch.inf)
    a = 5 * n_clusters
    penalty = torch.zeros(per_uav.shape, dtype=q.dtype).masked_fill_(~per_uav, -torch.inf)
    out = q.reshape(*q.shape[:-1], *([a] * k)).clone()
    lead = q.dim() - 1
    for i in range(k):
        shape = [1] * k
        shape[i] = a
        out += penalty[..., i, :].reshape(*penalty.shape[:lead], *shape)
    return out.reshape(q.shape)


def random_legal_actions(
    legal: np.ndarray, n_clusters: int, rng: np.random.Generator
) -> np.ndarray:
    """Uniform legal actions ``(G, B)`` for legal moves ``(G, B, K, 5)``: per UAV a uniform legal
    move and a uniform cluster, combined into the joint index."""
    keys = np.where(legal, rng.random(legal.shape), -1.0)
    moves = keys.argmax(axis=-1)  # (G, B, K)
    clusters = rng.integers(0, n_clusters, size=moves.shape)
    sub = moves * n_clusters + clusters
    joint = np.zeros(sub.shape[:-1], dtype=np.int64)
    for k in range(sub.shape[-1]):
        joint = joint * (5 * n_clusters) + sub[..., k]
    return joint


def exploration(
    legal: np.ndarray, n_clusters: int, eps: float, rng: np.random.Generator | None
) -> tuple[np.ndarray, np.ndarray] | None:
    """Which (group, episode) pairs explore, and their uniform legal actions, both ``(G, B)``;
    None when ``eps == 0`` (no draws are made then)."""
    if eps <= 0.0:
        return None
    explore = rng.random(legal.shape[:2]) < eps
    return explore, random_legal_actions(legal, n_clusters, rng)


def select_actions(
    q: torch.Tensor,
    legal: np.ndarray,
    n_clusters: int,
    eps: float,
    rng: np.random.Generator | None,
) -> np.ndarray:
    """Masked epsilon-greedy actions.

    Parameters
    ----------
    q : Tensor, shape (G, B, A)
        Q-values, ``A = (5C)^K``.
    legal : ndarray of bool, shape (G, B, K, 5)
        Legal moves of the K UAVs of each action.
    eps : float
        Probability of a uniform random legal action, per (group, episode).
    rng : numpy Generator
        Source of the exploration draws (unused, and may be None, when ``eps == 0``).

    Returns
    -------
    ndarray of int64, shape (G, B)
    """
    greedy = mask_illegal(q, torch.from_numpy(legal), n_clusters).argmax(dim=-1).numpy()
    drawn = exploration(legal, n_clusters, eps, rng)
    if drawn is None:
        return greedy
    explore, random = drawn
    return np.where(explore, random, greedy)


def _adam_options() -> dict:
    """Fused Adam where this torch has it on CPU (same arithmetic, one kernel per step)."""
    try:
        torch.optim.Adam([torch.zeros(1, requires_grad=True)], fused=True)
    except (RuntimeError, TypeError, ValueError):
        return {"foreach": True}
    return {"fused": True}


class DQNLearner:
    """G DQN networks trained together.

    Parameters
    ----------
    groups : int
        Number G of networks.
    in_dim : int
        Network input width.
    n_clusters, controlled : int
        C and K; the action count is ``(5C)^K``.
    cfg : DQNConfig
    generator : torch.Generator
        Source of the initial weights.
    """

    def __init__(
        self,
        groups: int,
        in_dim: int,
        n_clusters: int,
        controlled: int,
        cfg: DQNConfig,
        generator: torch.Generator,
    ):
        self.cfg = cfg
        self.groups = groups
        self.n_clusters = n_clusters
        self.controlled = controlled
        self.n_actions = (5 * n_clusters) ** controlled
        self.online = StackedMLP(groups, in_dim, cfg.hidden, self.n_actions, generator=generator)
        self.target = copy.deepcopy(self.online)
        self.target.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=cfg.lr, **_adam_options())
        self.updates = 0

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def q_values(self, x: torch.Tensor) -> torch.Tensor:
        """Online Q-values ``(G, B, A)`` of inputs ``(G, B, in)``."""
        return self.online(x)

    @torch.no_grad()
    def q_values_group(self, g: int, x: torch.Tensor) -> torch.Tensor:
        """Online Q-values ``(B, A)`` of network g for inputs ``(B, in)``."""
        return self.online.forward_group(g, x)

    # ------------------------------------------------------------------ learning
    def update(
        self,
        batch: Batch,
        encode: Callable[[torch.Tensor], torch.Tensor],
        reward_offset: torch.Tensor | None = None,
    ) -> dict:
        """One gradient step of every network on its own sampled transitions.

        ``encode`` turns raw observations ``(G, N, R)`` into network inputs ``(G, N, in)``;
        ``reward_offset`` (G,) is subtracted from every reward of network g (reward centering).
        Returns the mean loss and mean Q(s, a) over groups, as floats.
        """
        cfg = self.cfg
        x = encode(batch.obs)
        with torch.no_grad():
            next_x = encode(batch.next_obs)
            q_next = self.target(next_x)
            if cfg.double:
                q_pick = mask_illegal(self.online(next_x), batch.next_legal, self.n_clusters)
                v_next = q_next.gather(-1, q_pick.argmax(-1, keepdim=True)).squeeze(-1)
            else:
                v_next = mask_illegal(q_next, batch.next_legal, self.n_clusters).amax(-1)
            reward = (
                batch.reward if reward_offset is None else batch.reward - reward_offset[:, None]
            )
            y = reward + cfg.gamma * (~batch.done) * v_next
        q = self.online(x).gather(-1, batch.action.unsqueeze(-1)).squeeze(-1)
        if cfg.loss == "mse":
            per = F.mse_loss(q, y, reduction="none")
        else:
            per = F.huber_loss(q, y, reduction="none", delta=cfg.huber_delta)
        loss = per.mean(dim=1).sum()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.updates += 1
        self._update_target()
        return {"loss": float(loss.detach()) / self.groups, "q": float(q.detach().mean())}

    @torch.no_grad()
    def _update_target(self) -> None:
        cfg = self.cfg
        if cfg.target_update == "hard":
            if self.updates % cfg.target_period == 0:
                for t, o in zip(self.target.parameters(), self.online.parameters(), strict=True):
                    t.copy_(o)
        else:
            for t, o in zip(self.target.parameters(), self.online.parameters(), strict=True):
                t.lerp_(o, cfg.tau)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.updates = int(state["updates"])
