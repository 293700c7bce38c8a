"""The DQN learner shared by every scheme: masked epsilon-greedy, TD targets, loss, target network.

A learner set holds G Q-networks as one :class:`~rl.networks.StackedMLP` (online) and a copy
(target). An action of group g is an index into ``(5C)^K`` joint choices of the K UAVs it
controls: UAV k's own choice is ``move * C + cluster`` and the joint index is
``sum_k a_k (5C)^(K-1-k)`` (K = 1 for the MARL schemes, U for C-RL).

Exploration never picks an illegal move: a random action draws, per UAV, a move uniformly among
its legal moves and a cluster uniformly among all C; a greedy action is the arg-max of Q over
the legal actions only. TD targets take the same masked maximum at the next state:

    y = scale * r + gamma * (1 - done) * max_{a' legal} Q_target(s', a')

(n-step returns, :mod:`rl.nstep`: r the k-frame discounted return and gamma^k for gamma).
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

from aoi_opt import actions as codec
from aoi_opt.geometry import N_MOVES

from .config import DQNConfig
from .networks import StackedMLP
from .replay import Batch

__all__ = [
    "DQNLearner",
    "QNetworks",
    "StepStats",
    "legal_action_mask",
    "select_actions",
    "mask_illegal",
    "exploration",
    "random_legal_actions",
]


def legal_action_mask(legal: torch.Tensor, n_clusters: int) -> torch.Tensor:
    """Legal joint actions ``(..., (5C)^K)`` from the legal moves ``(..., K, 5)`` of K UAVs."""
    per_uav = codec.action_mask(legal, n_clusters)  # (..., K, 5C): action a -> move a // C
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
    if k == 1:  # action a = move * C + cluster: the move mask broadcasts over the C clusters
        lead = q.shape[:-1]
        illegal = ~legal[..., 0, :, None]  # (..., 5, 1)
        return q.view(*lead, N_MOVES, n_clusters).masked_fill(illegal, -torch.inf).view(q.shape)
    per_uav = codec.action_mask(legal, n_clusters)  # (..., K, 5C)
    a = codec.n_actions(n_clusters)
    penalty = torch.zeros(per_uav.shape, dtype=q.dtype, device=q.device)
    penalty.masked_fill_(~per_uav, -torch.inf)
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
    return codec.encode_joint(codec.encode(moves, clusters, n_clusters), n_clusters)


def _rng_blocks(n: int, rngs) -> list[tuple[slice, np.random.Generator]]:
    """Split ``n`` leading rows into ``len(rngs)`` equal blocks, one generator each.

    ``rngs`` is one numpy Generator (one block) or a sequence of S generators: S seeds
    trained together, each drawing for its own block exactly what it would draw alone.
    """
    if isinstance(rngs, np.random.Generator):
        return [(slice(0, n), rngs)]
    per = n // len(rngs)
    return [(slice(i * per, (i + 1) * per), r) for i, r in enumerate(rngs)]


def exploration(
    legal: np.ndarray, n_clusters: int, eps: float, rngs
) -> tuple[np.ndarray, np.ndarray] | None:
    """Which (group, episode) pairs explore, and their uniform legal actions, both ``(G, B)``;
    None when ``eps == 0`` (no draws are made then). ``rngs``: see :func:`_rng_blocks`."""
    if eps <= 0.0:
        return None
    explore = np.empty(legal.shape[:2], dtype=bool)
    actions = np.empty(legal.shape[:2], dtype=np.int64)
    for rows, rng in _rng_blocks(legal.shape[0], rngs):
        explore[rows] = rng.random(legal[rows].shape[:2]) < eps
        actions[rows] = random_legal_actions(legal[rows], n_clusters, rng)
    return explore, actions


def select_actions(
    q: torch.Tensor,
    legal: np.ndarray,
    n_clusters: int,
    eps: float,
    rng,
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
    rng : numpy Generator or sequence of S Generators
        Source of the exploration draws (unused, and may be None, when ``eps == 0``); S
        generators draw for S equal blocks of groups (seeds trained together).

    Returns
    -------
    ndarray of int64, shape (G, B)
    """
    legal_t = torch.from_numpy(legal).to(q.device)
    greedy = mask_illegal(q, legal_t, n_clusters).argmax(dim=-1).cpu().numpy()
    drawn = exploration(legal, n_clusters, eps, rng)
    if drawn is None:
        return greedy
    explore, random = drawn
    return np.where(explore, random, greedy)


def _adam_options(device: torch.device) -> dict:
    """Fused Adam where this torch has it on the device (same arithmetic, one kernel per step)."""
    try:
        torch.optim.Adam([torch.zeros(1, device=device, requires_grad=True)], fused=True)
    except (RuntimeError, TypeError, ValueError):
        return {"foreach": True}
    return {"fused": True}


