"""The DP oracle, checked against brute force over every plan."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from aoi_opt import AoiOptError, Scenario, SwarmSimulator, evaluate_plan, make_instance
from aoi_opt.dp import solve_dp
from aoi_opt.references import OPTIMAL


def brute_force(instance) -> float:
    """Minimum of P1 over every sequence of joint (move, cluster) actions, by replaying all
    of them at once in the simulator (an illegal move is hover, so the minimum is that of the
    legal plans)."""
    s = instance.scenario
    per_frame = list(itertools.product(range(5), range(s.n_clusters)))
    joint = list(itertools.product(per_frame, repeat=s.uavs))  # one frame, all UAVs
    plans = list(itertools.product(range(len(joint)), repeat=s.horizon))
    moves = np.array([[[joint[a][u][0] for u in range(s.uavs)] for a in p] for p in plans])
    clusters = np.array([[[joint[a][u][1] for u in range(s.uavs)] for a in p] for p in plans])
    sim = SwarmSimulator(instance)
    state = sim.reset(len(plans))
    total = np.zeros(len(plans))
    for t in range(s.horizon):
        out = sim.step(state, moves[:, t], clusters[:, t])
        total += out.cost
        state = out.state
    return float(total.min() / s.horizon)


CASES = [
    dict(uavs=1, devices=50, horizon=3, a_max=3),
    dict(uavs=1, devices=50, horizon=3, a_max=2, a_init=2, start="random"),
    dict(uavs=1, devices=60, horizon=3, a_max=4, weights=list(np.linspace(0, 0.04, 60))),
    dict(uavs=2, devices=50, horizon=2, a_max=3),
    dict(uavs=2, devices=40, horizon=2, a_max=3, start=[[2, 0], [0, 1]], zeta=50.0),
]


@pytest.mark.parametrize("fields", CASES)
def test_dp_equals_brute_force(fields):
    inst = make_instance(Scenario.preset("tiny", **fields), seed=1)
    res = solve_dp(inst)
    assert res.status == OPTIMAL and res.method == "dp"
    assert res.objective == pytest.approx(brute_force(inst), abs=1e-9)
    assert evaluate_plan(inst, res.plan).objective == res.objective
    assert res.extra["dp_value"] == pytest.approx(res.objective, abs=1e-9)
    assert res.bound <= res.objective and res.gap == pytest.approx(0.0, abs=1e-12)


def test_dp_plan_follows_uavs_that_start_apart():
    """Sorted states must be mapped back to the right UAVs: two UAVs in unsorted start cells."""
    sc = Scenario.preset("tiny", uavs=2, devices=75, horizon=5, start=[[2, 1], [0, 0]])
    inst = make_instance(sc, seed=0)
    res = solve_dp(inst)
    assert res.plan.moves.shape == (5, 2)
    assert evaluate_plan(inst, res.plan).objective == pytest.approx(res.extra["dp_value"], abs=1e-9)


def test_dp_refuses_beyond_its_budget(small_instance):
    with pytest.raises(AoiOptError, match="milp"):
        solve_dp(small_instance)
    tiny = make_instance(Scenario.preset("tiny"), seed=0)
    with pytest.raises(AoiOptError, match="too large"):
        solve_dp(tiny, max_transitions=50)
