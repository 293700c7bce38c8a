"""Each scheme knows exactly what SPEC's table says it knows, and nothing more."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from aoi_opt import HOVER, Scenario, SwarmSimulator, make_instance
from rl.config import DQNConfig
from rl.dqn import DQNLearner
from rl.errors import ActionSpaceTooLarge, RLConfigError
from rl.schemes import make_scheme

SMALL3 = Scenario.preset("small", uavs=3)


@pytest.fixture(scope="module")
def inst3():
    return make_instance(SMALL3, seed=0)


def _learner(scheme, seed=0):
    return DQNLearner(
        scheme.groups,
        scheme.in_dim,
        scheme.n_clusters,
        scheme.controlled,
        DQNConfig(hidden=(16,), lr=1e-4, target_period=250),
        torch.Generator().manual_seed(seed),
    )


def _play(scheme, sim, clusters_seq):
    """Hover every frame with the given clusters (T, B, U); encoded inputs of every frame."""
    b = clusters_seq.shape[1]
    state = sim.reset(b)
    scheme.reset(b)
    inputs, ages = [scheme.encode(scheme.observe(state))], [state.ages]
    for clusters in clusters_seq:
        out = sim.step(state, np.full(clusters.shape, HOVER), clusters)
        scheme.feedback(out, clusters)
        state = out.state
        inputs.append(scheme.encode(scheme.observe(state)))
        ages.append(state.ages)
    return inputs, ages


def test_d_marl_input_ignores_the_services_of_other_uavs(inst3):
    sim = SwarmSimulator(inst3)
    scheme = make_scheme("d-marl", inst3)
    rng = np.random.default_rng(0)
    a = rng.integers(0, inst3.n_clusters, size=(8, 1, 3))
    b = a.copy()
    b[:, :, 1:] = (a[:, :, 1:] + 1 + rng.integers(0, 2, size=a[:, :, 1:].shape)) % inst3.n_clusters
    inputs_a, ages_a = _play(scheme, sim, a)
    inputs_b, ages_b = _play(scheme, sim, b)
    assert any(
        not np.array_equal(x, y) for x, y in zip(ages_a, ages_b, strict=True)
    )  # true AoI differs
    for x, y in zip(inputs_a, inputs_b, strict=True):
        torch.testing.assert_close(x[0], y[0], rtol=0, atol=0)  # UAV 0 sees nothing of it


def test_d_marl_estimate_and_reward_follow_own_services_only(inst3):
    sim = SwarmSimulator(inst3)
    scheme = make_scheme("d-marl", inst3)
    s = inst3.scenario
    state = sim.reset(1)
    scheme.reset(1)
    clusters = np.array([[0, 1, 1]])
    out = sim.step(state, np.full((1, 3), HOVER), clusters)
    rewards = scheme.feedback(out, clusters)
    est0 = np.minimum(np.full(s.n_clusters, s.a_init + 1), s.a_max)
    est0[0] = 1
    assert np.array_equal(scheme.estimate[0, 0], est0)  # cluster 1 served by others: not known
    expected = -(est0 @ inst3.cluster_weights) - s.zeta / s.cluster_size * out.uav_power[0, 0]
    assert rewards[0, 0] == pytest.approx(expected)
    p1 = make_scheme("d-marl", inst3, reward="p1")  # its own powers at P1's weight zeta / D
    p1.reset(1)
    expected = -(est0 @ inst3.cluster_weights) - s.zeta / s.devices * out.uav_power[0, 0]
    assert p1.feedback(out, clusters)[0, 0] == pytest.approx(expected)
    raw = scheme.observe(out.state)
    assert raw[0, 0, 2:].tolist() == est0.tolist()


@pytest.mark.parametrize("name", ["co-marl", "pco-marl"])
def test_rewards_paper_is_eq_reward_and_p1_differs_from_the_stage_cost_by_others_powers(
    name, inst3
):
    sim = SwarmSimulator(inst3)
    s = inst3.scenario
    state = sim.reset(2)
    clusters = np.array([[0, 1, 1], [2, 2, 3]])
    out = sim.step(state, np.full((2, 3), HOVER), clusters)
    by_reward = {}
    for reward in ("paper", "p1"):
        scheme = make_scheme(name, inst3, reward=reward)
        scheme.reset(2)
        by_reward[reward] = scheme.feedback(out, clusters).numpy()  # (U, B)
    assert np.array_equal(by_reward["paper"], out.rewards.T)  # eq. (Reward), bit for bit
    others = s.zeta / s.devices * (out.uav_power.sum(axis=1)[None] - out.uav_power.T)
    # Each UAV's p1 reward is -(P1 stage cost) but for the other UAVs' powers, which its own
    # action does not change: its incentives are P1's.
    np.testing.assert_allclose(by_reward["p1"] - others, -np.broadcast_to(out.cost, (3, 2)))
    assert not np.allclose(by_reward["p1"], by_reward["paper"])
    with pytest.raises(RLConfigError, match="reward"):
        make_scheme(name, inst3, reward="team")


def test_pco_marl_sees_the_true_aoi(inst3):
    sim = SwarmSimulator(inst3)
    scheme = make_scheme("pco-marl", inst3)
    clusters = np.random.default_rng(1).integers(0, inst3.n_clusters, size=(6, 2, 3))
    inputs, ages = _play(scheme, sim, clusters)
    for x, a in zip(inputs, ages, strict=True):
        for u in range(3):
            torch.testing.assert_close(
                x[u, :, 2:], torch.from_numpy(a / inst3.scenario.a_max).float()
            )
    assert scheme.in_dim == 2 + inst3.n_clusters


def test_co_marl_input_changes_with_the_choices_of_its_predecessors(inst3):
    sim = SwarmSimulator(inst3)
    scheme = make_scheme("co-marl", inst3)
    learner = _learner(scheme)
    state = sim.reset(64)
    scheme.reset(64)
    legal = sim.legal_moves(state)
    raw, actions = scheme.act(learner, state, legal, 1.0, np.random.default_rng(0))
    c = inst3.n_clusters
    slots = raw[..., 2 + c :]
    # UAV u's slot v holds v's action for v < u, -1 for the others (itself and successors).
    for u in range(3):
        for v in range(3):
            if v < u:
                assert torch.equal(slots[u, :, v].long(), actions[v])
            else:
                assert (slots[u, :, v] == -1).all()
    # Another choice of UAV 0 changes UAV 1's and UAV 2's inputs but never UAV 0's own.
    raw2, actions2 = scheme.act(learner, state, legal, 1.0, np.random.default_rng(1))
    differ = actions[0] != actions2[0]
    assert differ.any()
    x1, x2 = scheme.encode(raw), scheme.encode(raw2)
    assert torch.equal(x1[0], x2[0])
    assert (x1[1, differ] != x2[1, differ]).any(dim=-1).all()
    # The one-hot encoding: move and cluster of the predecessor, zeros where not chosen.
    hot = x1[1, :, 2 + c :].reshape(64, 3, 5 + c)
    a0 = actions[0]
    assert torch.equal(hot[:, 0, :5].argmax(-1), a0 // c)
    assert torch.equal(hot[:, 0, 5:].argmax(-1), a0 % c)
    assert hot[:, 0].sum(-1).eq(2).all() and hot[:, 1:].eq(0).all()
    assert scheme.in_dim == x1.shape[-1] == 2 + c + 3 * (5 + c)


def test_co_marl_greedy_successor_reacts_to_its_predecessor(inst3):
    """With the networks wired so that UAV 1's best cluster is UAV 0's choice + 1."""
    sim = SwarmSimulator(inst3)
    scheme = make_scheme("co-marl", inst3)
    learner = _learner(scheme)
    c = inst3.n_clusters
    with torch.no_grad():
        for w, b in zip(learner.online.weights, learner.online.biases, strict=True):
            w.zero_()
            b.zero_()
    state = sim.reset(1)
    legal = sim.legal_moves(state)
    for first in range(c):
        with torch.no_grad():
            learner.online.biases[-1][0].zero_()
            learner.online.biases[-1][0, 0, HOVER * c + first] = 1.0  # UAV 0 picks `first`
        scheme.reset(1)
        # UAV 1: hidden unit k fires on "UAV 0 served cluster k" and votes for cluster k+1.
        with torch.no_grad():
            w0, w1 = learner.online.weights
            for k in range(c):
                w0[1, 2 + c + 5 + k, k] = 1.0
                w1[1, k, HOVER * c + (k + 1) % c] = 1.0
        _, actions = scheme.act(learner, state, legal, 0.0, None)
        assert actions[0, 0] == HOVER * c + first
        assert actions[1, 0] == HOVER * c + (first + 1) % c


def test_c_rl_sees_everything_and_decodes_joint_actions(inst3):
    scheme = make_scheme("c-rl", inst3)
    c = inst3.n_clusters
    assert (scheme.groups, scheme.controlled, scheme.n_actions) == (1, 3, (5 * c) ** 3)
    sim = SwarmSimulator(inst3)
    state = sim.step(
        sim.reset(2), np.array([[0, 2, 4], [1, 3, 4]]), np.array([[0, 1, 2], [3, 0, 1]])
    ).state
    raw = scheme.observe(state)
    i, j = state.cells // inst3.scenario.grid_y, state.cells % inst3.scenario.grid_y
    assert raw[0, :, 0:6:2].tolist() == i.tolist() and raw[0, :, 1:6:2].tolist() == j.tolist()
    assert raw[0, :, 6:].tolist() == state.ages.tolist()
    x = scheme.encode(raw)
    assert x.min() >= 0 and x.max() <= 1
    moves = np.array([[0, 2, 4]])
    clusters = np.array([[3, 0, 1]])
    sub = moves * c + clusters
    joint = (sub[:, 0] * 5 * c + sub[:, 1]) * 5 * c + sub[:, 2]
    m, k = scheme.decode(joint[None])
    assert m.tolist() == moves.tolist() and k.tolist() == clusters.tolist()


def test_c_rl_refuses_a_joint_action_space_this_machine_cannot_hold(paper_instance):
    with pytest.raises(ActionSpaceTooLarge) as err:
        make_scheme("c-rl", paper_instance)
    msg = str(err.value)
    assert "60^10" in msg and "max_joint_actions" in msg and err.value.field == "max_joint_actions"
    u3 = make_instance(Scenario.preset("paper", uavs=3), seed=0)
    assert make_scheme("c-rl", u3).n_actions == 60**3  # the paper's Table II case fits
    with pytest.raises(ActionSpaceTooLarge):
        make_scheme("c-rl", u3, max_joint_actions=1000)
    with pytest.raises(RLConfigError):
        make_scheme("q-learning", u3)


@pytest.mark.parametrize("name", ["co-marl", "pco-marl", "d-marl", "c-rl"])
def test_inputs_are_normalised(name, inst3):
    sim = SwarmSimulator(inst3)
    scheme = make_scheme(name, inst3)
    learner = _learner(scheme)
    rng = np.random.default_rng(0)
    state = sim.reset(16)
    scheme.reset(16)
    for _ in range(inst3.scenario.horizon):
        raw, actions = scheme.act(learner, state, sim.legal_moves(state), 1.0, rng)
        x = scheme.encode(raw)
        assert x.shape[-1] == scheme.in_dim and x.min() >= 0 and x.max() <= 1
        moves, clusters = scheme.decode(actions)
        out = sim.step(state, moves, clusters)
        assert not out.illegal.any()
        scheme.feedback(out, clusters)
        state = out.state


def test_co_marl_network_inputs_are_the_encoding_of_its_observations(inst3):
    """The inputs built incrementally while acting equal encode() of the stored observations."""
    sim = SwarmSimulator(inst3)
    scheme = make_scheme("co-marl", inst3)
    learner = _learner(scheme)
    seen = {}
    original = learner.q_values_groups

    def spy(groups, x):  # one seed: groups u::U is UAV u's network alone
        seen[groups.start] = x[0].clone()
        return original(groups, x)

    learner.q_values_groups = spy
    state = sim.reset(32)
    scheme.reset(32)
    for eps in (0.0, 0.5):
        raw, _ = scheme.act(learner, state, sim.legal_moves(state), eps, np.random.default_rng(2))
        x = scheme.encode(raw)
        for u in range(3):
            assert torch.equal(seen[u], x[u])