class StepStats:
    """Loss and mean Q(s, a) of one gradient step, per seed, computed only when read.

    Attributes
    ----------
    loss, q : list of float
        Per seed (S entries): the mean over its networks of the batch-mean TD loss, and of
        the batch-mean Q(s, a).
    """

    def __init__(self, q, y, diff, seeds: int, loss: str, delta: float):
        self._parts = (q, y, diff, seeds, loss, delta)

    @property
    def loss(self) -> list[float]:
        q, y, diff, seeds, loss, delta = self._parts
        with torch.no_grad():
            if loss == "mse":
                per = diff.square()
            else:
                per = F.huber_loss(q, y, reduction="none", delta=delta)
            return per.mean(dim=1).view(seeds, -1).mean(dim=1).tolist()

    @property
    def q(self) -> list[float]:
        q, _, _, seeds, _, _ = self._parts
        return q.view(seeds, -1).mean(dim=1).tolist()


class QNetworks:
    """Greedy access to a stack of online Q-networks (what acting needs, nothing more)."""

    def __init__(self, online: StackedMLP):
        self.online = online

    @property
    def device(self) -> torch.device:
        """Where the networks live."""
        return self.online.weights[0].device

    @torch.no_grad()
    def q_values(self, x: torch.Tensor) -> torch.Tensor:
        """Online Q-values ``(G, B, A)`` of inputs ``(G, B, in)``."""
        return self.online(x)

    @torch.no_grad()
    def q_values_groups(self, groups: slice, x: torch.Tensor) -> torch.Tensor:
        """Online Q-values ``(K, B, A)`` of the K networks ``groups`` for inputs ``(K, B, in)``."""
        return self.online.forward_groups(groups, x)


