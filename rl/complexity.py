"""Complexity figures of the paper's Table II: computations, time per episode, signalling.

Definitions
-----------
multiply-adds per decision
    The multiply-adds of the matrix products of the Q-network forward passes that one frame's
    decision of the whole swarm needs (all U UAVs, one episode), counted by
    :class:`torch.utils.flop_counter.FlopCounterMode` (which counts ``2 m n k`` FLOPs per
    ``m x k`` by ``k x n`` product; multiply-adds = FLOPs / 2). Bias additions, ReLUs,
    masking and the arg-max are not counted. For the MARL schemes this is
    ``U * sum_l in_l out_l``; for C-RL, one network with a ``(5C)^U``-wide output layer.
time per episode
    Wall time of one greedy episode of T frames at batch 1 through the policy interface
    (acting and simulating; no learning), median of ``repeats`` runs, on this machine's CPU.
signalling
    Messages per frame other than relayed data (SPEC): C-RL U; Co-MARL U(U-1) + 2U;
    PCo-MARL 3U; D-MARL 2U; random walk U. At U = 3: 3, 12, 9, 6, 3 (the paper's Table II).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from aoi_opt.instance import Instance
from aoi_opt.policy import Policy
from aoi_opt.rollout import rollout
from aoi_opt.simulator import SwarmSimulator

from .config import DQNConfig, untrained_config
from .dqn import DQNLearner
from .errors import RLConfigError
from .policy import LearnedPolicy
from .schemes import make_scheme

__all__ = [
    "SIGNALLING",
    "signalling",
    "decision_macs",
    "formula_macs",
    "episode_time",
    "Complexity",
    "scheme_complexity",
]

#: Messages per frame as a function of U (SPEC); ``rw`` is the random walk.
SIGNALLING = {
    "c-rl": lambda u: u,
    "co-marl": lambda u: u * (u - 1) + 2 * u,
    "pco-marl": lambda u: 3 * u,
    "d-marl": lambda u: 2 * u,
    "rw": lambda u: u,
}


def signalling(scheme: str, uavs: int) -> int:
    """Messages per frame of ``scheme`` (a learning scheme or ``rw``) with ``uavs`` UAVs."""
    if scheme not in SIGNALLING:
        raise RLConfigError("scheme", f"got {scheme!r}; allowed: {', '.join(SIGNALLING)}")
    return int(SIGNALLING[scheme](uavs))


def decision_macs(learner: DQNLearner, scheme, sim: SwarmSimulator) -> int:
    """Multiply-adds counted for one greedy decision of every UAV at batch 1 (from the start state)."""
    scheme.reset(1)
    state = sim.reset(1)
    legal = sim.legal_moves(state)
    with FlopCounterMode(display=False) as counter:
        scheme.act(learner, state, legal, 0.0, None)
    return counter.get_total_flops() // 2


def formula_macs(scheme, hidden=(64, 128, 64)) -> int:
    """``groups * sum_l in_l out_l``: what :func:`decision_macs` must count."""
    widths = (scheme.in_dim, *hidden, scheme.n_actions)
    return scheme.groups * sum(a * b for a, b in zip(widths[:-1], widths[1:], strict=True))


def episode_time(policy: Policy, instance: Instance, repeats: int = 20, seed: int = 0) -> float:
    """Median wall time, seconds, of one episode of ``policy`` at batch 1 (one warm-up run first)."""
    sim = SwarmSimulator(instance)
    rng = np.random.default_rng(seed)
    times = []
    for r in range(repeats + 1):
        start = time.perf_counter()
        for _ in rollout(policy, sim, 1, rng):
            pass
        if r:
            times.append(time.perf_counter() - start)
    return float(np.median(times))


@dataclass(frozen=True)
class Complexity:
    """One row of Table II for one scheme."""

    scheme: str
    uavs: int
    macs_per_decision: int
    episode_time_s: float
    signalling: int

    def to_dict(self) -> dict:
        return asdict(self)


def scheme_complexity(
    name: str,
    instance: Instance,
    learner: DQNLearner | None = None,
    dqn: DQNConfig | None = None,
    repeats: int = 20,
    max_joint_actions: int = 1 << 18,
) -> Complexity:
    """Table II row of a learning scheme on ``instance``.

    The counts do not depend on the weights, so an untrained ``learner`` (the default: fresh
    networks of ``dqn``) gives the same multiply-adds and, up to noise, the same time.
    """
    # Untrained networks: the counts do not depend on the weights.
    dqn = untrained_config(dqn or (learner.cfg if learner is not None else None))
    scheme = make_scheme(name, instance, max_joint_actions, hidden_last=dqn.hidden[-1])
    if learner is None:
        learner = DQNLearner(
            scheme.groups,
            scheme.in_dim,
            scheme.n_clusters,
            scheme.controlled,
            dqn,
            torch.Generator().manual_seed(0),
        )
    sim = SwarmSimulator(instance)
    with torch.no_grad():
        macs = decision_macs(learner, scheme, sim)
    seconds = episode_time(
        LearnedPolicy(learner, make_scheme(name, instance, max_joint_actions)), instance, repeats
    )
    return Complexity(
        name, instance.scenario.uavs, int(macs), seconds, signalling(name, instance.scenario.uavs)
    )
