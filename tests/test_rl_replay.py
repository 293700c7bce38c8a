"""Replay: what goes in comes out; wrap-around keeps the newest; state round trip; seeded sampling."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rl.replay import Replay


def _frames(g, b, r, k, start):
    """B frames whose every field encodes its frame number ``start + i`` (and the group)."""
    ids = torch.arange(start, start + b)
    grp = torch.arange(g)[:, None]
    obs = (ids[None, :, None] * 10 + grp[..., None]).expand(g, b, r).to(torch.int16)
    legal = ((ids[None, :, None, None] + torch.arange(5)) % 2 == 0).expand(g, b, k, 5)
    return obs, (ids * 10 + grp).long(), (ids * 10 + grp).float(), obs + 1, legal, ids % 3 == 0


def test_samples_are_whole_transitions_of_their_own_group():
    rep = Replay(capacity=50, groups=3, raw_dim=4, controlled=2)
    for start in range(0, 40, 8):
        rep.add(*_frames(3, 8, 4, 2, start))
    assert len(rep) == 40
    batch = rep.sample(64, np.random.default_rng(0))
    assert batch.obs.shape == (3, 64, 4) and batch.next_legal.shape == (3, 64, 2, 5)
    frame = batch.action // 10
    group = batch.action % 10
    assert torch.equal(group, torch.arange(3)[:, None].expand(3, 64))
    assert torch.equal(batch.obs[..., 0].long(), batch.action)
    assert torch.equal(batch.next_obs[..., 0].long(), batch.action + 1)
    assert torch.equal(batch.reward, batch.action.float())
    assert torch.equal(batch.done, frame % 3 == 0)
    assert torch.equal(batch.next_legal[..., 0, 0], frame % 2 == 0)
    assert frame.max() < 40
    # Groups draw independently.
    assert not torch.equal(frame[0], frame[1])


def test_wrap_around_keeps_the_newest_frames():
    rep = Replay(capacity=10, groups=1, raw_dim=1)
    for start in range(0, 26, 13):
        rep.add(*_frames(1, 13, 1, 1, start))
    assert len(rep) == 10
    held = set((rep.action[0] // 10).tolist())
    assert held == set(range(16, 26))


def test_state_round_trip_gives_the_same_samples():
    rep = Replay(capacity=30, groups=2, raw_dim=3)
    for start in range(0, 45, 9):
        rep.add(*_frames(2, 9, 3, 1, start))
    state = rep.state_dict()
    other = Replay(capacity=30, groups=2, raw_dim=3)
    other.load_state_dict(state)
    assert (other.pos, other.size) == (rep.pos, rep.size)
    a = rep.sample(20, np.random.default_rng(7))
    b = other.sample(20, np.random.default_rng(7))
    for name in ("obs", "action", "reward", "next_obs", "next_legal", "done"):
        assert torch.equal(getattr(a, name), getattr(b, name))
    # Both continue identically.
    rep.add(*_frames(2, 9, 3, 1, 100))
    other.add(*_frames(2, 9, 3, 1, 100))
    assert torch.equal(rep.action, other.action)
    with pytest.raises(ValueError):
        Replay(capacity=31, groups=2, raw_dim=3).load_state_dict(state)


def test_empty_replay_refuses_to_sample():
    with pytest.raises(ValueError):
        Replay(4, 1, 1).sample(1, np.random.default_rng(0))
