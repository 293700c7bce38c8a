"""The small learner and run that the trainer tests share (seconds per run)."""

from __future__ import annotations

from aoi_opt import Scenario, make_instance
from rl.config import DQNConfig, TrainConfig

#: A small learner: two hidden layers of 16, learning after 48 frames, 1/4 step per frame, at
#: the paper's rate (every setting that a run would fill in from its budget is given).
DQN = DQNConfig(
    hidden=(16, 16),
    lr=1e-4,
    learning_starts=48,
    batch_size=16,
    updates_per_frame=0.25,
    target_period=5,
    replay_size=500,
    lr_decay_to=1.0,
    eps_end=0.05,
)


def small_instance():
    """The ``small`` preset with 2 UAVs and 6 frames, instance seed 1."""
    return make_instance(Scenario.preset("small", uavs=2, horizon=6), seed=1)


def train_config(scheme: str, **changes) -> TrainConfig:
    """24 episodes, 4 in parallel, seed 3, evaluations of 4 episodes, one thread."""
    base = dict(scheme=scheme, episodes=24, envs=4, seed=3, eval_episodes=4, threads=1)
    return TrainConfig(**{**base, **changes})
