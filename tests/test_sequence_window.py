"""The window MILP by service sequences: equal to the compact window model with the
Lagrangian's prices (fixed and free starts), never above it with arbitrary prices, the same
after reduced-cost fixing, and the stationary bound it gives below the exact optimum on
random tiny instances."""

from __future__ import annotations

import numpy as np
import pytest
from test_bounds import exact_optimum, random_tiny_scenarios

from aoi_opt import Scenario, make_instance
from aoi_opt.errors import AoiOptError
from aoi_opt.lagrangian import lagrangian_potentials, trajectory_bound
from aoi_opt.milp import FreeStart, build_model
from aoi_opt.sequence_window import sequence_window_model, sequence_window_value
from aoi_opt.stationary_bound import stationary_window_bound
from aoi_opt.window_bound import start_states, window_value


def _window(inst, t0, L, mu):
    """Keyword arguments of the window ``[t0, t0 + L)`` priced by ``mu``'s cost-to-go."""
    av, cv = lagrangian_potentials(inst, mu)
    price = lambda t: (av[t], np.where(np.isfinite(cv[t]), cv[t], 0.0))  # noqa: E731
    kw = {"horizon": L, "terminal_cost": price(t0 + L)[0], "end_cell_cost": price(t0 + L)[1]}
    if t0 > 0:
        kw["free_start"] = start_states(inst, t0, inst.grid.steps_from(inst.start_flat), price(t0))
    return kw


@pytest.fixture(scope="module")
def small():
    inst = make_instance(Scenario.preset("small"), seed=0)
    return inst, np.asarray(trajectory_bound(inst, iterations=300).extra["multipliers"])


@pytest.mark.parametrize("t0, L", [(0, 3), (2, 2), (4, 3)])
def test_equal_to_the_compact_window_with_lagrangian_prices(small, t0, L):
    inst, mu = small
    kw = _window(inst, t0, L, mu)
    compact, _ = window_value(build_model(inst, **kw), None, 1e-9, 1)
    value, status = sequence_window_value(sequence_window_model(inst, **kw), rel_gap=1e-9)
    assert status == "kOptimal"
    assert value == pytest.approx(compact, rel=1e-7, abs=1e-9)


def test_never_above_the_compact_window_with_random_prices(small):
    inst, mu = small
    rng = np.random.default_rng(3)
    kw = _window(inst, 2, 2, mu)
    fs = kw["free_start"]
    kw["free_start"] = FreeStart(
        fs.cells, fs.ages, fs.age_cap, rng.normal(0, 5, fs.cell_cost.shape), fs.age_cost
    )
    kw["terminal_cost"] = rng.normal(0, 5, kw["terminal_cost"].shape)
    kw["terminal_cost"][:, 0] = 0.0
    compact, _ = window_value(build_model(inst, **kw), None, 1e-9, 1)
    value, _ = sequence_window_value(sequence_window_model(inst, **kw), rel_gap=1e-9)
    assert value <= compact + 1e-7 * max(1.0, abs(compact))


def test_reduced_cost_fixing_keeps_the_optimum(small):
    inst, mu = small
    kw = _window(inst, 4, 3, mu)
    direct, _ = sequence_window_value(sequence_window_model(inst, **kw), rel_gap=1e-9)
    fixed, status = sequence_window_value(
        sequence_window_model(inst, **kw), rel_gap=1e-9, direct_columns=5
    )
    assert status == "kOptimal"
    assert fixed == pytest.approx(direct, rel=1e-7, abs=1e-9)


@pytest.mark.parametrize("index", range(10))
def test_stationary_sequence_bound_below_exact_optimum_on_random_tiny_instances(index):
    scenario = random_tiny_scenarios(10, seed=11)[index]
    inst = make_instance(scenario, seed=index)
    opt = exact_optimum(inst)
    for window in (1, 2, 3):
        res = stationary_window_bound(inst, window=window, iterations=200, formulation="sequences")
        assert res.bound <= opt + 1e-7 * max(1.0, opt), (scenario, window, res.bound, opt)


def test_sequence_window_bad_input(small):
    inst, _ = small
    with pytest.raises(AoiOptError, match="horizon"):
        sequence_window_model(inst, horizon=0)
    with pytest.raises(AoiOptError, match="max_columns"):
        sequence_window_model(inst, horizon=12)
    with pytest.raises(AoiOptError, match="formulation"):
        stationary_window_bound(inst, window=2, iterations=10, formulation="dense")
