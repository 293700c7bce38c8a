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
the stack equals G independent Adams, stepped one seed's block at a time so that each element
is rounded as in its seed's run alone (:meth:`DQNLearner._adam_step`).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from aoi_opt import actions as codec

from .config import DQNConfig
from .errors import RLConfigError
from .masks import legal_action_mask, mask_illegal
from .networks import StackedMLP
from .replay import Batch
from .td_step import TDStep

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


def _legal_tensor(legal, device: torch.device | None = None) -> torch.Tensor:
    """Legal moves as a bool tensor (a numpy array is wrapped, copied only to another device)."""
    return torch.as_tensor(legal, dtype=torch.bool, device=device)


def _draw_random(rng: np.random.Generator, shape: tuple, n_clusters: int):
    """The draws of uniform legal actions for legal moves of ``shape`` ``(G, B, K, 5)``: a key
    per (UAV, move), float64 (the legal move of largest key is taken), and a cluster per UAV."""
    keys = rng.random(shape)
    clusters = rng.integers(0, n_clusters, size=shape[:-1])
    return keys, clusters


def _actions_of_draws(legal: torch.Tensor, keys, clusters, n_clusters: int) -> torch.Tensor:
    """Joint actions ``(G, B)``, int64 on ``legal``'s device: per UAV the legal move of largest
    key (keys are distinct, hover is always legal) and the drawn cluster."""
    dev = legal.device
    moves = torch.where(legal, torch.as_tensor(keys, device=dev), -1.0).argmax(dim=-1)
    clusters = torch.as_tensor(clusters, device=dev)
    return codec.encode_joint(codec.encode(moves, clusters, n_clusters), n_clusters)


