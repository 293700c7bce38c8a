"""The graph and greedy planners: conformance, quality against the baselines and the bound,
exact replay of their plans, and legal paths."""

from __future__ import annotations

import numpy as np
import pytest

from aoi_opt import (
    Scenario,
    SwarmSimulator,
    check_policy,
    evaluate_plan,
    evaluate_policy,
    make_instance,
)
from aoi_opt.bounds import scheduling_bound
from aoi_opt.errors import AoiOptError
from baselines import RandomWalk
from baselines.graph_planner import GraphPlanner, greedy_match, shortest_path_moves
from baselines.greedy import GreedyPlanner

PLANNERS = [GreedyPlanner, GraphPlanner]
PRESETS = ["tiny", "small", "paper"]


@pytest.fixture(scope="module")
def instances():
    return {p: make_instance(Scenario.preset(p), seed=0) for p in PRESETS}


@pytest.fixture(scope="module")
def bounds(instances):
    return {p: scheduling_bound(inst).bound for p, inst in instances.items()}


@pytest.mark.parametrize("cls", PLANNERS)
@pytest.mark.parametrize("preset", PRESETS)
def test_check_policy(cls, preset, instances):
    check_policy(cls(instances[preset]), instances[preset])


@pytest.mark.parametrize("cls", PLANNERS)
def test_check_policy_on_odd_instances(cls):
    # More UAVs than clusters, random starts, several no-fly cells, unequal weights.
    rng = np.random.default_rng(3)
    scenarios = [
        Scenario.preset("small", uavs=6, start="random"),
        Scenario.preset("small", no_fly=[[1, 1], [1, 2], [3, 3]], weights=tuple(rng.random(100))),
        Scenario.preset("paper", uavs=3, horizon=15),
    ]
    for s in scenarios:
        inst = make_instance(s, seed=1)
        check_policy(cls(inst), inst)


@pytest.mark.parametrize("cls", PLANNERS)
@pytest.mark.parametrize("preset", ["small", "paper"])
def test_planners_beat_random_walk_and_respect_the_bound(cls, preset, instances, bounds):
    inst = instances[preset]
    planner = evaluate_policy(cls(inst), inst, episodes=4)
    rw = evaluate_policy(RandomWalk(inst), inst, episodes=200, seed=0)
    assert planner.illegal_moves == 0
    assert planner.objective < 0.75 * rw.objective
    assert planner.average_aoi < rw.average_aoi
    assert bounds[preset] <= planner.objective
    # Deterministic: every episode scores the same.
    assert np.ptp(planner.objectives) == 0


@pytest.mark.parametrize("cls", PLANNERS)
@pytest.mark.parametrize("preset", PRESETS)
def test_plan_replays_to_the_policy_score(cls, preset, instances):
    inst = instances[preset]
    planner = cls(inst)
    plan = planner.plan(inst)
    assert plan.instance_digest == inst.digest
    assert plan.moves.shape == (inst.scenario.horizon, inst.scenario.uavs)
    replay = evaluate_plan(inst, plan)
    score = evaluate_policy(planner, inst, episodes=2)
    assert replay.objective == pytest.approx(score.objective, rel=1e-12)
    assert replay.objective == pytest.approx(plan.meta["objective"], rel=1e-12)
    assert plan.meta["method"] == planner.name


def test_graph_paths_never_enter_no_fly_cells():
    s = Scenario.preset("paper", no_fly=[[7, 7], [7, 8], [8, 7], [8, 8], [2, 5], [3, 5], [4, 5]])
    inst = make_instance(s, seed=2)
    grid = inst.grid
    steps, first = shortest_path_moves(grid)
    free = np.flatnonzero(grid.allowed)
    # Following first moves from every free cell to every free cell: legal, shortest, arrives.
    for a in free:
        cell = np.full(free.size, a)
        for _ in range(int(steps[a, free].max())):
            move = first[cell, free]
            assert grid.legal[cell, move].all()
            cell = grid.next_cell[cell, move]
            assert grid.allowed[cell].all()
        assert np.array_equal(cell, free)
    # Along the planner's own episode.
    planner = GraphPlanner(inst)
    sim = SwarmSimulator(inst)
    planner.reset(sim, 2, np.random.default_rng(0))
    state = sim.reset(2)
    for _ in range(s.horizon):
        out = sim.step(state, *planner.act(state))
        assert not out.illegal.any()
        assert grid.allowed[out.state.cells].all()
        state = out.state
    # Every UAV ends at its home.
    assert np.array_equal(state.cells[0], planner.homes)


def test_graph_groups_are_balanced(instances):
    inst = instances["paper"]
    planner = GraphPlanner(inst)
    sizes = np.bincount(planner.groups, minlength=inst.scenario.uavs)
    assert sizes.max() - sizes.min() <= 1 and sizes.sum() == inst.scenario.n_clusters


def test_greedy_match_takes_best_pairs_first():
    value = np.array([[[5.0, 4.0], [4.5, 0.0], [3.0, 1.0]]])  # (1, U=3, C=2)
    fallback = np.array([[0.0, -1.0, 2.0]])
    fallback_cluster = np.array([[1, 1, 0]])
    # (u0, k0) = 5 is fixed first; then u2's fallback (2.0, cluster 0) beats every pair left;
    # u1 is left with k1 (0.0), better than its fallback (-1.0).
    assert greedy_match(value, fallback, fallback_cluster).tolist() == [[0, 1, 0]]


def test_greedy_is_optimal_for_one_frame():
    # With H = 1 the assignment is the exact one-frame optimum; the bound is exact at T = 1
    # from a common start, so the two must meet.
    for preset in ("small", "paper"):
        inst = make_instance(Scenario.preset(preset, horizon=1), seed=0)
        score = evaluate_policy(GreedyPlanner(inst), inst, episodes=1)
        assert score.objective == pytest.approx(scheduling_bound(inst).bound, rel=1e-9)


def test_greedy_batches_distinct_states():
    # A batch of different states is solved per state: each row equals its solo decision.
    inst = make_instance(Scenario.preset("small"), seed=0)
    sim = SwarmSimulator(inst)
    planner = GreedyPlanner(inst)
    planner.reset(sim, 4, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    state = sim.reset(4)
    free = np.flatnonzero(inst.grid.allowed)
    cells = rng.choice(free, size=(4, inst.scenario.uavs))
    ages = rng.integers(1, inst.scenario.a_max + 1, size=(4, inst.scenario.n_clusters))
    cells[3], ages[3] = cells[0], ages[0]
    state = type(state)(cells, ages, np.array([0, 3, 5, 0]))
    moves, clusters = planner.act(state)
    for b in range(4):
        one = type(state)(cells[b : b + 1], ages[b : b + 1], state.frame[b : b + 1])
        m, k = planner.act(one)
        assert np.array_equal(m[0], moves[b]) and np.array_equal(k[0], clusters[b])
    assert np.array_equal(moves[3], moves[0])


def test_planners_refit_to_another_instance(instances):
    # Built for one instance, run on another: tables follow the simulator's instance.
    planner = GreedyPlanner(instances["small"])
    other = make_instance(Scenario.preset("small"), seed=5)
    plan = planner.plan(other)
    assert evaluate_plan(other, plan).objective == pytest.approx(plan.meta["objective"])


def test_bad_options_raise(instances):
    with pytest.raises(AoiOptError, match="lookahead"):
        GreedyPlanner(instances["tiny"], lookahead=0)
    with pytest.raises(AoiOptError, match="seed"):
        GraphPlanner(instances["tiny"], seed=0.5)
    with pytest.raises(AoiOptError, match="Instance"):
        GreedyPlanner(None)
