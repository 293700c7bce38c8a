"""The information structures of the paper's four schemes (SPEC, "What each scheme knows").

A scheme turns the simulator's batched state into each learner's raw observation, its rewards,
and its actions back into moves and clusters. It is the only place that decides what a learner
knows; everything else (networks, replay, trainer, policy) is shared.

========  =======  ==========================================================  ==========
scheme    G x K    raw observation of learner g (network input after encode)   reward
========  =======  ==========================================================  ==========
c-rl      1 x U    all UAV cells, true AoI of every cluster                    -(P1 stage cost)
co-marl   U x 1    own cell, true AoI, the actions already chosen this frame   r_u (SPEC)
                   by the UAVs before it in the fixed order 0, 1, ..., U-1
pco-marl  U x 1    own cell, true AoI                                          r_u (SPEC)
d-marl    U x 1    own cell, its own AoI estimate (reset only by its own       r_u on the
                   services, never told of others')                            estimate
========  =======  ==========================================================  ==========

G is the number of learners, K the number of UAVs one action moves. Raw observations are
small integers (``(G, B, R)``): cell ``(i, j)``, ages, and for Co-MARL one slot per UAV holding
the joint index ``move * C + cluster`` of its choice this frame, -1 while not chosen (its own
and its successors' slots stay -1). :meth:`Scheme.encode` makes the network input:

* cell coordinates scaled to [0, 1]: ``i / (grid_x - 1)``, ``j / (grid_y - 1)`` (0 on a
  one-cell axis);
* ages divided by ``A_max``, so in (0, 1];
* Co-MARL's chosen actions as one-hot moves (5) and one-hot clusters (C) per UAV slot,
  zeros for a slot not yet chosen.

Every method takes the simulator's states and results as numpy arrays (the numpy simulator)
or as tensors (:class:`~aoi_opt.torch_simulator.TorchSwarmSimulator`) and computes in torch on
the scheme's device (:meth:`Scheme.to`): on the CPU a numpy array is wrapped, not copied; on a
GPU with the torch simulator nothing leaves the device. Actions, rewards and observations
are tensors.

Seeds trained together. A scheme built with ``seeds=S`` plays S independent training runs
at once: the simulator holds ``S * B`` episodes, seed-major (episodes ``[s B, (s + 1) B)``
belong to seed s), and every learner-side array is ``(S * G, B, ...)``, seed-major too, so that
seed s's G networks are groups ``[s G, (s + 1) G)`` of one stack. With S = 1 every reshaping
below is a no-op view.
"""

from __future__ import annotations

import torch

from aoi_opt import actions as codec
from aoi_opt.geometry import N_MOVES
from aoi_opt.instance import Instance
from aoi_opt.simulator import StepResult, SwarmState
from aoi_opt.torch_simulator import TorchStepResult

from .config import REWARDS
from .dqn import QNetworks, exploration, legal_action_mask, select_actions
from .errors import ActionSpaceTooLarge, RLConfigError

__all__ = ["Scheme", "CRL", "CoMARL", "PCoMARL", "DMARL", "make_scheme", "SCHEME_CLASSES"]


