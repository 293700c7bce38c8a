"""The window bounds below the exact optimum on random tiny instances (the plain one also at
least the Lagrangian it is priced by); the stationary-price bound with middle windows, random
starts, initial ages and caps, and on ``small`` between the LP and the MILP's optimum."""

from __future__ import annotations

import numpy as np
import pytest
from test_bounds import exact_optimum, random_tiny_scenarios

from aoi_opt import Scenario, make_instance
from aoi_opt.errors import AoiOptError
from aoi_opt.lagrangian import lagrangian_potentials, trajectory_bound
from aoi_opt.milp import solve_lp_relaxation, solve_milp
from aoi_opt.stationary_bound import stationary_window_bound, union_start_states
from aoi_opt.window_bound import start_states, window_bound

WINDOW_BOUNDS = [
    # (bound, seed of its random tiny scenarios, whether it is at least its Lagrangian)
    pytest.param(window_bound, 5, True, id="window"),
    pytest.param(stationary_window_bound, 7, False, id="stationary"),
]


@pytest.mark.parametrize("index", range(10))
@pytest.mark.parametrize(("bound", "seed", "above_lagrangian"), WINDOW_BOUNDS)
def test_window_bounds_below_exact_optimum_on_random_tiny_instances(
    bound, seed, above_lagrangian, index
):
    scenario = random_tiny_scenarios(10, seed=seed)[index]
    inst = make_instance(scenario, seed=index)
    opt = exact_optimum(inst)
    for window in (1, 2):
        res = bound(inst, window=window, iterations=200)
        assert res.bound <= opt + 1e-7 * max(1.0, opt), (scenario, window, res.bound, opt)
        if above_lagrangian:
            assert res.bound >= res.extra["lagrangian"] - 1e-7 * max(1.0, opt)


def test_union_start_set_contains_each_frames_set():
    inst = make_instance(Scenario.preset("small"), seed=0)
    mu = np.asarray(trajectory_bound(inst, iterations=50).extra["multipliers"])
    age_value, cell_value = lagrangian_potentials(inst, mu)
    prices = (age_value[4], np.where(np.isfinite(cell_value[4]), cell_value[4], 0.0))
    reach = inst.grid.steps_from(inst.start_flat)
    frames = [2, 4, 6]
    union = union_start_states(inst, frames, reach, prices)
    for t in frames:
        fs = start_states(inst, t, reach, prices)
        assert (union.cells >= fs.cells).all() and (union.ages >= fs.ages).all()
        # a cap of the union is one every frame that allows the age has too
        for a in np.flatnonzero(union.age_cap):
            assert not fs.ages[:, a].any() or fs.age_cap[a] > 0


def test_stationary_bound_on_small_between_lp_and_optimum():
    inst = make_instance(Scenario.preset("small"), seed=0)
    opt = solve_milp(inst).objective
    lp = solve_lp_relaxation(inst).bound
    mu = np.asarray(trajectory_bound(inst, iterations=1500, target=opt).extra["multipliers"])
    res = stationary_window_bound(inst, window=3, multipliers=mu)
    assert lp - 1e-6 < res.bound <= opt + 1e-7
    assert sum(row["count"] for row in res.extra["windows"]) == 4  # T = 12 in windows of 3


def test_stationary_bound_bad_input():
    inst = make_instance(Scenario.preset("tiny", horizon=4), seed=0)
    with pytest.raises(AoiOptError, match="window"):
        stationary_window_bound(inst, window=0)
    with pytest.raises(AoiOptError, match="at"):
        stationary_window_bound(inst, window=2, at=9, iterations=10)
