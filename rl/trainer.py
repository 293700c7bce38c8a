"""Training loop: B parallel episodes of the batched simulator, one DQN learner set per scheme.

Each batched frame: every learner observes (through its scheme), acts masked epsilon-greedy,
the simulator advances all B episodes, the scheme returns the rewards, the B x G transitions go
into the replay, and ``B * updates_per_frame`` gradient steps are taken (fractional credit
carries over). The next frame's actions are chosen before the transition is stored, because
Co-MARL's next observation contains them.

The frames run where the learner runs (``TrainConfig.simulator``, ``auto``): the numpy
simulator on the CPU, :class:`~aoi_opt.torch_simulator.TorchSwarmSimulator` on any other device,
so that a GPU run keeps its states, observations, actions and rewards on the GPU. Both train
the same run (tested bit for bit on the CPU).

Seeding happens here, once: ``numpy.random.SeedSequence(seed)`` spawns one stream for the
initial weights (a ``torch.Generator``) and one numpy ``Generator`` for every exploration draw
and replay sample. Evaluation episodes use their own seed and no training randomness, so the
same seed gives the same run, with or without evaluations, checkpoints and resumes.

Seeds in one process: ``Trainer(..., seeds=(0, 1, 2))`` trains S independent runs as one
stacked set of ``S x G`` networks (one matrix product per layer for all of them), each seed
with its own replay block, random streams, exploration schedule, metrics and checkpoints
(see :mod:`rl.schemes` for the layout). A seed trained in a batch gives the same networks as
the same seed trained alone, bit for bit (tested): every network sees only its own
inputs, the loss is a sum over networks and Adam is elementwise, stepped one seed's block at a
time (a fused kernel rounds a block's tail by where it ends: :meth:`rl.dqn.DQNLearner._adam_step`).

Outputs in ``out_dir`` (when set; with S > 1 seeds, one such folder ``out_dir/seed-<s>`` per
seed, each the folder of a single run that can also be resumed alone): ``config.json``
(both configs, scheme, instance digest), ``metrics.csv`` (one row per batch of episodes,
evaluation columns filled when evaluated), ``checkpoint.pt`` (everything, see
:mod:`rl.checkpoint`; every ``checkpoint_every`` episodes, at the end, and after Ctrl-C) and
the generation before it, ``checkpoint-prev.pt`` (a resume falls back to it when the newest
is unreadable, and seeds of a batch resume from the newest generation they all hold),
``policy.pt`` (the same without the replay, at the end) and ``best.pt`` (the networks of the
best greedy evaluation so far, without the replay; the greedy policy of a DQN swarm can swing
between evaluations, so both are kept). Every file is written atomically.

The trainer is the loop itself; its other jobs are parts of their own: the metrics and the
run folder (:mod:`rl.train_metrics`), checkpoints and resuming (:mod:`rl.train_checkpoints`),
and the Ctrl-C handling (:mod:`rl.train_signals`).

Ctrl-C once: the running batch of episodes (at most T frames) finishes, an exact checkpoint is
written and :meth:`Trainer.train` returns. Ctrl-C twice: stop at once; the checkpoint then
written is marked ``exact = False`` (the interrupted batch's frames stay in replay and networks).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from aoi_opt.instance import Instance
from aoi_opt.policy import PolicyScore, evaluate_policy
from aoi_opt.resources import require_memory
from aoi_opt.simulator import SwarmSimulator
from aoi_opt.torch_simulator import TorchSwarmSimulator, usable_device

from .config import DQNConfig, TrainConfig, budget_defaults
from .denormals import denormals_flushed
from .dqn import DQNLearner
from .errors import RLConfigError
from .nstep import NStepWindow
from .policy import LearnedPolicy
from .replay import Replay, replay_bytes
from .schemes import make_scheme
from .train_checkpoints import TrainerCheckpoints
from .train_metrics import METRIC_FIELDS, TrainerMetrics
from .train_signals import install_stop_signals

#: The :class:`DQNConfig` settings that :meth:`Trainer.change_settings` may change mid-run.
CHANGEABLE_SETTINGS = frozenset(
    {
        "lr",
        "lr_decay_to",
        "lr_decay_end",
        "eps_start",
        "eps_end",
        "eps_decay",
        "loss",
        "huber_delta",
        "double",
        "batch_size",
        "updates_per_frame",
        "learning_starts",
        "target_update",
        "target_period",
        "tau",
        "reward_centering",
        "centering_rate",
    }
)

__all__ = [
    "Trainer",
    "TrainResult",
    "SeedResult",
    "METRIC_FIELDS",
    "CHANGEABLE_SETTINGS",
    "seed_folder",
]


@dataclass
class SeedResult:
    """One seed's part of a :class:`TrainResult`.

    Attributes
    ----------
    seed : int
    final_eval : PolicyScore or None
        Greedy evaluation at the end (None when stopped early or not evaluated).
    rows : list of dict
        Metric rows written in this call (see :data:`METRIC_FIELDS`).
    """

    seed: int
    final_eval: PolicyScore | None = None
    rows: list = field(default_factory=list)


@dataclass
class TrainResult:
    """What :meth:`Trainer.train` returns.

    Attributes
    ----------
    episodes_done : int
        Episodes done by each seed.
    frames_per_s : float
        Training frames (episode-frames, all seeds together) per second of wall time in this
        call.
    runs : list of SeedResult
        One per seed, in the trainer's seed order.
    interrupted : bool
    """

    episodes_done: int
    frames_per_s: float
    runs: list = field(default_factory=list)
    interrupted: bool = False

    @property
    def final_eval(self) -> PolicyScore | None:
        """The first seed's final evaluation (the only one of a single-seed run)."""
        return self.runs[0].final_eval

    @property
    def rows(self) -> list:
        """The first seed's metric rows."""
        return self.runs[0].rows


