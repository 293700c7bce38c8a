"""Instances: balanced clusters, device placement, seeding, files and start modes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aoi_opt import Instance, InstanceFileError, Scenario, ScenarioError, make_instance
from aoi_opt.instance import INSTANCE_FORMAT, INSTANCE_VERSION

SMALL = Scenario.preset("small")


@pytest.mark.parametrize("devices", [1, 7, 24, 25, 26, 49, 100, 151, 301])
def test_balanced_clusters(devices):
    s = Scenario.preset("small", devices=devices)
    inst = make_instance(s, seed=devices)
    assert s.cluster_size == 25
    assert s.n_clusters == math.ceil(devices / 25)
    labels = inst.cluster_of_device
    assert labels.shape == (devices,)
    assert set(labels.tolist()) == set(range(s.n_clusters))
    sizes = np.bincount(labels, minlength=s.n_clusters)
    np.testing.assert_array_equal(inst.cluster_sizes, sizes)
    assert sizes.sum() == devices
    assert sizes.max() - sizes.min() <= 1
    assert sizes.max() <= s.cluster_size


@pytest.mark.parametrize(
    "overrides",
    [
        {"duplex": "half", "devices": 100},  # D_c = 12, C = 9
        {"rate": 1.25e6, "devices": 9},  # D_c = 1: one device per cluster
        {"rate": 5e6, "devices": 37},  # D_c = 4, C = 10
    ],
)
def test_balanced_clusters_other_sizes(overrides):
    s = Scenario.preset("small", **overrides)
    sizes = make_instance(s, seed=1).cluster_sizes
    assert len(sizes) == s.n_clusters == math.ceil(s.devices / s.cluster_size)
    assert sizes.max() - sizes.min() <= 1 and sizes.max() <= s.cluster_size


def test_clusters_are_geometric(small_instance):
    """Clusters are compact: tighter than a random balanced partition by far."""
    pts, labels = small_instance.devices, small_instance.cluster_of_device

    def spread(lab):
        return sum(((pts[lab == k] - pts[lab == k].mean(0)) ** 2).sum() for k in set(lab))

    shuffled = np.random.default_rng(0).permutation(labels)
    assert spread(labels) < 0.5 * spread(shuffled)


@pytest.mark.parametrize(
    "scenario", [SMALL, Scenario(grid_x=4, grid_y=7, devices=500, uavs=1, no_fly=[])]
)
def test_devices_inside_the_area(scenario):
    inst = make_instance(scenario, seed=5)
    half = np.array([scenario.grid_x, scenario.grid_y]) * scenario.cell_side / 2
    assert inst.devices.shape == (scenario.devices, 2)
    assert (np.abs(inst.devices) <= half).all()
    # Uniform: they spread over the whole area, not a corner of it.
    assert (inst.devices.max(0) > 0.8 * half).all() and (inst.devices.min(0) < -0.8 * half).all()


def test_seeded_reproducibility():
    a, b = make_instance(SMALL, seed=11), make_instance(SMALL, seed=11)
    assert a.digest == b.digest
    np.testing.assert_array_equal(a.devices, b.devices)
    np.testing.assert_array_equal(a.cluster_of_device, b.cluster_of_device)
    np.testing.assert_array_equal(a.start_cells, b.start_cells)
    c = make_instance(SMALL, seed=12)
    assert c.digest != a.digest
    assert not np.array_equal(c.devices, a.devices)


def test_arrays_are_read_only(small_instance):
    with pytest.raises(ValueError):
        small_instance.devices[0, 0] = 1.0
    with pytest.raises(ValueError):
        small_instance.cluster_of_device[0] = 1


def test_weights_tables():
    w = np.arange(100, dtype=float)
    inst = make_instance(Scenario.preset("small", weights=w.tolist()), seed=0)
    np.testing.assert_array_equal(inst.device_weights, w)
    for k in range(inst.n_clusters):
        assert inst.cluster_weights[k] == pytest.approx(w[inst.cluster_of_device == k].sum())
    plain = make_instance(SMALL, seed=0)
    np.testing.assert_allclose(plain.cluster_weights, plain.cluster_sizes / 100, rtol=1e-12)


@pytest.mark.parametrize(
    "scenario",
    [
        SMALL,
        Scenario.preset("small", start="random", uavs=3, weights=[0.25] * 100, power_unit="W"),
        Scenario(grid_x=4, grid_y=7, devices=61, uavs=2, no_fly=[(0, 1)], start=[(3, 6), (0, 0)]),
    ],
)
def test_save_load_round_trip(tmp_path, scenario):
    inst = make_instance(scenario, seed=9)
    path = tmp_path / "sub" / "instance.json"
    inst.save(path)
    back = Instance.load(path)
    assert back.digest == inst.digest
    assert back.seed == 9
    assert back.scenario == inst.scenario
    for name in ("devices", "cluster_of_device", "start_cells", "start_flat"):
        np.testing.assert_array_equal(getattr(back, name), getattr(inst, name))
    for name in ("service_power", "service_power_w", "cluster_weights", "bs_gain"):
        np.testing.assert_array_equal(getattr(back, name), getattr(inst, name))
    data = json.loads(path.read_text())
    assert data["format"] == INSTANCE_FORMAT and data["version"] == INSTANCE_VERSION
    # No temporary file is left behind.
    assert [p.name for p in path.parent.iterdir()] == ["instance.json"]


def test_digest_ignores_seed_but_not_content(small_instance):
    d = small_instance.to_dict()
    s = small_instance.scenario.replace(start=[[0, 0]] * 2)
    a = Instance(s, None, d["devices"], d["cluster_of_device"], [[0, 0]] * 2)
    b = Instance(s, 99, d["devices"], d["cluster_of_device"], [[0, 0]] * 2)
    assert a.digest == b.digest != small_instance.digest


def _write(tmp_path, obj, name="bad.json"):
    path = tmp_path / name
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return path


def _good(tiny_instance):
    return tiny_instance.to_dict()


def _mutate(d, key, value):
    d = dict(d)
    if value is _DELETE:
        del d[key]
    else:
        d[key] = value
    return d


_DELETE = object()

_BAD_FILES = {
    "wrong format": ("format", "aoi-opt/plan"),
    "no format": ("format", _DELETE),
    "wrong version": ("version", 2),
    "no version": ("version", _DELETE),
    "no scenario": ("scenario", _DELETE),
    "no devices": ("devices", _DELETE),
    "no clusters": ("cluster_of_device", _DELETE),
    "no start cells": ("start_cells", _DELETE),
    "scenario not an object": ("scenario", [1, 2]),
    "unknown scenario field": ("scenario", {"colour": 1}),
    "invalid scenario value": ("scenario", {"grid_x": 3, "grid_y": 3, "uavs": 0}),
    "devices a string": ("devices", "abc"),
    "devices ragged": ("devices", [[0.0, 0.0]] * 49 + [[1.0]]),
    "devices too few": ("devices", [[0.0, 0.0]] * 10),
    "devices not finite": ("devices", [[0.0, 0.0]] * 49 + [[None, 0.0]]),
    "clusters not ints": ("cluster_of_device", [0] * 49 + ["a"]),
    "cluster out of range": ("cluster_of_device", [0] * 25 + [1] * 24 + [2]),
    "cluster too large": ("cluster_of_device", [0] * 26 + [1] * 24),
    "cluster empty": ("cluster_of_device", [0] * 50),
    "too many start cells": ("start_cells", [[0, 0], [1, 1]]),
    "start cell off the grid": ("start_cells", [[3, 0]]),
    "start cell no-fly": ("start_cells", [[2, 2]]),
}


@pytest.mark.parametrize("case", sorted(_BAD_FILES))
def test_malformed_files_raise(tmp_path, tiny_instance, case):
    key, value = _BAD_FILES[case]
    path = _write(tmp_path, _mutate(_good(tiny_instance), key, value))
    with pytest.raises(InstanceFileError):
        Instance.load(path)


@pytest.mark.parametrize("text", ["", "{not json", "[1, 2, 3]", '"instance"', "null"])
def test_not_json_raises(tmp_path, text):
    with pytest.raises(InstanceFileError):
        Instance.load(_write(tmp_path, text))


def test_binary_file_raises(tmp_path):
    path = tmp_path / "binary.json"
    path.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(InstanceFileError):
        Instance.load(path)


def test_missing_file_raises(tmp_path):
    with pytest.raises(InstanceFileError):
        Instance.load(tmp_path / "nowhere.json")


@pytest.mark.parametrize("key", ["cluster_of_device", "start_cells"])
def test_fractional_indices_are_rejected(tmp_path, tiny_instance, key):
    d = _good(tiny_instance)
    if key == "cluster_of_device":
        value = [k + 0.3 for k in d[key]]
    else:
        value = [[i + 0.5, j] for i, j in d[key]]
    with pytest.raises(InstanceFileError):
        Instance.load(_write(tmp_path, _mutate(d, key, value)))


def test_hand_made_instance_is_validated(tiny_instance):
    s, d = tiny_instance.scenario, tiny_instance.to_dict()
    with pytest.raises(ScenarioError) as err:
        Instance(s, None, d["devices"][:-1], d["cluster_of_device"], d["start_cells"])
    assert err.value.field == "devices"
    with pytest.raises(ScenarioError) as err:
        Instance(s, None, d["devices"], d["cluster_of_device"][:-1], d["start_cells"])
    assert err.value.field == "cluster_of_device"
    with pytest.raises(ScenarioError) as err:
        Instance(s, None, d["devices"], d["cluster_of_device"], [[2, 2]])
    assert err.value.field == "start_cells"


def test_start_mode_bs():
    s = Scenario.preset("small", uavs=3)
    inst = make_instance(s, seed=0)
    assert inst.start_cells.tolist() == [[2, 2]] * 3
    assert inst.start_flat.tolist() == [2 * 5 + 2] * 3
    # On an even grid the BS cell is floor((n - 1) / 2).
    even = make_instance(Scenario(grid_x=4, grid_y=6, devices=20, uavs=2, no_fly=[]), seed=0)
    assert even.start_cells.tolist() == [[1, 2]] * 2
    assert even.start_flat.tolist() == [1 * 6 + 2] * 2


def test_start_mode_random():
    s = Scenario.preset("small", uavs=4, start="random")
    insts = [make_instance(s, seed=k) for k in range(6)]
    grid = s.grid()
    for inst in insts:
        assert grid.allowed[inst.start_flat].all()
    np.testing.assert_array_equal(insts[0].start_cells, make_instance(s, seed=0).start_cells)
    assert len({inst.start_cells.tobytes() for inst in insts}) > 1
    # The start rule draws from its own stream: devices and clusters do not change.
    bs = make_instance(s.replace(start="bs"), seed=3)
    np.testing.assert_array_equal(insts[3].devices, bs.devices)
    np.testing.assert_array_equal(insts[3].cluster_of_device, bs.cluster_of_device)


def test_start_mode_explicit():
    cells = [(0, 0), (4, 4), (0, 4)]
    s = Scenario.preset("small", uavs=3, start=cells)
    inst = make_instance(s, seed=0)
    assert [tuple(c) for c in inst.start_cells.tolist()] == cells
    assert inst.start_flat.tolist() == [0, 24, 4]
