"""Channel formulas (eqs. ch_gain_d, Tx_P, ch_gain_BS) against numbers computed by hand."""

from __future__ import annotations

import numpy as np
import pytest

from aoi_opt import Scenario, make_instance
from aoi_opt.channel import (
    bs_gain,
    db_to_linear,
    dbm_to_watt,
    device_gain,
    device_power,
    power_scale,
    snr_threshold,
)

S = Scenario()


def test_unit_conversions():
    assert db_to_linear(-30.0) == pytest.approx(1e-3, rel=1e-12)
    assert db_to_linear(0.0) == 1.0
    assert db_to_linear(10.0) == pytest.approx(10.0, rel=1e-12)
    assert dbm_to_watt(-100.0) == pytest.approx(1e-13, rel=1e-12)
    assert dbm_to_watt(30.0) == pytest.approx(1.0, rel=1e-12)
    assert dbm_to_watt(0.0) == pytest.approx(1e-3, rel=1e-12)


def test_snr_threshold():
    assert snr_threshold(S) == 31.0  # 2^(5e6 / 1e6) - 1
    assert snr_threshold(S.replace(packet_bits=1e6)) == 1.0
    assert snr_threshold(S.replace(bandwidth=2.5e6)) == pytest.approx(2**2 - 1, rel=1e-12)


def test_device_gain_and_power_right_under_the_uav():
    uav = np.array([0.0, 0.0])
    dev = np.array([0.0, 0.0])
    # g = 1e-3 / (100^2) = 1e-7; P = 31 * 1e-13 / 1e-3 * 1e4 W = 3.1e-5 W.
    assert device_gain(S, uav, dev) == pytest.approx(1e-7, rel=1e-12)
    assert device_power(S, uav, dev) == pytest.approx(3.1e-5, rel=1e-12)


def test_device_power_off_axis_and_broadcast():
    # A device 300 m east and 400 m north: distance^2 = 25e4 -> h^2 + d^2 = 26e4.
    uav = np.array([100.0, -100.0])
    dev = np.array([400.0, 300.0])
    assert device_power(S, uav, dev) == pytest.approx(31 * 1e-10 * 26e4, rel=1e-12)
    # Broadcast (cells, 1, 2) against (1, devices, 2) gives (cells, devices).
    uavs = np.array([[0.0, 0.0], [100.0, 0.0]])[:, None, :]
    devs = np.array([[0.0, 0.0], [0.0, 100.0], [100.0, 0.0]])[None]
    p = device_power(S, uavs, devs)
    assert p.shape == (2, 3)
    expect = 31 * 1e-10 * np.array([[1e4, 2e4, 2e4], [2e4, 3e4, 1e4]])
    np.testing.assert_allclose(p, expect, rtol=1e-12)


def test_device_power_scales_with_height_and_noise():
    z = np.zeros(2)
    base = device_power(S, z, z)
    assert device_power(S.replace(uav_height=200.0), z, z) == pytest.approx(4 * base, rel=1e-12)
    assert device_power(S.replace(noise_dbm=-90.0), z, z) == pytest.approx(10 * base, rel=1e-12)
    assert device_power(S.replace(beta0_db=-20.0), z, z) == pytest.approx(base / 10, rel=1e-12)


def test_bs_gain():
    # BS at (0, 0), h_u - h_BS = 85 m.
    assert bs_gain(S, np.array([0.0, 0.0])) == pytest.approx(1e-3 / 85**2, rel=1e-12)
    assert bs_gain(S, np.array([300.0, 400.0])) == pytest.approx(1e-3 / (85**2 + 25e4), rel=1e-12)
    g = bs_gain(S, np.zeros((4, 3, 2)))
    assert g.shape == (4, 3)


def test_power_scale():
    assert power_scale(S) == 1000.0
    assert power_scale(S.replace(power_unit="W")) == 1.0


def test_instance_tables_use_the_formulas():
    inst = make_instance(Scenario.preset("small"), seed=3)
    grid = inst.grid
    # Centre of cell (i, j) on 5 x 5 with L_c = 100: ((i - 2) 100, (j - 2) 100).
    assert grid.centres[grid.flat((0, 4))].tolist() == [-200.0, 200.0]
    assert grid.centres[grid.flat((2, 2))].tolist() == [0.0, 0.0]
    c, k = grid.flat((4, 1)), 2
    ux, uy = 200.0, -100.0
    members = np.flatnonzero(inst.cluster_of_device == k)
    by_hand = sum(
        31 * 1e-13 / 1e-3 * (100.0**2 + (ux - x) ** 2 + (uy - y) ** 2)
        for x, y in inst.devices[members]
    )
    assert inst.service_power_w[c, k] == pytest.approx(by_hand, rel=1e-12)
    assert inst.service_power[c, k] == pytest.approx(1000 * by_hand, rel=1e-12)
    inst_w = make_instance(Scenario.preset("small", power_unit="W"), seed=3)
    assert inst_w.service_power[c, k] == pytest.approx(by_hand, rel=1e-12)
    assert inst.bs_gain[c] == pytest.approx(1e-3 / (85**2 + ux**2 + uy**2), rel=1e-12)


def test_non_square_grid_centres():
    grid = Scenario(grid_x=4, grid_y=3, no_fly=[], devices=10, uavs=1).grid()
    # x offsets (i - 1.5) 100, y offsets (j - 1) 100.
    assert grid.centres[grid.flat((0, 0))].tolist() == [-150.0, -100.0]
    assert grid.centres[grid.flat((3, 2))].tolist() == [150.0, 100.0]
    assert grid.flat((3, 2)) == 3 * 3 + 2
    assert grid.cell(11) == (3, 2)
