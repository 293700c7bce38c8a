"""Scenario: Table I defaults, presets, TOML, round trips, immutability and field errors."""

from __future__ import annotations

import dataclasses
import math

import pytest

from aoi_opt import PRESETS, Scenario, ScenarioError


def test_table_one_defaults():
    s = Scenario()
    assert (s.grid_x, s.grid_y, s.cell_side) == (11, 11, 100.0)  # 1100 m x 1100 m
    assert s.devices == 300
    assert s.uavs == 10
    assert (s.uav_height, s.uav_speed) == (100.0, 25.0)
    assert s.bs_height == 15.0
    assert s.beta0_db == -30.0
    assert s.noise_dbm == -100.0
    assert (s.bandwidth, s.packet_bits) == (1e6, 5e6)
    assert s.a_max == 30
    assert s.a_init == 1
    assert s.horizon == 60
    assert s.weights is None
    assert s.zeta == 5.0
    assert s.power_unit == "mW"
    assert s.rate == 31.25e6
    assert s.duplex == "full"
    assert set(s.no_fly) == {(7, 7), (7, 8), (8, 7), (8, 8)}
    assert s.start == "bs"
    assert s.grid().bs_cell() == (5, 5)
    # Every field is covered above.
    assert s.clusters is None and s.n_clusters == 12
    assert len(dataclasses.fields(Scenario)) == 23


def test_cluster_size_and_count():
    s = Scenario()
    assert s.duplex_factor == 1
    assert (s.cluster_size, s.n_clusters) == (25, 12)
    half = s.replace(duplex="half")
    assert half.duplex_factor == 2
    assert (half.cluster_size, half.n_clusters) == (12, 25)  # floor(12.5) = 12, ceil(300/12)
    assert s.replace(devices=301).n_clusters == 13
    assert s.replace(devices=1).n_clusters == 1


def test_cluster_size_is_exact_where_float_division_floors_wrongly():
    # R_T L_c / (M v_u) = 1e5 * 20.4 / (3e5 * 3.4) = 2 exactly in decimal ...
    fields = dict(rate=1e5, cell_side=20.4, uav_speed=3.4, packet_bits=3e5, devices=10)
    naive = fields["rate"] * fields["cell_side"] / (fields["packet_bits"] * fields["uav_speed"])
    assert naive < 2 and math.floor(naive) == 1  # ... but 1.9999999999999998 in float
    s = Scenario(**fields)
    assert s.cluster_size == 2
    assert s.n_clusters == 5
    # Half duplex at twice the rate is the same ratio.
    assert Scenario(**{**fields, "rate": 2e5, "duplex": "half"}).cluster_size == 2


def test_cluster_size_floors_a_fraction():
    # 30 Mbps: 30e6 * 100 / (5e6 * 25) = 24 exactly; 30.5 Mbps: 24.4 -> 24.
    assert Scenario(rate=30e6).cluster_size == 24
    assert Scenario(rate=30.5e6).cluster_size == 24
    assert Scenario(rate=22.5e6, duplex="half").cluster_size == 9  # 9.0 exactly


def test_presets():
    assert set(PRESETS) == {"paper", "small", "tiny"}
    assert Scenario.preset("paper") == Scenario()
    small = Scenario.preset("small")
    assert (small.grid_x, small.grid_y, small.devices, small.uavs) == (5, 5, 100, 2)
    assert (small.a_max, small.horizon, small.no_fly) == (6, 12, ((3, 3),))
    assert small.n_clusters == 4
    tiny = Scenario.preset("tiny")
    assert (tiny.grid_x, tiny.grid_y, tiny.devices, tiny.uavs) == (3, 3, 50, 1)
    assert (tiny.a_max, tiny.horizon, tiny.no_fly) == (4, 6, ((2, 2),))
    assert tiny.n_clusters == 2
    assert Scenario.preset("small", uavs=3, duplex="half").uavs == 3
    with pytest.raises(ScenarioError) as err:
        Scenario.preset("huge")
    assert err.value.field == "preset"


