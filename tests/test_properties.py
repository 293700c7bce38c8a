"""Invariants of the model on random small scenarios, seeds and action sequences (hypothesis)."""

from __future__ import annotations

import numpy as np
from conftest import random_legal_plan
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from aoi_opt import (
    Instance,
    Plan,
    Scenario,
    ScenarioError,
    SwarmSimulator,
    evaluate_plan,
    evaluate_policy,
    make_instance,
)
from aoi_opt.registry import make_policy

SETTINGS = settings(
    max_examples=50,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.filter_too_much],
)


@st.composite
def scenarios(draw):
    """A valid small scenario; invalid draws (no-fly over the start, cut grid) are skipped."""
    gx = draw(st.integers(1, 5))
    gy = draw(st.integers(1, 5))
    cells = [(i, j) for i in range(gx) for j in range(gy)]
    no_fly = draw(st.lists(st.sampled_from(cells), unique=True, max_size=len(cells) // 3))
    a_max = draw(st.integers(1, 6))
    fields = dict(
        grid_x=gx,
        grid_y=gy,
        cell_side=draw(st.sampled_from([50.0, 100.0])),
        devices=draw(st.integers(1, 30)),
        uavs=draw(st.integers(1, 3)),
        a_max=a_max,
        a_init=draw(st.integers(1, a_max)),
        horizon=draw(st.integers(1, 10)),
        # D_c = 1, 4, 10 or 25 at the default packet size and speed.
        rate=draw(st.sampled_from([1.25e6, 5e6, 12.5e6, 31.25e6])),
        duplex=draw(st.sampled_from(["full", "half"])),
        power_unit=draw(st.sampled_from(["mW", "W"])),
        no_fly=no_fly,
        start=draw(st.sampled_from(["bs", "random"])),
    )
    try:
        s = Scenario(**fields)
    except ScenarioError:
        assume(False)
    if draw(st.booleans()):
        weights = draw(
            st.lists(st.floats(0, 10, allow_nan=False), min_size=s.devices, max_size=s.devices)
        )
        s = s.replace(weights=weights)
    return s


@SETTINGS
@given(s=scenarios(), seed=st.integers(0, 2**32 - 1), action_seed=st.integers(0, 2**32 - 1))
def test_rollout_invariants(s, seed, action_seed):
    instance = make_instance(s, seed)
    sim = SwarmSimulator(instance)
    grid = instance.grid
    rng = np.random.default_rng(action_seed)
    batch = 3
    state = sim.reset(batch)
    assert (state.ages == s.a_init).all()
    assert grid.allowed[state.cells].all()
    for _ in range(s.horizon):
        moves = rng.integers(0, 5, size=(batch, s.uavs))  # illegal ones included
        clusters = rng.integers(0, s.n_clusters, size=(batch, s.uavs))
        out = sim.step(state, moves, clusters)
        new = out.state
        # 1 <= A <= A_max.
        assert (new.ages >= 1).all() and (new.ages <= s.a_max).all()
        # No UAV off the grid or in a no-fly cell.
        assert ((new.cells >= 0) & (new.cells < grid.n_cells)).all()
        assert grid.allowed[new.cells].all()
        # Every UAV moved by at most one cell, along an axis.
        for b, u in np.ndindex(batch, s.uavs):
            (i0, j0), (i1, j1) = grid.cell(state.cells[b, u]), grid.cell(new.cells[b, u])
            assert abs(i1 - i0) + abs(j1 - j0) <= 1
            assert out.illegal[b, u] == (not grid.legal[state.cells[b, u], moves[b, u]])
        # A served cluster's age is 1; the others age by one, capped.
        for b in range(batch):
            served = np.zeros(s.n_clusters, dtype=bool)
            served[clusters[b]] = True
            np.testing.assert_array_equal(out.served[b], served)
            expect = np.where(served, 1, np.minimum(state.ages[b] + 1, s.a_max))
            np.testing.assert_array_equal(new.ages[b], expect)
        assert (out.power_term >= 0).all()
        np.testing.assert_allclose(out.cost, out.aoi_term + out.power_term, rtol=1e-12)
        state = new
    assert out.done.all()


@SETTINGS
@given(s=scenarios(), seed=st.integers(0, 2**32 - 1))
def test_same_seed_same_instance_and_rollout(s, seed):
    a, b = make_instance(s, seed), make_instance(s, seed)
    assert a.digest == b.digest
    np.testing.assert_array_equal(a.devices, b.devices)
    np.testing.assert_array_equal(a.cluster_of_device, b.cluster_of_device)
    np.testing.assert_array_equal(a.start_cells, b.start_cells)
    np.testing.assert_array_equal(a.service_power, b.service_power)
    pa, pb = make_policy("random-walk", a), make_policy("random-walk", b)
    ra = evaluate_policy(pa, a, episodes=3, batch_size=2, seed=seed)
    rb = evaluate_policy(pb, b, episodes=3, batch_size=2, seed=seed)
    np.testing.assert_array_equal(ra.objectives, rb.objectives)
    np.testing.assert_array_equal(ra.average_aois, rb.average_aois)


@SETTINGS
@given(s=scenarios(), seed=st.integers(0, 2**32 - 1), plan_seed=st.integers(0, 2**32 - 1))
def test_saved_instance_and_plan_score_the_same(tmp_path_factory, s, seed, plan_seed):
    tmp = tmp_path_factory.mktemp("roundtrip")
    instance = make_instance(s, seed)
    plan = random_legal_plan(instance, plan_seed)
    before = evaluate_plan(instance, plan)
    instance.save(tmp / "instance.json")
    plan.save(tmp / "plan.json")
    inst2, plan2 = Instance.load(tmp / "instance.json"), Plan.load(tmp / "plan.json")
    assert inst2.digest == instance.digest
    after = evaluate_plan(inst2, plan2)
    assert after.objective == before.objective
    assert after.average_aoi == before.average_aoi
    assert after.mean_power_term == before.mean_power_term
    np.testing.assert_array_equal(after.aoi_terms, before.aoi_terms)
    np.testing.assert_array_equal(after.power_terms, before.power_terms)
