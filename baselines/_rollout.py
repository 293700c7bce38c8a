"""Record one episode of a policy as an open-loop :class:`~aoi_opt.plan.Plan`.

A deterministic planner is an open-loop plan in disguise: :func:`rollout_plan` runs it for
one episode (batch 1) and writes down its moves and clusters, so that ``--plan-out`` and
:func:`~aoi_opt.plan.evaluate_plan` can replay it exactly. :class:`PlannerMixin` gives a
policy class the ``plan(instance)`` method built on it.
"""

from __future__ import annotations

import numpy as np

from aoi_opt.instance import Instance
from aoi_opt.plan import Plan
from aoi_opt.policy import Policy
from aoi_opt.simulator import SwarmSimulator

__all__ = ["rollout_plan", "PlannerMixin"]


def rollout_plan(policy: Policy, instance: Instance, seed: int = 0) -> Plan:
    """Run ``policy`` for one episode of ``instance`` and return what it did as a Plan.

    Parameters
    ----------
    policy : Policy
    instance : Instance
    seed : int
        Seed of the generator handed to ``policy.reset`` (irrelevant to deterministic ones).

    Returns
    -------
    Plan
        Moves and clusters of shape (T, U), ``instance_digest`` set, and ``meta`` holding the
        policy name and the episode's ``objective``, ``average_aoi`` and ``mean_power_term``
        as the simulator scored them.
    """
    sim = SwarmSimulator(instance)
    policy.reset(sim, 1, np.random.default_rng(seed))
    state = sim.reset(1)
    horizon, uavs = sim.horizon, sim.n_uavs
    moves = np.empty((horizon, uavs), dtype=np.int64)
    clusters = np.empty((horizon, uavs), dtype=np.int64)
    aoi = power = 0.0
    for t in range(horizon):
        m, k = policy.act(state)
        out = sim.step(state, m, k)
        policy.observe(out)
        moves[t], clusters[t] = np.asarray(m)[0], np.asarray(k)[0]
        aoi += float(out.aoi_term[0])
        power += float(out.power_term[0])
        state = out.state
    return Plan(
        moves,
        clusters,
        instance_digest=instance.digest,
        meta={
            "method": policy.name,
            "objective": (aoi + power) / horizon,
            "average_aoi": aoi / horizon,
            "mean_power_term": power / horizon,
        },
    )


class PlannerMixin:
    """Adds ``plan(instance=None) -> Plan`` to a deterministic policy with ``self.instance``."""

    def plan(self, instance: Instance | None = None) -> Plan:
        """One episode on ``instance`` (default: the one the planner was built for), as a Plan."""
        return rollout_plan(self, self.instance if instance is None else instance)