def test_toml_loading(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('preset = "small"\nuavs = 3\nno_fly = [[1, 1], [1, 2]]\nduplex = "half"\n')
    s = Scenario.from_toml(path)
    assert s == Scenario.preset("small", uavs=3, no_fly=[(1, 1), (1, 2)], duplex="half")
    assert s.no_fly == ((1, 1), (1, 2))
    assert Scenario.from_toml(path, uavs=4).uavs == 4
    assert Scenario.resolve(str(path)) == s
    assert Scenario.resolve("tiny") == Scenario.preset("tiny")
    # Without a preset key the base is the paper's scenario.
    plain = tmp_path / "plain.toml"
    plain.write_text("horizon = 10\n")
    assert Scenario.from_toml(plain) == Scenario(horizon=10)


@pytest.mark.parametrize(
    "text, field",
    [
        ("colour = 3\n", "colour"),
        ("uavs = 0\n", "uavs"),
        ("this is = not toml [\n", "scenario"),
        ('preset = "nope"\n', "preset"),
    ],
)
def test_toml_errors(tmp_path, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        Scenario.from_toml(path)
    assert err.value.field == field


def test_toml_missing_file_and_bad_spec(tmp_path):
    with pytest.raises(ScenarioError):
        Scenario.from_toml(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError):
        Scenario.resolve("neither-a-preset-nor-a-file")


def test_round_trips():
    s = Scenario.preset(
        "small", weights=[0.5] * 100, start=[(0, 0), (4, 4)], no_fly=[(2, 3)], power_unit="W"
    )
    d = s.to_dict()
    assert Scenario.from_dict(d) == s
    assert s.replace() == s
    assert s.replace(uavs=2) == s
    r = s.replace(zeta=1.0)
    assert r.zeta == 1.0 and s.zeta == 5.0 and r != s
    assert r.replace(zeta=5.0) == s
    # to_dict is JSON-ready: lists, not tuples.
    assert d["no_fly"] == [[2, 3]] and d["start"] == [[0, 0], [4, 4]]


def test_immutable_and_hashable():
    s = Scenario()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.uavs = 3
    d = s.to_dict()
    d["no_fly"].append([0, 0])
    assert len(s.no_fly) == 4
    assert isinstance(s.no_fly, tuple)
    assert hash(s) == hash(Scenario())
    w = Scenario.preset("tiny", weights=[1.0] * 50)
    assert isinstance(w.weights, tuple)
    hash(w)


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"colour": "red"}, "colour"),
        ({"grid_x": 0}, "grid_x"),
        ({"grid_y": -3}, "grid_y"),
        ({"grid_x": 2.5}, "grid_x"),
        ({"cell_side": 0.0}, "cell_side"),
        ({"cell_side": -100.0}, "cell_side"),
        ({"devices": 0}, "devices"),
        ({"uavs": 0}, "uavs"),
        ({"uav_height": 0.0}, "uav_height"),
        ({"uav_speed": -25.0}, "uav_speed"),
        ({"bandwidth": 0.0}, "bandwidth"),
        ({"packet_bits": 0.0}, "packet_bits"),
        ({"horizon": 0}, "horizon"),
        ({"a_max": 0}, "a_max"),
        ({"rate": 0.0}, "rate"),
        ({"rate": 1e6}, "rate"),  # D_c = floor(0.8) = 0 < 1
        ({"rate": 2e6, "duplex": "half"}, "rate"),  # floor(0.8) = 0
        ({"a_init": 31}, "a_init"),  # > a_max = 30
        ({"a_init": 0}, "a_init"),
        ({"zeta": -1.0}, "zeta"),
        ({"duplex": "simplex"}, "duplex"),
        ({"power_unit": "dBm"}, "power_unit"),
        ({"weights": [1.0] * 299}, "weights"),
        ({"weights": [1.0] * 299 + [-0.1]}, "weights"),
        ({"weights": [1.0] * 299 + [float("nan")]}, "weights"),
        ({"no_fly": [(5, 5)]}, "no_fly"),  # covers the BS start cell
        ({"no_fly": [(11, 0)]}, "no_fly"),  # off the grid
        ({"no_fly": [(i, 3) for i in range(11)]}, "no_fly"),  # cuts the grid in two
        ({"no_fly": [(0, 1), (1, 0)]}, "no_fly"),  # isolates the corner (0, 0)
        ({"start": "top"}, "start"),
        ({"start": [(0, 0)]}, "start"),  # one cell for 10 UAVs
        ({"uavs": 1, "start": [(11, 11)]}, "start"),
        ({"uavs": 1, "start": [(7, 7)]}, "no_fly"),  # explicit start in the no-fly zone
    ],
)
def test_errors_name_the_field(overrides, field):
    with pytest.raises(ScenarioError) as err:
        Scenario.from_dict(overrides)
    assert err.value.field == field
    assert f"'{field}'" in str(err.value)


def test_replace_validates_again():
    with pytest.raises(ScenarioError) as err:
        Scenario().replace(devices=10, weights=[1.0] * 11)
    assert err.value.field == "weights"


def test_random_start_may_sit_beside_a_no_fly_bs_cell():
    # The BS cell may be no-fly when the UAVs start elsewhere.
    s = Scenario.preset("small", no_fly=[(2, 2)], start="random")
    assert not s.grid().allowed[s.grid().flat((2, 2))]


def test_parse_field():
    assert Scenario.parse_field("uavs", "3") == 3
    assert Scenario.parse_field("rate", "2.5e7") == 2.5e7
    assert Scenario.parse_field("duplex", "half") == "half"
    assert Scenario.parse_field("no_fly", "[[1, 2]]") == [[1, 2]]
    assert Scenario.parse_field("start", "random") == "random"
    assert Scenario.parse_field("weights", "none") is None
    for name, text in (("uavs", "2.5"), ("uavs", "x"), ("colour", "1")):
        with pytest.raises(ScenarioError) as err:
            Scenario.parse_field(name, text)
        assert err.value.field == name
