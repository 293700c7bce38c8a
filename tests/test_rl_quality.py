"""Learning works: Co-MARL and PCo-MARL beat round robin and the random walk on P1.

Instance: the ``small`` preset (5 x 5 cells, one no-fly cell, 2 UAVs, 4 clusters of 25
devices, T = 12, A_max = 6). Round robin hovers at the BS cell and serves the clusters in turn
(average AoI 1.5, the best possible here, but it pays the power of serving every cluster from
the centre): P1 = 1.905; the random walk: P1 = 2.73. A learner must schedule as well as round
robin and also fly to where serving is cheap. Budget: 4 000 episodes (48 000 frames) with 16
gradient steps of 128 transitions per batched frame of 64 episodes, about half a minute per
scheme here. Over training seeds 0-5 both schemes reach 1.75-1.77 (the 2-cycle optimum
of this instance is about 1.748); the test asks for 5% below round robin and 25% below the
random walk. Short runs with the budget-following defaults (400 episodes, no setting given)
must beat round robin too, on two of training seeds 0-2.
"""

from __future__ import annotations

import pytest

from aoi_opt import evaluate_policy
from baselines.random_walk import RandomWalk
from baselines.round_robin import RoundRobin
from rl.config import DQNConfig, TrainConfig
from rl.trainer import Trainer

BUDGET = TrainConfig(episodes=4000, envs=64, seed=0, eval_episodes=10)
# The quick settings (studies.base.QUICK_DQN): plain DQN targets, the paper's rate.
LEARNER = DQNConfig(
    reward="paper",
    double=False,
    lr=1e-4,
    learning_starts=500,
    updates_per_frame=0.25,
    target_period=200,
)


@pytest.fixture(scope="module")
def baseline_scores(small_instance):
    return {
        p.name: evaluate_policy(p, small_instance, episodes=200, seed=0).objective
        for p in (RoundRobin(), RandomWalk())
    }


@pytest.mark.parametrize("scheme", ["co-marl", "pco-marl"])
def test_learned_scheme_beats_round_robin_and_random_walk(scheme, small_instance, baseline_scores):
    trainer = Trainer(small_instance, BUDGET.replace(scheme=scheme), LEARNER)
    result = trainer.train(progress=False)
    score = result.final_eval
    assert score.illegal_moves == 0
    assert score.objective < 0.95 * baseline_scores["round-robin"], (
        score.to_dict(),
        baseline_scores,
    )
    assert score.objective < 0.75 * baseline_scores["random-walk"], (
        score.to_dict(),
        baseline_scores,
    )


def test_short_runs_with_the_defaults_beat_round_robin(small_instance, baseline_scores):
    # aoi-opt train --scheme pco-marl --scenario small --episodes 400 --train-seed S, nothing
    # else given: the defaults follow the budget (16 parallel episodes, 1 gradient step per
    # frame, lr 1e-3, the step falling to a tenth over the second half). Over training seeds
    # 0-11, 10 end below round robin (README, Quality); seeds 0-2 hold one of the misses, so the
    # test asks for two of three.
    scores = []
    for seed in range(3):
        trainer = Trainer(small_instance, TrainConfig(scheme="pco-marl", episodes=400, seed=seed))
        assert (trainer.config.envs, trainer.dqn.updates_per_frame, trainer.dqn.lr) == (
            16,
            1.0,
            1e-3,
        )
        scores.append(trainer.train(progress=False).final_eval.objective)
    beat = sum(score < baseline_scores["round-robin"] for score in scores)
    assert beat >= 2, (scores, baseline_scores)