class Scheme:
    """Base of the MARL schemes: one learner per UAV seeing its own cell and an AoI vector.

    Attributes
    ----------
    groups : int
        Number G of learners.
    controlled : int
        UAVs per action, K.
    raw_dim : int
        Width R of a raw observation.
    in_dim : int
        Network input width.
    n_actions : int
        ``(5C)^K``.
    """

    name = "scheme"
    controlled = 1

    def __init__(self, instance: Instance, seeds: int = 1, reward: str = "paper"):
        s = instance.scenario
        if seeds < 1:
            raise RLConfigError("seeds", f"must be an integer >= 1, got {seeds}")
        if reward not in REWARDS:
            raise RLConfigError("reward", f"got {reward!r}; allowed: {', '.join(REWARDS)}")
        self.reward = reward
        self.seeds = int(seeds)
        self.instance = instance
        self.n_uavs = s.uavs
        self.n_clusters = s.n_clusters
        self.a_max = s.a_max
        self.a_init = s.a_init
        self.grid_y = s.grid_y
        self.cluster_weights = torch.as_tensor(instance.cluster_weights, dtype=torch.float64)
        # eq. (Reward) weighs a UAV's own powers by zeta / D_c, C = D / D_c times P1's weight
        # zeta / D; 'p1' uses P1's, so that r_u = -(P1 stage cost) + the other UAVs' powers.
        self.reward_power_coef = s.zeta / (s.cluster_size if reward == "paper" else s.devices)
        self.groups = self.n_uavs
        self.raw_dim = 2 + self.n_clusters
        self.n_actions = codec.n_actions(self.n_clusters, self.controlled)
        self.batch = 0
        big = max(s.a_max, s.grid_x, s.grid_y, codec.n_actions(s.n_clusters))
        self.obs_dtype = torch.int16 if big < 2**15 else torch.int32
        sx = 1.0 / (s.grid_x - 1) if s.grid_x > 1 else 0.0
        sy = 1.0 / (s.grid_y - 1) if s.grid_y > 1 else 0.0
        self._scale_cells = (sx, sy)
        self._scale = self._base_scale(1)
        self.device = torch.device("cpu")

    def to(self, device: str | torch.device) -> Scheme:
        """Make observations, network inputs, actions and rewards on ``device`` (that of the
        learner's networks)."""
        self.device = torch.device(device)
        for name, value in vars(self).items():
            if isinstance(value, torch.Tensor):
                setattr(self, name, value.to(self.device))
        return self

    @property
    def in_dim(self) -> int:
        return self.raw_dim

    def _base_scale(self, n_cell_pairs: int) -> torch.Tensor:
        sx, sy = self._scale_cells
        cells = [sx, sy] * n_cell_pairs
        return torch.tensor(cells + [1.0 / self.a_max] * self.n_clusters, dtype=torch.float32)

    # ------------------------------------------------------------------ seed layout
    def by_seed(self, x):
        """``(G, S B, ...)`` -> ``(S G, B, ...)``: episodes of seed s to its block of groups."""
        g, sb = x.shape[0], x.shape[1]
        if self.seeds == 1:
            return x
        b = sb // self.seeds
        rest = tuple(x.shape[2:])
        return x.reshape(g, self.seeds, b, *rest).swapaxes(0, 1).reshape(self.seeds * g, b, *rest)

    def from_seed(self, x):
        """``(S G, B, ...)`` -> ``(G, S B, ...)``, the inverse of :meth:`by_seed`."""
        if self.seeds == 1:
            return x
        sg, b = x.shape[0], x.shape[1]
        g = sg // self.seeds
        rest = tuple(x.shape[2:])
        return x.reshape(self.seeds, g, b, *rest).swapaxes(0, 1).reshape(g, self.seeds * b, *rest)

    # ------------------------------------------------------------------ episode state
    def reset(self, batch: int) -> None:
        """Start ``batch`` new episodes (``S B`` with S seeds; clears any per-learner memory)."""
        if batch % self.seeds:
            raise ValueError(f"{batch} episodes do not split into {self.seeds} seeds")
        self.batch = batch

    # ------------------------------------------------------------------ observations
    def tensor(self, x) -> torch.Tensor:
        """``x`` (an array of the numpy simulator, or a tensor) as a tensor on this device."""
        return torch.as_tensor(x, device=self.device)

    def _cells_ij(self, state: SwarmState) -> tuple[torch.Tensor, torch.Tensor]:
        cells = self.tensor(state.cells)
        return cells // self.grid_y, cells % self.grid_y  # each (B, U)

    def _ages_seen(self, state: SwarmState) -> torch.Tensor:
        """AoI vector each learner sees, ``(U, B, C)``."""
        ages = self.tensor(state.ages)
        return ages[None].expand(self.n_uavs, *ages.shape)

    def _raw(self, batch: int, fill: int | None = None) -> torch.Tensor:
        """An uninitialised (or ``fill``-ed) raw observation block ``(G, B, R)``."""
        shape = (self.groups, batch, self.raw_dim)
        if fill is None:
            return torch.empty(shape, dtype=self.obs_dtype, device=self.device)
        return torch.full(shape, fill, dtype=self.obs_dtype, device=self.device)

    def observe(self, state: SwarmState) -> torch.Tensor:
        """Raw observations ``(S G, B, R)``: own cell ``(i, j)`` and the AoI vector seen."""
        i, j = self._cells_ij(state)
        raw = self._raw(state.batch)
        raw[:, :, 0] = i.T
        raw[:, :, 1] = j.T
        raw[:, :, 2 : 2 + self.n_clusters] = self._ages_seen(state)
        return self.by_seed(raw).contiguous()

    def encode(self, raw: torch.Tensor) -> torch.Tensor:
        """Network inputs ``(G, N, in_dim)`` of raw observations ``(G, N, R)``."""
        return raw.to(torch.float32) * self._scale

    def group_legal(self, legal) -> torch.Tensor:
        """Legal moves per learner, ``(S G, B, K, 5)``, from the simulator's ``(S B, U, 5)``."""
        return self.by_seed(self.tensor(legal).permute(1, 0, 2)[:, :, None, :])

    # ------------------------------------------------------------------ acting
    def act(
        self,
        learner: QNetworks,
        state: SwarmState,
        legal,
        eps: float,
        rng,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw observations ``(S G, B, R)`` and masked epsilon-greedy actions ``(S G, B)``
        (int64), given the simulator's legal moves ``(S B, U, 5)``.

        ``rng``: one numpy Generator, or S of them (one per seed); None when ``eps == 0``.
        """
        raw = self.observe(state)
        q = learner.q_values(self.encode(raw))
        return raw, select_actions(q, self.group_legal(legal), self.n_clusters, eps, rng)

    def final_observation(self, learner, state, legal, eps, rng) -> torch.Tensor:
        """Raw observation of the state after the last frame (to bootstrap the last target)."""
        return self.observe(state)

    def decode(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Moves and clusters ``(S B, U)`` of actions ``(S G, B)``."""
        return codec.decode(self.from_seed(actions).T, self.n_clusters)

    # ------------------------------------------------------------------ rewards
    def feedback(self, out: StepResult | TorchStepResult, clusters) -> torch.Tensor:
        """Rewards ``(S G, B)``, float64, of the frame just played (and update any per-learner
        memory): ``-AoI term - reward_power_coef * own powers`` (with 'paper', the simulator's
        ``rewards``, computed the same way)."""
        aoi, power = self.tensor(out.aoi_term), self.tensor(out.uav_power)
        return self.by_seed((-aoi[:, None] - self.reward_power_coef * power).T)


class PCoMARL(Scheme):
    """Partially cooperative MARL: own cell and the true AoI broadcast by the BS."""

    name = "pco-marl"


class DMARL(Scheme):
    """Decentralised MARL: own cell and its own AoI estimate; reward on that estimate.

    UAV u's estimate of cluster k's age becomes 1 when u itself serves k and otherwise grows by
    one up to ``A_max``; it never hears of the other UAVs' services. Its reward is eq. (Reward)
    with its estimate in place of the true ages: ``-theta . A_hat_u - (zeta / D_c) P_u``.
    """

    name = "d-marl"

    def reset(self, batch: int) -> None:
        super().reset(batch)
        shape = (batch, self.n_uavs, self.n_clusters)
        self.estimate = torch.full(shape, self.a_init, dtype=torch.int64, device=self.device)

    def _ages_seen(self, state: SwarmState) -> torch.Tensor:
        if self.estimate.shape[0] != state.batch:
            raise ValueError(
                f"d-marl was reset for {self.estimate.shape[0]} episodes, got {state.batch}"
            )
        return self.estimate.permute(1, 0, 2)

    def feedback(self, out, clusters) -> torch.Tensor:
        clusters = self.tensor(clusters)
        own = clusters[:, :, None] == torch.arange(self.n_clusters, device=self.device)
        self.estimate = torch.where(own, 1, torch.clamp_max(self.estimate + 1, self.a_max))
        aoi_hat = self.estimate.to(torch.float64) @ self.cluster_weights  # (S B, U)
        power = self.tensor(out.uav_power)
        return self.by_seed((-aoi_hat - self.reward_power_coef * power).T)


class CoMARL(Scheme):
    """Cooperative MARL: UAVs decide one after another in the order 0, 1, ..., U-1; each sees
    its own cell, the true AoI, and the (move, cluster) already chosen this frame by the UAVs
    before it. One network call per UAV per frame: the only loop over agents when acting."""

    name = "co-marl"

    def __init__(self, instance: Instance, seeds: int = 1, reward: str = "paper"):
        super().__init__(instance, seeds, reward)
        self.raw_dim = 2 + self.n_clusters + self.n_uavs
        self.order = list(range(self.n_uavs))
        rank = torch.empty(self.n_uavs, dtype=torch.int64)
        rank[self.order] = torch.arange(self.n_uavs)
        #: ``_precedes[u, v]``: UAV v decides before UAV u.
        self._precedes = rank[None, :] < rank[:, None]
        # Row a + 1 of the table: one-hot move (5) and one-hot cluster (C) of action a;
        # row 0 (a = -1, not chosen yet): zeros.
        c = self.n_clusters
        a = torch.arange(codec.n_actions(c))
        move, cluster = codec.decode(a, c)
        table = torch.zeros(codec.n_actions(c) + 1, N_MOVES + c)
        table[a + 1, move] = 1.0
        table[a + 1, N_MOVES + cluster] = 1.0
        self._hot_table = table

    @property
    def in_dim(self) -> int:
        return 2 + self.n_clusters + self.n_uavs * (N_MOVES + self.n_clusters)

    def observe(self, state: SwarmState) -> torch.Tensor:
        """Raw observations ``(S G, B, R)`` before any UAV has chosen: every action slot -1."""
        i, j = self._cells_ij(state)
        c = self.n_clusters
        raw = self._raw(state.batch, fill=-1)
        raw[:, :, 0] = i.T
        raw[:, :, 1] = j.T
        raw[:, :, 2 : 2 + c] = self._ages_seen(state)
        return self.by_seed(raw).contiguous()

    def encode(self, raw: torch.Tensor) -> torch.Tensor:
        c = self.n_clusters
        base = raw[..., : 2 + c] * self._scale
        chosen = raw[..., 2 + c :].to(torch.int64) + 1  # (G, N, U), 0 = not chosen
        hot = torch.nn.functional.embedding(chosen, self._hot_table).flatten(-2)
        return torch.cat([base, hot], dim=-1)

    def act(self, learner, state, legal, eps, rng):
        """Sequential decisions: UAV u's network runs once its predecessors have chosen.

        The exploration draws of all UAVs are made first (they do not depend on the greedy
        choices); then each UAV in order takes its greedy or random action. While UAV u
        decides, exactly its predecessors have chosen, so its input is its own cell and AoI
        followed by the one-hot choices made so far (zeros for the rest). With S seeds, UAV
        u's S networks (groups u, U + u, ...) run as one batched call.
        """
        c, u_n, sn = self.n_clusters, self.n_uavs, self.seeds
        raw = self.observe(state)  # (S U, B, R)
        b = raw.shape[1]
        base = (raw[..., : 2 + c] * self._scale).view(sn, u_n, b, 2 + c)
        width = N_MOVES + c
        dev = self.device
        chosen_hot = torch.zeros(sn, b, u_n * width, device=dev)
        legal_g = self.group_legal(legal)  # (S U, B, 1, 5)
        illegal = ~legal_action_mask(legal_g, c)
        illegal = illegal.reshape(sn, u_n, b, codec.n_actions(c))
        drawn = exploration(legal_g, c, eps, rng)
        if drawn is not None:  # on the device: no host round trip per UAV
            explore, random = (d.view(sn, u_n, b) for d in drawn)
        chosen = torch.empty((sn, u_n, b), dtype=torch.int64, device=dev)
        for u in self.order:
            x = torch.cat([base[:, u], chosen_hot], dim=2)  # (S, B, in)
            q = learner.q_values_groups(slice(u, None, u_n), x)
            a = q.masked_fill_(illegal[:, u], -torch.inf).argmax(dim=2)
            if drawn is not None:
                a = torch.where(explore[:, u], random[:, u], a)
            chosen[:, u] = a
            chosen_hot[:, :, u * width : (u + 1) * width] = self._hot_table[a + 1]
        # Action slots of the stored observations: v's action where v precedes u, else -1.
        per_episode = chosen.permute(0, 2, 1)[:, None]  # (S, 1, B, U)
        slots = torch.where(self._precedes[None, :, None, :], per_episode, -1)  # (S, U, B, U)
        raw[..., 2 + c :] = slots.reshape(sn * u_n, b, u_n)
        return raw, chosen.view(sn * u_n, b)

    def final_observation(self, learner, state, legal, eps, rng):
        return self.act(learner, state, legal, eps, rng)[0]


class CRL(Scheme):
    """Centralised RL at the BS: one learner sees every UAV cell and the true AoI and picks the
    joint (move, cluster) of all U UAVs, ``(5C)^U`` actions; its reward is -(P1 stage cost)."""

    name = "c-rl"

    def __init__(
        self,
        instance: Instance,
        max_joint_actions: int = 1 << 18,
        hidden_last: int = 64,
        seeds: int = 1,
        reward: str = "paper",
    ):
        super().__init__(instance, seeds, reward)
        u, c = self.n_uavs, self.n_clusters
        joint = codec.n_actions(c, u)
        if joint > max_joint_actions:
            weights = joint * hidden_last
            mib = 4 * weights * 4 / 2**20  # float32, online + target + two Adam moments
            raise ActionSpaceTooLarge(
                "max_joint_actions",
                f"C-RL's joint action space (5C)^U = {codec.n_actions(c)}^{u} = {joint:,} actions exceeds the "
                f"limit {max_joint_actions:,}: its output layer alone would hold {weights:,} weights "
                f"(about {mib:,.0f} MiB with target network and Adam moments); use fewer UAVs or "
                f"clusters, a MARL scheme, or raise max_joint_actions",
            )
        self.controlled = u
        self.groups = 1
        self.raw_dim = 2 * u + c
        self.n_actions = joint
        self._scale = self._base_scale(u)

    def observe(self, state: SwarmState) -> torch.Tensor:
        i, j = self._cells_ij(state)
        raw = self._raw(state.batch)
        raw[0, :, 0 : 2 * self.n_uavs : 2] = i
        raw[0, :, 1 : 2 * self.n_uavs : 2] = j
        raw[0, :, 2 * self.n_uavs :] = self.tensor(state.ages)
        return self.by_seed(raw).contiguous()

    def encode(self, raw: torch.Tensor) -> torch.Tensor:
        return raw.to(torch.float32) * self._scale

    def group_legal(self, legal) -> torch.Tensor:
        return self.by_seed(self.tensor(legal)[None])

    def decode(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        sub = codec.decode_joint(self.from_seed(actions)[0], self.n_clusters, self.n_uavs)
        return codec.decode(sub, self.n_clusters)

    def feedback(self, out, clusters) -> torch.Tensor:
        return self.by_seed(-self.tensor(out.cost)[None])


SCHEME_CLASSES = {cls.name: cls for cls in (CRL, CoMARL, PCoMARL, DMARL)}


def make_scheme(
    name: str,
    instance: Instance,
    max_joint_actions: int = 1 << 18,
    hidden_last: int = 64,
    seeds: int = 1,
    reward: str = "paper",
) -> Scheme:
    """The scheme called ``name`` (``c-rl``, ``co-marl``, ``pco-marl``, ``d-marl``) on ``instance``,
    for ``seeds`` runs played together (see the module docstring), its MARL learners rewarded
    by ``reward`` (:data:`rl.config.REWARDS`; C-RL's reward is -(P1 stage cost) either way).

    Raises
    ------
    RLConfigError
        For an unknown name.
    ActionSpaceTooLarge
        For C-RL with ``(5C)^U > max_joint_actions``.
    """
    if name not in SCHEME_CLASSES:
        raise RLConfigError("scheme", f"got {name!r}; allowed: {', '.join(SCHEME_CLASSES)}")
    if name == "c-rl":
        return CRL(instance, max_joint_actions, hidden_last, seeds, reward)
    return SCHEME_CLASSES[name](instance, seeds, reward)
