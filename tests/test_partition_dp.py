"""Partition plans: one UAV's group DP is exact (equal to the optimum when U = 1), every
partition plan is legal and replays to at most its DP value, and the search never reports a
plan worse than its start."""

from __future__ import annotations

import numpy as np
import pytest
from test_bounds import exact_optimum, random_tiny_scenarios

from aoi_opt import Scenario, make_instance
from aoi_opt.errors import AoiOptError
from aoi_opt.milp import solve_milp
from aoi_opt.partition_dp import (
    best_periodic_partition,
    group_dp,
    groups_of_plan,
    partition_plan,
    partition_search,
    periodic_costs,
)
from aoi_opt.plan import evaluate_plan


@pytest.mark.parametrize("scenario", random_tiny_scenarios(8, seed=3))
def test_one_uav_group_dp_is_the_optimum(scenario):
    # With one UAV and all clusters in its group, the group DP is P1 itself.
    if scenario.uavs != 1:
        scenario = Scenario.from_dict({**scenario.to_dict(), "uavs": 1})
    inst = make_instance(scenario, seed=1)
    value, moves, clusters = group_dp(inst, range(scenario.n_clusters), inst.start_flat[0])
    opt = exact_optimum(inst)
    assert value / scenario.horizon == pytest.approx(opt, rel=1e-9, abs=1e-12)
    plan, total = partition_plan(inst, [list(range(scenario.n_clusters))])
    assert evaluate_plan(inst, plan).objective == pytest.approx(opt, rel=1e-9, abs=1e-12)


def test_partition_plans_replay_below_their_dp_value():
    inst = make_instance(Scenario.preset("small"), seed=0)
    s = inst.scenario
    rng = np.random.default_rng(0)
    for _ in range(3):
        labels = rng.integers(0, s.uavs, size=s.n_clusters)
        groups = [[k for k in range(s.n_clusters) if labels[k] == u] for u in range(s.uavs)]
        plan, total = partition_plan(inst, groups)
        assert evaluate_plan(inst, plan).objective <= total / s.horizon + 1e-12


def test_age_cap_keeps_plans_legal_and_dp_monotone():
    # A smaller state budget caps ages lower: the DP minimises over fewer plans.
    inst = make_instance(Scenario.preset("small", uavs=1), seed=0)
    group = list(range(inst.scenario.n_clusters))
    start = inst.start_flat[0]
    full = group_dp(inst, group, start)[0]
    capped, moves, clusters = group_dp(inst, group, start, max_states=inst.grid.n_cells * 4**4)
    assert capped >= full - 1e-9


def test_search_improves_greedy_and_replays():
    inst = make_instance(Scenario.preset("small"), seed=0)
    res = partition_search(inst, time_limit=30)
    assert res.objective <= res.extra["start_objective"]
    assert evaluate_plan(inst, res.plan).objective == res.objective
    assert res.objective >= solve_milp(inst).objective - 1e-9
    groups = res.extra["groups"]
    assert sorted(k for grp in groups for k in grp) == list(range(inst.scenario.n_clusters))
    assert groups_of_plan(inst, res.plan) is not None


def test_bad_groups_are_refused():
    inst = make_instance(Scenario.preset("small"), seed=0)
    with pytest.raises(AoiOptError, match="partition"):
        partition_plan(inst, [[0]] + [[] for _ in range(inst.scenario.uavs - 1)])
    with pytest.raises(AoiOptError, match="group"):
        group_dp(inst, [0, 0], 0)


def test_best_periodic_partition_is_the_least_by_enumeration():
    inst = make_instance(Scenario.preset("small"), seed=0)  # C = 4, U = 2: groups of 2
    s = inst.scenario
    costs = periodic_costs(inst, [2])
    best = best_periodic_partition(inst)
    assert sorted(k for grp in best for k in grp) == list(range(s.n_clusters))
    value = sum(costs[tuple(grp)] for grp in best)
    brute = min(costs[g] + costs[tuple(sorted(set(range(4)) - set(g)))] for g in costs)
    assert value == pytest.approx(brute)


def test_periodic_cost_of_one_cluster_is_hovering_at_its_best_cell():
    inst = make_instance(Scenario.preset("small"), seed=0)
    s = inst.scenario
    power = inst.service_power * (s.zeta / s.devices)
    costs = periodic_costs(inst, [1])
    for k in range(s.n_clusters):
        best = power[inst.grid.allowed, k].min()
        assert costs[(k,)] == pytest.approx(inst.cluster_weights[k] + best)


def test_groups_too_large_for_the_state_budget_keep_the_start_plan():
    # K = 2 ages for 4 clusters: no plan keeps the ages within K, so the DP has no plan and
    # the search reports the start plan.
    inst = make_instance(Scenario.preset("small", uavs=1), seed=0)
    small_budget = inst.grid.n_cells * 2**4
    value, moves, _ = group_dp(inst, range(4), inst.start_flat[0], max_states=small_budget)
    assert value == np.inf and (moves == 4).all()
    res = partition_search(inst, time_limit=10, max_states=small_budget)
    assert res.objective == res.extra["start_objective"]
    assert evaluate_plan(inst, res.plan).objective == res.objective
