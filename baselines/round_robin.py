"""Cyclic round robin: the UAVs hover and serve the clusters in turn.

At frame t UAV u serves cluster ``(t U + u) mod C``, so each frame serves U consecutive
clusters of the cycle 0, 1, ..., C-1, 0, ...; with equal weights no schedule beats this in
steady state (SPEC). The UAVs never move, so the power term is whatever the start cells give.
Being deterministic, it is also a plan: :meth:`RoundRobin.plan` (and
``aoi-opt solve --method round-robin --plan-out FILE``).
"""

from __future__ import annotations

import numpy as np

from aoi_opt.geometry import HOVER
from aoi_opt.policy import Planner

__all__ = ["RoundRobin"]


class RoundRobin(Planner):
    """Hover and serve cluster ``(t U + u) mod C`` at frame t.

    Parameters
    ----------
    instance : Instance, optional
        The instance :meth:`plan` plans for by default (the policy itself works on any).
    """

    name = "round-robin"

    def act(self, state):
        u = np.arange(self.sim.n_uavs)
        clusters = (state.frame[:, None] * self.sim.n_uavs + u[None, :]) % self.sim.n_clusters
        moves = np.full(state.cells.shape, HOVER, dtype=np.int64)
        return moves, clusters.astype(np.int64)
