"""Training loop: B parallel episodes of the batched simulator, one DQN learner set per scheme.

Each batched frame: every learner observes (through its scheme), acts masked epsilon-greedy,
the simulator advances all B episodes, the scheme returns the rewards, the B x G transitions go
into the replay, and ``B * updates_per_frame`` gradient steps are taken (fractional credit
carries over). The next frame's actions are chosen before the transition is stored, because
Co-MARL's next observation contains them.

Seeding happens here, once: ``numpy.random.SeedSequence(seed)`` spawns one stream for the
initial weights (a ``torch.Generator``) and one numpy ``Generator`` for every exploration draw
and replay sample. Evaluation episodes use their own seed and no training randomness, so the
same seed gives the same run, with or without evaluations, checkpoints and resumes.

Outputs in ``out_dir`` (when set): ``config.json`` (both configs, scheme, instance digest),
``metrics.csv`` (one row per batch of episodes, evaluation columns filled when evaluated),
``checkpoint.pt`` (everything, see :mod:`rl.checkpoint`; every ``checkpoint_every`` episodes,
at the end, and after Ctrl-C), ``policy.pt`` (the same without the replay, at the end) and
``best.pt`` (the networks of the best greedy evaluation so far, without the replay; the
greedy policy of a DQN swarm can swing between evaluations, so both are kept).

Ctrl-C once: the running batch of episodes (at most T frames) finishes, an exact checkpoint is
written and :meth:`Trainer.train` returns. Ctrl-C twice: stop at once; the checkpoint then
written is marked ``exact = False`` (the interrupted batch's frames stay in replay and networks).
"""

from __future__ import annotations

import csv
import math
import signal
import threading
import time
import warnings
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from aoi_opt.instance import Instance
from aoi_opt.io import write_json_atomic
from aoi_opt.policy import PolicyScore, evaluate_policy
from aoi_opt.simulator import SwarmSimulator

from .checkpoint import instance_from_dict, load_checkpoint, save_checkpoint
from .config import DQNConfig, TrainConfig
from .dqn import DQNLearner
from .errors import CheckpointError
from .policy import LearnedPolicy
from .replay import Replay
from .schemes import make_scheme

__all__ = ["Trainer", "TrainResult", "METRIC_FIELDS"]

#: Columns of ``metrics.csv``.
METRIC_FIELDS = (
    "episodes",
    "frames",
    "updates",
    "epsilon",
    "wall_s",
    "frames_per_s",
    "train_average_aoi",
    "train_objective",
    "loss",
    "q_mean",
    "eval_objective",
    "eval_objective_ci95",
    "eval_average_aoi",
    "eval_power_term",
)


@dataclass
class TrainResult:
    """What :meth:`Trainer.train` returns.

    Attributes
    ----------
    episodes_done : int
    frames_per_s : float
        Training frames (episode-frames) per second of wall time in this call.
    final_eval : PolicyScore or None
        Greedy evaluation at the end (None when stopped early).
    rows : list of dict
        Metric rows written in this call (see :data:`METRIC_FIELDS`).
    interrupted : bool
    """

    episodes_done: int
    frames_per_s: float
    final_eval: PolicyScore | None
    rows: list = field(default_factory=list)
    interrupted: bool = False


