"""Epsilon-greedy scoring of a trained policy and the service spread of ``studies.exploration``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from usage_errors import assert_usage_error

from aoi_opt import Scenario, evaluate_policy, make_instance
from aoi_opt.cli import main as aoi_opt_main
from aoi_opt.policy import rollout_plan
from aoi_opt.registry import make_policy
from rl.config import DQNConfig, TrainConfig
from rl.errors import RLConfigError
from rl.policy import LearnedPolicy
from rl.trainer import Trainer
from studies.exploration import main, score_with_exploration

DQN = DQNConfig(
    hidden=(16, 16), learning_starts=40, batch_size=16, updates_per_frame=0.25, replay_size=400
)


@pytest.fixture(scope="module")
def d_marl_run(tmp_path_factory):
    """A D-MARL run of 16 episodes on ``small`` (U = 3, 8 frames): its instance and policy file."""
    out = tmp_path_factory.mktemp("d-marl")
    inst = make_instance(Scenario.preset("small", uavs=3, horizon=8), seed=0)
    config = TrainConfig(scheme="d-marl", episodes=16, envs=8, out_dir=str(out))
    Trainer(inst, config, DQN).train(progress=False, evaluate=False)
    return inst, out / "policy.pt"


def test_epsilon_zero_is_the_greedy_policy_and_epsilon_draws_from_the_seed(d_marl_run):
    inst, path = d_marl_run
    greedy = evaluate_policy(LearnedPolicy.from_checkpoint(path), inst, episodes=4, seed=1)
    zero = evaluate_policy(LearnedPolicy.from_checkpoint(path, epsilon=0), inst, episodes=4, seed=9)
    assert np.array_equal(greedy.objectives, zero.objectives)  # no randomness taken at 0

    def explore(seed):
        policy = LearnedPolicy.from_checkpoint(path, epsilon=1.0)
        assert policy.name == "d-marl (eps 1)"
        return evaluate_policy(policy, inst, episodes=6, seed=seed)

    a, b = explore(3), explore(3)
    assert np.array_equal(a.objectives, b.objectives) and a.illegal_moves == 0
    # Uniform random legal actions: the six episodes differ from each other and from greedy's.
    assert len(set(a.objectives.round(12))) > 1
    assert not np.allclose(a.objectives, greedy.objectives[0])
    assert not np.array_equal(a.objectives, explore(4).objectives)


@pytest.mark.parametrize("bad", [-0.1, 1.5, math.nan])
def test_epsilon_out_of_range_is_refused_by_name(d_marl_run, bad):
    with pytest.raises(RLConfigError, match="'epsilon'.*\\[0, 1\\]"):
        LearnedPolicy.from_checkpoint(d_marl_run[1], epsilon=bad)


def test_service_spread_counts_the_distinct_clusters_served_per_frame(d_marl_run):
    inst = d_marl_run[0]
    planner = make_policy("greedy", inst)
    plan = rollout_plan(planner, inst)  # (T, U) clusters, counted here independently
    expected = np.mean([len(set(row)) for row in plan.clusters.tolist()]) / inst.scenario.uavs
    score = score_with_exploration(make_policy("greedy", inst), inst, episodes=1)
    assert score.service_spread == pytest.approx(expected, abs=1e-12)
    assert score.objective == pytest.approx(plan.meta["objective"], abs=1e-12)
    assert score.average_aoi == pytest.approx(plan.meta["average_aoi"], abs=1e-12)
    assert 0 < score.service_spread <= 1


def test_the_command_prints_a_line_per_policy_and_exits_2_on_bad_input(d_marl_run, capsys):
    path = str(d_marl_run[1])
    assert main([path, "--epsilons", "0,0.5", "--episodes", "3", "--compare", "round-robin"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [ln.split(":")[0] for ln in lines] == ["d-marl", "d-marl (eps 0.5)", "round-robin"]
    assert "(1 episodes)" in lines[0] and "(3 episodes)" in lines[1]
    assert main([path, "--epsilons", "", "--episodes", "2", "--compare", "greedy"]) == 0
    assert [ln.split(":")[0] for ln in capsys.readouterr().out.strip().splitlines()] == ["greedy"]
    for argv in ([path, "--epsilons", "2"], ["/nonexistent/policy.pt"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error:")
    # Usage errors come from the project's parser: one line naming the option, exit 2.
    for argv, option in (
        ([path, "--episodes", "0"], "--episodes"),
        ([path, "--seed", "-1"], "--seed"),
        ([path, "--epsilons", "a,b"], "--epsilons"),
        ([], "checkpoint"),
    ):
        assert_usage_error(main, argv, "studies.exploration", option, capsys)


def test_aoi_opt_evaluate_scores_epsilon_greedy(d_marl_run, capsys):
    path = str(d_marl_run[1])
    assert (
        aoi_opt_main(["evaluate", "--checkpoint", path, "--episodes", "2", "--epsilon", "0.5"]) == 0
    )
    assert "d-marl (eps 0.5)" in capsys.readouterr().out
    assert aoi_opt_main(["evaluate", "--checkpoint", path, "--epsilon", "1.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "epsilon" in err[0]
