"""The training benchmark's slow reference (``benchmarks/reference_trainer.py``): it trains
with the settings the benchmark gives it, and refuses a replay it would have left unbounded."""

import sys
from dataclasses import replace
from pathlib import Path

import pytest

from rl.config import DQNConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_training import authors_dqn  # noqa: E402
from reference_trainer import ReferenceTrainer  # noqa: E402


def test_the_reference_trainer_bounds_its_replay_and_steps_once_per_agent_per_frame(small_instance):
    inst = small_instance
    dqn = replace(authors_dqn(), replay_size=40, hidden=(16,))
    trainer = ReferenceTrainer(inst, "pco-marl", dqn, seed=0, total_frames=100)
    trainer.train_frames(100)
    assert trainer.frames == 100
    assert all(len(m) == 40 for m in trainer.memory)  # bounded: the oldest frames dropped
    # one step per agent per frame once its replay holds learning_starts (32) transitions
    assert trainer.updates == (100 - 31) * trainer.scheme.groups


def test_the_reference_trainer_refuses_settings_left_to_the_budget(small_instance):
    with pytest.raises(ValueError, match="replay_size"):
        ReferenceTrainer(small_instance, "pco-marl", DQNConfig(), seed=0)
    hard = DQNConfig(replay_size=100, lr=1e-4, lr_decay_to=1.0)  # target period left to the budget
    with pytest.raises(ValueError, match="target_period"):
        ReferenceTrainer(small_instance, "pco-marl", hard, seed=0)
    no_floor = replace(authors_dqn(), eps_end=None)  # epsilon's floor left to the budget
    with pytest.raises(ValueError, match="eps_end"):
        ReferenceTrainer(small_instance, "pco-marl", no_floor, seed=0)
