"""The exact MILP of P1 and its LP relaxation, checked against the DP oracle and the simulator."""

from __future__ import annotations

import numpy as np
import pytest

from aoi_opt import (
    AoiOptError,
    Plan,
    Scenario,
    ScenarioError,
    SwarmSimulator,
    SwarmState,
    evaluate_plan,
    evaluate_policy,
    make_instance,
)
from aoi_opt.bounds import counting_bound, scheduling_bound
from aoi_opt.dp import solve_dp
from aoi_opt.milp import (
    build,
    build_model,
    decode,
    decode_values,
    encode_plan,
    solve_lp_relaxation,
    solve_milp,
)
from aoi_opt.references import (
    OPTIMAL,
    TIME_LIMIT,
    TIME_LIMIT_NO_SOLUTION,
    ReferenceResult,
    relative_gap,
)
from aoi_opt.registry import make_policy, policy_names

TOL = 1e-6
#: Planners whose objective must never beat the optimum (those registered are used).
PLANNERS = ("round-robin", "random-walk", "greedy", "graph", "mpc")
PLANNER_OPTIONS = {"mpc": {"window": 2}}


def random_tiny_scenario(seed: int) -> Scenario:
    """A random tiny scenario: 3x3, 3x2 or 2x3 cells, maybe a no-fly cell, U in {1, 2},
    C in {2, 3}, A_max 3..4, T 3..5, sometimes random weights, start, A_0 and zeta."""
    rng = np.random.default_rng(seed)
    for _ in range(100):
        gx, gy = [(3, 3), (3, 2), (2, 3)][rng.integers(3)]
        n_clusters = int(rng.integers(2, 4))
        devices = int(rng.integers(25 * (n_clusters - 1) + 1, 25 * n_clusters + 1))  # D_c = 25
        a_max = int(rng.integers(3, 5))
        fields = dict(
            grid_x=gx,
            grid_y=gy,
            devices=devices,
            uavs=int(rng.integers(1, 3)),
            a_max=a_max,
            a_init=int(rng.integers(1, a_max + 1)) if rng.random() < 0.3 else 1,
            horizon=int(rng.integers(3, 6)),
            no_fly=[[int(rng.integers(gx)), int(rng.integers(gy))]] if rng.random() < 0.7 else [],
            start="random" if rng.random() < 0.4 else "bs",
            zeta=float(rng.choice([5.0, 40.0])),
        )
        if rng.random() < 0.4:
            fields["weights"] = (rng.random(devices) * 2 / devices).tolist()
        try:
            return Scenario.preset("small", **fields)
        except ScenarioError:  # the no-fly cell cut the grid or covered the BS
            continue
    raise RuntimeError("no valid random scenario")  # pragma: no cover


def assert_honest(instance, res: ReferenceResult):
    """Whatever the status: a plan exactly when an objective, the objective is the replay,
    the bound never exceeds it, and the gap is theirs."""
    assert (res.plan is None) == (res.objective is None)
    if res.plan is not None:
        assert evaluate_plan(instance, res.plan).objective == pytest.approx(
            res.objective, abs=1e-12
        )
    if res.bound is not None and res.objective is not None:
        assert res.bound <= res.objective + 1e-12
    assert res.gap == relative_gap(res.objective, res.bound)
    if res.status == OPTIMAL:
        assert res.plan is not None and res.gap <= 1e-6


# ---------------------------------------------------------------------- the oracle
@pytest.mark.parametrize("seed", range(24))
def test_milp_equals_dp_and_bounds_order(seed):
    inst = make_instance(random_tiny_scenario(seed), seed=seed)
    dp = solve_dp(inst)
    milp = solve_milp(inst)
    lp = solve_lp_relaxation(inst)
    assert milp.status == OPTIMAL and dp.status == OPTIMAL and lp.status == OPTIMAL
    assert milp.objective == pytest.approx(dp.objective, abs=TOL)
    # the model's own objective reproduces the replay
    assert milp.extra["model_objective"] == pytest.approx(milp.objective, abs=TOL)
    assert_honest(inst, milp)
    # every bound <= the optimum <= every planner's objective
    for bound in (
        lp.bound,
        milp.bound,
        dp.bound,
        scheduling_bound(inst).bound,
        counting_bound(inst).bound,
    ):
        assert bound <= dp.objective + 1e-9
    names = [n for n in PLANNERS if n in policy_names()]
    assert "round-robin" in names
    for name in names:
        policy = make_policy(name, inst, **PLANNER_OPTIONS.get(name, {}))
        score = evaluate_policy(policy, inst, episodes=4, batch_size=4, seed=seed)
        assert score.objectives.min() >= dp.objective - 1e-9, name


