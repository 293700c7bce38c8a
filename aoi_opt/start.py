"""The plan a search starts from: the greedy planner's where it is installed."""

from __future__ import annotations

import numpy as np

from .geometry import HOVER
from .instance import Instance
from .plan import Plan

__all__ = ["start_plan"]


def start_plan(instance: Instance) -> tuple[Plan, str]:
    """The greedy planner's plan if it is registered (through the policy registry, since
    :mod:`aoi_opt` never imports the planners), else round robin while hovering (always
    legal); with the name of the method that made it."""
    from .registry import make_policy, policy_names

    if "greedy" in policy_names():
        policy = make_policy("greedy", instance)
        if hasattr(policy, "plan"):
            return policy.plan(instance), "greedy"
    s = instance.scenario
    t = np.arange(s.horizon)[:, None]
    u = np.arange(s.uavs)[None, :]
    clusters = (t * s.uavs + u) % s.n_clusters
    return Plan(np.full((s.horizon, s.uavs), HOVER), clusters, instance.digest), "round-robin"
