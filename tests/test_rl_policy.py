"""A learned scheme is a Policy like any baseline: it passes check_policy and is scored alike."""

from __future__ import annotations

import numpy as np
import pytest

from aoi_opt import Scenario, SwarmSimulator, check_policy, evaluate_policy, make_instance
from rl.config import DQNConfig, TrainConfig
from rl.errors import CheckpointError
from rl.policy import LearnedPolicy, c_rl, co_marl, d_marl, pco_marl
from rl.trainer import Trainer

DQN = DQNConfig(
    hidden=(16, 16), learning_starts=40, batch_size=16, updates_per_frame=0.25, replay_size=400
)
SCENARIOS = {
    "small": Scenario.preset("small", uavs=3, horizon=8),
    "non-square": Scenario(
        grid_x=4, grid_y=6, devices=40, uavs=2, horizon=8, no_fly=[(2, 2), (2, 3)]
    ),
}


@pytest.mark.parametrize("where", sorted(SCENARIOS))
@pytest.mark.parametrize("scheme", ["co-marl", "pco-marl", "d-marl", "c-rl"])
def test_learned_policy_passes_the_conformance_check(scheme, where, tmp_path):
    inst = make_instance(SCENARIOS[where], seed=0)
    tr = Trainer(inst, TrainConfig(scheme=scheme, episodes=16, envs=8, out_dir=str(tmp_path)), DQN)
    tr.train(progress=False, evaluate=False)
    policy = tr.policy()
    check_policy(policy, inst)
    assert policy.name == scheme
    # The policy file gives the very same greedy actions.
    loaded = LearnedPolicy.from_checkpoint(tmp_path / "policy.pt")
    check_policy(loaded, inst)
    a = evaluate_policy(policy, inst, episodes=5, seed=1)
    b = evaluate_policy(loaded, inst, episodes=5, seed=1)
    assert np.array_equal(a.objectives, b.objectives) and a.illegal_moves == 0
    assert np.array_equal(tr.evaluate(episodes=5, seed=1).objectives, a.objectives)


def test_d_marl_policy_keeps_its_own_estimates(tmp_path):
    inst = make_instance(SCENARIOS["small"], seed=0)
    tr = Trainer(inst, TrainConfig(scheme="d-marl", episodes=8, envs=8), DQN)
    policy = tr.policy()
    sim = SwarmSimulator(inst)
    policy.reset(sim, 2, np.random.default_rng(0))
    state = sim.reset(2)
    moves, clusters = policy.act(state)
    out = sim.step(state, moves, clusters)
    policy.observe(out)
    est = policy.scheme.estimate
    for u in range(3):
        assert (est[:, u][np.arange(2), clusters[:, u]] == 1).all()
        assert (est[:, u] == 1).sum() == 2  # only its own service reset an age (one per episode)


def test_learned_policy_refuses_another_instance(tmp_path):
    inst = make_instance(SCENARIOS["small"], seed=0)
    Trainer(
        inst, TrainConfig(scheme="pco-marl", episodes=8, envs=8, out_dir=str(tmp_path)), DQN
    ).train(progress=False, evaluate=False)
    other = make_instance(SCENARIOS["small"], seed=1)
    with pytest.raises(CheckpointError):
        pco_marl(other, checkpoint=str(tmp_path / "policy.pt"))
    with pytest.raises(CheckpointError):
        LearnedPolicy.from_checkpoint(tmp_path / "policy.pt").reset(SwarmSimulator(other), 1, None)
    with pytest.raises(CheckpointError, match="scheme"):
        co_marl(inst, checkpoint=str(tmp_path / "policy.pt"))
    assert pco_marl(inst, checkpoint=str(tmp_path / "policy.pt")).name == "pco-marl"


@pytest.mark.parametrize("factory", [co_marl, pco_marl, d_marl, c_rl])
def test_registry_factories_without_checkpoint_pass_the_conformance_check(factory):
    inst = make_instance(SCENARIOS["non-square"], seed=1)
    policy = factory(inst)
    assert policy.name == factory.__name__.replace("_", "-")
    check_policy(policy, inst)
