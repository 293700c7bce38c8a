"""Plans: exact scoring by replay, illegal plans, shape and digest checks, files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from reference_loop import LoopSimulator

from aoi_opt import IllegalPlanError, InstanceFileError, Plan, evaluate_plan

H, N, S, E, W = 4, 0, 1, 2, 3


def _hover_plan(instance):
    s = instance.scenario
    moves = np.full((s.horizon, s.uavs), H)
    clusters = np.arange(s.horizon * s.uavs).reshape(s.horizon, s.uavs) % s.n_clusters
    return moves, clusters


@pytest.mark.parametrize("which", ["tiny_instance", "small_instance", "paper_instance"])
def test_evaluate_plan_equals_manual_replay(request, which, legal_plan):
    instance = request.getfixturevalue(which)
    plan = legal_plan(instance, seed=4)
    score = evaluate_plan(instance, plan)
    ref = LoopSimulator(instance)
    state = ref.reset(1)
    aoi, power = [], []
    for t in range(instance.scenario.horizon):
        out = ref.step(state, plan.moves[t][None], plan.clusters[t][None])
        assert not out.illegal.any()
        aoi.append(out.aoi_term[0])
        power.append(out.power_term[0])
        state = out.state
    aoi, power = np.array(aoi), np.array(power)
    np.testing.assert_allclose(score.aoi_terms, aoi, rtol=1e-12)
    np.testing.assert_allclose(score.power_terms, power, rtol=1e-12)
    assert score.objective == pytest.approx(np.mean(aoi + power), rel=1e-12)
    assert score.average_aoi == pytest.approx(aoi.mean(), rel=1e-12)
    assert score.mean_power_term == pytest.approx(power.mean(), rel=1e-12)
    assert score.objective == pytest.approx(score.average_aoi + score.mean_power_term, rel=1e-12)


def test_hover_plan_by_hand(tiny_instance):
    """Tiny preset (C = 2, A_max = 4, A_0 = 1): always serve cluster 0 from the BS cell."""
    s = tiny_instance.scenario
    plan = Plan(np.full((s.horizon, 1), H), np.zeros((s.horizon, 1)))
    score = evaluate_plan(tiny_instance, plan)
    w0, w1 = tiny_instance.cluster_weights
    ages1 = np.minimum(np.arange(2, s.horizon + 2), s.a_max)  # 2, 3, 4, 4, 4, 4
    np.testing.assert_allclose(score.aoi_terms, w0 * 1 + w1 * ages1, rtol=1e-12)
    bs = tiny_instance.grid.flat((1, 1))
    p = s.zeta / s.devices * tiny_instance.service_power[bs, 0]
    np.testing.assert_allclose(score.power_terms, p, rtol=1e-12)


def test_illegal_move_into_no_fly(small_instance):
    # Small preset: 5 x 5, UAVs start at (2, 2), no-fly (3, 3).
    moves, clusters = _hover_plan(small_instance)
    moves[1, 1] = N  # UAV 1 to (2, 3)
    moves[4, 1] = E  # ... then into (3, 3): illegal
    moves[6, 0] = 7  # later errors do not matter
    with pytest.raises(IllegalPlanError) as err:
        evaluate_plan(small_instance, Plan(moves, clusters))
    assert (err.value.frame, err.value.uav) == (4, 1)
    assert "frame 4" in str(err.value) and "UAV 1" in str(err.value)


def test_illegal_move_off_the_grid(small_instance):
    moves, clusters = _hover_plan(small_instance)
    moves[0:3, 0] = W  # (2, 2) -> (1, 2) -> (0, 2) -> off the grid at frame 2
    moves[5, 1] = S
    with pytest.raises(IllegalPlanError) as err:
        evaluate_plan(small_instance, Plan(moves, clusters))
    assert (err.value.frame, err.value.uav) == (2, 0)


@pytest.mark.parametrize(
    "frame, uav, move, cluster",
    [(3, 1, 5, None), (7, 0, -1, None), (5, 1, None, 4), (0, 0, None, -1)],
)
def test_out_of_range_decisions(small_instance, frame, uav, move, cluster):
    moves, clusters = _hover_plan(small_instance)
    if move is not None:
        moves[frame, uav] = move
    if cluster is not None:
        clusters[frame, uav] = cluster
    with pytest.raises(IllegalPlanError) as err:
        evaluate_plan(small_instance, Plan(moves, clusters))
    assert (err.value.frame, err.value.uav) == (frame, uav)


def test_wrong_shape_refused(small_instance):
    moves, clusters = _hover_plan(small_instance)
    for m, c in ((moves[:-1], clusters[:-1]), (moves[:, :1], clusters[:, :1])):
        with pytest.raises(InstanceFileError):
            evaluate_plan(small_instance, Plan(m, c))
    with pytest.raises(ValueError):
        Plan(moves, clusters[:-1])
    with pytest.raises(ValueError):
        Plan(moves[0], clusters[0])


def test_other_digest_refused(small_instance, legal_plan):
    plan = legal_plan(small_instance, seed=0)
    assert plan.instance_digest == small_instance.digest
    good = evaluate_plan(small_instance, plan)
    other = Plan(plan.moves, plan.clusters, instance_digest="0123456789abcdef")
    with pytest.raises(InstanceFileError):
        evaluate_plan(small_instance, other)
    assert evaluate_plan(small_instance, other, check_digest=False).objective == good.objective
    anon = Plan(plan.moves, plan.clusters)
    assert evaluate_plan(small_instance, anon).objective == good.objective


def test_save_load_round_trip(tmp_path, small_instance, legal_plan):
    plan = legal_plan(small_instance, seed=2)
    plan = Plan(plan.moves, plan.clusters, plan.instance_digest, meta={"method": "test", "x": 1})
    path = tmp_path / "plan.json"
    plan.save(path)
    back = Plan.load(path)
    np.testing.assert_array_equal(back.moves, plan.moves)
    np.testing.assert_array_equal(back.clusters, plan.clusters)
    assert back.instance_digest == plan.instance_digest
    assert back.meta == plan.meta
    assert back.horizon == plan.horizon and back.n_uavs == plan.n_uavs
    data = json.loads(path.read_text())
    assert all(m in "NSEWH" for row in data["moves"] for m in row)
    assert (
        evaluate_plan(small_instance, back).objective
        == evaluate_plan(small_instance, plan).objective
    )


@pytest.mark.parametrize(
    "change",
    [
        {"moves": [["X", "H"]] * 12},
        {"moves": None},
        {"clusters": [["a", 0]] * 12},
        {"clusters": [[0]] * 12},  # not the shape of the moves
        {"moves": [["H", "H"]] * 11 + [["H"]]},  # ragged
        {"format": "aoi-opt/instance"},
        {"version": 9},
    ],
)
def test_malformed_plan_files(tmp_path, small_instance, change):
    moves, clusters = _hover_plan(small_instance)
    data = {**Plan(moves, clusters).to_dict(), **change}
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InstanceFileError):
        Plan.load(path)


def test_plan_file_missing_moves(tmp_path, small_instance):
    data = Plan(*_hover_plan(small_instance)).to_dict()
    del data["moves"]
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InstanceFileError):
        Plan.load(path)


def test_plan_file_fractional_clusters(tmp_path, small_instance):
    moves, clusters = _hover_plan(small_instance)
    data = Plan(moves, clusters).to_dict()
    data["clusters"] = [[0.5, 1.9]] * len(moves)
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InstanceFileError):
        Plan.load(path)
