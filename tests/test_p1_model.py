"""The readable cvxpy model of P1: its optimum equals the fast path's on the small suite, an
edit changes it as it should, and Clarabel cross-checks the fast path's LP relaxation."""

from __future__ import annotations

import cvxpy as cp
import pytest
from test_bounds import random_tiny_scenarios

from aoi_opt import Scenario, evaluate_plan, make_instance
from aoi_opt.errors import AoiOptError
from aoi_opt.milp import build, solve_lp_relaxation, solve_milp
from aoi_opt.p1_model import build_p1_model, solve_p1_model

SUITE = [
    Scenario.preset("tiny"),
    Scenario.preset("tiny", uavs=2, devices=75, horizon=3),
    Scenario.preset("small", horizon=2),
    *random_tiny_scenarios(6, seed=3),
]


@pytest.mark.parametrize("index", range(len(SUITE)))
def test_readable_model_equals_the_fast_path(index):
    inst = make_instance(SUITE[index], seed=index)
    fast = solve_milp(inst)
    res = solve_p1_model(inst)
    assert res.status == "optimal"
    assert res.objective == pytest.approx(fast.objective, rel=1e-7, abs=1e-9)
    assert res.extra["model_objective"] == pytest.approx(res.objective, rel=1e-6, abs=1e-9)
    assert evaluate_plan(inst, res.plan).objective == res.objective


def test_an_added_constraint_re_solves():
    # Forbid UAV 0 from hovering at its start after frame 1: the optimum can only rise.
    inst = make_instance(Scenario.preset("tiny", horizon=3), seed=0)
    model = build_p1_model(inst)
    base = solve_p1_model(inst, model).objective
    l0 = model.variables["l"][0]
    col = list(model.cells).index(int(inst.start_flat[0]))
    edited = cp.Problem(model.problem.objective, [*model.problem.constraints, l0[1:, col] == 0])
    model.problem = edited
    res = solve_p1_model(inst, model)
    assert res.objective >= base - 1e-9
    cell = int(inst.start_flat[0])  # the plan obeys the new rule: UAV 0 is never back there
    for t in range(3):
        cell = int(inst.grid.next_cell[cell, res.plan.moves[t, 0]])
        assert cell != int(inst.start_flat[0])


def test_readable_model_refuses_large_instances():
    with pytest.raises(AoiOptError, match="too large"):
        build_p1_model(make_instance(Scenario.preset("paper"), seed=0))


@pytest.mark.parametrize("preset", ["tiny", "small"])
def test_clarabel_cross_checks_the_lp_relaxation(preset):
    inst = make_instance(Scenario.preset(preset), seed=0)
    problem, _ = build(inst, relax=True)
    problem.solve(solver=cp.CLARABEL)
    assert problem.value == pytest.approx(solve_lp_relaxation(inst).bound, rel=1e-6)
