"""A slow, obviously correct loop version of one frame, written from SPEC.md alone.

This is the reference that the batched :class:`aoi_opt.simulator.SwarmSimulator` is tested
against, step by step. It deliberately shares no table with the library: it reads only the
scenario's constants and the instance's raw data (device positions, cluster of each device,
start cells), and recomputes everything else by hand, one episode, one UAV and one device at
a time:

- cell centres ``((i - (n_x - 1) / 2) L_c, (j - (n_y - 1) / 2) L_c)``;
- ``beta_0 = 10^(beta0_db / 10)``, ``sigma^2 = 10^(noise_dbm / 10) / 1000`` W;
- ``P_d = (2^(M/B) - 1) sigma^2 / beta_0 * (h_u^2 + |l_u - (x_d, y_d)|^2)`` W, times 1000 in mW;
- ``D_c = floor(R_T L_c / (k M v_u))`` in decimal arithmetic;
- ages are kept per *device*, shape (B, D), not per cluster.

Moves are N = +j, S = -j, E = +i, W = -i, H = hover (indices 0..4). A move off the grid or
into a no-fly cell is taken as hover and flagged. Service happens from the new cell.

The benchmark (``benchmarks/bench_simulator.py``) imports :class:`LoopSimulator` too: keep
``LoopSimulator(instance)``, ``reset(batch)`` and ``step(state, moves, clusters)`` with
``(B, U)`` arrays, and ``result.state``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import Decimal, localcontext

import numpy as np

__all__ = ["LoopState", "LoopStep", "LoopSimulator"]

# (di, dj) of N, S, E, W, H, written out from SPEC (north is +j, east is +i).
_OFFSETS = [(0, 1), (0, -1), (1, 0), (-1, 0), (0, 0)]


@dataclass
class LoopState:
    """State of B episodes, as plain arrays.

    cells : int array (B, U, 2) of (i, j); ages : int array (B, D), one age per device;
    frame : int array (B,).
    """

    cells: np.ndarray
    ages: np.ndarray
    frame: np.ndarray


@dataclass
class LoopStep:
    """One frame's outcome; every array is batch first.

    cells_flat (B, U) = i * grid_y + j of the new cells; aoi_term, power_term, cost (B,);
    rewards, uav_power, bs_gain (B, U); served (B, C) bool; illegal (B, U) bool;
    legal (B, U, 5) bool (moves legal from the new cells); done (B,) bool.
    """

    state: LoopState
    cells_flat: np.ndarray
    aoi_term: np.ndarray
    power_term: np.ndarray
    cost: np.ndarray
    rewards: np.ndarray
    uav_power: np.ndarray
    served: np.ndarray
    illegal: np.ndarray
    legal: np.ndarray
    bs_gain: np.ndarray
    done: np.ndarray


class LoopSimulator:
    """Plain-loop frames of one instance (reference implementation; slow on purpose)."""

    def __init__(self, instance):
        s = instance.scenario
        self.s = s
        self.nx, self.ny = s.grid_x, s.grid_y
        self.n_uavs = s.uavs
        self.n_devices = s.devices
        self.devices = [(float(x), float(y)) for x, y in np.asarray(instance.devices)]
        self.cluster_of = [int(k) for k in np.asarray(instance.cluster_of_device)]
        self.start = [(int(i), int(j)) for i, j in np.asarray(instance.start_cells)]
        self.no_fly = {(int(i), int(j)) for i, j in s.no_fly}

        # D_c and C, exactly (each float read as the decimal it prints as).
        k = 2 if s.duplex == "half" else 1
        with localcontext() as ctx:
            ctx.prec = 200  # products of 17-digit decimals stay exact
            num = Decimal(repr(float(s.rate))) * Decimal(repr(float(s.cell_side)))
            den = k * Decimal(repr(float(s.packet_bits))) * Decimal(repr(float(s.uav_speed)))
            self.d_c = int(num // den)
        self.n_clusters = math.ceil(self.n_devices / self.d_c)
        self.members = [[] for _ in range(self.n_clusters)]
        for d, c in enumerate(self.cluster_of):
            self.members[c].append(d)

        # Weights theta_d.
        if s.weights is None:
            self.theta = [1.0 / self.n_devices] * self.n_devices
        else:
            self.theta = [float(w) for w in s.weights]

        # Channel constants, converted by hand.
        self.beta0 = 10.0 ** (s.beta0_db / 10.0)
        self.sigma2_w = 10.0 ** (s.noise_dbm / 10.0) / 1000.0
        self.snr = 2.0 ** (s.packet_bits / s.bandwidth) - 1.0
        self.unit = 1000.0 if s.power_unit == "mW" else 1.0

    # ------------------------------------------------------------------ geometry
    def centre(self, i: int, j: int) -> tuple[float, float]:
        """Centre of cell (i, j), metres."""
        return (
            (i - (self.nx - 1) / 2) * self.s.cell_side,
            (j - (self.ny - 1) / 2) * self.s.cell_side,
        )

    def allowed(self, i: int, j: int) -> bool:
        """Cell on the grid and outside the no-fly set."""
        return 0 <= i < self.nx and 0 <= j < self.ny and (i, j) not in self.no_fly

    def legal_mask(self, i: int, j: int) -> list[bool]:
        """Legal moves from (i, j), N S E W H."""
        return [self.allowed(i + di, j + dj) for di, dj in _OFFSETS]

    # ------------------------------------------------------------------ channel
    def device_power(self, i: int, j: int, d: int) -> float:
        """Transmit power of device d served from cell (i, j), objective unit."""
        ux, uy = self.centre(i, j)
        x, y = self.devices[d]
        dist2 = (ux - x) ** 2 + (uy - y) ** 2
        watts = self.snr * self.sigma2_w / self.beta0 * (self.s.uav_height**2 + dist2)
        return watts * self.unit

    def service_power(self, i: int, j: int, k: int) -> float:
        """Summed power of cluster k's devices served from (i, j), objective unit."""
        total = 0.0
        for d in range(self.n_devices):
            if self.cluster_of[d] == k:
                total += self.device_power(i, j, d)
        return total

    def bs_gain(self, i: int, j: int) -> float:
        """UAV-BS gain beta_0 / ((h_u - h_BS)^2 + |l_u|^2), BS at (0, 0)."""
        ux, uy = self.centre(i, j)
        return self.beta0 / ((self.s.uav_height - self.s.bs_height) ** 2 + ux**2 + uy**2)

    # ------------------------------------------------------------------ episodes
    def reset(self, batch: int = 1) -> LoopState:
        """B fresh episodes: UAVs at their start cells, every device at age A_0."""
        cells = np.array([[list(c) for c in self.start] for _ in range(batch)], dtype=np.int64)
        ages = np.full((batch, self.n_devices), self.s.a_init, dtype=np.int64)
        return LoopState(cells.reshape(batch, self.n_uavs, 2), ages, np.zeros(batch, np.int64))

    def step(self, state: LoopState, moves, clusters) -> LoopStep:
        """Play one frame of every episode; ``moves`` and ``clusters`` have shape (B, U)."""
        moves = np.asarray(moves)
        clusters = np.asarray(clusters)
        batch = state.cells.shape[0]
        U, D, C = self.n_uavs, self.n_devices, self.n_clusters
        if moves.shape != (batch, U) or clusters.shape != (batch, U):
            raise ValueError("moves and clusters must have shape (B, U)")

        new_cells = np.zeros((batch, U, 2), dtype=np.int64)
        new_ages = np.zeros((batch, D), dtype=np.int64)
        cells_flat = np.zeros((batch, U), dtype=np.int64)
        aoi_term = np.zeros(batch)
        power_term = np.zeros(batch)
        cost = np.zeros(batch)
        rewards = np.zeros((batch, U))
        uav_power = np.zeros((batch, U))
        served = np.zeros((batch, C), dtype=bool)
        illegal = np.zeros((batch, U), dtype=bool)
        legal = np.zeros((batch, U, 5), dtype=bool)
        bs_gain = np.zeros((batch, U))
        done = np.zeros(batch, dtype=bool)

        for b in range(batch):
            # 1-2. Moves; an illegal one is hover, flagged.
            for u in range(U):
                m, k = int(moves[b, u]), int(clusters[b, u])
                if not 0 <= m < 5:
                    raise ValueError(f"move {m} not in [0, 5)")
                if not 0 <= k < C:
                    raise ValueError(f"cluster {k} not in [0, {C})")
                i, j = int(state.cells[b, u, 0]), int(state.cells[b, u, 1])
                di, dj = _OFFSETS[m]
                if self.allowed(i + di, j + dj):
                    i, j = i + di, j + dj
                else:
                    illegal[b, u] = True
                new_cells[b, u] = (i, j)
                cells_flat[b, u] = i * self.ny + j
                legal[b, u] = self.legal_mask(i, j)
                bs_gain[b, u] = self.bs_gain(i, j)
                # 3. Service from the new cell: every device of cluster k pays its power.
                uav_power[b, u] = self.service_power(i, j, k)
                served[b, k] = True
            # 5. AoI per device.
            for d in range(D):
                if served[b, self.cluster_of[d]]:
                    new_ages[b, d] = 1
                else:
                    new_ages[b, d] = min(self.s.a_max, int(state.ages[b, d]) + 1)
            # Costs.
            aoi = 0.0
            for d in range(D):
                aoi += self.theta[d] * new_ages[b, d]
            total_power = 0.0
            for u in range(U):
                total_power += uav_power[b, u]
            aoi_term[b] = aoi
            power_term[b] = self.s.zeta / D * total_power
            cost[b] = aoi_term[b] + power_term[b]
            for u in range(U):
                rewards[b, u] = -aoi - self.s.zeta / self.d_c * uav_power[b, u]
            done[b] = state.frame[b] + 1 >= self.s.horizon

        new_state = LoopState(new_cells, new_ages, np.asarray(state.frame) + 1)
        return LoopStep(
            state=new_state,
            cells_flat=cells_flat,
            aoi_term=aoi_term,
            power_term=power_term,
            cost=cost,
            rewards=rewards,
            uav_power=uav_power,
            served=served,
            illegal=illegal,
            legal=legal,
            bs_gain=bs_gain,
            done=done,
        )

    def cluster_ages(self, state: LoopState) -> np.ndarray:
        """Per-cluster ages (B, C), checking that all devices of a cluster agree."""
        out = np.zeros((state.ages.shape[0], self.n_clusters), dtype=np.int64)
        for b in range(state.ages.shape[0]):
            for k, devs in enumerate(self.members):
                values = {int(state.ages[b, d]) for d in devs}
                if len(values) != 1:
                    raise AssertionError(f"cluster {k} devices disagree on age: {values}")
                out[b, k] = values.pop()
        return out