def test_lp_relaxation_is_strictly_weaker_somewhere():
    """The LP is a bound, not the optimum: on the small preset at T = 4 it leaves a gap."""
    inst = make_instance(Scenario.preset("small", horizon=4), seed=0)
    lp = solve_lp_relaxation(inst)
    milp = solve_milp(inst)
    assert lp.plan is None and lp.objective is None
    assert lp.bound < milp.objective - 1e-4
    assert milp.bound <= milp.objective


# ---------------------------------------------------------------------- the model itself
@pytest.mark.parametrize("seed", range(6))
def test_model_scores_every_legal_plan_as_the_simulator(seed, legal_plan):
    inst = make_instance(random_tiny_scenario(100 + seed), seed=seed)
    model = build_model(inst)
    for k in range(5):
        plan = legal_plan(inst, seed=k)
        x = encode_plan(inst, model, plan)
        assert model.violation(x) == 0.0
        assert model.objective_of(x) == pytest.approx(
            evaluate_plan(inst, plan).objective, abs=1e-12
        )
        back = decode_values(inst, model, x)
        assert evaluate_plan(inst, back).objective == pytest.approx(
            evaluate_plan(inst, plan).objective, abs=1e-12
        )


def test_served_cluster_is_always_reset():
    """Exactness at every feasible point: a point that serves a cluster but keeps its age
    (s = 0 while some y > 0) violates the model."""
    inst = make_instance(Scenario.preset("tiny", horizon=1), seed=0)
    model = build_model(inst)
    plan = Plan(np.full((1, 1), 4), np.zeros((1, 1), dtype=int))
    x = encode_plan(inst, model, plan)
    assert model.violation(x) == 0.0
    s0 = model.s_index[1, 0]
    a0 = inst.scenario.a_init
    x[s0] = 0.0
    x[model.q_index[1, 0, a0]] = 0.0
    x[model.r_index[1, 0, a0]] = 1.0
    assert model.violation(x) >= 1.0 - 1e-12


def test_window_model_matches_a_manual_rollout(legal_plan):
    """Receding-horizon windows: another start, other ages, a shorter horizon."""
    inst = make_instance(Scenario.preset("small", horizon=8), seed=3)
    s = inst.scenario
    cells0 = np.array([0, 7])
    ages0 = np.array([6, 1, 3, 2])
    model = build_model(inst, start_cells=cells0, ages0=ages0, horizon=4)
    assert not model.full
    sim = SwarmSimulator(inst)
    rng = np.random.default_rng(0)
    state = SwarmState(cells0[None], ages0[None], np.zeros(1, dtype=np.int64))
    moves, clusters, cost = [], [], 0.0
    for _ in range(4):
        legal = sim.legal_moves(state)[0]
        m = np.array([rng.choice(np.flatnonzero(row)) for row in legal])
        k = rng.integers(0, s.n_clusters, s.uavs)
        out = sim.step(state, m[None], k[None])
        cost += out.cost[0]
        moves.append(m)
        clusters.append(k)
        state = out.state
    x = encode_plan(inst, model, Plan(np.array(moves), np.array(clusters)))
    assert model.violation(x) == 0.0
    assert model.objective_of(x) == pytest.approx(cost / 4, abs=1e-12)
    res = solve_milp(inst, start_cells=cells0, ages0=ages0, horizon=4)
    assert res.status == OPTIMAL and res.plan.horizon == 4
    assert res.objective <= cost / 4 + 1e-9


# ---------------------------------------------------------------------- backends and options
def test_cvxpy_backend_build_and_decode_agree():
    inst = make_instance(Scenario.preset("tiny", uavs=2, devices=75, horizon=4), seed=2)
    direct = solve_milp(inst)
    via = solve_milp(inst, backend="cvxpy")
    assert via.status == OPTIMAL and via.extra["backend"] == "cvxpy"
    assert via.objective == pytest.approx(direct.objective, abs=TOL)
    assert via.bound == pytest.approx(direct.bound, abs=TOL)
    problem, variables = build(inst)
    import cvxpy as cp

    problem.solve(solver=cp.HIGHS, mip_rel_gap=1e-9)
    assert problem.value == pytest.approx(direct.objective, abs=TOL)
    assert variables["y"].shape == (
        variables.model.blocks["y"].stop - variables.model.blocks["y"].start,
    )
    plan = decode(inst, variables)
    assert evaluate_plan(inst, plan).objective == pytest.approx(direct.objective, abs=TOL)


