"""Explicit instances: given device positions, cluster assignments, start cells and constants."""

from __future__ import annotations

import json

import numpy as np
import pytest

from aoi_opt import Instance, Scenario, cli, make_instance
from aoi_opt.devices import instance_from_device_file, instance_from_devices
from aoi_opt.dp import solve_dp
from aoi_opt.errors import InstanceFileError, ScenarioError
from aoi_opt.milp import solve_milp

TINY = Scenario.preset("tiny", horizon=5)


def _csv(path, devices, clusters=None):
    lines = ["x,y" + (",cluster" if clusters is not None else "")]
    for n, (x, y) in enumerate(devices):
        lines.append(f"{x!r},{y!r}" + (f",{clusters[n]}" if clusters is not None else ""))
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("with_clusters", [True, False])
def test_given_positions_and_clusters_solve_like_the_generated_instance(tmp_path, with_clusters):
    gen = make_instance(TINY.replace(uavs=2), seed=4)
    labels = gen.cluster_of_device.tolist() if with_clusters else None
    path = _csv(tmp_path / "devices.csv", gen.devices.tolist(), labels)
    got = instance_from_device_file(path, TINY.replace(uavs=2), seed=4)
    assert got.digest == gen.digest  # the same instance, not merely a similar one
    a, b = solve_milp(gen), solve_milp(got)
    assert a.status == b.status == "optimal"
    assert b.objective == pytest.approx(a.objective, rel=1e-9)


def test_free_cluster_count_and_sizes_solve_like_the_generated_equivalent(tmp_path):
    # Six devices in clusters of sizes 1, 1 and 4, and a fourth cluster left empty: the
    # D_c rule cannot give this; the scenario's 'clusters' field frees it.
    xy = [[-100.0, -100.0], [100.0, 100.0], [0.0, 10.0], [5.0, 0.0], [-20.0, 30.0], [40.0, -5.0]]
    labels = [0, 1, 2, 2, 2, 2]
    path = tmp_path / "devices.json"
    path.write_text(json.dumps({"devices": xy, "clusters": labels, "n_clusters": 4}))
    inst = instance_from_device_file(path, TINY)
    assert inst.n_clusters == 4 and inst.cluster_sizes.tolist() == [1, 1, 4, 0]
    assert inst.scenario.clusters == 4 and inst.scenario.devices == 6
    exact = solve_milp(inst)
    assert exact.status == "optimal"
    assert solve_dp(inst).objective == pytest.approx(exact.objective, rel=1e-9)
    # The generated instance of the same scenario (its own balanced clusters of 6 devices
    # into 4), written out and read back, is the same instance with the same optimum.
    gen = make_instance(TINY.replace(devices=6, clusters=4), seed=1)
    back = instance_from_device_file(
        _csv(tmp_path / "gen.csv", gen.devices.tolist(), gen.cluster_of_device.tolist()),
        TINY.replace(clusters=4),
    )
    assert back.digest == gen.digest
    assert solve_milp(back).objective == pytest.approx(solve_milp(gen).objective, rel=1e-9)


def test_start_cells_have_one_source(tmp_path):
    gen = make_instance(TINY, seed=0)
    d = gen.to_dict()
    with pytest.raises(ScenarioError, match="start_cells.*disagree with scenario field 'start'"):
        Instance(gen.scenario, None, d["devices"], d["cluster_of_device"], [[0, 0]])
    # Start cells from the file become the scenario's start.
    path = tmp_path / "d.json"
    path.write_text(json.dumps({"devices": d["devices"], "start_cells": [[0, 1]]}))
    inst = instance_from_device_file(path, TINY)
    assert inst.scenario.start == ((0, 1),) and inst.start_cells.tolist() == [[0, 1]]
    with pytest.raises(InstanceFileError, match="disagree"):
        instance_from_device_file(path, TINY.replace(start=[[1, 0]]))
    # Listing the BS cell is the same instance as start = "bs".
    listed = Instance(
        TINY.replace(start=[[1, 1]]), None, d["devices"], d["cluster_of_device"], [[1, 1]]
    )
    assert listed.digest == gen.digest


def test_linear_channel_constants(tmp_path):
    gen = make_instance(TINY, seed=2)
    path = tmp_path / "d.json"
    body = {"devices": gen.devices.tolist(), "scenario": {"beta0": 1e-3, "noise_w": 1e-13}}
    path.write_text(json.dumps(body))
    got = instance_from_device_file(path, TINY, seed=2)
    assert got.scenario.beta0_db == pytest.approx(-30.0, abs=1e-12)
    assert got.scenario.noise_dbm == pytest.approx(-100.0, abs=1e-12)
    np.testing.assert_allclose(got.service_power, gen.service_power, rtol=1e-12)
    body["scenario"]["beta0_db"] = -20.0
    path.write_text(json.dumps(body))
    with pytest.raises(InstanceFileError, match="beta0.*give one"):
        instance_from_device_file(path, TINY)


@pytest.mark.parametrize(
    "content, needle",
    [
        ("x,z\n1,2\n", "need columns x, y"),
        ("x,y,cluster\n1,2,-1\n", "cluster an integer >= 0"),
        ("x,y\n1,nan\n", "finite"),
        ("x,y,cluster\n1,2,-5\n3,4,0\n", "cluster an integer >= 0"),
        ("x,y,cluster\n1,2\n", "line 2 has 2 values"),
    ],
)
def test_bad_csv_is_one_line_exit_2(capsys, tmp_path, content, needle):
    path = tmp_path / "d.csv"
    path.write_text(content)
    rc = cli.main(
        [
            "instance",
            "--scenario",
            "tiny",
            "--device-file",
            str(path),
            "--out",
            str(tmp_path / "i.json"),
        ]
    )
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1 and needle in err, err


def test_cli_device_file_and_devices_flag(capsys, tmp_path):
    gen = make_instance(TINY, seed=0)
    path = _csv(tmp_path / "d.csv", gen.devices.tolist(), gen.cluster_of_device.tolist())
    out_file = tmp_path / "i.json"
    argv = ["instance", "--scenario", "tiny", "--horizon", "5", "--device-file", str(path)]
    assert cli.main([*argv, "--out", str(out_file)]) == 0
    assert Instance.load(out_file).digest == gen.digest
    capsys.readouterr()
    rc = cli.main([*argv, "--devices", "7", "--out", str(out_file)])
    _, err = capsys.readouterr()
    assert rc == 2 and "--devices 7 contradicts" in err


def test_more_clusters_than_devices_when_assigned(tmp_path):
    path = tmp_path / "d.json"
    body = {"devices": [{"x": 0, "y": 0, "cluster": 0}, {"x": 50, "y": -20, "cluster": 2}]}
    path.write_text(json.dumps(body))
    inst = instance_from_device_file(path, TINY)
    assert inst.cluster_sizes.tolist() == [1, 0, 1]
    assert solve_milp(inst).objective == pytest.approx(solve_dp(inst).objective, rel=1e-9)
    with pytest.raises(ScenarioError, match="need clusters <= devices"):
        make_instance(TINY.replace(devices=2, clusters=3))


def test_library_refusals():
    with pytest.raises(ScenarioError, match="clusters"):
        instance_from_devices(TINY, [[0.0, 0.0], [1.0, 1.0]], clusters=[0])
    with pytest.raises(ScenarioError, match="devices"):
        instance_from_devices(TINY, [1.0, 2.0])