def random_legal_actions(legal, n_clusters: int, rng: np.random.Generator) -> torch.Tensor:
    """Uniform legal actions ``(G, B)`` for legal moves ``(G, B, K, 5)`` (bool tensor or array):
    per UAV a uniform legal move and a uniform cluster, combined into the joint index."""
    legal = _legal_tensor(legal)
    return _actions_of_draws(legal, *_draw_random(rng, tuple(legal.shape), n_clusters), n_clusters)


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
    legal, n_clusters: int, eps: float, rngs
) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Which (group, episode) pairs explore, and their uniform legal actions, both ``(G, B)``
    on ``legal``'s device; None when ``eps == 0`` (no draws are made then).

    The draws come from the numpy generators ``rngs`` (see :func:`_rng_blocks`) and depend on
    the shape of ``legal`` only, never on its values: they are made on the host and copied to
    the device once, and combined with the legal moves there, so a learner on a GPU reads
    nothing back and takes the very actions it would take on the CPU.
    """
    if eps <= 0.0:
        return None
    legal = _legal_tensor(legal)
    g, b = legal.shape[:2]
    explore = np.empty((g, b), dtype=bool)
    keys = np.empty(tuple(legal.shape))
    clusters = np.empty(tuple(legal.shape[:-1]), dtype=np.int64)
    for rows, rng in _rng_blocks(g, rngs):
        explore[rows] = rng.random((rows.stop - rows.start, b)) < eps
        keys[rows], clusters[rows] = _draw_random(rng, keys[rows].shape, n_clusters)
    actions = _actions_of_draws(legal, keys, clusters, n_clusters)
    return torch.as_tensor(explore, device=legal.device), actions


def select_actions(
    q: torch.Tensor,
    legal,
    n_clusters: int,
    eps: float,
    rng,
) -> torch.Tensor:
    """Masked epsilon-greedy actions.

    Parameters
    ----------
    q : Tensor, shape (G, B, A)
        Q-values, ``A = (5C)^K``.
    legal : bool Tensor or ndarray, shape (G, B, K, 5)
        Legal moves of the K UAVs of each action.
    eps : float
        Probability of a uniform random legal action, per (group, episode).
    rng : numpy Generator or sequence of S Generators
        Source of the exploration draws (unused, and may be None, when ``eps == 0``); S
        generators draw for S equal blocks of groups (seeds trained together).

    Returns
    -------
    Tensor of int64, shape (G, B), on ``q``'s device
    """
    legal = _legal_tensor(legal, q.device)
    greedy = mask_illegal(q, legal, n_clusters).argmax(dim=-1)
    drawn = exploration(legal, n_clusters, eps, rng)
    if drawn is None:
        return greedy
    explore, random = drawn
    return torch.where(explore, random, greedy)


def _rows(tensors: Sequence[torch.Tensor], rows: slice | None) -> list[torch.Tensor]:
    """Views of ``rows`` of each stacked tensor (the tensors themselves for None)."""
    return list(tensors) if rows is None else [t[rows] for t in tensors]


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
    compile : bool
        Compile the gradient step (:mod:`rl.td_step`).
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
        compile: bool = False,
    ):
        for name in ("lr", "target_period"):
            if getattr(cfg, name) is None:
                raise RLConfigError(
                    name, "left to the budget: fill it in first (rl.config.budget_defaults)"
                )
        self.cfg = cfg
        self.compile = bool(compile)
        self._step: TDStep | None = None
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
        # The parameters in their fixed order, once: Module.parameters() walks the module
        # tree at every call (a twentieth of a small network's step, called three times).
        self._params = tuple(self.online.parameters())
        self._target_params = tuple(self.target.parameters())
        self.optimizer = torch.optim.Adam(self._params, lr=cfg.lr, **_adam_options(self.device))
        self._adam_blocks: list[tuple] | None = None  # see _seed_adam_blocks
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
        The arithmetic is :class:`TDStep` (compiled where ``compile`` is set), then one Adam
        step and the target update. Returns the step's :class:`StepStats`.
        """
        cfg = self.cfg
        grads, q, y, diff = self._td_step(encode)(self.online, self.target, batch, reward_offset)
        for p, g in zip(self._params, grads, strict=True):
            p.grad = g
        self._adam_step()
        self.updates += 1
        self._update_target()
        return StepStats(q, y, diff, self.seeds, cfg.loss, cfg.huber_delta)

    def reconfigure(self, cfg: DQNConfig) -> None:
        """Take ``cfg`` for the next updates (loss, targets, step size; the trainer checks which
        settings may change mid-run: :meth:`rl.trainer.Trainer.change_settings`). The networks,
        the optimiser's moments and the update count stay; the step's arithmetic is rebuilt."""
        if tuple(cfg.hidden) != tuple(self.cfg.hidden):
            raise RLConfigError("hidden", "the networks' layers cannot change mid-run")
        self.cfg = cfg
        self._step = None

    def set_step_size(self, lr: float) -> None:
        """Adam's step size for the next updates (the trainer's schedule, ``lr_decay_to``)."""
        for group in self.optimizer.param_groups:
            group["lr"] = float(lr)

    def _td_step(self, encode: Callable[[torch.Tensor], torch.Tensor]) -> TDStep:
        """The step's arithmetic for this ``encode`` (built, and compiled, once)."""
        # == not is: a bound method (scheme.encode) is a new object at every attribute access.
        if self._step is None or self._step.encode != encode:
            self._step = TDStep(self.cfg, self.n_clusters, encode, self.compile)
        return self._step

    def _adam_step(self) -> None:
        """``optimizer.step()``; with fused Adam, its kernel called directly, once per seed's
        block of the stack (the same call with the same arguments as ``step()``, without the
        optimizer's per-step Python work, a tenth of a small network's step).

        Per seed, because the kernel's vector loop and its scalar tail round differently
        (fused multiply-add or not): over the whole stack, the last elements of a seed's block
        (an output layer of 60 actions is no multiple of the vector width) would fall in the
        vector loop, alone in the tail, and a seed in a batch would drift from its run alone.
        """
        opt = self.optimizer
        group = opt.param_groups[0]
        params = group["params"]
        if not group.get("fused"):
            opt.step()
            return
        if any(p not in opt.state for p in params):
            self._init_adam_state()
        steps = [opt.state[p]["step"] for p in params]
        beta1, beta2 = group["betas"]
        torch._foreach_add_(steps, 1)
        grads = [p.grad for p in params]
        for rows, weights, exp_avg, exp_avg_sq in self._seed_adam_blocks():
            torch._fused_adam_(
                weights,
                _rows(grads, rows),
                exp_avg,
                exp_avg_sq,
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

    def _seed_adam_blocks(self) -> list[tuple]:
        """Per seed: its rows of the stack (None for a single seed: the whole tensors) and its
        views of the parameters and of Adam's two moments. Made once and kept, since slicing
        costs microseconds a view on the hot path (96 views a step at 3 seeds, more than the
        kernel); remade after anything replaces the moment tensors (:meth:`_init_adam_state`,
        :meth:`load_state_dict`)."""
        if self._adam_blocks is None:
            params = self.optimizer.param_groups[0]["params"]
            state = [self.optimizer.state[p] for p in params]
            exp_avg = [st["exp_avg"] for st in state]
            exp_avg_sq = [st["exp_avg_sq"] for st in state]
            blocks = [None] if self.seeds == 1 else [self.seed_block(s) for s in range(self.seeds)]
            self._adam_blocks = [
                (rows, _rows(params, rows), _rows(exp_avg, rows), _rows(exp_avg_sq, rows))
                for rows in blocks
            ]
        return self._adam_blocks

    def _init_adam_state(self) -> None:
        """Adam's state as ``torch.optim.Adam`` makes it for fused steps (step count a float32
        scalar on the device, zero moments), so checkpoints hold the optimizer's own layout."""
        for p in self.optimizer.param_groups[0]["params"]:
            self.optimizer.state[p] = {
                "step": torch.zeros((), dtype=torch.float32, device=p.device),
                "exp_avg": torch.zeros_like(p, memory_format=torch.preserve_format),
                "exp_avg_sq": torch.zeros_like(p, memory_format=torch.preserve_format),
            }
        self._adam_blocks = None

    @torch.no_grad()
    def _update_target(self) -> None:
        cfg = self.cfg
        if cfg.target_update == "hard":
            if self.updates % cfg.target_period == 0:
                torch._foreach_copy_(self._target_params, self._params)
        else:  # one call for every tensor: the same lerp, without a dispatch per tensor
            torch._foreach_lerp_(self._target_params, self._params, cfg.tau)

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
        self._adam_blocks = None  # the moments may be new tensors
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
