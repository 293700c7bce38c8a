"""The paper's random-walk baseline (RW): a uniform legal move and a uniform cluster."""

from __future__ import annotations

import numpy as np

from aoi_opt.policy import BasePolicy

__all__ = ["RandomWalk"]


class RandomWalk(BasePolicy):
    """Each UAV, each frame: a move drawn uniformly among its legal moves (hover included)
    and a cluster drawn uniformly among all C clusters, independently of everything else."""

    name = "random-walk"

    def act(self, state):
        legal = self.sim.legal_moves(state)  # (B, U, 5)
        # Uniform among legal moves: the arg-max of uniform keys over the legal set.
        keys = np.where(legal, self.rng.random(legal.shape), -1.0)
        moves = keys.argmax(axis=-1)
        clusters = self.rng.integers(0, self.sim.n_clusters, size=state.cells.shape)
        return moves, clusters