def seed_folder(out_dir: str | Path, seed: int) -> Path:
    """Folder of seed ``seed`` in the run folder of several seeds trained together."""
    return Path(out_dir) / f"seed-{seed}"


class _SeedRun:
    """What one seed of a batch owns: its config, random streams and progress records."""

    def __init__(self, config: TrainConfig, envs: int):
        self.config = config
        init_ss, explore_ss = np.random.SeedSequence(config.seed).spawn(2)
        self.init_generator = torch.Generator().manual_seed(int(init_ss.generate_state(1)[0]))
        self.rng = np.random.default_rng(explore_ss)
        self.best_objective: float | None = None
        self.best_episodes = 0
        self.recent_aoi: deque[float] = deque(maxlen=max(100, envs))
        self.last_stats = {"loss": math.nan, "q": math.nan}
        self.saved_episodes: int | None = None  # episode count of the newest checkpoint.pt

    @property
    def out_dir(self) -> Path | None:
        return Path(self.config.out_dir) if self.config.out_dir else None


class Trainer(TrainerCheckpoints, TrainerMetrics):
    """Trains one scheme's learners on one instance, for one seed or several together.

    Parameters
    ----------
    instance : Instance
    config : TrainConfig
    dqn : DQNConfig, optional
    seeds : sequence of int, optional
        Seeds trained together (default: ``(config.seed,)``). With more than one, seed s
        writes into ``seed_folder(config.out_dir, s)``; every other setting is shared.

    Examples
    --------
    >>> from aoi_opt import Scenario, make_instance
    >>> inst = make_instance(Scenario.preset("tiny"), seed=0)
    >>> tr = Trainer(inst, TrainConfig(scheme="pco-marl", episodes=8, envs=4))
    >>> tr.train(progress=False, evaluate=False).episodes_done
    8
    >>> Trainer(inst, TrainConfig(scheme="pco-marl", episodes=8, envs=4), seeds=(0, 1)).seeds
    (0, 1)
    """

    def __init__(
        self,
        instance: Instance,
        config: TrainConfig,
        dqn: DQNConfig | None = None,
        seeds: Sequence[int] | None = None,
    ):
        seeds = (config.seed,) if seeds is None else tuple(int(x) for x in seeds)
        if not seeds or len(set(seeds)) != len(seeds):
            raise RLConfigError("seeds", f"need one or more distinct seeds, got {list(seeds)}")
        self.instance = instance
        self.seeds = seeds
        # Settings left at None follow the budget; the filled-in values are what is stored.
        config, self.dqn = budget_defaults(
            config,
            dqn if dqn is not None else DQNConfig(),
            instance.scenario.horizon,
            instance.scenario.n_clusters,
            instance.scenario.uavs,
        )
        several = len(seeds) > 1
        self.runs = [_SeedRun(self._seed_config(config, x, several), config.envs) for x in seeds]
        self.config = self.runs[0].config if len(seeds) == 1 else config
        self.device = _usable_device(config.device)
        self.sim = _simulator(instance, config.simulator, self.device)
        n = len(seeds)
        self.scheme = make_scheme(
            config.scheme,
            instance,
            config.max_joint_actions,
            hidden_last=self.dqn.hidden[-1],
            seeds=n,
            reward=self.dqn.reward,
        ).to(self.device)
        s = self.scheme
        itemsize = torch.empty((), dtype=s.obs_dtype).element_size()
        discounted = self.dqn.n_step > 1
        need = replay_bytes(
            self.dqn.replay_size, n * s.groups, s.raw_dim, s.controlled, itemsize, discounted
        )
        require_memory(
            need,
            f"the replay of {n} seed(s) x {s.groups} learner(s)",
            "replay_size or the number of seeds",
        )
        self.learner = DQNLearner(
            n * s.groups,
            s.in_dim,
            s.n_clusters,
            s.controlled,
            self.dqn,
            [r.init_generator for r in self.runs],
            device=self.device,
            compile=bool(config.compile),
        )
        self.replay = Replay(
            self.dqn.replay_size,
            n * s.groups,
            s.raw_dim,
            s.controlled,
            s.obs_dtype,
            self.device,
            discounted=discounted,
        )
        # n-step returns: the frames waiting for their return (empty between batches).
        self.window = NStepWindow(self.dqn.n_step, self.dqn.gamma) if discounted else None
        self.episodes_done = 0
        self.frames = 0  # episode-frames of each seed
        self.update_credit = 0.0
        self.reward_mean: torch.Tensor | None = None  # (S G,)
        self._last_update = None
        self._elapsed = (0.0, 0.0)  # wall and CPU seconds of the earlier train() calls
        self._clock: tuple[float, float] | None = None  # the running call's start

    @staticmethod
    def _seed_config(config: TrainConfig, seed: int, several: bool) -> TrainConfig:
        """Seed ``seed``'s own config: its seed and, among several, its own folder."""
        out = config.out_dir
        if several and out:
            out = str(seed_folder(out, seed))
        return config.replace(seed=seed, out_dir=out)

    # ------------------------------------------------------------------ single-seed view
    @property
    def rng(self) -> np.random.Generator:
        """The first seed's numpy stream (the only one of a single-seed run)."""
        return self.runs[0].rng

    @property
    def init_generator(self) -> torch.Generator:
        return self.runs[0].init_generator

    @property
    def rngs(self) -> list[np.random.Generator]:
        return [r.rng for r in self.runs]

    @property
    def _streams(self):
        """What acting and sampling draw from: the one stream, or one per seed."""
        return self.rngs if len(self.runs) > 1 else self.rng

    # ------------------------------------------------------------------ schedule
    @property
    def total_frames(self) -> int:
        return self.config.episodes * self.sim.horizon

    def epsilon(self, frames: int | None = None) -> float:
        """Exploration rate after ``frames`` training frames of a seed (default: now)."""
        d = self.dqn
        f = self.frames if frames is None else frames
        span = d.eps_decay * self.total_frames
        if span <= 0:
            return d.eps_end
        return d.eps_start + (d.eps_end - d.eps_start) * min(1.0, f / span)

    def step_size(self, frames: int | None = None) -> float:
        """Adam step size after ``frames`` training frames of a seed (default: now): ``lr``
        until epsilon's decay ends, then linearly to ``lr * lr_decay_to`` by the frame
        ``lr_decay_end * total_frames`` (the last one by default), held after it."""
        d = self.dqn
        f = self.frames if frames is None else frames
        start, end = d.eps_decay * self.total_frames, d.lr_decay_end * self.total_frames
        if d.lr_decay_to == 1.0 or f <= start:
            return d.lr
        progress = 1.0 if end <= start else min(1.0, (f - start) / (end - start))
        return d.lr * (1.0 - (1.0 - d.lr_decay_to) * progress)

    def change_settings(self, **changes) -> DQNConfig:
        """Change learner settings of a running trainer (one resumed from a checkpoint, say)
        for the frames still to play; returns the new settings.

        Only :data:`CHANGEABLE_SETTINGS` may change: the schedules (epsilon's and the step's,
        which are functions of the frames played, so a changed schedule takes effect at once
        at its value for the current frame), the loss, the targets, the steps per frame and
        the batch size, and reward centering. The others fix tensor shapes (``hidden``,
        ``replay_size``, ``n_step``) or what the replay already holds (``reward``,
        ``reward_scale``, ``bootstrap_at_horizon``, and ``gamma``, which n-step returns hold).
        Values are checked as :class:`DQNConfig` checks them (RLConfigError naming the field).
        """
        fixed = sorted(set(changes) - CHANGEABLE_SETTINGS)
        if fixed:
            allowed = ", ".join(sorted(CHANGEABLE_SETTINGS))
            raise RLConfigError(fixed[0], f"cannot change mid-run; changeable: {allowed}")
        self.dqn = self.dqn.replace(**changes)
        self.learner.reconfigure(self.dqn)
        return self.dqn

    # ------------------------------------------------------------------ one batch
    def play_batch(self, batch: int) -> list[dict]:
        """Play ``batch`` training episodes of every seed in parallel, learning as they go
        (float32 denormals flushed on this thread as ``config.flush_denormals`` says).

        Returns, per seed, the episodes' mean average AoI and mean P1 objective and their
        per-episode average AoI.
        """
        with denormals_flushed(self.config.flush_denormals):
            return self._play_batch(batch)

    def _play_batch(self, batch: int) -> list[dict]:
        sim, scheme, learner = self.sim, self.scheme, self.learner
        rngs = self._streams
        n_seeds = len(self.runs)
        scale = self.dqn.reward_scale
        bootstrap = self.dqn.bootstrap_at_horizon
        horizon = sim.horizon
        episodes = n_seeds * batch
        state = sim.reset(episodes)
        scheme.reset(episodes)
        raw, actions = scheme.act(learner, state, sim.legal_moves(state), self.epsilon(), rngs)
        aoi_sum = torch.zeros(episodes, dtype=torch.float64, device=self.device)
        cost_sum = torch.zeros(episodes, dtype=torch.float64, device=self.device)
        no_done = torch.zeros(batch, dtype=torch.bool, device=self.device)
        reward_sum = torch.zeros(learner.groups, dtype=torch.float64, device=self.device)
        started = self.reward_mean is not None
        for t in range(horizon):
            moves, clusters = scheme.decode(actions)
            out = self._step(state, moves, clusters)
            rewards = scheme.feedback(out, clusters)
            self.frames += batch
            eps = self.epsilon()
            if t < horizon - 1:
                next_raw, next_actions = scheme.act(learner, out.state, out.legal, eps, rngs)
            else:
                next_raw = scheme.final_observation(learner, out.state, out.legal, eps, rngs)
                next_actions = None
            done = no_done if bootstrap else scheme.tensor(out.done[:batch])
            scaled = (rewards * scale).to(torch.float32).contiguous()  # (S G, B)
            self._store(
                raw,
                actions,
                scaled,
                next_raw,
                scheme.group_legal(out.legal),
                done,
                last=t == horizon - 1,
            )
            reward_sum += scaled.sum(dim=1, dtype=torch.float64)
            self._learn(batch)
            aoi_sum += scheme.tensor(out.aoi_term)
            cost_sum += scheme.tensor(out.cost)
            state, raw, actions = out.state, next_raw, next_actions
        if started:  # a batch that began before learning does not move the mean
            self._track_reward((reward_sum / (batch * horizon)).to(torch.float32))
        if self._last_update is not None:
            for run, loss, q in zip(
                self.runs, self._last_update.loss, self._last_update.q, strict=True
            ):
                run.last_stats = {"loss": loss, "q": q}
            self._last_update = None
        per_episode = (aoi_sum / horizon).reshape(n_seeds, batch).cpu().numpy()
        objective = (cost_sum / horizon).reshape(n_seeds, batch).cpu().numpy()
        return [
            {
                "average_aoi": float(per_episode[i].mean()),
                "objective": float(objective[i].mean()),
                "per_episode_aoi": per_episode[i],
                **run.last_stats,
            }
            for i, run in enumerate(self.runs)
        ]

    def _step(self, state, moves: torch.Tensor, clusters: torch.Tensor):
        """One frame of every episode: on the device for the torch simulator (the actions come
        from masks, so their range check and its host sync are skipped), else on the host."""
        if isinstance(self.sim, TorchSwarmSimulator):
            return self.sim.step(state, moves, clusters, check=False)
        return self.sim.step(state, moves.cpu().numpy(), clusters.cpu().numpy())

    def _store(self, obs, action, reward, next_obs, next_legal, done, last: bool) -> None:
        """Write one frame into the replay: as it is (one-step returns), or through the
        n-step window (:mod:`rl.nstep`), which writes the transition it completes and, at
        the episodes' last frame, every pending one."""
        if self.window is None:
            self.replay.add(obs, action, reward, next_obs, next_legal, done)
            return
        ready = self.window.push(obs, action, reward, next_obs, next_legal, done)
        if last:
            ready += self.window.flush(next_obs, next_legal, done)
        for tr in ready:
            self.replay.add(*tr)

    def _track_reward(self, batch_mean: torch.Tensor) -> None:
        """Reward centering: ``r_mean += rate * (mean of the last batch of episodes - r_mean)``."""
        self.reward_mean += self.dqn.centering_rate * (batch_mean - self.reward_mean)

    def _learn(self, frames: int) -> None:
        d = self.dqn
        if len(self.replay) < d.learning_starts:
            return
        self.update_credit += frames * d.updates_per_frame
        n = int(self.update_credit)
        self.update_credit -= n
        if self.reward_mean is None:  # centering starts from the replay's mean reward
            self.reward_mean = self.replay.reward[:, : len(self.replay)].mean(dim=1)
        offset = self.reward_mean if d.reward_centering else None
        self.learner.set_step_size(self.step_size())
        rngs = self._streams
        for _ in range(n):
            batch = self.replay.sample(d.batch_size, rngs)
            self._last_update = self.learner.update(batch, self.scheme.encode, offset)

    # ------------------------------------------------------------------ evaluation
    def policy(self, index: int = 0) -> LearnedPolicy:
        """Greedy policy of the current networks of seed number ``index`` (a fresh scheme
        object; shares the networks)."""
        scheme = make_scheme(
            self.config.scheme,
            self.instance,
            self.config.max_joint_actions,
            hidden_last=self.dqn.hidden[-1],
        ).to(self.device)
        networks = self.learner if len(self.runs) == 1 else self.learner.greedy_view(index)
        return LearnedPolicy(networks, scheme)

    def evaluate(
        self, episodes: int | None = None, seed: int | None = None, index: int = 0
    ) -> PolicyScore:
        """Greedy score on P1 of seed number ``index``, through :func:`aoi_opt.policy.evaluate_policy`."""
        c = self.config
        return evaluate_policy(
            self.policy(index),
            self.instance,
            episodes=episodes or c.eval_episodes,
            batch_size=1024,
            seed=c.eval_seed if seed is None else seed,
        )

    # ------------------------------------------------------------------ loop
    def train(
        self, progress: bool = True, evaluate: bool = True, stop_after: int | None = None
    ) -> TrainResult:
        """Train until ``config.episodes`` episodes are done (or Ctrl-C).

        ``evaluate=False`` skips every greedy evaluation (periodic and final).
        ``stop_after`` stops, as the first Ctrl-C does (exact checkpoint, ``interrupted``),
        at the first batch boundary with at least that many episodes done.
        """
        c = self.config
        torch.set_num_threads(c.threads)
        for run in self.runs:
            if run.out_dir is not None:
                self._prepare_folder(run)
        stop = {"requested": False}
        restore = install_stop_signals(stop)
        bar = self._bar() if progress else None
        results = [SeedResult(run.config.seed) for run in self.runs]
        start_frames, start = self.frames, time.perf_counter()
        self._clock = (start, time.process_time())
        interrupted = False
        try:
            while self.episodes_done < c.episodes and not stop["requested"]:
                b = min(c.envs, c.episodes - self.episodes_done)
                stats = self.play_batch(b)
                before = self.episodes_done
                self.episodes_done += b
                wall = time.perf_counter() - start
                fps = len(self.runs) * (self.frames - start_frames) / max(wall, 1e-9)
                last = self.episodes_done >= c.episodes
                evaluating = evaluate and (
                    last or _crossed(before, self.episodes_done, c.eval_every)
                )
                checkpointing = last or _crossed(before, self.episodes_done, c.checkpoint_every)
                for i, (run, st, res) in enumerate(zip(self.runs, stats, results, strict=True)):
                    run.recent_aoi.extend(st["per_episode_aoi"].tolist())
                    row = self._row(st, *self.elapsed(), fps)
                    if evaluating:
                        score = self._evaluate_into(row, i)
                        if last:
                            res.final_eval = score
                    res.rows.append(row)
                    if run.out_dir is not None:
                        self._append_metrics(run.out_dir / "metrics.csv", row)
                        if checkpointing:
                            self.save_seed(i)
                if bar is not None:
                    bar.update(b)
                    bar.set_postfix_str(self._postfix(fps))
                if stop_after is not None and self.episodes_done >= stop_after:
                    stop["requested"] = True
            if stop["requested"] and self.episodes_done < c.episodes:
                interrupted = True
                self._save_all()
        except KeyboardInterrupt:
            interrupted = True
            self._save_all(exact=False)
        finally:
            self._elapsed, self._clock = self.elapsed(), None
            restore()
            if bar is not None:
                bar.close()
        if not interrupted:
            for i, run in enumerate(self.runs):
                if run.out_dir is not None:
                    self.save_seed(i, run.out_dir / "policy.pt", include_replay=False)
        fps = len(self.runs) * (self.frames - start_frames) / max(time.perf_counter() - start, 1e-9)
        return TrainResult(self.episodes_done, fps, results, interrupted)

    def _evaluate_into(self, row: dict, index: int) -> PolicyScore:
        """Evaluate seed number ``index`` greedily, fill the row's columns, keep its best."""
        run = self.runs[index]
        score = self.evaluate(index=index)
        row.update(
            eval_objective=score.objective,
            eval_objective_ci95=score.objective_ci,
            eval_average_aoi=score.average_aoi,
            eval_power_term=score.power_term,
        )
        if run.best_objective is None or score.objective < run.best_objective:
            run.best_objective = score.objective
            run.best_episodes = self.episodes_done
            if run.out_dir is not None:
                self.save_seed(index, run.out_dir / "best.pt", include_replay=False)
        return score

    def _save_all(self, exact: bool = True) -> None:
        for i, run in enumerate(self.runs):
            if run.out_dir is not None:
                self.save_seed(i, exact=exact)

    def elapsed(self) -> tuple[float, float]:
        """Seconds of training so far, wall clock and process CPU time (every thread), over
        every :meth:`train` call of the run, across resumes (kept in the checkpoints)."""
        wall, cpu = self._elapsed
        if self._clock is not None:
            wall += time.perf_counter() - self._clock[0]
            cpu += time.process_time() - self._clock[1]
        return wall, cpu


def _usable_device(name: str) -> torch.device:
    """``torch.device(name)``, refused with a one-line error where this machine lacks it."""
    try:
        return usable_device(name)
    except ValueError as exc:
        raise RLConfigError("device", str(exc).removeprefix(f"device {name!r}: ")) from None


def _simulator(
    instance: Instance, choice: str, device: torch.device
) -> SwarmSimulator | TorchSwarmSimulator:
    """The simulator of the training frames (:attr:`TrainConfig.simulator`): the torch one, in
    float64, on the learner's device; or the numpy one."""
    if choice == "torch" or (choice == "auto" and device.type != "cpu"):
        return TorchSwarmSimulator(instance, device, dtype=torch.float64)
    return SwarmSimulator(instance)


def _crossed(before: int, after: int, every: int) -> bool:
    """Whether a multiple of ``every`` lies in ``(before, after]`` (never for every = 0)."""
    return every > 0 and after // every > before // every
