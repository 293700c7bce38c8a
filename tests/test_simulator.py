"""The batched SwarmSimulator agrees, step by step, with the plain loop of reference_loop.py."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from edge_scenarios import EDGE_SCENARIOS
from reference_loop import LoopSimulator

from aoi_opt import Scenario, SwarmSimulator, make_instance

RTOL = 1e-9

_RNG_WEIGHTS = np.random.default_rng(123)
_WEIGHTS = _RNG_WEIGHTS.exponential(size=100)
_WEIGHTS[::7] = 0.0  # some devices do not count at all

# Each scenario exercises one feature of the model; all are small enough for the loop.
SCENARIOS = {
    # The paper's Table I: 11 x 11, the 2 x 2 no-fly zone, 10 UAVs on 12 clusters.
    "paper": Scenario.preset("paper"),
    # 5 x 5 with a no-fly cell; 2 UAVs, 4 clusters.
    "small-no-fly": Scenario.preset("small"),
    **EDGE_SCENARIOS,  # "a-max-cap", "duplicate-clusters"
    # A random non-negative weight per device (zeros included).
    "unequal-weights": Scenario.preset("small", weights=_WEIGHTS.tolist()),
    # Half duplex: D_c = 12, C = 9, last cluster smaller (100 = 9 * 11 + 1).
    "half-duplex": Scenario.preset("small", duplex="half"),
    # Power in W in the objective.
    "power-w": Scenario.preset("small", power_unit="W", zeta=50.0),
    # Random start cells, more UAVs.
    "random-start": Scenario.preset("small", uavs=4, start="random", horizon=20),
    # D_c = 2 exactly, where float division would give 1.999... (see test_scenario).
    "exact-cluster-size": Scenario(
        grid_x=3,
        grid_y=3,
        cell_side=20.4,
        uav_speed=3.4,
        packet_bits=3e5,
        rate=1e5,
        devices=9,
        uavs=2,
        horizon=15,
        no_fly=[],
    ),
    # A non-square grid, an L-shaped no-fly set, explicit start cells, D not a multiple of D_c.
    "non-square": Scenario(
        grid_x=4,
        grid_y=7,
        devices=61,
        uavs=3,
        a_max=8,
        horizon=25,
        no_fly=[(1, 2), (2, 2), (2, 3)],
        start=[(0, 0), (3, 6), (1, 3)],
    ),
}


def _random_actions(rng, sim, state, n_clusters):
    """Moves biased towards illegal ones and clusters biased towards duplicates, (B, U)."""
    legal = sim.legal_moves(state)  # (B, U, 5)
    moves = rng.integers(0, 5, size=legal.shape[:2])
    for b, u in np.ndindex(*legal.shape[:2]):
        bad = np.flatnonzero(~legal[b, u])
        if bad.size and rng.random() < 0.3:
            moves[b, u] = rng.choice(bad)
    clusters = rng.integers(0, n_clusters, size=legal.shape[:2])
    copy = rng.random(clusters.shape) < 0.3
    clusters = np.where(copy, clusters[:, :1], clusters)  # same cluster as UAV 0
    return moves, clusters


def _close(a, b):
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=RTOL, atol=0)


@pytest.mark.parametrize("batch", [1, 4])
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_batched_matches_loop(name, batch):
    instance = make_instance(SCENARIOS[name], seed=7)
    s = instance.scenario
    sim, ref = SwarmSimulator(instance), LoopSimulator(instance)
    assert sim.n_clusters == ref.n_clusters
    rng = np.random.default_rng(zlib.crc32(f"{name}/{batch}".encode()))
    state, rstate = sim.reset(batch), ref.reset(batch)
    np.testing.assert_array_equal(state.ages, ref.cluster_ages(rstate))
    n_illegal = n_dup = 0
    for t in range(s.horizon):
        moves, clusters = _random_actions(rng, sim, state, s.n_clusters)
        out = sim.step(state, moves, clusters)
        rout = ref.step(rstate, moves, clusters)
        where = f"{name}, B={batch}, frame {t}"
        np.testing.assert_array_equal(out.state.cells, rout.cells_flat, err_msg=where)
        np.testing.assert_array_equal(out.state.ages, ref.cluster_ages(rout.state), err_msg=where)
        np.testing.assert_array_equal(out.state.frame, rout.state.frame, err_msg=where)
        np.testing.assert_array_equal(out.illegal, rout.illegal, err_msg=where)
        np.testing.assert_array_equal(out.legal, rout.legal, err_msg=where)
        np.testing.assert_array_equal(out.served, rout.served, err_msg=where)
        np.testing.assert_array_equal(out.done, rout.done, err_msg=where)
        for field in ("aoi_term", "power_term", "cost", "rewards", "uav_power", "bs_gain"):
            got, want = getattr(out, field), getattr(rout, field)
            assert np.shape(got) == np.shape(want), f"{where}: {field} shape"
            _close(got, want)
        n_illegal += int(rout.illegal.sum())
        n_dup += int(sum(len(set(row)) < len(row) for row in clusters))
        state, rstate = out.state, rout.state
    assert out.done.all()
    # The rollout did exercise what it is meant to test.
    assert n_illegal > 0
    if s.uavs > 1:
        assert n_dup > 0


def test_ages_reach_the_cap():
    """A cluster never served sits at A_max, not above, in both implementations."""
    instance = make_instance(SCENARIOS["a-max-cap"], seed=0)
    sim, ref = SwarmSimulator(instance), LoopSimulator(instance)
    state, rstate = sim.reset(1), ref.reset(1)
    hover, zero = np.full((1, 1), 4), np.zeros((1, 1), dtype=np.int64)
    for _ in range(10):
        out, rout = sim.step(state, hover, zero), ref.step(rstate, hover, zero)
        state, rstate = out.state, rout.state
    assert state.ages.tolist() == [[1, 3]]
    assert ref.cluster_ages(rstate).tolist() == [[1, 3]]


def test_reference_loop_by_hand(tiny_instance):
    """One frame of the reference on the tiny preset, checked against numbers by hand."""
    ref = LoopSimulator(tiny_instance)
    st = ref.reset(1)
    out = ref.step(st, np.array([[0]]), np.array([[1]]))  # north from the BS cell (1, 1)
    assert out.state.cells.tolist() == [[[1, 2]]]
    assert out.cells_flat.tolist() == [[5]]
    ages = ref.cluster_ages(out.state)[0]
    assert ages.tolist() == [2, 1]
    w = tiny_instance.cluster_weights
    assert out.aoi_term[0] == pytest.approx(2 * w[0] + w[1], rel=1e-12)
    # Legal from (1, 2) on 3 x 3 with (2, 2) no-fly: N off grid, S ok, E no-fly, W ok, H ok.
    assert out.legal[0, 0].tolist() == [False, True, False, True, True]
    # A move into the no-fly cell is hover, flagged.
    out2 = ref.step(out.state, np.array([[2]]), np.array([[0]]))
    assert out2.illegal.tolist() == [[True]] and out2.cells_flat.tolist() == [[5]]


def test_step_does_not_mutate_inputs(small_instance):
    sim = SwarmSimulator(small_instance)
    state = sim.reset(3)
    state = sim.step(state, np.full((3, 2), 4), np.array([[0, 1]] * 3)).state
    before = (state.cells.copy(), state.ages.copy(), state.frame.copy())
    moves = np.array([[0, 2], [1, 3], [4, 0]])
    clusters = np.array([[2, 2], [3, 0], [1, 1]])
    m0, c0 = moves.copy(), clusters.copy()
    out = sim.step(state, moves, clusters)
    np.testing.assert_array_equal(state.cells, before[0])
    np.testing.assert_array_equal(state.ages, before[1])
    np.testing.assert_array_equal(state.frame, before[2])
    np.testing.assert_array_equal(moves, m0)
    np.testing.assert_array_equal(clusters, c0)
    # Stepping the same state twice gives the same result.
    again = sim.step(state, moves, clusters)
    np.testing.assert_array_equal(out.state.cells, again.state.cells)
    np.testing.assert_array_equal(out.state.ages, again.state.ages)
    np.testing.assert_array_equal(out.cost, again.cost)


@pytest.mark.parametrize(
    "moves, clusters",
    [
        ([[5, 4]], [[0, 0]]),
        ([[-1, 4]], [[0, 0]]),
        ([[4, 4]], [[4, 0]]),  # C = 4 on the small preset
        ([[4, 4]], [[0, -1]]),
    ],
)
def test_out_of_range_action_raises(small_instance, moves, clusters):
    sim = SwarmSimulator(small_instance)
    with pytest.raises(ValueError):
        sim.step(sim.reset(1), np.array(moves), np.array(clusters))


@pytest.mark.parametrize("shape", [(2, 3), (1, 2), (2,)])
def test_wrong_action_shape_raises(small_instance, shape):
    sim = SwarmSimulator(small_instance)
    with pytest.raises(ValueError):
        sim.step(sim.reset(2), np.full(shape, 4), np.zeros(shape, dtype=np.int64))


@pytest.mark.parametrize("moves, clusters", [([[4.7, 4.0]], [[0, 1]]), ([[4, 4]], [[0.9, 1]])])
def test_fractional_actions_raise(small_instance, moves, clusters):
    sim = SwarmSimulator(small_instance)
    with pytest.raises(ValueError):
        sim.step(sim.reset(1), np.array(moves), np.array(clusters))


def test_reset_rejects_empty_batch(small_instance):
    with pytest.raises(ValueError):
        SwarmSimulator(small_instance).reset(0)
