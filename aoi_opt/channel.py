"""Air-to-ground channel and device transmit power (the paper's eqs. ch_gain_d, Tx_P, ch_gain_BS).

All quantities are SI internally (W, m, Hz, bit); :func:`power_scale` converts a power in W
to the unit of the objective (mW by default, SPEC).
"""

from __future__ import annotations

import numpy as np

from .scenario import Scenario

__all__ = [
    "db_to_linear",
    "dbm_to_watt",
    "snr_threshold",
    "device_gain",
    "device_power",
    "bs_gain",
    "power_scale",
]


def db_to_linear(db: float) -> float:
    """``10 ** (db / 10)``."""
    return 10.0 ** (db / 10.0)


def dbm_to_watt(dbm: float) -> float:
    """A power in dBm, in W."""
    return 10.0 ** ((dbm - 30.0) / 10.0)


def snr_threshold(s: Scenario) -> float:
    """``2^(M/B) - 1``: the SNR that sends an M-bit packet in one second over B Hz (31 by default)."""
    return 2.0 ** (s.packet_bits / s.bandwidth) - 1.0


def device_gain(s: Scenario, uav_xy: np.ndarray, device_xy: np.ndarray) -> np.ndarray:
    """Eq. (ch_gain_d): ``g = beta_0 / (h_u^2 + |l_u - (x_d, y_d)|^2)``, linear.

    ``uav_xy`` has shape ``(..., 2)`` and ``device_xy`` shape ``(..., 2)``, broadcast together
    (metres); the result has the broadcast shape without the last axis.
    """
    d2 = np.sum((np.asarray(uav_xy) - np.asarray(device_xy)) ** 2, axis=-1)
    return db_to_linear(s.beta0_db) / (s.uav_height**2 + d2)


def device_power(s: Scenario, uav_xy: np.ndarray, device_xy: np.ndarray) -> np.ndarray:
    """Eq. (Tx_P): ``P_d = (2^(M/B) - 1) sigma^2 / g``, in W; shapes as :func:`device_gain`."""
    return snr_threshold(s) * dbm_to_watt(s.noise_dbm) / device_gain(s, uav_xy, device_xy)


def bs_gain(s: Scenario, uav_xy: np.ndarray) -> np.ndarray:
    """Eq. (ch_gain_BS): ``g = beta_0 / ((h_u - h_BS)^2 + |l_u|^2)``, BS at (0, 0); linear.

    ``uav_xy`` has shape ``(..., 2)`` in metres. It enters no cost (SPEC: relaying always succeeds).
    """
    d2 = np.sum(np.asarray(uav_xy) ** 2, axis=-1)
    return db_to_linear(s.beta0_db) / ((s.uav_height - s.bs_height) ** 2 + d2)


def power_scale(s: Scenario) -> float:
    """Factor from W to the objective's power unit (1000 for mW, 1 for W)."""
    return 1000.0 if s.power_unit == "mW" else 1.0
