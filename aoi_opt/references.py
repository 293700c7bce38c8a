"""The result that every exact reference, bound and planner on P1 returns.

A :class:`ReferenceResult` never claims more than it has: ``plan`` is None unless a plan
was found, ``objective`` is then the plan's score replayed in the simulator
(:func:`~aoi_opt.plan.evaluate_plan`), and ``bound`` is a proven lower bound on the optimum
of P1 (None when none was proven). Objectives and bounds are in the unit of P1 (mean over
the T frames of AoI term + power term).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .plan import Plan

__all__ = [
    "ReferenceResult",
    "OPTIMAL",
    "TIME_LIMIT",
    "TIME_LIMIT_NO_SOLUTION",
    "FEASIBLE",
    "BOUND",
    "INFEASIBLE",
    "SOLVER_ERROR",
    "STATUSES",
    "relative_gap",
]

#: The plan is optimal (within the requested gap) and ``bound`` proves it.
OPTIMAL = "optimal"
#: The time limit was hit with an incumbent plan; ``bound`` may leave a gap.
TIME_LIMIT = "time_limit"
#: The time limit was hit before any plan was found: no plan, no objective.
TIME_LIMIT_NO_SOLUTION = "time_limit_no_solution"
#: A planner's plan, scored exactly, with no claim of optimality.
FEASIBLE = "feasible"
#: A lower bound only: no plan, no objective.
BOUND = "bound"
#: The model has no feasible point (P1 itself is always feasible: this signals a bug).
INFEASIBLE = "infeasible"
#: The solver stopped for another reason; nothing it returned is trusted.
SOLVER_ERROR = "solver_error"
STATUSES = (OPTIMAL, TIME_LIMIT, TIME_LIMIT_NO_SOLUTION, FEASIBLE, BOUND, INFEASIBLE, SOLVER_ERROR)


def relative_gap(objective: float | None, bound: float | None) -> float | None:
    """``(objective - bound) / |objective|`` (0 when both are 0); None if either is missing."""
    if objective is None or bound is None or not math.isfinite(bound):
        return None
    diff = max(objective - bound, 0.0)
    scale = abs(objective)
    if scale == 0.0:
        return 0.0 if diff == 0.0 else math.inf
    return diff / scale


@dataclass(frozen=True)
class ReferenceResult:
    """What an exact solver, a bound or a planner reports about one instance.

    Attributes
    ----------
    method : str
        ``"milp"``, ``"lp"``, ``"dp"``, or a bound/planner name.
    status : str
        One of :data:`STATUSES`.
    objective : float or None
        P1 of ``plan`` replayed in the simulator; None without a plan.
    bound : float or None
        Proven lower bound on the optimum of P1; None if none was proven.
    gap : float or None
        :func:`relative_gap` of ``objective`` and ``bound``.
    plan : Plan or None
        The plan found, if any.
    solve_time_s : float
        Wall-clock seconds spent building and solving.
    nodes : int or None
        Branch-and-bound nodes (MILP), states (DP), or None.
    extra : dict
        Method-specific details (model size, solver status text, model objective, ...).
    """

    method: str
    status: str
    objective: float | None
    bound: float | None
    gap: float | None
    plan: Plan | None
    solve_time_s: float
    nodes: int | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status {self.status!r} not in {STATUSES}")
        if (self.plan is None) != (self.objective is None):
            raise ValueError("a result has an objective exactly when it has a plan")

    @classmethod
    def solved(
        cls, method, status, plan, objective, bound, solve_time_s, /, nodes=None, **extra
    ) -> ReferenceResult:
        """A result from its plan and objective (or None) and its bound (or None); ``gap`` is
        the one they achieve (:func:`relative_gap`)."""
        return cls(
            method=method,
            status=status,
            objective=objective,
            bound=bound,
            gap=relative_gap(objective, bound),
            plan=plan,
            solve_time_s=solve_time_s,
            nodes=nodes,
            extra=extra,
        )

    @classmethod
    def lower_bound(
        cls, method: str, bound: float, solve_time_s: float, /, **extra
    ) -> ReferenceResult:
        """A result that proves ``bound`` (status ``"bound"``) and holds no plan; ``extra``
        takes any keyword (``bound`` too: the kind of bound, as the bounds name it)."""
        return cls(
            method=method,
            status=BOUND,
            objective=None,
            bound=float(bound),
            gap=None,
            plan=None,
            solve_time_s=solve_time_s,
            nodes=None,
            extra=extra,
        )

    def to_dict(self) -> dict:
        """JSON-ready summary; the plan is included as its file body (or None)."""
        return {
            "method": self.method,
            "status": self.status,
            "objective": self.objective,
            "bound": self.bound,
            "gap": self.gap,
            "solve_time_s": self.solve_time_s,
            "nodes": self.nodes,
            "extra": dict(self.extra),
            "plan": None if self.plan is None else self.plan.to_dict(),
        }
