"""Every registered policy passes the conformance check; evaluate_policy scores them right."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from aoi_opt import (
    AoiOptError,
    PlanPolicy,
    Scenario,
    check_policy,
    evaluate_plan,
    evaluate_policy,
    make_instance,
)
from aoi_opt.registry import make_policy, policy_names

CHECK_SCENARIOS = {
    "tiny": Scenario.preset("tiny"),
    "small": Scenario.preset("small"),
    "small-random-start": Scenario.preset("small", uavs=3, start="random", duplex="half"),
    "non-square": Scenario(
        grid_x=4, grid_y=6, devices=40, uavs=3, horizon=15, no_fly=[(2, 2), (2, 3)]
    ),
    "paper": Scenario.preset("paper"),
}


def test_registry_lists_the_baselines():
    names = policy_names()
    assert {"random-walk", "round-robin"} <= set(names)
    assert names == sorted(names)
    with pytest.raises(AoiOptError):
        make_policy("no-such-policy", make_instance(CHECK_SCENARIOS["tiny"], seed=0))


# Options that keep slow planners quick in the conformance run; their full-size behaviour is
# measured by the benchmarks. The receding-horizon MILP is skipped at paper scale here.
FAST_OPTIONS = {"mpc": {"window": 2, "time_limit": 2.0}}
SLOW_AT = {("mpc", "paper")}
#: C-RL's joint action space (5C)^U = 60^10 at paper scale is refused by design.
REFUSED_AT = {("c-rl", "paper")}


@pytest.mark.parametrize("scenario", sorted(CHECK_SCENARIOS))
@pytest.mark.parametrize("name", policy_names())
def test_check_policy(name, scenario):
    if (name, scenario) in SLOW_AT:
        pytest.skip(f"{name} on {scenario} is measured by the benchmarks, not the suite")
    instance = make_instance(CHECK_SCENARIOS[scenario], seed=1)
    if (name, scenario) in REFUSED_AT:
        with pytest.raises(AoiOptError, match="joint"):
            make_policy(name, instance)
        return
    policy = make_policy(name, instance, **FAST_OPTIONS.get(name, {}))
    # Registry and code agree on the name.
    assert policy.name == name
    check_policy(policy, instance)


def _rw_expected_aoi(n_clusters, uavs, a_init, a_max, horizon):
    """E[average AoI] of the random walk with equal weights (cluster weights sum to one).

    Each UAV serves a uniform cluster, so a cluster is served in a frame with probability
    p = 1 - (1 - 1/C)^U, independently across frames and of the moves. At frame t
    (0-based) the last service was j frames ago with probability p q^j (age min(j + 1,
    A_max)), or never with probability q^(t+1) (age min(A_0 + t + 1, A_max)).
    """
    p = 1 - (1 - 1 / n_clusters) ** uavs
    q = 1 - p
    e = [
        sum(p * q**j * min(j + 1, a_max) for j in range(t + 1))
        + q ** (t + 1) * min(a_init + t + 1, a_max)
        for t in range(horizon)
    ]
    return float(np.mean(e))


@pytest.mark.parametrize(
    "scenario",
    [
        Scenario.preset("paper"),  # C = 12, U = 10, A_max never binds
        Scenario.preset("small", devices=100),  # C = 4, U = 2, A_max = 6
        Scenario.preset("tiny", a_max=3, horizon=20),  # C = 2, U = 1, A_max binds
    ],
)
def test_random_walk_matches_its_expectation(scenario):
    instance = make_instance(scenario, seed=0)
    assert np.ptp(instance.cluster_weights) < 1e-12  # equal clusters: the formula holds
    assert instance.cluster_weights.sum() == pytest.approx(1.0)
    s = scenario
    expected = _rw_expected_aoi(s.n_clusters, s.uavs, s.a_init, s.a_max, s.horizon)
    score = evaluate_policy(make_policy("random-walk", instance), instance, episodes=400, seed=3)
    assert score.illegal_moves == 0
    # Seeded, so this is deterministic; three half-widths leave room for a change of stream.
    assert score.average_aoi_ci > 0
    assert abs(score.average_aoi - expected) < 3 * score.average_aoi_ci


def test_random_walk_expectation_paper_value():
    # p = 1 - (11/12)^10 = 0.581...; the 60-frame mean is 1.7122 (A_0 = 1).
    assert _rw_expected_aoi(12, 10, 1, 30, 60) == pytest.approx(1.71222, abs=1e-5)


def test_round_robin_paper_value(paper_instance):
    """U = 10, C = 12, A_0 = 1: the finite-horizon average AoI is exactly the steady 7/6.

    Frame t serves clusters 10t, ..., 10t + 9 (mod 12); the two left out, 10t + 10 and
    10t + 11, were served at frame t - 1 (they lie in 10t - 10, ..., 10t - 1 mod 12), so
    their age is 2. At t = 0 they were never served and have age A_0 + 1 = 2 too. Every
    frame: 10 ages of 1 and 2 of 2, AoI term = 14/12 = 7/6 = 1.1667 (SPEC's figure).
    """
    score = evaluate_policy(make_policy("round-robin", paper_instance), paper_instance, 4)
    assert score.average_aoi == pytest.approx(7 / 6, rel=1e-12)
    np.testing.assert_allclose(score.average_aois, 7 / 6, rtol=1e-12)
    assert score.illegal_moves == 0


def test_round_robin_three_uavs():
    """U = 3, C = 12, A_0 = 1, T = 60: 149/60, below SPEC's steady 2.5.

    Frame 0: 3 ages 1 and 9 never served at age 2 -> 21/12. Frame 1: 3 x 1, 3 x 2, 6 x 3
    -> 27/12. From frame 2 on every frame holds 3 x 1, 3 x 2, 3 x 3, 3 x 4 -> 30/12 = 2.5.
    Mean: (21 + 27 + 58 * 30) / (12 * 60) = 149/60.
    """
    instance = make_instance(Scenario.preset("paper", uavs=3), seed=0)
    score = evaluate_policy(make_policy("round-robin", instance), instance, 2)
    assert Fraction(21 + 27 + 58 * 30, 12 * 60) == Fraction(149, 60)
    assert score.average_aoi == pytest.approx(149 / 60, rel=1e-12)


def test_round_robin_with_binding_cap():
    """U = 1, C = 12, A_max = 5: ages are capped, steady term g(12) / 12 with
    g(I) = sum_{k=1..I} min(k, A_max) = 1 + 2 + 3 + 4 + 8 * 5 = 50.

    Frame t < 11 (cluster t served): served clusters have ages 1..t+1 capped, the 11 - t
    never served have age min(A_0 + t + 1, A_max).
    """
    s = Scenario.preset("paper", uavs=1, a_max=5, horizon=30)
    instance = make_instance(s, seed=0)

    def g(i):
        return sum(min(k, s.a_max) for k in range(1, i + 1))

    terms = [
        (g(t + 1) + (11 - t) * min(s.a_init + t + 1, s.a_max)) if t < 11 else g(12)
        for t in range(s.horizon)
    ]
    expected = float(Fraction(sum(terms), 12 * s.horizon))
    assert g(12) == 50
    score = evaluate_policy(make_policy("round-robin", instance), instance, 1)
    assert score.average_aoi == pytest.approx(expected, rel=1e-12)


def test_round_robin_beats_random_walk(paper_instance):
    rr = evaluate_policy(make_policy("round-robin", paper_instance), paper_instance, 8, seed=0)
    rw = evaluate_policy(make_policy("random-walk", paper_instance), paper_instance, 64, seed=0)
    assert rr.average_aoi + rr.average_aoi_ci < rw.average_aoi - rw.average_aoi_ci


def test_ci_shrinks_with_episodes(small_instance):
    policy = make_policy("random-walk", small_instance)
    few = evaluate_policy(policy, small_instance, episodes=20, seed=0)
    many = evaluate_policy(policy, small_instance, episodes=320, seed=0)
    assert few.episodes == 20 and many.episodes == 320
    assert many.objectives.shape == (320,)
    # sqrt(320 / 20) = 4: the half-width falls by about four.
    assert many.objective_ci < few.objective_ci / 2
    assert many.average_aoi_ci < few.average_aoi_ci / 2
    assert abs(many.objective - few.objective) < few.objective_ci + many.objective_ci


def test_same_seed_same_score(small_instance):
    policy = make_policy("random-walk", small_instance)
    a = evaluate_policy(policy, small_instance, episodes=30, batch_size=8, seed=5)
    b = evaluate_policy(policy, small_instance, episodes=30, batch_size=8, seed=5)
    c = evaluate_policy(policy, small_instance, episodes=30, batch_size=8, seed=6)
    np.testing.assert_array_equal(a.objectives, b.objectives)
    assert a.objective == b.objective and a.objective_ci == b.objective_ci
    assert not np.array_equal(a.objectives, c.objectives)
    summary = a.to_dict()
    assert summary["policy"] == "random-walk" and summary["episodes"] == 30
    assert summary["objective"] == a.objective


def test_score_components(small_instance):
    score = evaluate_policy(make_policy("random-walk", small_instance), small_instance, 10)
    np.testing.assert_allclose(score.objectives, score.average_aois + score.power_terms, rtol=1e-12)
    assert score.average_aoi == pytest.approx(score.average_aois.mean(), rel=1e-12)
    assert score.power_term == pytest.approx(score.power_terms.mean(), rel=1e-12)


def test_evaluate_policy_rejects_bad_counts(small_instance):
    policy = make_policy("random-walk", small_instance)
    with pytest.raises(ValueError):
        evaluate_policy(policy, small_instance, episodes=0)
    with pytest.raises(ValueError):
        evaluate_policy(policy, small_instance, episodes=3, batch_size=0)


@pytest.mark.parametrize("which", ["small_instance", "paper_instance"])
def test_plan_policy_replays_the_plan(request, which, legal_plan):
    instance = request.getfixturevalue(which)
    plan = legal_plan(instance, seed=8)
    exact = evaluate_plan(instance, plan)
    policy = PlanPolicy(plan)
    check_policy(policy, instance)
    score = evaluate_policy(policy, instance, episodes=3, batch_size=2, seed=0)
    np.testing.assert_allclose(score.objectives, exact.objective, rtol=1e-12)
    np.testing.assert_allclose(score.average_aois, exact.average_aoi, rtol=1e-12)
    np.testing.assert_allclose(score.power_terms, exact.mean_power_term, rtol=1e-12)
    assert score.illegal_moves == 0


def test_plan_policy_refuses_a_plan_of_another_shape(small_instance, tiny_instance, legal_plan):
    policy = PlanPolicy(legal_plan(tiny_instance, seed=0))
    with pytest.raises(ValueError):
        evaluate_policy(policy, small_instance, episodes=1)