class Trainer:
    """Trains one scheme's learners on one instance.

    Parameters
    ----------
    instance : Instance
    config : TrainConfig
    dqn : DQNConfig, optional

    Examples
    --------
    >>> from aoi_opt import Scenario, make_instance
    >>> inst = make_instance(Scenario.preset("tiny"), seed=0)
    >>> tr = Trainer(inst, TrainConfig(scheme="pco-marl", episodes=8, envs=4))
    >>> tr.train(progress=False, evaluate=False).episodes_done
    8
    """

    def __init__(self, instance: Instance, config: TrainConfig, dqn: DQNConfig | None = None):
        self.instance = instance
        self.config = config
        self.dqn = dqn if dqn is not None else DQNConfig()
        self.sim = SwarmSimulator(instance)
        self.scheme = make_scheme(
            config.scheme, instance, config.max_joint_actions, hidden_last=self.dqn.hidden[-1]
        )
        init_ss, explore_ss = np.random.SeedSequence(config.seed).spawn(2)
        self.init_generator = torch.Generator().manual_seed(int(init_ss.generate_state(1)[0]))
        self.rng = np.random.default_rng(explore_ss)
        s = self.scheme
        self.learner = DQNLearner(
            s.groups, s.in_dim, s.n_clusters, s.controlled, self.dqn, self.init_generator
        )
        self.replay = Replay(self.dqn.replay_size, s.groups, s.raw_dim, s.controlled, s.obs_dtype)
        self.episodes_done = 0
        self.frames = 0
        self.update_credit = 0.0
        self.reward_mean: torch.Tensor | None = None
        self.best_objective: float | None = None
        self.best_episodes = 0
        self.recent_aoi: deque[float] = deque(maxlen=max(100, config.envs))
        self._last_stats = {"loss": math.nan, "q": math.nan}

    # ------------------------------------------------------------------ schedule
    @property
    def total_frames(self) -> int:
        return self.config.episodes * self.sim.horizon

    def epsilon(self, frames: int | None = None) -> float:
        """Exploration rate after ``frames`` training frames (default: now)."""
        d = self.dqn
        f = self.frames if frames is None else frames
        span = d.eps_decay * self.total_frames
        if span <= 0:
            return d.eps_end
        return d.eps_start + (d.eps_end - d.eps_start) * min(1.0, f / span)

    # ------------------------------------------------------------------ one batch
    def play_batch(self, batch: int) -> dict:
        """Play ``batch`` training episodes in parallel, learning as they go.

        Returns the episodes' mean average AoI and mean P1 objective, and the last loss and
        mean Q of the gradient steps taken (nan before learning starts).
        """
        sim, scheme, learner, rng = self.sim, self.scheme, self.learner, self.rng
        scale = self.dqn.reward_scale
        bootstrap = self.dqn.bootstrap_at_horizon
        horizon = sim.horizon
        state = sim.reset(batch)
        scheme.reset(batch)
        raw, actions = scheme.act(learner, state, sim.legal_moves(state), self.epsilon(), rng)
        aoi_sum = np.zeros(batch)
        cost_sum = np.zeros(batch)
        reward_sum = torch.zeros(scheme.groups, dtype=torch.float64)
        started = self.reward_mean is not None
        for t in range(horizon):
            moves, clusters = scheme.decode(actions)
            out = sim.step(state, moves, clusters)
            rewards = scheme.feedback(out, clusters)
            self.frames += batch
            eps = self.epsilon()
            if t < horizon - 1:
                next_raw, next_actions = scheme.act(learner, out.state, out.legal, eps, rng)
            else:
                next_raw = scheme.final_observation(learner, out.state, out.legal, eps, rng)
                next_actions = None
            done = np.zeros(batch, dtype=bool) if bootstrap else out.done
            scaled = torch.from_numpy(np.ascontiguousarray(rewards * scale, dtype=np.float32))
            self.replay.add(
                raw,
                torch.from_numpy(actions),
                scaled,
                next_raw,
                torch.from_numpy(np.ascontiguousarray(scheme.group_legal(out.legal))),
                torch.from_numpy(done),
            )
            reward_sum += scaled.sum(dim=1, dtype=torch.float64)
            self._learn(batch)
            aoi_sum += out.aoi_term
            cost_sum += out.cost
            state, raw, actions = out.state, next_raw, next_actions
        if started:  # a batch that began before learning does not move the mean
            self._track_reward((reward_sum / (batch * horizon)).to(torch.float32))
        return {
            "average_aoi": float(aoi_sum.mean() / horizon),
            "objective": float(cost_sum.mean() / horizon),
            "per_episode_aoi": aoi_sum / horizon,
            **self._last_stats,
        }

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
        for _ in range(n):
            batch = self.replay.sample(d.batch_size, self.rng)
            self._last_stats = self.learner.update(batch, self.scheme.encode, offset)

    # ------------------------------------------------------------------ evaluation
    def policy(self) -> LearnedPolicy:
        """Greedy policy of the current networks (a fresh scheme object; shares the networks)."""
        scheme = make_scheme(
            self.config.scheme,
            self.instance,
            self.config.max_joint_actions,
            hidden_last=self.dqn.hidden[-1],
        )
        return LearnedPolicy(self.learner, scheme)

    def evaluate(self, episodes: int | None = None, seed: int | None = None) -> PolicyScore:
        """Greedy score on P1 through :func:`aoi_opt.policy.evaluate_policy`."""
        c = self.config
        return evaluate_policy(
            self.policy(),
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
        out_dir = Path(c.out_dir) if c.out_dir else None
        if out_dir is not None:
            self._write_config(out_dir)
            self._truncate_metrics(out_dir / "metrics.csv")
        stop = {"requested": False}
        restore = self._install_sigint(stop)
        bar = self._bar() if progress else None
        rows: list[dict] = []
        start_frames, start = self.frames, time.perf_counter()
        final_eval = None
        interrupted = False
        try:
            while self.episodes_done < c.episodes and not stop["requested"]:
                b = min(c.envs, c.episodes - self.episodes_done)
                stats = self.play_batch(b)
                before = self.episodes_done
                self.episodes_done += b
                self.recent_aoi.extend(stats["per_episode_aoi"].tolist())
                wall = time.perf_counter() - start
                fps = (self.frames - start_frames) / max(wall, 1e-9)
                row = self._row(stats, wall, fps)
                last = self.episodes_done >= c.episodes
                if evaluate and (last or _crossed(before, self.episodes_done, c.eval_every)):
                    score = self.evaluate()
                    row.update(
                        eval_objective=score.objective,
                        eval_objective_ci95=score.objective_ci,
                        eval_average_aoi=score.average_aoi,
                        eval_power_term=score.power_term,
                    )
                    if last:
                        final_eval = score
                    if self.best_objective is None or score.objective < self.best_objective:
                        self.best_objective = score.objective
                        self.best_episodes = self.episodes_done
                        if out_dir is not None:
                            self.save(out_dir / "best.pt", include_replay=False)
                rows.append(row)
                if out_dir is not None:
                    self._append_metrics(out_dir / "metrics.csv", row)
                    if _crossed(before, self.episodes_done, c.checkpoint_every) or last:
                        self.save(out_dir / "checkpoint.pt")
                if bar is not None:
                    bar.update(b)
                    bar.set_postfix_str(self._postfix(fps))
                if stop_after is not None and self.episodes_done >= stop_after:
                    stop["requested"] = True
            if stop["requested"] and self.episodes_done < c.episodes:
                interrupted = True
                if out_dir is not None:
                    self.save(out_dir / "checkpoint.pt")
        except KeyboardInterrupt:
            interrupted = True
            if out_dir is not None:
                self.save(out_dir / "checkpoint.pt", exact=False)
        finally:
            restore()
            if bar is not None:
                bar.close()
        if out_dir is not None and not interrupted:
            self.save(out_dir / "policy.pt", include_replay=False)
        fps = (self.frames - start_frames) / max(time.perf_counter() - start, 1e-9)
        return TrainResult(self.episodes_done, fps, final_eval, rows, interrupted)

    def _row(self, stats: dict, wall: float, fps: float) -> dict:
        row = dict.fromkeys(METRIC_FIELDS, "")
        row.update(
            episodes=self.episodes_done,
            frames=self.frames,
            updates=self.learner.updates,
            epsilon=round(self.epsilon(), 6),
            wall_s=round(wall, 3),
            frames_per_s=round(fps, 1),
            train_average_aoi=stats["average_aoi"],
            train_objective=stats["objective"],
            loss=stats["loss"],
            q_mean=stats["q"],
        )
        return row

    def _postfix(self, fps: float) -> str:
        aoi = float(np.mean(self.recent_aoi)) if self.recent_aoi else math.nan
        return f"{fps:,.0f} frames/s, avg AoI {aoi:.3f}, eps {self.epsilon():.3f}, loss {self._last_stats['loss']:.3g}"

    def _bar(self):
        from tqdm.auto import tqdm

        return tqdm(
            total=self.config.episodes,
            initial=self.episodes_done,
            desc=f"train {self.config.scheme}",
            unit="episode",
        )

    @staticmethod
    def _install_sigint(stop: dict):
        """First Ctrl-C asks to stop after the running batch; the second interrupts at once.

        A process started with SIGINT ignored (``nohup``, a background job of a script) keeps
        ignoring it, as Python itself does."""
        if threading.current_thread() is not threading.main_thread():
            return lambda: None
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            return lambda: None

        def handler(signum, frame):
            if stop["requested"]:
                raise KeyboardInterrupt
            stop["requested"] = True
            print(
                "\nstopping after this batch of episodes (Ctrl-C again to stop at once)", flush=True
            )

        previous = signal.signal(signal.SIGINT, handler)
        return lambda: signal.signal(signal.SIGINT, previous)

    # ------------------------------------------------------------------ files
    def _write_config(self, out_dir: Path) -> None:
        write_json_atomic(
            out_dir / "config.json",
            {
                "format": "aoi-opt/rl-run",
                "version": 1,
                "scheme": self.config.scheme,
                "train_config": self.config.to_dict(),
                "dqn_config": self.dqn.to_dict(),
                "instance_digest": self.instance.digest,
                "instance_seed": self.instance.seed,
                "scenario": self.instance.scenario.to_dict(),
            },
        )

    @staticmethod
    def _append_metrics(path: Path, row: dict) -> None:
        new = not path.exists()
        with path.open("a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=METRIC_FIELDS)
            if new:
                writer.writeheader()
            writer.writerow(row)

    def _truncate_metrics(self, path: Path) -> None:
        """Drop rows beyond the current episode count (left by a run that outlived its checkpoint)."""
        if not path.exists():
            return
        with path.open(newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if int(r["episodes"]) <= self.episodes_done]
        with path.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=METRIC_FIELDS)
            writer.writeheader()
            writer.writerows(rows)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self, include_replay: bool = True, exact: bool = True) -> dict:
        """Everything needed to continue: configs, instance, networks, optimiser, replay, RNGs."""
        return {
            "scheme": self.config.scheme,
            "train_config": self.config.to_dict(),
            "dqn_config": self.dqn.to_dict(),
            "instance": self.instance.to_dict(),
            "learner": self.learner.state_dict(),
            "replay": self.replay.state_dict() if include_replay else None,
            "rng": {
                "numpy": self.rng.bit_generator.state,
                "torch": torch.get_rng_state(),
                "torch_init": self.init_generator.get_state(),
            },
            "progress": {
                "episodes_done": self.episodes_done,
                "frames": self.frames,
                "update_credit": self.update_credit,
                "reward_mean": self.reward_mean,
                "best_objective": self.best_objective,
                "best_episodes": self.best_episodes,
                "recent_aoi": list(self.recent_aoi),
                "last_stats": dict(self._last_stats),
            },
            "exact": exact,
        }

    def save(self, path: str | Path, include_replay: bool = True, exact: bool = True) -> None:
        """Write a checkpoint atomically (see :mod:`rl.checkpoint`)."""
        save_checkpoint(path, self.state_dict(include_replay=include_replay, exact=exact))

    @classmethod
    def resume(cls, path: str | Path, **overrides) -> Trainer:
        """A trainer continuing the checkpoint at ``path``.

        ``overrides`` replace :class:`TrainConfig` fields (for example ``episodes`` to train
        longer, which stretches the epsilon schedule, or ``out_dir``); the scheme, seed and
        learner settings stay those of the checkpoint.
        """
        ckpt = load_checkpoint(path)
        if not ckpt.get("exact", True):
            warnings.warn(
                f"{path} was written in the middle of a batch of episodes (second Ctrl-C): "
                "the resumed run will not equal an uninterrupted one",
                stacklevel=2,
            )
        if ckpt.get("replay") is None:
            raise CheckpointError(f"{path} holds no replay (a policy file); cannot resume from it")
        fixed = {"scheme", "seed", "envs", "max_joint_actions"} & set(overrides)
        if fixed:
            raise CheckpointError(f"cannot change {', '.join(sorted(fixed))} when resuming")
        config = TrainConfig.from_dict({**ckpt["train_config"], **overrides})
        trainer = cls(
            instance_from_dict(ckpt["instance"]), config, DQNConfig.from_dict(ckpt["dqn_config"])
        )
        trainer.learner.load_state_dict(ckpt["learner"])
        trainer.replay.load_state_dict(ckpt["replay"])
        trainer.rng.bit_generator.state = ckpt["rng"]["numpy"]
        torch.set_rng_state(ckpt["rng"]["torch"])
        trainer.init_generator.set_state(ckpt["rng"]["torch_init"])
        p = ckpt["progress"]
        trainer.episodes_done = int(p["episodes_done"])
        trainer.frames = int(p["frames"])
        trainer.update_credit = float(p["update_credit"])
        trainer.reward_mean = p["reward_mean"]
        trainer.best_objective = p.get("best_objective")
        trainer.best_episodes = int(p.get("best_episodes", 0))
        trainer.recent_aoi.extend(p["recent_aoi"])
        trainer._last_stats = dict(p["last_stats"])
        return trainer


def _crossed(before: int, after: int, every: int) -> bool:
    """Whether a multiple of ``every`` lies in ``(before, after]`` (never for every = 0)."""
    return every > 0 and after // every > before // every
