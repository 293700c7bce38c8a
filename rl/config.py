"""Settings of the learners: one frozen dataclass per concern, one line of doc per field.

:class:`DQNConfig` holds the learner. The paper fixes the network (hidden layers 64, 128, 64),
Adam with learning rate 1e-4, gamma = 0.99 and the MSE loss; everything else is this project's
choice, made to learn well on the batched trainer and written down here:

* ``replay_size`` 100 000 frames per learner (more with over 25 clusters, as the steps per
  frame grow: :func:`default_replay_size`, 400 000 at C = 50), ``batch_size`` 128, Double DQN
  targets (``double``);
* ``reward`` 'p1': each UAV's own service powers weighed as P1 weighs them (zeta / D), not as
  eq. (Reward) does (zeta / D_c, C times more: 12 on the paper scenario; ``reward='paper'``
  gives the paper's reward back). Each UAV's reward is then -(P1 stage cost) up to the other
  UAVs' powers, which its action does not change, so the learners optimise P1 itself. With the
  paper's reward no setting of the ``learner-settings`` study brought Co- or PCo-MARL at U = 3
  below average AoI 2.9 (P1 3.1-3.4, 100 000 episodes included); with 'p1' both reach AoI
  2.48-2.49 and P1 within 2.7% of the best certified plan at 20 000 episodes (D-MARL, which
  sees only its own services, serves more with it: P1 4.25 at U = 10 against 3.43 with the
  paper's reward, both below the random walk's 6.28);
* settings that follow the budget (:func:`budget_defaults`, where left at None): at the
  paper's budget of 100 000 episodes (6 million frames) B = 64 parallel episodes,
  ``updates_per_frame`` 1/16 (four gradient steps per batched frame on 128 transitions per
  learner, each transition replayed about 8 times: about 375 000 gradient steps) and
  ``learning_starts`` 2 000 frames, at the paper's ``lr`` 1e-4; with more than 25 clusters
  (the rate figure's low rates: C = 30 to 50) more steps per frame, 1/16 * (C / 25)^2
  (:func:`min_updates_per_frame`: 1/4 at C = 50); a short run (under 160 000
  frames) plays at least 25 batches of episodes, takes about 10 000 gradient steps in all (at
  most one per frame), starts learning after a tenth of its frames and learns at ``lr`` 1e-3,
  so that 400 episodes of the small scenario learn too;
* Double DQN and 1/16 step per frame come from the ``learner-settings`` study (README,
  "Learner settings"): at 20 000 episodes of the paper scenario they bring Co- and PCo-MARL
  at U = 10 from P1 about 5 (the earlier 1/64 without Double DQN, worse than the random walk)
  to about 1.85, at four times the gradient steps;
* epsilon decays linearly from 1.0 to 0.05 over the first half of the training frames (to 0.1
  for PCo-MARL in a long run on more than 25 clusters: :func:`default_eps_end`), and the
  step size falls linearly over the second half from ``lr`` to a tenth of it at the last frame
  (``lr_decay_to`` 0.1, :data:`DEFAULT_LR_DECAY_TO`; 1 gives the paper's constant step;
  ``lr_decay_end`` below 1 ends the decay earlier and holds the small step after it);
* hard target updates every 250 gradient steps, every 1 000 in a long run for a learner with
  many actions (C-RL at U >= 2, any learner on more than 25 clusters:
  :func:`default_target_period`); soft updates with ``tau`` as an option;
* rewards are multiplied by ``reward_scale`` = 0.1 before learning (a positive scale changes no
  greedy policy);
* reward centering (Naik et al., 2024, "Reward Centering"): each learner subtracts a running
  mean of its own scaled reward (started from the replay's mean when learning starts, then
  moved by ``centering_rate`` towards each batch's mean). With gamma = 0.99 the paper's
  rewards (about -1 to -30 per frame) give Q-values of hundreds that a network trained at
  lr 1e-4 reaches only slowly; a constant subtracted from every reward shifts every Q-value
  of the time-limit-bootstrapped problem by the same amount and changes no greedy policy;
* the horizon is a time limit, not a terminal state: the last frame's target bootstraps from the
  next state (``bootstrap_at_horizon``), since the state does not show the frame number.

:class:`TrainConfig` holds the run: scheme, episodes, parallel episodes (B), seed, evaluation and
checkpoint periods, output folder, threads, device.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from typing import Any

from aoi_opt.validate import as_float, as_int, as_list

from .errors import RLConfigError

__all__ = [
    "DQNConfig",
    "TrainConfig",
    "SCHEMES",
    "budget_defaults",
    "min_updates_per_frame",
    "default_replay_size",
    "default_eps_end",
    "default_target_period",
    "DEFAULT_LR_DECAY_TO",
    "saved_dqn_config",
    "untrained_config",
]

# Upper bounds, so that a setting can never ask for more memory than a machine holds (each
# with the memory it implies): hidden layers of at most 4 096 units (a 4 096 x 4 096 layer is
# 64 MiB of float32 weights with Adam's moments), at most 16 of them; a replay of at most
# 10^7 frames per learner (a few GiB at the paper's observation sizes); at most 10^5
# parallel episodes; a C-RL joint action space of at most 2^22 (its output layer, 2^22 x 64
# float32 weights with Adam's moments, is 3 GiB).
MAX_WIDTH = 4096
MAX_LAYERS = 16
MAX_REPLAY = 10**7
MAX_ENVS = 10**5
MAX_JOINT_ACTIONS = 1 << 22
MAX_N_STEP = 64

#: Step size at the last training frame, as a fraction of ``lr``, reached linearly from the
#: end of epsilon's decay (half the run). The paper keeps a constant step (1). Why a tenth:
#: at C = 38 clusters (half duplex at 20 Mbps, U = 10, 20 000 episodes) PCo-MARL collapsed on
#: both instances at a constant 1e-4 (its training average AoI jumped 2.87 -> 6.39 within 400
#: episodes, 6 500-6 800 episodes after epsilon reached its floor, then its TD loss grew from
#: 0.0005 to 762 and 3 255 and its greedy AoI ended at 10.8 and 6.4, the random walk's 4.08 and
#: 4.10); with the decay neither did, and the greedy AoI ended at 2.614 and 2.598 (greedy
#: planner 2.405 and 2.406), below the 2.841 and 2.936 of a constant 5e-5
#: (``results/fig-rate-diag/``). On the paper scenario (12 clusters, 20 000 episodes) it
#: lowered Co- and PCo-MARL's final P1 at U = 10 on all six instance-scheme pairs probed
#: (1.613-1.660 against 1.640-1.733 at a constant step; four of six below the greedy
#: planner) and at U = 3 on three of four (``results/decay-u10-probes/``,
#: ``decay-u3-probes/``); D-MARL's P1 fell at U = 3 (3.81 against 4.21) and was level at
#: U = 10 over three instances (mean -0.3%). In the ``learner-settings`` study (instance seed
#: 0, training seeds 0-2, 20 000 episodes, candidate "1/16 double p1-reward decay") it lowered
#: Co-MARL's mean P1 at U = 10 from 1.737 to 1.651 and PCo-MARL's from 1.704 to 1.659, every
#: seed within 4.4% of the best certified plan, left both level at U = 3 and moved D-MARL's
#: by about 1%, within its seed spread; at 100 000 episodes (U = 10) Co-MARL ended at
#: 1.613-1.644 and PCo-MARL at 1.625-1.629 against 1.655-1.678 at a constant step, five of six
#: below the greedy planner's 1.631. In short runs (400 episodes of the small
#: scenario, training seeds 0-11) it leaves Co-MARL level (mean P1 1.804 against 1.803) and
#: lowers PCo-MARL's mean (1.858 against 1.872). It was first the default above 25 clusters
#: only; the cells of the figures made before it came to every cluster count name 1.
DEFAULT_LR_DECAY_TO = 0.1

#: Per-UAV rewards of the MARL schemes (:class:`rl.schemes.Scheme`).
REWARDS: tuple[str, ...] = ("paper", "p1")

#: The four learning schemes of the paper (Section III-B), by CLI name.
SCHEMES: tuple[str, ...] = ("c-rl", "co-marl", "pco-marl", "d-marl")

#: Simulators the trainer steps its frames with (:attr:`TrainConfig.simulator`).
SIMULATORS: tuple[str, ...] = ("auto", "numpy", "torch")


def _f(default, doc: str, kind: type | None = None):
    """A documented field; ``kind`` is the value type of a field whose default is None."""
    return field(default=default, metadata={"doc": doc, "kind": kind or type(default)})


class _Config:
    """Shared helpers: dict round trip and field docs."""

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]):
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise RLConfigError(unknown[0], f"unknown setting; allowed: {', '.join(sorted(names))}")
        return cls(**data)

    @classmethod
    def field_docs(cls) -> dict[str, str]:
        return {f.name: f.metadata.get("doc", "") for f in dataclasses.fields(cls)}

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class DQNConfig(_Config):
    """One DQN learner set (one network per group, trained together)."""

    hidden: tuple[int, ...] = _f((64, 128, 64), "hidden layer widths (paper: 64, 128, 64)")
    lr: float | None = _f(None, "Adam learning rate (paper: 1e-4; none: from the budget)", float)
    gamma: float = _f(0.99, "discount factor (paper: 0.99)")
    loss: str = _f("mse", "TD loss: 'mse' (paper) or 'huber'")
    huber_delta: float = _f(1.0, "Huber loss threshold, in scaled reward units")
    double: bool = _f(True, "Double DQN targets (online arg-max, target value)")
    n_step: int = _f(1, "return length: n-step TD targets (1: one-step, the paper)")
    replay_size: int | None = _f(
        None, "replay capacity, frames per learner (none: from the cluster count)", int
    )
    batch_size: int = _f(128, "transitions per learner per gradient step")
    learning_starts: int | None = _f(
        None, "frames stored before the first gradient step (none: from the budget)", int
    )
    updates_per_frame: float | None = _f(
        None, "gradient steps per training frame, of one episode (none: from the budget)", float
    )
    eps_start: float = _f(1.0, "exploration rate at the start")
    eps_end: float | None = _f(
        None,
        "exploration rate after the decay (none: from the scheme, the cluster count and the "
        "budget, rl.config.default_eps_end)",
        float,
    )
    eps_decay: float = _f(0.5, "fraction of the training frames over which epsilon decays linearly")
    lr_decay_to: float = _f(
        DEFAULT_LR_DECAY_TO,
        "step size at the end of training, as a fraction of lr, reached linearly from the end of "
        "epsilon's decay (1: constant, the paper's)",
    )
    lr_decay_end: float = _f(
        1.0,
        "fraction of the training frames by which the step has reached lr * lr_decay_to, held "
        "after (from eps_decay to 1; 1: the last frame)",
    )
    target_update: str = _f("hard", "target network update: 'hard' (copy) or 'soft' (Polyak)")
    target_period: int | None = _f(
        None,
        "gradient steps between hard target updates (none: from the scheme and the budget, "
        "rl.config.default_target_period)",
        int,
    )
    tau: float = _f(0.005, "Polyak rate of soft target updates, per gradient step")
    reward_scale: float = _f(0.1, "factor applied to rewards before learning (> 0)")
    reward_centering: bool = _f(
        True, "subtract a running mean of each learner's reward before learning (Naik et al. 2024)"
    )
    centering_rate: float = _f(0.1, "step size of that running mean, per batch of episodes")
    bootstrap_at_horizon: bool = _f(
        True, "bootstrap the last frame's target (time limit, not terminal)"
    )
    reward: str = _f(
        "p1",
        "per-UAV reward of the MARL schemes: 'paper' (eq. Reward: -AoI term - zeta/D_c x own "
        "powers) or 'p1' (own powers at P1's weight zeta/D: -(P1 stage cost) but for what the "
        "UAV cannot change)",
    )

    def __post_init__(self):
        widths = as_list(self.hidden, "hidden", "a list of layer widths", RLConfigError)
        if not 1 <= len(widths) <= MAX_LAYERS:
            raise RLConfigError("hidden", f"need 1 to {MAX_LAYERS} widths, got {len(widths)}")
        hidden = tuple(as_int(h, "hidden", 1, MAX_WIDTH, RLConfigError) for h in widths)
        object.__setattr__(self, "hidden", hidden)
        _positive(self, "reward_scale", "huber_delta", "centering_rate")
        if self.lr is not None:
            _positive(self, "lr")
        if self.updates_per_frame is not None:
            _positive(self, "updates_per_frame")
        gamma = as_float(self.gamma, "gamma", 0.0, 1.0, error=RLConfigError)
        if gamma == 1.0:
            raise RLConfigError("gamma", f"must lie in [0, 1), got {self.gamma}")
        object.__setattr__(self, "gamma", gamma)
        _choice(self, "loss", ("mse", "huber"))
        _choice(self, "target_update", ("hard", "soft"))
        if self.replay_size is not None:
            _int_at_least(self, "replay_size", 1, MAX_REPLAY)
        _int_at_least(self, "batch_size", 1, MAX_REPLAY)
        if self.learning_starts is not None:
            _int_at_least(self, "learning_starts", 1)
        if self.target_period is not None:
            _int_at_least(self, "target_period", 1)
        _int_at_least(self, "n_step", 1, MAX_N_STEP)
        _unit_interval(self, "eps_start", "eps_decay", "tau")
        if self.eps_end is not None:
            _unit_interval(self, "eps_end")
        _unit_interval(self, "lr_decay_to", "lr_decay_end")
        if self.lr_decay_end < self.eps_decay:
            raise RLConfigError(
                "lr_decay_end",
                f"must lie in [eps_decay, 1] = [{self.eps_decay}, 1] (the step's decay starts at "
                f"epsilon's floor), got {self.lr_decay_end}",
            )
        _choice(self, "reward", REWARDS)
        for name in ("double", "reward_centering", "bootstrap_at_horizon"):
            if not isinstance(getattr(self, name), bool):
                raise RLConfigError(name, f"must be true or false, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class TrainConfig(_Config):
    """One training run."""

    scheme: str = _f("pco-marl", f"learning scheme: {', '.join(SCHEMES)}")
    episodes: int = _f(1000, "training episodes in all")
    envs: int | None = _f(None, "episodes played in parallel, B (none: from the budget)", int)
    seed: int = _f(0, "seed of the networks, exploration and replay sampling")
    eval_every: int = _f(0, "episodes between greedy evaluations (0: only at the end)")
    eval_episodes: int = _f(100, "episodes of each greedy evaluation")
    eval_seed: int = _f(12345, "seed of the evaluation episodes")
    checkpoint_every: int = _f(0, "episodes between checkpoints (0: only at the end and on Ctrl-C)")
    out_dir: str | None = _f(
        None, "folder for config, metrics CSV and checkpoint (none: keep nothing)"
    )
    threads: int = _f(1, "torch CPU threads")
    device: str = _f(
        "cpu", "torch device of the networks, replay and updates: cpu, cuda, cuda:N or mps"
    )
    max_joint_actions: int = _f(
        1 << 18, "largest C-RL joint action space (5C)^U held (2^18: U = 3 at C = 12 fits)"
    )
    simulator: str = _f(
        "auto",
        "simulator of the training frames: numpy, torch (on the device: no host round trip per"
        " frame) or auto (numpy on the CPU, torch on any other device)",
    )
    compile: bool = _f(False, "compile the gradient step with torch.compile (rl.td_step)")
    flush_denormals: bool = _f(
        True, "flush float32 denormals to zero while training (rl.denormals: same learning, faster)"
    )

    def __post_init__(self):
        _choice(self, "scheme", SCHEMES)
        _choice(self, "simulator", SIMULATORS)
        _int_at_least(self, "episodes", 1)
        if self.envs is not None:
            _int_at_least(self, "envs", 1, MAX_ENVS)
        _int_at_least(self, "eval_episodes", 1)
        _int_at_least(self, "threads", 1, 1024)
        _int_at_least(self, "max_joint_actions", 1, MAX_JOINT_ACTIONS)
        for name in ("eval_every", "checkpoint_every", "seed", "eval_seed"):
            _int_at_least(self, name, 0)
        for name in ("compile", "flush_denormals"):
            if not isinstance(getattr(self, name), bool):
                raise RLConfigError(name, f"must be true or false, got {getattr(self, name)!r}")
        if not isinstance(self.device, str) or not re.fullmatch(
            r"cpu|cuda(:\d+)?|mps", self.device
        ):
            raise RLConfigError("device", f"got {self.device!r}; allowed: cpu, cuda, cuda:N, mps")


def _positive(cfg, *names):
    for name in names:
        value = as_float(getattr(cfg, name), name, lo=0.0, lo_open=True, error=RLConfigError)
        object.__setattr__(cfg, name, value)


def _unit_interval(cfg, *names):
    for name in names:
        value = as_float(getattr(cfg, name), name, 0.0, 1.0, error=RLConfigError)
        object.__setattr__(cfg, name, value)


def _choice(cfg, name, allowed):
    v = getattr(cfg, name)
    if not isinstance(v, str) or v not in allowed:
        raise RLConfigError(name, f"got {v!r}; allowed: {', '.join(allowed)}")


def _int_at_least(cfg, name, lo, hi=None):
    v = getattr(cfg, name)
    if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
        bound = f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]"
        raise RLConfigError(name, f"must be {bound}, got {v!r}")


#: Budget-following defaults (:func:`budget_defaults`): at least this many batches of parallel
#: episodes, at most this many episodes in parallel, about this many gradient steps in a short
#: run, and never fewer steps per frame than the floor (the paper-scale setting).
MIN_BATCHES = 25
MAX_DEFAULT_ENVS = 64
SHORT_RUN_STEPS = 10_000
MIN_UPDATES_PER_FRAME = 1 / 16
#: Up to this many clusters the floor is MIN_UPDATES_PER_FRAME; above, it grows as (C / 25)^2.
CLUSTERS_AT_FLOOR = 25
MAX_LEARNING_STARTS = 2_000
#: Replay capacity (frames per learner) up to CLUSTERS_AT_FLOOR clusters; above, it grows as
#: the floor of the steps per frame does.
REPLAY_AT_FLOOR = 100_000
#: The paper's learning rate, and the one of short runs: runs of fewer than
#: SHORT_RUN_STEPS / MIN_UPDATES_PER_FRAME = 160 000 frames, which take about 10 000 gradient
#: steps in all (at 1e-4 the networks barely move in so few steps).
PAPER_LR = 1e-4
SHORT_RUN_LR = 1e-3
SHORT_RUN_FRAMES = round(SHORT_RUN_STEPS / MIN_UPDATES_PER_FRAME)


def min_updates_per_frame(clusters: int) -> float:
    """The fewest gradient steps per training frame for a scenario of ``clusters`` clusters.

    1/16 up to :data:`CLUSTERS_AT_FLOOR` = 25 clusters (the paper scenario has 12), then
    growing with the square of the cluster count: 1/16 * (C / 25)^2, at most 1 (C = 30: 0.09,
    C = 38: 0.144, C = 50: 1/4). Why: with many clusters the state (C ages) and each UAV's
    action set (C clusters) grow, and at 1/16 the greedy policies of Co- and PCo-MARL settle
    into two-cycles between recently served clusters while the TD loss grows as epsilon falls
    (half duplex at 15 Mbps, C = 50, U = 10: average AoI 10.9-14.6 on 3 seeds at 5 000
    episodes, against the random walk's 5.1). Probes at 5 000 episodes (one seed, PCo-MARL):
    1/16 learns at C = 30 and below (AoI 2.72 against the random walk's 3.35), C = 38 at 1/8
    (3.31 against 4.06), C = 50 at 1/4 (3.96 against 5.10).
    """
    c = int(clusters)
    if c < 1:
        raise RLConfigError("clusters", f"must be an integer >= 1, got {clusters!r}")
    return min(1.0, MIN_UPDATES_PER_FRAME * max(1.0, (c / CLUSTERS_AT_FLOOR) ** 2))


def default_replay_size(clusters: int) -> int:
    """Replay capacity, frames per learner, for a scenario of ``clusters`` clusters.

    100 000 up to :data:`CLUSTERS_AT_FLOOR` = 25 clusters, then as many times more as
    :func:`min_updates_per_frame` takes steps: 100 000 * (C / 25)^2 (C = 30: 144 000, C = 38:
    231 040, C = 50: 400 000), at most :data:`MAX_REPLAY`. Why: at the steps of C = 50 (1/4
    per frame) a replay of 100 000 frames holds the last 1 700 episodes only, and once epsilon
    nears its floor the TD loss takes off and the policies collapse (half duplex at 15 Mbps,
    U = 10, training seed 0, 20 000 episodes, ``python -m studies.divergence``): PCo-MARL's
    loss passed 3 times its lowest (0.0032) at episode 9 536 and reached 1.5 by 11 392, its
    training average AoI rose from 4.10 to 6.8 and its greedy AoI was 14.4 at 10 000;
    Co-MARL's loss passed 3 times its lowest (0.0018) at 13 120, its AoI rose from 3.81. With
    400 000 frames (the last 6 700 episodes) PCo-MARL's loss never did (0.0024 at the end) and
    its greedy AoI ended at 3.59 (random walk 5.13, greedy planner 2.97). A target network
    updated four times less often (every 1 000 steps) did not help: onset at 10 560. The
    runs: ``results/fig-rate-diag/``.
    """
    scale = min_updates_per_frame(clusters) / MIN_UPDATES_PER_FRAME
    return min(MAX_REPLAY, round(REPLAY_AT_FLOOR * scale))


#: Gradient steps between hard target updates: of the per-UAV learners on up to
#: CLUSTERS_AT_FLOOR clusters, and of the learners with many actions in a long run (see
#: default_target_period).
TARGET_PERIOD = 250
SLOW_TARGET_PERIOD = 1000


def long_run_on_many_clusters(frames: int, clusters: int) -> bool:
    """Whether a run of ``frames`` training frames on ``clusters`` clusters takes the settings
    of long runs on many clusters (:func:`default_target_period`, :func:`default_eps_end`): from
    :data:`SHORT_RUN_FRAMES` frames on, on more than :data:`CLUSTERS_AT_FLOOR` = 25 clusters."""
    return frames >= SHORT_RUN_FRAMES and int(clusters) > CLUSTERS_AT_FLOOR


def default_target_period(scheme: str, uavs: int, frames: int, clusters: int) -> int:
    """Gradient steps between hard target updates for ``scheme`` with ``uavs`` UAVs on
    ``clusters`` clusters, in a run of ``frames`` training frames (of one episode each).

    1 000 in a long run (from :data:`SHORT_RUN_FRAMES` on) for a learner with many actions:
    C-RL over a joint action (U >= 2), and any learner on more than
    :data:`CLUSTERS_AT_FLOOR` = 25 clusters (5 C > 125 actions per UAV); 250 otherwise: the
    per-UAV learners and C-RL at U = 1 on up to 25 clusters (the paper scenario has 12), and
    short runs.

    Why, C-RL: its one learner picks the joint action of all UAVs ((5 C)^U outputs: 3 600 at
    U = 2 on the paper scenario), and at 250 its Q values drift up without bound: at U = 2,
    20 000 episodes, its mean Q rose from 0 to 30 while its greedy policy ended level with the
    random walk (P1 6.44-7.13 on three instances, the random walk 6.65-6.68), and at the
    paper's 100 000 episodes the mean Q reached 1.8e4 and 1.1e5 and the final P1 12.2 and
    11.1. Updated every 1 000 steps the target held the mean Q near 2 and the same run
    (instance 0) ended at P1 3.99 (greedy planner 3.72); a Huber loss or half the step size
    did not stop the drift (``results/crl-u2-probes/``). At U = 1 (60 outputs) 1 000 ended
    0.1-0.5% above 250 on P1 on each of the three ``fig-uavs-20k`` instances.

    Why, many clusters: at the paper's 100 000 episodes on 30 clusters (half duplex 25 Mbps,
    U = 10) Co- and PCo-MARL at 250 reach an average AoI of 2.02-2.04 by 55 000 episodes, then
    collapse once epsilon is at its floor: within one batch of episodes their greedy policies
    stop following the ages (greedy AoI 7.2-10.9 at the worst evaluation; Co-MARL's network
    at 60 000 episodes on instance 1 keeps serving clusters it has just served, mean age 1.8
    against 3.0 at 55 000, from afar, 13 times the power per service), and they end above
    their own 20 000-episode runs (PCo 2.149 and 2.207, Co 2.168 on instance 1). With 1 000
    the same runs end lower: PCo-MARL at P1 2.314 and 2.195 (AoI 2.061, 2.008; 2.430 and 2.562
    at 250), Co-MARL on instance 1 at 2.163 (AoI 1.999; 2.551 at 250), below the greedy
    planner's 2.180 and the best plan known; their worst evaluations after the floor 2.061-2.606
    (``results/fig-rate-100k/``). On 12 clusters the per-UAV learners at 250 hold level to
    100 000 episodes (``learner-settings-100k-u10``), so they keep it there.
    """
    joint_long_run = scheme == "c-rl" and int(uavs) >= 2 and frames >= SHORT_RUN_FRAMES
    if joint_long_run or long_run_on_many_clusters(frames, clusters):
        return SLOW_TARGET_PERIOD
    return TARGET_PERIOD


#: Epsilon's floor (after its decay): everywhere but where default_eps_end widens it, and there.
EPS_END = 0.05
WIDE_EPS_END = 0.1
#: The schemes whose floor is widened in a long run on many clusters (default_eps_end).
WIDE_FLOOR_SCHEMES = frozenset({"pco-marl"})


def default_eps_end(scheme: str, frames: int, clusters: int) -> float:
    """Epsilon's floor for ``scheme`` in a run of ``frames`` training frames on ``clusters``
    clusters.

    0.1 for PCo-MARL in a long run on more than 25 clusters (:func:`long_run_on_many_clusters`),
    0.05 otherwise (the paper scenario has 12).

    Why: at the paper's 100 000 episodes on 30 clusters (half duplex 25 Mbps, U = 10) with the
    slow target (:func:`default_target_period`), PCo-MARL at 0.05 still had one TD-loss onset
    per run (at 89 664 and 65 024 episodes), a dip to greedy AoI 2.606 on instance 1 and a
    last evaluation on instance 0 2.9% above its level from 70 000 to 95 000; it ended at P1
    2.314 and 2.195. At 0.1 neither run has an onset, the worst evaluations after the floor
    are 2.033 and 2.032, and they end at P1 2.182 and 2.168 (AoI 1.999, 2.000), at or below
    the best plans known (2.182, 2.180) and below the greedy planner's (2.204, 2.180).
    Co-MARL needs no wider floor there: at 0.05 it converges on both instances without an
    onset (P1 2.175, 2.163, below every planner's), and at 0.1 on instance 0 it ends the same
    (2.178). D-MARL gains nothing from it either: on instance 0 it ends
    at P1 5.048 at 0.1 against 4.936 at 0.05 (random walk 5.206), its greedy AoI after the
    floor within 3.02-3.33 at 0.1 and 3.10-3.39 at 0.05. The runs: ``results/fig-rate-100k/``.
    """
    if scheme in WIDE_FLOOR_SCHEMES and long_run_on_many_clusters(frames, clusters):
        return WIDE_EPS_END
    return EPS_END


#: DQN settings added after runs were saved, with the value the runs saved before them trained
#: with (a checkpoint or record without the field was trained so): the paper's reward, a
#: constant step.
ADDED_SINCE_SAVED = {"reward": "paper", "lr_decay_to": 1.0, "lr_decay_end": 1.0}

#: DQN settings added after study cells were keyed, with the value that behaves as before
#: them: a cell's key leaves such a setting out at that value (studies.base.learner_cell_params),
#: so the records made before it keep their keys, and a cell that changes it gets a key of its own.
KEY_NEUTRAL = {"lr_decay_end": 1.0}


def saved_dqn_config(data: dict[str, Any]) -> DQNConfig:
    """The :class:`DQNConfig` a saved run (a checkpoint's or ``config.json``'s ``dqn_config``)
    trained with: the settings added since it was saved take :data:`ADDED_SINCE_SAVED`."""
    return DQNConfig.from_dict({**ADDED_SINCE_SAVED, **data})


def untrained_config(dqn: DQNConfig | None = None) -> DQNConfig:
    """``dqn`` (default: the defaults) for untrained networks that only act (conformance
    tests, Table II's counts): the settings that follow the budget and matter to training
    only, the step size, the target period and epsilon's floor, filled in with the paper's
    values."""
    dqn = dqn or DQNConfig()
    changes = {"lr": PAPER_LR, "target_period": TARGET_PERIOD, "eps_end": EPS_END}
    return dqn.replace(**{k: v for k, v in changes.items() if getattr(dqn, k) is None})


def budget_defaults(
    config: TrainConfig, dqn: DQNConfig, horizon: int, clusters: int, uavs: int
) -> tuple[TrainConfig, DQNConfig]:
    """``config`` and ``dqn`` with every setting left at None filled in from the budget.

    With ``F = episodes * horizon`` training frames (of one episode each) on a scenario of
    ``clusters`` clusters and ``uavs`` UAVs, and ``m`` = :func:`min_updates_per_frame`
    (``clusters``), 1/16 up to 25 clusters:

    * ``envs`` B = min(64, episodes // 25), at least 1: a short run plays at least 25 batches
      of episodes, so that the policy that collects the data improves between them;
    * ``updates_per_frame`` = min(1, max(m, 10 000 / F)): a run of 160 000 frames or more
      (the paper's: 6 million) takes m gradient steps per frame (1/16 on the paper
      scenario); a shorter one takes about 10 000 steps in all, at most one per frame (400
      episodes of the small scenario, 4 800 frames: 1 per frame);
    * ``learning_starts`` = min(2 000, F // 10), at least 1: a short run starts learning after a
      tenth of its frames;
    * ``replay_size`` = :func:`default_replay_size` (``clusters``): 100 000 frames up to 25
      clusters, 100 000 * (C / 25)^2 above;
    * ``lr`` = 1e-4 (the paper's) from 160 000 frames on, 1e-3 in a shorter run (measured on
      400 episodes of the small scenario, training seeds 0-11: at 1e-4 Co-MARL beat round
      robin on 4 of 12 seeds, at 1e-3 on 12 of 12; PCo-MARL 8 and 10 of 12);
    * ``target_period`` = :func:`default_target_period` (``config.scheme``, ``uavs``, F,
      ``clusters``): 1 000 from 160 000 frames on for C-RL at U >= 2 and on more than 25
      clusters, 250 otherwise;
    * ``eps_end`` = :func:`default_eps_end` (``config.scheme``, F, ``clusters``): 0.1 from
      160 000 frames on for PCo-MARL on more than 25 clusters, 0.05 otherwise.

    A setting given explicitly is kept. The trainer stores the filled-in values, so a resumed
    run keeps them even when its budget is raised.
    """
    frames = config.episodes * int(horizon)
    if config.envs is None:
        config = config.replace(envs=max(1, min(MAX_DEFAULT_ENVS, config.episodes // MIN_BATCHES)))
    changes = {}
    if dqn.updates_per_frame is None:
        changes["updates_per_frame"] = min(
            1.0, max(min_updates_per_frame(clusters), SHORT_RUN_STEPS / frames)
        )
    if dqn.replay_size is None:
        changes["replay_size"] = default_replay_size(clusters)
    if dqn.learning_starts is None:
        changes["learning_starts"] = max(1, min(MAX_LEARNING_STARTS, frames // 10))
    if dqn.lr is None:
        changes["lr"] = PAPER_LR if frames >= SHORT_RUN_FRAMES else SHORT_RUN_LR
    if dqn.target_period is None:
        changes["target_period"] = default_target_period(config.scheme, uavs, frames, clusters)
    if dqn.eps_end is None:
        changes["eps_end"] = default_eps_end(config.scheme, frames, clusters)
    return config, (dqn.replace(**changes) if changes else dqn)
