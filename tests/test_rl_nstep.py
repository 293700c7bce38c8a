"""n-step returns: the window's returns and discounts are the formula; targets use them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from aoi_opt import Scenario, make_instance
from rl.config import DQNConfig, TrainConfig
from rl.nstep import NStepWindow
from rl.replay import Batch, Replay
from rl.td_step import TDStep
from rl.trainer import Trainer


def _frame(t: int, g: int = 2, b: int = 3, r: int = 4):
    """Frame t of B episodes: observations t, actions t, rewards (t+1) * (g+1), no terminal."""
    obs = torch.full((g, b, r), t, dtype=torch.int16)
    reward = (t + 1.0) * torch.arange(1, g + 1, dtype=torch.float32)[:, None].expand(g, b)
    legal = torch.full((g, b, 1, 5), t % 2 == 0)
    return (
        obs,
        torch.full((g, b), t),
        reward.contiguous(),
        obs + 1,
        legal,
        torch.zeros(b, dtype=bool),
    )


@pytest.mark.parametrize("n", [1, 2, 3])
def test_window_returns_are_discounted_sums_to_the_state_n_frames_later(n):
    gamma, horizon = 0.9, 5
    window = NStepWindow(n, gamma)
    out = []
    for t in range(horizon):
        obs, act, rew, nxt, legal, done = _frame(t)
        out += window.push(obs, act, rew, nxt, legal, done)
        if t == horizon - 1:
            out += window.flush(nxt, legal, done)
    assert len(out) == horizon and len(window) == 0
    for t, tr in enumerate(out):
        k = min(n, horizon - t)
        assert int(tr.obs[0, 0, 0]) == t and int(tr.action[0, 0]) == t
        assert int(tr.next_obs[0, 0, 0]) == t + k  # the state k frames later
        assert tr.discount == pytest.approx(gamma**k)
        expected = sum(gamma**j * (t + j + 1.0) for j in range(k))
        assert torch.allclose(tr.reward[0], torch.full((3,), expected))
        assert torch.allclose(tr.reward[1], torch.full((3,), 2 * expected))


def test_a_terminal_frame_ends_every_pending_return_there():
    window = NStepWindow(3, 0.5)
    obs, act, rew, nxt, legal, done = _frame(0)
    assert window.push(obs, act, rew, nxt, legal, done) == []
    obs, act, rew, nxt, legal, _ = _frame(1)
    out = window.push(obs, act, rew, nxt, legal, torch.ones(3, dtype=bool))
    assert [tr.discount for tr in out] == [0.25, 0.5] and all(tr.done.all() for tr in out)
    assert torch.allclose(out[0].reward[0], torch.full((3,), 1.0 + 0.5 * 2.0))


def test_a_one_step_discount_gives_the_one_step_target():
    g, n, in_dim, c = 2, 16, 5, 2
    gen = torch.Generator().manual_seed(1)
    legal = torch.rand(g, n, 1, 5, generator=gen) < 0.7
    legal[..., 0] = True
    batch = Batch.of(
        torch.randn(g, n, in_dim, generator=gen),
        torch.randint(0, 5 * c, (g, n), generator=gen),
        torch.randn(g, n, generator=gen),
        torch.randn(g, n, in_dim, generator=gen),
        legal,
        torch.rand(g, n, generator=gen) < 0.3,
    )
    offset = torch.tensor([0.5, -0.25])
    cfg = DQNConfig(hidden=(8,), gamma=0.9)
    step = TDStep(cfg, c, encode=lambda raw: raw)
    v = torch.randn(g, n, generator=gen)

    def targets(b: Batch) -> torch.Tensor:
        return step.targets(b.reward, b.done, b.discount, v, offset)

    one = targets(batch)
    disc = dataclasses.replace(batch, discount=torch.full((g, n), 0.9))
    assert torch.allclose(targets(disc), one, atol=1e-6)
    # A 2-frame return: the offset is taken per frame, the bootstrap discounted twice.
    two = dataclasses.replace(batch, discount=torch.full((g, n), 0.81))
    expected = batch.reward - offset[:, None] * 1.9 + 0.81 * (~batch.done) * v
    assert torch.allclose(targets(two), expected, atol=1e-6)


def test_a_discounted_replay_keeps_each_slot_s_discount_and_refuses_a_mix():
    replay = Replay(8, 2, 4, discounted=True)
    for t in range(3):
        obs, act, rew, nxt, legal, done = _frame(t)
        replay.add(obs, act, rew, nxt, legal, done, discount=0.9 ** (t + 1))
    batch = replay.sample(20, np.random.default_rng(0))
    frame = batch.obs[..., 0].long()  # which frame each sampled slot holds
    assert torch.allclose(batch.discount, 0.9 ** (frame + 1).float())
    with pytest.raises(ValueError, match="discount"):
        replay.add(*_frame(0))
    with pytest.raises(ValueError, match="discount"):
        Replay(8, 2, 4).load_state_dict(replay.state_dict())


def test_n_step_training_is_deterministic_and_resumes_exactly(tmp_path):
    inst = make_instance(Scenario.preset("small", uavs=2, horizon=6), seed=1)
    dqn = DQNConfig(
        hidden=(16,), learning_starts=30, batch_size=16, updates_per_frame=0.5, n_step=3
    )
    cfg = TrainConfig(scheme="pco-marl", episodes=24, envs=4, seed=2, threads=1)
    full = Trainer(inst, cfg, dqn)
    full.train(progress=False, evaluate=False)
    assert full.learner.updates > 0 and full.replay.discount is not None
    out = tmp_path / "run"
    first = Trainer(inst, cfg.replace(out_dir=str(out), checkpoint_every=8), dqn)
    first.train(progress=False, evaluate=False, stop_after=12)
    resumed = Trainer.resume(out)
    resumed.train(progress=False, evaluate=False)
    assert all(
        torch.equal(a, b)
        for a, b in zip(
            resumed.learner.online.parameters(), full.learner.online.parameters(), strict=True
        )
    )
    assert torch.equal(resumed.replay.discount, full.replay.discount)
