"""The same DQN learners trained the way the authors' published code does: the slow reference.

One environment (batch 1); each frame, the U networks are called one after another, each agent
stores its transition in its own replay (a deque of tuples) and takes one gradient step with its
own Adam on its own minibatch. The networks, minibatch size, targets, loss, masking, epsilon
schedule and scheme observations are this package's (reward centering is left out: it costs
nothing measurable), so the comparison in ``benchmarks/bench_training.py`` measures only the
way of training: batched episodes and stacked networks against agent-by-agent loops.

It is a benchmark baseline, not a supported trainer (so it lives beside the benchmark, not in
the library): no checkpoints, no evaluation. Target networks follow ``target_update``: hard
copies every ``target_period`` steps of each agent, or soft (Polyak) updates with ``tau`` after
every step, as the authors' trainer does.
"""

from __future__ import annotations

import random
import time
from collections import deque

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from aoi_opt.instance import Instance
from aoi_opt.simulator import SwarmSimulator
from rl.config import DQNConfig
from rl.dqn import legal_action_mask, random_legal_actions
from rl.schemes import make_scheme

__all__ = ["ReferenceTrainer"]


def _mlp(in_dim: int, hidden, out_dim: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    widths = (in_dim, *hidden)
    for a, b in zip(widths[:-1], widths[1:], strict=True):
        layers += [nn.Linear(a, b), nn.ReLU()]
    layers.append(nn.Linear(widths[-1], out_dim))
    return nn.Sequential(*layers)


class ReferenceTrainer:
    """Agent-by-agent DQN training of a MARL scheme (``co-marl``, ``pco-marl``, ``d-marl``).

    Parameters
    ----------
    instance : Instance
    scheme : str
    dqn : DQNConfig
        ``updates_per_frame`` is ignored: one gradient step per agent per frame, as the
        authors' code does.
    seed : int
    total_frames : int
        Length of the epsilon schedule.
    """

    def __init__(
        self,
        instance: Instance,
        scheme: str,
        dqn: DQNConfig,
        seed: int = 0,
        total_frames: int = 10_000,
    ):
        if scheme == "c-rl":
            raise ValueError("the reference trainer covers the MARL schemes only")
        if dqn.replay_size is None:  # the library fills it from the budget; this trainer cannot
            raise ValueError(
                "replay_size: the reference trainer needs a replay of 1 or more frames"
            )
        if dqn.target_update == "hard" and dqn.target_period is None:  # the same
            raise ValueError("target_period: the reference trainer needs a period for hard updates")
        if dqn.eps_end is None:  # the same
            raise ValueError("eps_end: the reference trainer needs epsilon's floor")
        if dqn.lr_decay_to != 1.0:  # it steps at a constant lr
            raise ValueError("lr_decay_to: the reference trainer steps at a constant lr (1.0)")
        torch.manual_seed(seed)
        random.seed(seed)
        self.rng = np.random.default_rng(seed)
        self.sim = SwarmSimulator(instance)
        self.scheme = make_scheme(scheme, instance)
        self.cfg = dqn
        s = self.scheme
        self.nets = [_mlp(s.in_dim, dqn.hidden, s.n_actions) for _ in range(s.groups)]
        self.targets = [_mlp(s.in_dim, dqn.hidden, s.n_actions) for _ in range(s.groups)]
        for t, n in zip(self.targets, self.nets, strict=True):
            t.load_state_dict(n.state_dict())
        self.opts = [torch.optim.Adam(n.parameters(), lr=dqn.lr) for n in self.nets]
        self.memory = [deque(maxlen=dqn.replay_size) for _ in range(s.groups)]
        self.frames = 0
        self.updates = 0
        self.total_frames = total_frames

    def _eps(self) -> float:
        d = self.cfg
        span = d.eps_decay * self.total_frames
        return (
            d.eps_end
            if span <= 0
            else d.eps_start + (d.eps_end - d.eps_start) * min(1.0, self.frames / span)
        )

    def _act_agent(self, u: int, raw_u: torch.Tensor, legal_u: np.ndarray) -> int:
        """One agent, one network call, masked epsilon-greedy (as in the authors' loop)."""
        c = self.scheme.n_clusters
        if self.rng.random() < self._eps():
            return int(random_legal_actions(legal_u[None, None, None], c, self.rng)[0, 0])
        with torch.no_grad():
            q = self.nets[u](self.scheme.encode(raw_u[None, None])[0, 0])
        mask = legal_action_mask(torch.from_numpy(legal_u[None]), c)[0]
        return int(q.masked_fill(~mask, -torch.inf).argmax())

    def _act(self, state, legal) -> tuple[torch.Tensor, np.ndarray]:
        s = self.scheme
        raw = s.observe(state)  # (U, 1, R)
        actions = np.empty((s.groups, 1), dtype=np.int64)
        slots = 2 + s.n_clusters
        for u in range(s.groups):
            actions[u, 0] = self._act_agent(u, raw[u, 0], legal[0, u])
            if s.name == "co-marl":
                raw[u + 1 :, 0, slots + u] = int(actions[u, 0])
        return raw, actions

    def _update_agent(self, u: int) -> None:
        d = self.cfg
        batch = random.sample(self.memory[u], d.batch_size)
        obs, act, rew, nxt, legal = zip(*batch, strict=True)
        x = self.scheme.encode(torch.stack(obs)[None])[0]
        nx = self.scheme.encode(torch.stack(nxt)[None])[0]
        mask = legal_action_mask(torch.from_numpy(np.stack(legal))[:, None], self.scheme.n_clusters)
        with torch.no_grad():
            v = self.targets[u](nx).masked_fill(~mask, -torch.inf).amax(-1)
            y = torch.tensor(rew, dtype=torch.float32) + d.gamma * v
        q = self.nets[u](x).gather(1, torch.tensor(act)[:, None])[:, 0]
        loss = F.mse_loss(q, y)
        self.opts[u].zero_grad()
        loss.backward()
        self.opts[u].step()
        if d.target_update == "soft":
            with torch.no_grad():
                for t, o in zip(
                    self.targets[u].parameters(), self.nets[u].parameters(), strict=True
                ):
                    t.lerp_(o, d.tau)

    def train_frames(self, frames: int) -> float:
        """Train for ``frames`` frames; return frames per second (learning included once the
        replays hold ``batch_size`` transitions)."""
        sim, s = self.sim, self.scheme
        state = sim.reset(1)
        s.reset(1)
        raw, actions = self._act(state, sim.legal_moves(state))
        start = time.perf_counter()
        for _ in range(frames):
            moves, clusters = s.decode(actions)
            out = sim.step(state, moves, clusters)
            rewards = s.feedback(out, clusters) * self.cfg.reward_scale
            self.frames += 1
            next_raw, next_actions = self._act(out.state, out.legal)
            for u in range(s.groups):
                self.memory[u].append(
                    (
                        raw[u, 0],
                        int(actions[u, 0]),
                        float(rewards[u, 0]),
                        next_raw[u, 0],
                        out.legal[0, u],
                    )
                )
                if len(self.memory[u]) >= max(self.cfg.batch_size, self.cfg.learning_starts):
                    self._update_agent(u)
                    self.updates += 1
            hard = self.cfg.target_update == "hard"
            if hard and self.updates and self.updates % (self.cfg.target_period * s.groups) == 0:
                for t, n in zip(self.targets, self.nets, strict=True):
                    t.load_state_dict(n.state_dict())
            state, raw, actions = out.state, next_raw, next_actions
            if bool(out.done[0]):
                state = sim.reset(1)
                s.reset(1)
                raw, actions = self._act(state, sim.legal_moves(state))
        return frames / (time.perf_counter() - start)