def test_warm_start_keeps_the_optimum():
    inst = make_instance(Scenario.preset("tiny", uavs=2, devices=75, horizon=5), seed=4)
    cold = solve_milp(inst)
    rr = make_policy("round-robin", inst)
    sim = SwarmSimulator(inst)
    rr.reset(sim, 1, np.random.default_rng(0))
    state, moves, clusters = sim.reset(1), [], []
    for _ in range(inst.scenario.horizon):
        m, k = rr.act(state)
        state = sim.step(state, m, k).state
        moves.append(m[0])
        clusters.append(k[0])
    warm = solve_milp(inst, warm_start=Plan(np.array(moves), np.array(clusters)))
    assert warm.extra["warm_start"] and warm.status == OPTIMAL
    assert warm.objective == pytest.approx(cold.objective, abs=TOL)
    assert warm.extra["warm_start_objective"] >= warm.objective - 1e-9


def test_solve_milp_warm_starts_from_greedy_by_default(tiny_instance):
    from aoi_opt.policy import rollout_plan
    from aoi_opt.registry import make_policy

    res = solve_milp(tiny_instance)
    greedy = rollout_plan(make_policy("greedy", tiny_instance), tiny_instance)
    assert res.extra["warm_start"] and res.status == OPTIMAL
    assert res.extra["warm_start_objective"] == pytest.approx(greedy.meta["objective"], abs=1e-9)
    assert not solve_milp(tiny_instance, warm_start=None).extra["warm_start"]


@pytest.mark.parametrize("backend", ["highs", "cvxpy"])
def test_time_limit_reports_honestly(small_instance, backend):
    """A limit hit before any incumbent claims no plan (HiGHS's all-zero "solution" is not
    read); a later limit returns the incumbent, replayed, with a consistent bound and gap."""
    first = solve_milp(small_instance, time_limit=1e-3, backend=backend, warm_start=None)
    assert first.status == TIME_LIMIT_NO_SOLUTION
    assert first.plan is None and first.objective is None and first.gap is None
    assert first.to_dict()["plan"] is None
    later = solve_milp(small_instance, time_limit=0.4, backend=backend)
    assert later.status in (TIME_LIMIT, TIME_LIMIT_NO_SOLUTION, OPTIMAL)
    assert_honest(small_instance, later)
    if later.status == TIME_LIMIT:
        assert later.extra["max_violation"] <= 1e-6


# ---------------------------------------------------------------------- refusals
def test_refuses_an_instance_too_large(paper_instance):
    with pytest.raises(AoiOptError, match="mpc"):
        solve_milp(paper_instance)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"time_limit": 0}, "time_limit"),
        ({"rel_gap": -1}, "gap"),
        ({"threads": 0}, "threads"),
        ({"backend": "gurobi"}, "backend"),
        ({"horizon": 0}, "horizon"),
        ({"ages0": [0, 1]}, "ages0"),
        ({"start_cells": [8]}, "start_cells"),  # (2, 2) is the tiny preset's no-fly cell
    ],
)
def test_bad_arguments_are_refused(tiny_instance, kwargs, match):
    with pytest.raises(AoiOptError, match=match):
        solve_milp(tiny_instance, **kwargs)


def test_illegal_warm_start_is_refused(tiny_instance):
    s = tiny_instance.scenario
    plan = Plan(
        np.full((s.horizon, 1), 1), np.zeros((s.horizon, 1), dtype=int)
    )  # south, off the grid
    with pytest.raises(AoiOptError, match="illegal"):
        solve_milp(tiny_instance, warm_start=plan)


# ---------------------------------------------------------------------- receding horizon
def test_receding_horizon_policy():
    from aoi_opt import check_policy
    from baselines.mpc import RecedingHorizon

    inst = make_instance(Scenario.preset("tiny", uavs=2, devices=75, horizon=5), seed=4)
    opt = solve_dp(inst).objective
    check_policy(RecedingHorizon(inst, window=2), inst, batch=2)
    full = RecedingHorizon(inst, window=5, replan_every=5, time_limit=None)
    assert evaluate_policy(full, inst, episodes=1).objective == pytest.approx(opt, abs=TOL)
    assert full.solves == 1
    short = RecedingHorizon(inst, window=2, replan_every=1)
    score = evaluate_policy(short, inst, episodes=3, batch_size=3)
    assert score.objective >= opt - 1e-9 and score.illegal_moves == 0
    assert short.solves == inst.scenario.horizon  # identical episodes are solved once
    with pytest.raises(AoiOptError, match="replan_every"):
        RecedingHorizon(inst, window=2, replan_every=3)


def test_thread_count_can_change_between_solves(tiny_instance):
    """HiGHS sizes one global scheduler per process; a new thread count must still solve."""
    one = solve_milp(tiny_instance, threads=1)
    two = solve_milp(tiny_instance, threads=2)
    assert one.status == two.status == OPTIMAL
    assert two.objective == pytest.approx(one.objective, abs=TOL)
