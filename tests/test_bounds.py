"""Lower bounds on P1: valid below the exact optimum, tight where they must be, and fast.

The exact optimum of a tiny instance comes from :func:`exact_optimum`, a forward dynamic
programme written here on top of the simulator itself (independent of any solver): the
state is (UAV cells, ages) at a frame, every joint (move, cluster) action is expanded and
stepped, and equal successor states keep their cheapest prefix.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from aoi_opt import Scenario, ScenarioError, SwarmSimulator, evaluate_policy, make_instance
from aoi_opt.bounds import counting_bound, lagrangian, power_floors, scheduling_bound
from aoi_opt.errors import AoiOptError
from baselines import RandomWalk, RoundRobin


def exact_optimum(instance) -> float:
    """Optimum of P1 by exhaustive forward DP over (cells, ages); tiny instances only."""
    sim = SwarmSimulator(instance)
    s = instance.scenario
    actions = np.array(
        list(itertools.product(range(5), range(s.n_clusters), repeat=s.uavs))
    ).reshape(-1, s.uavs, 2)  # (n_actions, U, [move, cluster])
    n_act = len(actions)
    state = sim.reset(1)
    cost = np.zeros(1)
    for _ in range(s.horizon):
        n = state.batch
        rep = lambda a: np.repeat(a, n_act, axis=0)  # noqa: E731
        expanded = type(state)(rep(state.cells), rep(state.ages), rep(state.frame))
        moves = np.tile(actions[..., 0], (n, 1))
        clusters = np.tile(actions[..., 1], (n, 1))
        out = sim.step(expanded, moves, clusters)
        total = rep(cost) + out.cost
        key = np.concatenate([out.state.cells, out.state.ages], axis=1)
        order = np.lexsort((total,) + tuple(key.T[::-1]))  # by key, then by cost
        key, total = key[order], total[order]
        first = np.ones(len(key), dtype=bool)
        first[1:] = (key[1:] != key[:-1]).any(axis=1)
        key, cost = key[first], total[first]
        state = type(state)(
            key[:, : s.uavs], key[:, s.uavs :], np.full(len(key), out.state.frame[0])
        )
    return float(cost.min() / s.horizon)


def random_tiny_scenarios(count: int, seed: int = 0):
    """Valid random tiny scenarios: U = 1 on grids up to 4 x 4 and T <= 6, or U = 2 on grids
    up to 3 x 3 and T <= 3; 1 to 3 clusters, random caps, initial ages, weights, zeta, no-fly
    cell and starts."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        uavs = int(rng.integers(1, 3))
        gx, gy = rng.integers(2, 5 if uavs == 1 else 4, size=2)
        n_clusters = int(rng.integers(1, 4))
        a_max = int(rng.integers(2, 6 if uavs == 1 else 4))
        devices = 25 * n_clusters - int(rng.integers(0, 3))
        weights = rng.random(devices)
        no_fly = [] if rng.random() < 0.3 else [tuple(int(v) for v in rng.integers(0, [gx, gy]))]
        kw = dict(
            grid_x=int(gx),
            grid_y=int(gy),
            devices=devices,
            uavs=uavs,
            a_max=a_max,
            a_init=int(rng.integers(1, a_max + 1)),
            horizon=int(rng.integers(1, 7 if uavs == 1 else 4)),
            zeta=float(rng.choice([0.0, 5.0, 20.0])),
            no_fly=no_fly,
            start="random" if rng.random() < 0.5 else "bs",
            weights=tuple(weights / weights.sum()) if rng.random() < 0.5 else None,
        )
        try:
            out.append(Scenario.preset("tiny", **kw))
        except ScenarioError:
            continue
    return out


N_RANDOM = 40


@pytest.mark.parametrize("index", range(N_RANDOM))
def test_bounds_below_exact_optimum_on_random_tiny_instances(index):
    scenario = random_tiny_scenarios(N_RANDOM)[index]
    inst = make_instance(scenario, seed=index)
    opt = exact_optimum(inst)
    res = scheduling_bound(inst)
    tol = 1e-9 * max(1.0, abs(opt))
    assert res.bound <= opt + tol, (scenario, res.bound, opt)
    assert scheduling_bound(inst, method="subgradient").bound <= opt + tol
    # Weak duality: any multipliers >= 0 give a valid bound.
    lam = np.random.default_rng(index).exponential(0.3, size=scenario.horizon)
    assert lagrangian(inst, lam) <= opt + tol
    # The counting bound is valid and never above the scheduling bound.
    cb = counting_bound(inst).bound
    assert cb <= opt + tol
    assert cb <= res.bound + 1e-7
    if scenario.horizon == 1 and (scenario.uavs == 1 or scenario.start == "bs"):
        # One frame from a common start: the relaxation is exact (module docstring).
        assert res.bound == pytest.approx(opt, rel=1e-9, abs=1e-12)


