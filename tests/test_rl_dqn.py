"""DQN core: masked epsilon-greedy never picks an illegal move; TD targets are the formula."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from rl.config import DQNConfig
from rl.dqn import (
    DQNLearner,
    legal_action_mask,
    mask_illegal,
    random_legal_actions,
    select_actions,
)
from rl.replay import Batch


def _random_legal(rng, shape):
    legal = rng.random((*shape, 5)) < 0.4
    legal[..., 4] = True  # hover is always legal
    return legal


def _moves_of(actions, n_clusters, k):
    """Per-UAV moves of joint actions (..., ) with K UAVs, UAV 0 most significant."""
    base = 5 * n_clusters
    out = []
    for _ in range(k):
        out.append((actions % base) // n_clusters)
        actions = actions // base
    return np.stack(out[::-1], axis=-1)


@pytest.mark.parametrize("k", [1, 2])
def test_legal_action_mask_matches_brute_force(k):
    c = 3
    rng = np.random.default_rng(0)
    legal = _random_legal(rng, (2, 4, k))
    mask = legal_action_mask(torch.from_numpy(legal), c).numpy()
    assert mask.shape == (2, 4, (5 * c) ** k)
    for g, b in itertools.product(range(2), range(4)):
        for a in range((5 * c) ** k):
            moves = _moves_of(np.array(a), c, k)
            assert mask[g, b, a] == all(legal[g, b, i, moves[i]] for i in range(k))


@pytest.mark.parametrize("k", [1, 2, 3])
def test_mask_illegal_sets_exactly_the_illegal_joint_actions_to_minus_infinity(k):
    c = 2
    legal = torch.from_numpy(_random_legal(np.random.default_rng(k), (2, 3, k)))
    q = torch.randn(2, 3, (5 * c) ** k)
    out = mask_illegal(q, legal, c)
    mask = legal_action_mask(legal, c)
    assert torch.equal(out[mask], q[mask]) and torch.isneginf(out[~mask]).all()


@pytest.mark.parametrize("eps", [0.0, 0.3, 1.0])
@pytest.mark.parametrize("k", [1, 2])
def test_masked_epsilon_greedy_never_picks_an_illegal_move(eps, k):
    c = 4
    rng = np.random.default_rng(1)
    for trial in range(20):
        legal = _random_legal(rng, (3, 50, k))
        # Q-values that favour illegal actions strongly: greedy must still avoid them.
        mask = legal_action_mask(torch.from_numpy(legal), c)
        q = torch.randn(3, 50, (5 * c) ** k) + 100.0 * (~mask)
        actions = select_actions(q, legal, c, eps, np.random.default_rng(trial))
        assert actions.shape == (3, 50) and actions.dtype == torch.int64
        actions = actions.numpy()
        moves = _moves_of(actions, c, k)
        assert np.take_along_axis(legal, moves[..., None], axis=-1).all()
        if eps == 0.0:  # greedy = arg-max over the legal set
            best = q.masked_fill(~mask, -torch.inf).argmax(-1).numpy()
            assert np.array_equal(actions, best)


def test_random_legal_actions_cover_every_legal_choice_uniformly():
    c = 3
    legal = np.zeros((1, 6000, 1, 5), dtype=bool)
    legal[..., [0, 2, 4]] = True
    a = random_legal_actions(legal, c, np.random.default_rng(0))[0].numpy()
    moves, clusters = a // c, a % c
    assert set(np.unique(moves)) == {0, 2, 4}
    counts = np.bincount(moves * c + clusters, minlength=5 * c)
    legal_counts = counts[[m * c + k for m in (0, 2, 4) for k in range(c)]]
    assert legal_counts.sum() == 6000
    assert np.all(np.abs(legal_counts - 6000 / 9) < 6 * np.sqrt(6000 / 9))


def _batch(g, n, in_dim, k, c, seed):
    gen = torch.Generator().manual_seed(seed)
    legal = torch.rand(g, n, k, 5, generator=gen) < 0.5
    legal[..., 4] = True
    return Batch.of(
        obs=torch.randn(g, n, in_dim, generator=gen),
        action=torch.randint(0, (5 * c) ** k, (g, n), generator=gen),
        reward=torch.randn(g, n, generator=gen),
        next_obs=torch.randn(g, n, in_dim, generator=gen),
        next_legal=legal,
        done=torch.rand(g, n, generator=gen) < 0.3,
    )


@pytest.mark.parametrize("double", [False, True])
@pytest.mark.parametrize("loss", ["mse", "huber"])
def test_update_minimises_the_td_loss_of_the_formula(double, loss):
    g, n, in_dim, c = 2, 16, 5, 2
    cfg = DQNConfig(hidden=(8, 8), gamma=0.9, double=double, loss=loss, lr=1e-3, target_period=250)
    learner = DQNLearner(g, in_dim, c, 1, cfg, torch.Generator().manual_seed(0))
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():  # make target and online differ so that Double DQN matters
        for p in learner.target.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=gen))
    batch = _batch(g, n, in_dim, 1, c, seed=3)
    offset = torch.tensor([0.5, -0.25])
    # The target, written out.
    mask = legal_action_mask(batch.next_legal, c)
    with torch.no_grad():
        q_next_t = learner.target(batch.next_obs)
        if double:
            pick = learner.online(batch.next_obs).masked_fill(~mask, -torch.inf).argmax(-1)
            v = q_next_t.gather(-1, pick[..., None])[..., 0]
        else:
            v = q_next_t.masked_fill(~mask, -torch.inf).max(-1).values
        y = batch.reward - offset[:, None] + 0.9 * (~batch.done) * v
        q = learner.online(batch.obs).gather(-1, batch.action[..., None])[..., 0]
        err = q - y
        per = err**2 if loss == "mse" else torch.nn.functional.huber_loss(q, y, reduction="none")
        expected = per.mean(1).sum() / g
    stats = learner.update(batch, lambda raw: raw, offset)
    assert stats.loss[0] == pytest.approx(float(expected), rel=1e-5)
    assert learner.updates == 1
    # Repeated steps on the same batch drive the loss down (the target network is frozen).
    for _ in range(200):
        last = learner.update(batch, lambda raw: raw, offset).loss[0]
    assert last < 0.5 * stats.loss[0]


def test_hard_and_soft_target_updates():
    batch = _batch(1, 8, 3, 1, 2, seed=0)
    hard = DQNLearner(
        1,
        3,
        2,
        1,
        DQNConfig(hidden=(4,), target_period=3, lr=1e-4),
        torch.Generator().manual_seed(0),
    )
    for i in range(1, 7):
        hard.update(batch, lambda r: r)
        same = all(
            torch.equal(a, b)
            for a, b in zip(hard.online.parameters(), hard.target.parameters(), strict=True)
        )
        assert same == (i % 3 == 0)
    soft = DQNLearner(
        1,
        3,
        2,
        1,
        DQNConfig(hidden=(4,), target_update="soft", tau=0.5, lr=1e-4, target_period=1),
        torch.Generator().manual_seed(0),
    )
    before = soft.target.weight0.detach().clone()
    soft.update(batch, lambda r: r)
    torch.testing.assert_close(
        soft.target.weight0, 0.5 * before + 0.5 * soft.online.weight0.detach()
    )


def test_direct_fused_adam_step_equals_the_optimizer_step():
    cfg = DQNConfig(hidden=(8, 8), lr=1e-2, target_period=250)
    batch = _batch(2, 16, 5, 1, 2, seed=4)
    fast = DQNLearner(2, 5, 2, 1, cfg, torch.Generator().manual_seed(0))
    plain = DQNLearner(2, 5, 2, 1, cfg, torch.Generator().manual_seed(0))
    plain._adam_step = plain.optimizer.step  # the optimizer's own step, every time
    for _ in range(5):
        fast.update(batch, lambda r: r)
        plain.update(batch, lambda r: r)
    for a, b in zip(fast.online.parameters(), plain.online.parameters(), strict=True):
        assert torch.equal(a, b)
    for a, b in zip(fast.optimizer.state.values(), plain.optimizer.state.values(), strict=True):
        assert all(torch.equal(a[k], b[k]) for k in ("step", "exp_avg", "exp_avg_sq"))
