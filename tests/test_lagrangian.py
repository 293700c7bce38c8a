"""The trajectory Lagrangian bound: below the exact optimum for any multipliers, equal to the
MILP's LP relaxation at its best, and refusing bad input."""

from __future__ import annotations

import numpy as np
import pytest
from test_bounds import exact_optimum, random_tiny_scenarios

from aoi_opt import Scenario, make_instance
from aoi_opt.bounds import scheduling_bound
from aoi_opt.errors import AoiOptError
from aoi_opt.lagrangian import trajectory_bound, trajectory_lagrangian
from aoi_opt.milp import solve_lp_relaxation, solve_milp

N_RANDOM = 16


@pytest.mark.parametrize("index", range(N_RANDOM))
def test_trajectory_bound_below_exact_optimum_on_random_tiny_instances(index):
    scenario = random_tiny_scenarios(N_RANDOM, seed=11)[index]
    inst = make_instance(scenario, seed=index)
    opt = exact_optimum(inst)
    tol = 1e-9 * max(1.0, abs(opt))
    assert trajectory_bound(inst, iterations=200).bound <= opt + tol
    # Weak duality: any multipliers >= 0 give a valid bound, however poor.
    rng = np.random.default_rng(index)
    for scale in (0.1, 1.0, 10.0):
        mu = rng.exponential(scale, size=(scenario.horizon, scenario.n_clusters))
        assert trajectory_lagrangian(inst, mu) <= opt + tol


@pytest.mark.parametrize("horizon", [6, 12])
def test_trajectory_bound_reaches_the_lp_relaxation_below_the_milp(horizon):
    inst = make_instance(Scenario.preset("small", horizon=horizon), seed=0)
    opt = solve_milp(inst).objective
    lp = solve_lp_relaxation(inst).bound
    res = trajectory_bound(inst, iterations=1500, target=opt)
    assert res.bound <= opt + 1e-9
    assert res.bound <= lp + 1e-7  # the best L equals the LP optimum (module docstring)
    assert res.bound >= lp - 1e-4 * lp  # and the ascent gets there
    assert res.bound >= scheduling_bound(inst).bound - 1e-9
    # The reported multipliers reproduce the reported bound.
    assert trajectory_lagrangian(inst, res.extra["multipliers"]) == pytest.approx(res.bound)


def test_trajectory_bound_bad_input():
    inst = make_instance(Scenario.preset("tiny"), seed=0)
    s = inst.scenario
    with pytest.raises(AoiOptError, match="multipliers"):
        trajectory_lagrangian(inst, -np.ones((s.horizon, s.n_clusters)))
    with pytest.raises(AoiOptError, match="multipliers"):
        trajectory_lagrangian(inst, np.ones(s.horizon))
    with pytest.raises(AoiOptError, match="iterations"):
        trajectory_bound(inst, iterations=0)
    with pytest.raises(AoiOptError, match="time_limit"):
        trajectory_bound(inst, time_limit=0)
