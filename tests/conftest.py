"""Shared fixtures and helpers of the core tests.

``tests/`` is on ``sys.path`` under pytest's default import mode, so test modules import the
reference loop as ``from reference_loop import LoopSimulator``.
"""

from __future__ import annotations

import numpy as np
import pytest

from aoi_opt import Plan, Scenario, SwarmSimulator, make_instance


def random_legal_plan(instance, seed: int = 0) -> Plan:
    """A plan of uniformly random legal moves and random clusters (drawn by replay)."""
    s = instance.scenario
    sim = SwarmSimulator(instance)
    rng = np.random.default_rng(seed)
    state = sim.reset(1)
    moves = np.empty((s.horizon, s.uavs), dtype=np.int64)
    clusters = rng.integers(0, s.n_clusters, size=(s.horizon, s.uavs))
    for t in range(s.horizon):
        legal = sim.legal_moves(state)[0]  # (U, 5)
        moves[t] = [rng.choice(np.flatnonzero(row)) for row in legal]
        state = sim.step(state, moves[t][None], clusters[t][None]).state
    return Plan(moves, clusters, instance_digest=instance.digest)


@pytest.fixture(scope="session")
def tiny_instance():
    return make_instance(Scenario.preset("tiny"), seed=0)


@pytest.fixture(scope="session")
def small_instance():
    return make_instance(Scenario.preset("small"), seed=0)


@pytest.fixture(scope="session")
def paper_instance():
    return make_instance(Scenario.preset("paper"), seed=0)


@pytest.fixture
def legal_plan():
    """The :func:`random_legal_plan` helper, as a fixture."""
    return random_legal_plan