def brute_force_optimum(instance) -> float:
    """Optimum of P1 by scoring every plan (all (5 C)^(U T) of them) in one batch."""
    sim = SwarmSimulator(instance)
    s = instance.scenario
    actions = np.array(
        list(itertools.product(range(5), range(s.n_clusters), repeat=s.uavs))
    ).reshape(-1, s.uavs, 2)
    plans = np.array(list(itertools.product(range(len(actions)), repeat=s.horizon)))
    state = sim.reset(len(plans))
    total = np.zeros(len(plans))
    for t in range(s.horizon):
        a = actions[plans[:, t]]
        out = sim.step(state, a[..., 0], a[..., 1])
        total += out.cost
        state = out.state
    return float(total.min() / s.horizon)


@pytest.mark.parametrize("index", range(0, N_RANDOM, 3))
def test_exact_dp_matches_brute_force(index):
    scenario = random_tiny_scenarios(N_RANDOM)[index]
    if (5 * scenario.n_clusters) ** (scenario.uavs * scenario.horizon) > 2e5:
        pytest.skip("too many plans to enumerate")
    inst = make_instance(scenario, seed=index)
    assert exact_optimum(inst) == pytest.approx(brute_force_optimum(inst), rel=1e-12)


def test_exact_optimum_matches_a_hand_computation():
    # One UAV, one frame, zeta = 0: serve either cluster, the other ages from A_0 to A_0 + 1.
    s = Scenario.preset("tiny", horizon=1, zeta=0.0, a_init=2)
    inst = make_instance(s, seed=0)
    w = inst.cluster_weights
    assert exact_optimum(inst) == pytest.approx(w.sum() + 2 * w.min())


def test_one_frame_bound_is_exact_on_the_small_preset():
    inst = make_instance(Scenario.preset("small", horizon=1), seed=0)
    assert scheduling_bound(inst).bound == pytest.approx(exact_optimum(inst), rel=1e-9)


def test_one_frame_bound_by_hand_on_the_paper_preset():
    # T = 1 from A_0 = 1: every cluster ends at age 1 (served) or 2. The optimum serves the
    # U clusters of largest w_k - q_k(1) > 0 (one UAV each) and the rest pay p_min(1).
    inst = make_instance(Scenario.preset("paper", horizon=1), seed=0)
    s = inst.scenario
    p = power_floors(inst)[0]
    w = inst.cluster_weights
    saving = np.sort(w - (p - p.min()))[::-1][: s.uavs]
    expected = 2 * w.sum() - saving[saving > 0].sum() + s.uavs * p.min()
    assert scheduling_bound(inst).bound == pytest.approx(expected, rel=1e-12)


def test_bound_is_finite_horizon_aware():
    # From A_0 = 1 every age starts low; the bound for T = 2 must not exceed that of T = 60
    # by steady-state reasoning: it is the exact one-frame cost at T = 1, and grows with T here.
    base = Scenario.preset("small")
    values = [scheduling_bound(make_instance(base.replace(horizon=t), 0)).bound for t in (1, 3, 12)]
    assert values[0] == pytest.approx(exact_optimum(make_instance(base.replace(horizon=1), 0)))
    assert values[0] != pytest.approx(values[2])


@pytest.mark.parametrize("preset", ["small", "paper"])
def test_bound_below_baselines(preset):
    inst = make_instance(Scenario.preset(preset), seed=0)
    bound = scheduling_bound(inst).bound
    assert counting_bound(inst).bound <= bound + 1e-7
    for policy in (RandomWalk(inst), RoundRobin(inst)):
        score = evaluate_policy(policy, inst, episodes=20, seed=1)
        assert bound <= score.objectives.min()


def test_paper_scale_bound_is_tight_to_the_lp():
    # Its speed (about 0.5 s on one core) is a benchmark's business, not a test's.
    inst = make_instance(Scenario.preset("paper"), seed=0)
    res = scheduling_bound(inst)
    assert res.objective is None and res.plan is None
    assert res.extra["lp_value"] is not None
    assert abs(res.extra["dual_gap"]) <= 1e-6 * res.bound
    # It beats the counting bound and the AoI floor that ignores power.
    assert res.bound > counting_bound(inst).bound
    assert res.bound > 14 / 12  # U = 10 of C = 12 served per frame, equal weights


def test_subgradient_never_beats_the_lp_multipliers():
    inst = make_instance(Scenario.preset("small"), seed=0)
    lp = scheduling_bound(inst).bound
    sg = scheduling_bound(inst, method="subgradient", iterations=50).bound
    assert sg <= lp + 1e-9
    assert sg > 0.9 * lp  # and it is not useless


def test_bad_arguments_raise():
    inst = make_instance(Scenario.preset("tiny"), seed=0)
    with pytest.raises(AoiOptError, match="method"):
        scheduling_bound(inst, method="simplex")
    with pytest.raises(AoiOptError, match="iterations"):
        scheduling_bound(inst, iterations=0)
    with pytest.raises(AoiOptError, match="multipliers"):
        lagrangian(inst, -np.ones(inst.scenario.horizon))