class DQNLearner(QNetworks):
    """G DQN networks trained together.

    Parameters
    ----------
    groups : int
        Number G of networks in all.
    in_dim : int
        Network input width.
    n_clusters, controlled : int
        C and K; the action count is ``(5C)^K``.
    cfg : DQNConfig
    generator : torch.Generator or sequence of S torch.Generators
        Source of the initial weights. S generators: S seeds trained together, generator s
        drawing the G / S networks of block s exactly as a run of that seed alone draws its
        networks.
    device : str or torch.device
        Where networks, optimiser state and updates live. Initial weights are always drawn on
        the CPU, so a seed starts from the same networks on every device.
    """

    def __init__(
        self,
        groups: int,
        in_dim: int,
        n_clusters: int,
        controlled: int,
        cfg: DQNConfig,
        generator,
        device: str | torch.device = "cpu",
    ):
        self.cfg = cfg
        self.groups = groups
        self.n_clusters = n_clusters
        self.controlled = controlled
        self.n_actions = codec.n_actions(n_clusters, controlled)
        gens = [generator] if isinstance(generator, torch.Generator) else list(generator)
        if groups % len(gens):
            raise ValueError(f"{groups} networks do not split into {len(gens)} seeds")
        self.seeds = len(gens)
        per = groups // self.seeds
        nets = [StackedMLP(per, in_dim, cfg.hidden, self.n_actions, generator=g) for g in gens]
        online = nets[0] if self.seeds == 1 else StackedMLP.stack(nets)
        super().__init__(online.to(device))
        self.target = copy.deepcopy(self.online)
        self.target.requires_grad_(False)
        self.optimizer = torch.optim.Adam(
            self.online.parameters(), lr=cfg.lr, **_adam_options(self.device)
        )
        self.updates = 0

    def seed_block(self, s: int) -> slice:
        """Groups of seed s."""
        per = self.groups // self.seeds
        return slice(s * per, (s + 1) * per)

    def greedy_view(self, s: int) -> QNetworks:
        """Seed s's online networks alone (sharing storage: they follow the training)."""
        return QNetworks(self.online.block(self.seed_block(s)))

    @torch.no_grad()
    def update(
        self,
        batch: Batch,
        encode: Callable[[torch.Tensor], torch.Tensor],
        reward_offset: torch.Tensor | None = None,
    ) -> StepStats:
        """One gradient step of every network on its own sampled transitions.

        ``encode`` turns raw observations ``(G, N, R)`` into network inputs ``(G, N, in)``;
        ``reward_offset`` (G,) is subtracted from every reward of network g (reward centering).
        The gradient of the loss is formed by hand (:meth:`StackedMLP.backward_into_grads`):
        for ``l(q) = mean_n (q - y)^2`` it is ``2 (q - y) / N`` at the action taken and 0
        elsewhere, for Huber ``clamp(q - y, -delta, delta) / N``. Returns the mean loss and
        mean Q(s, a) over groups as floats, or None with ``stats=False`` (saves their cost).
        """
        cfg = self.cfg
        n = batch.size
        both = encode(batch.observations)  # (G, 2N, in): states, then next states
        next_x = both[:, n:]
        q_next = self.target(next_x)
        if cfg.double:  # one online pass over states and next states
            acts = self.online.forward_saving(both)
            q_pick = mask_illegal(acts[-1][:, n:], batch.next_legal, self.n_clusters)
            v_next = q_next.gather(-1, q_pick.argmax(-1, keepdim=True)).squeeze(-1)
            acts = [a[:, :n] for a in acts]
        else:
            v_next = mask_illegal(q_next, batch.next_legal, self.n_clusters).amax(-1)
            acts = self.online.forward_saving(both[:, :n])
        y = self._targets(batch, v_next, reward_offset)
        index = batch.action.unsqueeze(-1)
        q = acts[-1].gather(-1, index).squeeze(-1)
        diff = q - y
        if cfg.loss == "mse":
            d_q = diff * (2.0 / n)
        else:
            d_q = diff.clamp(-cfg.huber_delta, cfg.huber_delta) / n
        d_out = torch.zeros_like(acts[-1]).scatter_(-1, index, d_q.unsqueeze(-1))
        self.online.backward_into_grads(acts, d_out)
        self._adam_step()
        self.updates += 1
        self._update_target()
        return StepStats(q, y, diff, self.seeds, cfg.loss, cfg.huber_delta)

    def _targets(self, batch: Batch, v_next: torch.Tensor, offset: torch.Tensor | None):
        """TD targets ``(G, N)``: ``r - c + gamma (1 - done) v_next``; for a k-frame return the
        centring offset c is taken once per frame, ``c (1 - gamma^k) / (1 - gamma)``, and the
        bootstrap discount is ``gamma^k``."""
        gamma = self.cfg.gamma
        if batch.discount is None:
            reward = batch.reward if offset is None else batch.reward - offset[:, None]
            return reward + gamma * (~batch.done) * v_next
        reward = batch.reward
        if offset is not None:
            reward = reward - offset[:, None] * ((1.0 - batch.discount) / (1.0 - gamma))
        return reward + batch.discount * (~batch.done) * v_next

    def _adam_step(self) -> None:
        """``optimizer.step()``; with fused Adam, its kernel called directly once the state
        exists (the same call with the same arguments, without the optimizer's per-step
        Python work, a tenth of a small network's step)."""
        opt = self.optimizer
        group = opt.param_groups[0]
        params = group["params"]
        if not group.get("fused") or any(p not in opt.state for p in params):
            opt.step()
            return
        state = [opt.state[p] for p in params]
        steps = [st["step"] for st in state]
        beta1, beta2 = group["betas"]
        torch._foreach_add_(steps, 1)
        torch._fused_adam_(
            params,
            [p.grad for p in params],
            [st["exp_avg"] for st in state],
            [st["exp_avg_sq"] for st in state],
            [],
            steps,
            amsgrad=False,
            lr=group["lr"],
            beta1=beta1,
            beta2=beta2,
            weight_decay=group["weight_decay"],
            eps=group["eps"],
            maximize=False,
            grad_scale=None,
            found_inf=None,
        )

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
    def state_dict(self, seed: int | None = None) -> dict:
        """Networks, optimiser and update count; ``seed`` keeps only that seed's block, which is
        then the state of a learner trained alone."""
        if seed is None:
            return {
                "online": self.online.state_dict(),
                "target": self.target.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "updates": self.updates,
            }
        rows = self.seed_block(seed)
        opt = self.optimizer.state_dict()
        return {
            "online": {k: v[rows].clone() for k, v in self.online.state_dict().items()},
            "target": {k: v[rows].clone() for k, v in self.target.state_dict().items()},
            "optimizer": {
                "state": {
                    i: {k: (v[rows].clone() if v.dim() > 0 else v.clone()) for k, v in st.items()}
                    for i, st in opt["state"].items()
                },
                "param_groups": opt["param_groups"],
            },
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict, seed: int | None = None) -> None:
        """Restore :meth:`state_dict`; ``seed`` loads a single learner's state into that block
        (every block must then be loaded, all at the same update count)."""
        if seed is None:
            self.online.load_state_dict(state["online"])
            self.target.load_state_dict(state["target"])
            self.optimizer.load_state_dict(state["optimizer"])
            self.updates = int(state["updates"])
            return
        rows = self.seed_block(seed)
        with torch.no_grad():
            for net, part in ((self.online, state["online"]), (self.target, state["target"])):
                for name, dst in net.state_dict().items():
                    if part[name].shape != dst[rows].shape:
                        raise ValueError(
                            f"{name} has shape {tuple(part[name].shape)}, need {tuple(dst[rows].shape)}"
                        )
                    dst[rows].copy_(part[name])
        params = list(self.online.parameters())
        saved = state["optimizer"]["state"]
        for i, p in enumerate(params):
            st = saved.get(i, saved.get(str(i)))
            if st is None:  # not yet stepped
                continue
            mine = self.optimizer.state[p]
            for k, v in st.items():
                if v.dim() == 0:
                    mine[k] = v.clone()
                else:
                    if k not in mine:
                        mine[k] = torch.zeros_like(p)
                    mine[k][rows].copy_(v)
        self.updates = int(state["updates"])
