"""The torch simulator gives the numpy simulator's frames: equal states and masks, float results
within the stated bound (``TorchSwarmSimulator.rtol``), on the CPU and on CUDA where present."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
import torch
from edge_scenarios import EDGE_SCENARIOS

from aoi_opt import Scenario, SwarmSimulator, make_instance
from aoi_opt.torch_simulator import TorchSwarmSimulator, TorchSwarmState, usable_device

_WEIGHTS = np.random.default_rng(5).exponential(size=100)
_WEIGHTS[::7] = 0.0  # some devices do not count at all

SCENARIOS = {
    # 3 x 3 with a no-fly cell, one UAV.
    "tiny": Scenario.preset("tiny"),
    # 5 x 5 with a no-fly cell; 2 UAVs, 4 clusters.
    "small": Scenario.preset("small"),
    # The paper's Table I: 11 x 11, the 2 x 2 no-fly zone, 10 UAVs on 12 clusters.
    "paper-u10": Scenario.preset("paper"),
    # The paper's instance at U = 3 (Table II), random start cells.
    "paper-u3-random-start": Scenario.preset("paper", uavs=3, start="random"),
    **EDGE_SCENARIOS,  # "a-max-cap", "duplicate-clusters"
    # Unequal weights (zeros included), half duplex (C = 9, last cluster smaller).
    "weights-half-duplex": Scenario.preset("small", weights=_WEIGHTS.tolist(), duplex="half"),
}

EXACT_STATE = ("cells", "ages", "frame")
EXACT_RESULT = ("served", "illegal", "legal", "done")
LOOKED_UP = ("uav_power", "bs_gain")  # gathers from one table: equal in float64
SUMMED = ("aoi_term", "power_term", "cost", "rewards")  # sums: equal up to their order

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def _actions(rng, legal: np.ndarray, n_clusters: int):
    """Moves biased towards illegal ones, clusters towards duplicates; (B, U) each."""
    b, u, _ = legal.shape
    moves = rng.integers(0, 5, size=(b, u))
    # With probability 0.4 a uniformly drawn illegal move, where the cell has one.
    score = np.where(~legal, rng.random(legal.shape), -1.0)
    has_bad = (~legal).any(axis=2)
    moves = np.where(has_bad & (rng.random((b, u)) < 0.4), score.argmax(axis=2), moves)
    clusters = rng.integers(0, n_clusters, size=(b, u))
    clusters = np.where(rng.random((b, u)) < 0.3, clusters[:, :1], clusters)
    return moves, clusters


def _assert_frame(got, want, rtol: float, exact_floats: bool, where: str):
    for name in EXACT_STATE:
        np.testing.assert_array_equal(
            getattr(got.state, name), getattr(want.state, name), err_msg=f"{where}: {name}"
        )
    for name in EXACT_RESULT:
        a, b = getattr(got, name), getattr(want, name)
        assert a.dtype == b.dtype and a.shape == b.shape, f"{where}: {name} dtype or shape"
        np.testing.assert_array_equal(a, b, err_msg=f"{where}: {name}")
    for name in LOOKED_UP + SUMMED:
        a, b = getattr(got, name), getattr(want, name)
        assert a.shape == b.shape, f"{where}: {name} shape {a.shape} != {b.shape}"
        if exact_floats and name in LOOKED_UP:
            np.testing.assert_array_equal(a, b, err_msg=f"{where}: {name}")
        else:  # every term is non-negative: a relative bound holds
            diff = np.abs(a.astype(np.float64) - b)
            assert (diff <= rtol * np.abs(b)).all(), f"{where}: {name} off by {diff.max():.3g}"


def _play(name: str, batch: int, device: str, dtype, as_numpy_input: bool = False) -> dict:
    """One full episode of both simulators on the same actions; counts of what it exercised."""
    instance = make_instance(SCENARIOS[name], seed=3)
    s = instance.scenario
    sim, tsim = SwarmSimulator(instance), TorchSwarmSimulator(instance, device, dtype)
    rng = np.random.default_rng(zlib.crc32(f"{name}/{batch}".encode()))
    state, tstate = sim.reset(batch), tsim.reset(batch)
    np.testing.assert_array_equal(tsim.legal_moves(tstate).cpu().numpy(), sim.legal_moves(state))
    seen = {"illegal": 0, "duplicates": 0, "capped": 0}
    for t in range(s.horizon):
        moves, clusters = _actions(rng, sim.legal_moves(state), s.n_clusters)
        want = sim.step(state, moves, clusters)
        if as_numpy_input:
            tout = tsim.step(tstate, moves, clusters)
        else:
            put = {"device": tsim.device}
            tout = tsim.step(tstate, torch.tensor(moves, **put), torch.tensor(clusters, **put))
        where = f"{name}, B={batch}, {device}, {dtype}, frame {t}"
        _assert_frame(tout.numpy(), want, tsim.rtol, dtype == torch.float64, where)
        seen["illegal"] += int(want.illegal.sum())
        seen["duplicates"] += int(sum(len(set(row)) < len(row) for row in clusters))
        seen["capped"] += int((want.state.ages == s.a_max).sum())
        state, tstate = want.state, tout.state  # each simulator follows its own states
    assert tout.done.all().item()
    return seen


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_float64_equals_numpy(name, device):
    seen = _play(name, batch=6, device=device, dtype=torch.float64)
    assert seen["illegal"] > 0  # the rollout did test what it is meant to test
    if SCENARIOS[name].uavs > 1:
        assert seen["duplicates"] > 0
    if name == "a-max-cap":
        assert seen["capped"] > 0


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("name", ["paper-u10", "a-max-cap", "weights-half-duplex"])
def test_float32_within_its_bound(name, device):
    _play(name, batch=4, device=device, dtype=torch.float32)


def test_array_like_actions_and_batch_one():
    _play("small", batch=1, device="cpu", dtype=torch.float64, as_numpy_input=True)


def test_the_bounds_are_what_the_docstring_says():
    paper = make_instance(Scenario.preset("paper"), seed=0)  # C = 12, U = 10: (2 * 12 + 4) eps
    assert TorchSwarmSimulator(paper).rtol == pytest.approx(28 * 2.0**-52)
    assert TorchSwarmSimulator(paper, dtype=torch.float32).rtol == pytest.approx(28 * 2.0**-23)


def test_numpy_state_continues_on_the_device(small_instance):
    """A mid-episode numpy state converts to the device and back; both go on alike."""
    sim, tsim = SwarmSimulator(small_instance), TorchSwarmSimulator(small_instance)
    rng = np.random.default_rng(0)
    state = sim.reset(3)
    for _ in range(5):
        state = sim.step(state, *_actions(rng, sim.legal_moves(state), 4)).state
    tstate = tsim.state_from_numpy(state)
    for name in EXACT_STATE:
        np.testing.assert_array_equal(getattr(tstate.numpy(), name), getattr(state, name))
    moves, clusters = _actions(rng, sim.legal_moves(state), 4)
    want, got = sim.step(state, moves, clusters), tsim.step(tstate, moves, clusters).numpy()
    _assert_frame(got, want, tsim.rtol, True, "continued")


def test_step_is_pure_and_unchecked_step_agrees(small_instance):
    tsim = TorchSwarmSimulator(small_instance)
    state = tsim.reset(2)
    before = [getattr(state, n).clone() for n in EXACT_STATE]
    moves, clusters = torch.tensor([[0, 2], [4, 1]]), torch.tensor([[1, 1], [3, 0]])
    checked = tsim.step(state, moves, clusters)
    unchecked = tsim.step(state, moves, clusters, check=False)
    for name, old in zip(EXACT_STATE, before, strict=True):
        assert torch.equal(getattr(state, name), old)
        assert torch.equal(getattr(checked.state, name), getattr(unchecked.state, name))
    assert torch.equal(checked.rewards, unchecked.rewards)
    assert checked.state.ages[0].tolist() == [2, 1, 2, 2]  # cluster 1 served by both UAVs


@pytest.fixture(scope="module")
def tiny_sim(tiny_instance):
    return TorchSwarmSimulator(tiny_instance)


@pytest.mark.parametrize(
    ("moves", "clusters", "field"),
    [
        (torch.zeros((2, 2), dtype=torch.int64), torch.zeros((2, 1), dtype=torch.int64), "moves"),
        (torch.zeros((2, 1), dtype=torch.int64), torch.zeros((1, 1), dtype=torch.int64), "clusters"),
        (torch.full((2, 1), 5), torch.zeros((2, 1), dtype=torch.int64), r"moves must lie in \[0, 5\)"),
        (torch.full((2, 1), -1), torch.zeros((2, 1), dtype=torch.int64), r"moves must lie"),
        (torch.zeros((2, 1), dtype=torch.int64), torch.full((2, 1), 2), r"clusters must lie in \[0, 2\)"),
        (torch.zeros((2, 1)), torch.zeros((2, 1), dtype=torch.int64), "moves must be an integer"),
        (torch.zeros((2, 1), dtype=torch.int64), torch.zeros((2, 1), dtype=torch.bool), "clusters must be an integer"),
        (np.full((2, 1), 0.5), np.zeros((2, 1), dtype=int), "moves"),
        (torch.zeros((2, 1), dtype=torch.int64, device="meta"), torch.zeros((2, 1), dtype=torch.int64), "moves are on meta"),
    ],
)  # fmt: skip
def test_bad_actions_name_the_field(tiny_sim, moves, clusters, field):
    with pytest.raises(ValueError, match=field):
        tiny_sim.step(tiny_sim.reset(2), moves, clusters)


def test_bad_set_up_names_the_field(tiny_instance, tiny_sim):
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="device 'cuda': CUDA is not available"):
            TorchSwarmSimulator(tiny_instance, "cuda")
    with pytest.raises(ValueError, match="device 'gpu0' is not a torch device"):
        usable_device("gpu0")
    with pytest.raises(ValueError, match="dtype must be torch.float64 or torch.float32"):
        TorchSwarmSimulator(tiny_instance, dtype=torch.float16)
    for batch in (0, -3, 2.0, True):
        with pytest.raises(ValueError, match="batch must be an integer >= 1"):
            tiny_sim.reset(batch)
    numpy_state = SwarmSimulator(tiny_instance).reset(1)
    with pytest.raises(ValueError, match="state must be a TorchSwarmState"):
        tiny_sim.step(numpy_state, [[4]], [[0]])
    meta = TorchSwarmState(*(torch.zeros((1, 1), dtype=torch.int64, device="meta"),) * 3)
    with pytest.raises(ValueError, match="state is on meta"):
        tiny_sim.legal_moves(meta)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_unchecked_step_never_syncs_with_the_host(small_instance):
    tsim = TorchSwarmSimulator(small_instance, "cuda")
    state = tsim.reset(8)
    moves = torch.full((8, 2), 4, device=tsim.device)
    clusters = torch.zeros((8, 2), dtype=torch.int64, device=tsim.device)
    torch.cuda.set_sync_debug_mode("error")
    try:
        for _ in range(3):
            state = tsim.step(state, moves, clusters, check=False).state
    finally:
        torch.cuda.set_sync_debug_mode("default")
    assert state.frame.tolist() == [3] * 8
