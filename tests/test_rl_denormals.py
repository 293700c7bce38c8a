"""Denormals flushed while training (rl.denormals): the thread's flag is set and restored, and
a flushed run's Adam state holds no denormal where an unflushed one does."""

from __future__ import annotations

import pytest
import torch

from aoi_opt import Scenario, make_instance
from rl.config import DQNConfig, TrainConfig
from rl.denormals import denormals_flushed, flushing_denormals
from rl.errors import RLConfigError
from rl.trainer import Trainer

TINY = torch.finfo(torch.float32).tiny


@pytest.fixture
def one_thread():
    # The flag belongs to the calling thread: one thread keeps all the arithmetic on it.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.parametrize("start", [False, True])
def test_the_block_sets_the_flag_and_restores_what_was_there(start):
    torch.set_flush_denormal(start)
    try:
        assert flushing_denormals() is start
        with denormals_flushed():
            assert flushing_denormals()
            assert torch.tensor([1e-39]).mul_(1.0).item() == 0.0
        assert flushing_denormals() is start
        with denormals_flushed(False):
            assert not flushing_denormals()
            assert torch.tensor([1e-39]).mul_(1.0).item() > 0.0
        assert flushing_denormals() is start
    finally:
        torch.set_flush_denormal(False)


def _denormal_moments(trainer: Trainer) -> int:
    """Entries of the optimiser's moments strictly between 0 and the smallest normal float."""
    return sum(
        int(((v.abs() > 0) & (v.abs() < TINY)).sum())
        for state in trainer.learner.optimizer.state.values()
        for v in state.values()
        if torch.is_tensor(v) and v.numel() > 1
    )


def _trained(flush: bool) -> Trainer:
    inst = make_instance(Scenario.preset("small"), seed=0)
    config = TrainConfig(scheme="pco-marl", episodes=10_000, envs=16, flush_denormals=flush)
    # One step per frame: about 1 100 steps in six batches, enough for the first moments of
    # idle weights to decay into the denormal range.
    dqn = DQNConfig(updates_per_frame=1.0, learning_starts=64, batch_size=32, lr=1e-3)
    trainer = Trainer(inst, config, dqn)
    for _ in range(6):
        trainer.play_batch(16)
    return trainer


def test_flushed_training_holds_no_denormals_and_leaves_the_flag_alone(one_thread):
    before = flushing_denormals()
    plain = _trained(flush=False)
    assert _denormal_moments(plain) > 0  # the slow case exists on this setting
    flushed = _trained(flush=True)
    assert _denormal_moments(flushed) == 0
    assert flushing_denormals() is before  # play_batch restored the caller's setting
    # The same frames and steps, and the same learning up to the flushed values.
    assert flushed.frames == plain.frames and flushed.learner.updates == plain.learner.updates
    pairs = zip(flushed.learner.online.parameters(), plain.learner.online.parameters(), strict=True)
    for a, b in pairs:
        assert torch.allclose(a, b, rtol=0, atol=1e-3)


def test_flush_denormals_must_be_a_bool():
    with pytest.raises(RLConfigError, match="flush_denormals"):
        TrainConfig(flush_denormals="yes")
