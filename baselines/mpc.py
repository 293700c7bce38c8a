"""Receding-horizon planner (MPC): re-solve the exact MILP over a short window, apply its start.

Rule
----
Every ``replan_every`` frames, for each episode of the batch, the exact MILP of
:mod:`aoi_opt.milp` is solved over the next ``H = min(window, frames left)`` frames from the
episode's current UAV cells and cluster ages (objective: the mean over the window of AoI
term + power term, no terminal cost), and the first ``replan_every`` frames of its plan are
applied. Identical episodes (same cells, ages and frame) are solved once. If a solve ends
without a plan (time limit before any incumbent), the UAVs hover and serve the clusters of
largest weighted age, one each, for that frame.

With ``window >= T`` and ``replan_every >= T`` it is the exact MILP of P1 (time limit
permitting). Cost: one MILP of about ``window / T`` of the full model's size per replan
(measured: the ``small`` preset, window 6, 12 solves in 0.9 s; the ``paper`` preset, window
6, about 3900 variables, the first solve proven optimal in 4.5 s). Solutions are memoised
per policy object by (cells, ages, frame): a solve cut short by ``time_limit`` depends on
wall-clock time, and the memo keeps the policy deterministic across its episodes.

Each window solve is warm-started from the greedy planner's decisions over the same window
from the same state (``warm_start=True``), so a solve cut short by its time limit is never
worse than greedy over that window.

Parameters: ``RecedingHorizon(instance, window=6, replan_every=1, time_limit=10.0,
rel_gap=1e-6, threads=1, warm_start=True)``.
"""

from __future__ import annotations

import numpy as np

from aoi_opt.geometry import HOVER
from aoi_opt.instance import Instance
from aoi_opt.milp import solve_milp
from aoi_opt.plan import Plan
from aoi_opt.policy import Planner
from aoi_opt.rollout import rollout
from aoi_opt.simulator import SwarmState
from aoi_opt.validate import as_float, as_int

from .greedy import GreedyPlanner

__all__ = ["RecedingHorizon"]


class RecedingHorizon(Planner):
    """Receding-horizon MILP planner (module docstring).

    Parameters
    ----------
    instance : Instance
    window : int
        Frames planned at each solve, >= 1.
    replan_every : int
        Frames applied from each plan before solving again, in ``[1, window]``.
    time_limit : float or None
        Seconds per window solve (None: until proven optimal).
    rel_gap : float
        Relative optimality gap of each window solve.
    threads : int
        HiGHS threads.
    warm_start : bool
        Hand each window solve the greedy planner's window plan as its first incumbent.
    """

    name = "mpc"

    def __init__(
        self,
        instance: Instance,
        window: int = 6,
        replan_every: int = 1,
        time_limit: float | None = 10.0,
        rel_gap: float = 1e-6,
        threads: int = 1,
        warm_start: bool = True,
    ):
        instance = self._planned_instance(instance)
        window = as_int(window, "window", lo=1)
        replan_every = as_int(replan_every, "replan_every", lo=1, hi=window)
        if time_limit is not None:
            time_limit = as_float(time_limit, "time_limit", lo=0.0, lo_open=True)
        self.instance = instance
        self.window = window
        self.replan_every = replan_every
        self.time_limit = time_limit
        self.rel_gap = as_float(rel_gap, "rel_gap", lo=0.0, hi=1.0)
        self.threads = as_int(threads, "threads", lo=1, hi=1024)
        self.warm_start = bool(warm_start)
        self.solves = 0
        self.failed_solves = 0
        # (cells, ages, frame) -> plan segment, kept across episodes: a solve cut short by
        # the time limit depends on wall-clock time, so memoising it is what makes the
        # policy deterministic (same state, same action) and repeated episodes cheap.
        self._cache = {}

    def fit(self, instance: Instance) -> None:
        """Plan for ``instance`` from now on (the memo of window solves starts empty)."""
        self.instance = instance
        self._cache = {}

    def reset(self, sim, batch, rng):
        super().reset(sim, batch, rng)
        self._segments = [None] * batch  # per episode: (first frame, moves (H, U), clusters)

    def _solve(self, cells: np.ndarray, ages: np.ndarray, frame: int):
        key = (tuple(cells.tolist()), tuple(ages.tolist()), frame)
        if key in self._cache:
            return self._cache[key]
        horizon = min(self.window, self.sim.horizon - frame)
        warm = self._greedy_window(cells, ages, frame, horizon) if self.warm_start else None
        res = solve_milp(
            self.instance,
            time_limit=self.time_limit,
            rel_gap=self.rel_gap,
            threads=self.threads,
            start_cells=cells,
            ages0=ages,
            horizon=horizon,
            warm_start=warm,
        )
        self.solves += 1
        if res.plan is not None:
            segment = (frame, res.plan.moves, res.plan.clusters)
        else:  # no incumbent in time: hover and serve the stalest clusters for one frame
            self.failed_solves += 1
            w_age = self.instance.cluster_weights * ages
            order = np.argsort(-w_age, kind="stable")
            k = order[np.arange(cells.size) % order.size]
            segment = (frame, np.full((1, cells.size), HOVER), k[None].astype(np.int64))
        self._cache[key] = segment
        return segment

    def _greedy_window(self, cells: np.ndarray, ages: np.ndarray, frame: int, horizon: int) -> Plan:
        """The greedy planner's next ``horizon`` decisions from this state, as a window plan."""
        state = SwarmState(cells[None].copy(), ages[None].copy(), np.array([frame]))
        frames = list(rollout(GreedyPlanner(self.instance), self.sim, start=state, frames=horizon))
        return Plan(
            np.array([f.moves[0] for f in frames], dtype=np.int64).reshape(horizon, cells.size),
            np.array([f.clusters[0] for f in frames], dtype=np.int64).reshape(horizon, cells.size),
        )

    def act(self, state):
        batch, n_uavs = state.cells.shape
        moves = np.empty((batch, n_uavs), dtype=np.int64)
        clusters = np.empty((batch, n_uavs), dtype=np.int64)
        for b in range(batch):
            t = int(state.frame[b])
            seg = self._segments[b]
            if seg is None or t - seg[0] >= min(self.replan_every, seg[1].shape[0]) or t < seg[0]:
                seg = self._solve(state.cells[b], state.ages[b], t)
                self._segments[b] = seg
            moves[b] = seg[1][t - seg[0]]
            clusters[b] = seg[2][t - seg[0]]
        return moves, clusters
