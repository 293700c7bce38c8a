"""Planners as open-loop plans: :class:`PlannerMixin` adds ``plan(instance)`` to a policy.

The recording itself is :func:`aoi_opt.policy.rollout_plan` (one episode at batch 1, written
down as a :class:`~aoi_opt.plan.Plan`), re-exported here for the planners' callers.
"""

from __future__ import annotations

from aoi_opt.errors import AoiOptError
from aoi_opt.instance import Instance
from aoi_opt.plan import Plan
from aoi_opt.policy import rollout_plan

__all__ = ["rollout_plan", "PlannerMixin"]


class PlannerMixin:
    """Adds ``plan(instance=None) -> Plan`` to a deterministic policy with ``self.instance``."""

    def plan(self, instance: Instance | None = None) -> Plan:
        """One episode on ``instance`` (default: the one the planner was built for), as a Plan."""
        instance = getattr(self, "instance", None) if instance is None else instance
        if instance is None:
            raise AoiOptError(f"{self.name}.plan() needs an instance: pass one, or build with one")
        return rollout_plan(self, instance)
