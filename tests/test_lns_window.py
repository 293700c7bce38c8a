"""Neighbourhood search and the window decomposition bound: the search never worsens a plan
and its windows cost exactly what they change; the bound closes most of the LP gap (below the
exact optimum and at least its Lagrangian: ``test_stationary_bound.py``, beside its twin)."""

from __future__ import annotations

import numpy as np
import pytest

from aoi_opt import Scenario, make_instance
from aoi_opt.errors import AoiOptError
from aoi_opt.lagrangian import trajectory_bound
from aoi_opt.lns import improve_plan, plan_states, reoptimise_window, terminal_age_cost
from aoi_opt.milp import build_model, encode_plan, solve_lp_relaxation, solve_milp
from aoi_opt.plan import Plan, evaluate_plan
from aoi_opt.policy import rollout_plan
from aoi_opt.window_bound import window_bound
from baselines.greedy import GreedyPlanner


@pytest.fixture(scope="module")
def small():
    inst = make_instance(Scenario.preset("small"), seed=0)
    return inst, rollout_plan(GreedyPlanner(inst), inst), solve_milp(inst).objective


def test_window_model_prices_the_rest_of_the_plan_exactly(small):
    # Two plans that differ only in frames [t0, t0 + H): the model's objective difference of
    # their windows (end cells and terminal age cost fixed by the rest) is their P1 difference.
    inst, plan, _ = small
    T, t0, H = plan.horizon, 0, 8
    other = reoptimise_window(inst, plan, t0, H, time_limit=60)
    assert other is not None  # greedy is not optimal on this window
    cells, ages = plan_states(inst, plan)
    model = build_model(
        inst,
        start_cells=cells[t0],
        ages0=ages[t0],
        horizon=H,
        end_cells=cells[t0 + H],
        terminal_cost=terminal_age_cost(inst, plan.clusters[t0 + H :]),
    )
    values = []
    for p in (plan, other):
        x = encode_plan(inst, model, Plan(p.moves[t0 : t0 + H], p.clusters[t0 : t0 + H]))
        assert model.violation(x) == 0
        values.append((model.objective_of(x) * H, evaluate_plan(inst, p).objective * T))
    (m0, p0), (m1, p1) = values
    assert m1 < m0
    assert m1 - m0 == pytest.approx(p1 - p0, rel=1e-9, abs=1e-12)


def test_lns_improves_greedy_and_replays(small):
    inst, plan, opt = small
    start = evaluate_plan(inst, plan).objective
    res = improve_plan(inst, plan, window=8, stride=4, time_limit=60)
    assert res.extra["start_objective"] == pytest.approx(start)
    assert opt - 1e-9 <= res.objective < start  # greedy is 1.2% above the optimum here
    assert evaluate_plan(inst, res.plan).objective == res.objective
    # A window of the whole horizon is the exact MILP.
    assert improve_plan(inst, plan, window=plan.horizon).objective == pytest.approx(opt)


def test_lns_bad_input(small):
    inst, plan, _ = small
    with pytest.raises(AoiOptError, match="window"):
        improve_plan(inst, plan, window=0)
    with pytest.raises(AoiOptError, match="stride"):
        improve_plan(inst, plan, window=4, stride=5)
    with pytest.raises(AoiOptError, match="time_limit"):
        improve_plan(inst, plan, time_limit=0)


def test_window_bound_closes_most_of_the_lp_gap_on_small(small):
    inst, _, opt = small
    lp = solve_lp_relaxation(inst).bound
    mu = np.asarray(trajectory_bound(inst, iterations=1500, target=opt).extra["multipliers"])
    res = window_bound(inst, window=4, multipliers=mu)
    assert res.bound <= opt + 1e-7
    # Measured: LP gap 2.5%, window-4 gap 0.6% (shared machine); assert half the LP gap.
    assert opt - res.bound < 0.5 * (opt - lp)
