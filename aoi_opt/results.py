"""One result schema for every command's ``--json`` output, and the digits of text output.

Every JSON result that ``aoi-opt simulate``, ``evaluate-plan``, ``solve``, ``evaluate``,
``bench`` (and ``certify``) prints is a *record*: a JSON object tagged
``"format": "aoi-opt/result"``, ``"version": 1`` and ``"kind"`` (the command), whose other
keys are taken from :data:`FIELDS` only, so that one name means one thing everywhere
(``mean_power_term``, never ``power_term`` in one command and ``mean_power_term`` in another).
``evaluate`` prints a JSON list of records, one per policy; the others print one record.

A new command builds its output with :func:`make_record` (which refuses a field not in
:data:`FIELDS`) and adds any new field to :data:`FIELDS` here, with its meaning and unit.
Text output formats numbers with :func:`fmt`: 10 significant digits, enough to compare two
results at 1e-6.

Fields
------
See :data:`FIELDS` (``python -c "import aoi_opt.results as r; print(r.describe())"``).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = [
    "RESULT_FORMAT",
    "RESULT_VERSION",
    "FIELDS",
    "make_record",
    "check_record",
    "policy_score_fields",
    "plan_score_fields",
    "reference_fields",
    "fmt",
    "describe",
]

RESULT_FORMAT = "aoi-opt/result"
RESULT_VERSION = 1

#: Every field a result record may carry: name -> meaning (units). P1 values are in the
#: objective's unit: mean over the T frames of (AoI term + power term).
FIELDS: dict[str, str] = {
    "format": f"always {RESULT_FORMAT!r}",
    "version": f"schema version, {RESULT_VERSION}",
    "kind": "command that made it: simulate, evaluate-plan, solve, evaluate, bench, certify",
    # what was scored, and on what
    "policy": "policy name (simulate, evaluate, bench)",
    "method": "solver or planner (solve): milp, dp, lp, bound, greedy, graph, mpc, round-robin",
    "policy_options": "keyword options given to the policy factory",
    "policy_seed": "seed of the policy's generator",
    "batch_size": "episodes simulated at once",
    "instance_digest": "Instance.digest of the instance scored",
    "instance_seed": "seed the instance was realised with (null for a hand-made one)",
    "scenario": "every Scenario field of the instance",
    "suite": "benchmark suite name (bench)",
    "suite_version": "benchmark suite file version (bench)",
    "id": "instance id within the suite (bench)",
    # scores
    "episodes": "episodes scored",
    "objective": "P1: mean over frames of AoI term + power term (mean over episodes)",
    "objective_ci95": "half-width of the 95% Student-t interval of objective (null if < 2 episodes)",
    "average_aoi": "mean over frames of the weighted AoI term",
    "average_aoi_ci95": "half-width of the 95% interval of average_aoi",
    "mean_power_term": "mean over frames of the power term (zeta / D) sum of device powers",
    "aoi_terms": "AoI term of each frame, length T (evaluate-plan)",
    "power_terms": "power term of each frame, length T (evaluate-plan)",
    "illegal_moves": "UAV-frames whose move was illegal (replaced by hover)",
    # references and gaps
    "status": "optimal, time_limit, time_limit_no_solution, feasible, bound, infeasible, solver_error",
    "bound": "proven lower bound on the optimum of P1 (null if none)",
    "optimum": "proven optimum of P1 (bench: the suite's)",
    "gap": "solve: (objective - bound) / |objective|; bench: (objective - optimum) / optimum",
    "gap_ci95": "half-width of the 95% interval of gap",
    "solve_time_s": "wall-clock seconds of the solve",
    "nodes": "branch-and-bound nodes (milp) or states (dp)",
    "extra": "method-specific details",
    "plan": "the plan found, as a plan file body (null if none)",
    "plan_meta": "the plan file's meta (evaluate-plan)",
    "plan_method": "certify: the method that found the reported plan",
    "bound_method": "certify: the method that proved the reported bound",
    # bench
    "instances": "per-instance records (bench)",
    "summary": "bench summary: n_instances, mean_gap, worst_gap, worst_id, gap_ci95",
    "n_instances": "instances scored",
    "mean_gap": "mean over instances of gap",
    "worst_gap": "largest gap over instances",
    "worst_id": "id of the instance with the largest gap",
    "skipped": "instances not scored, each with its id and the reason",
    "reason": "why an instance was not scored",
}


def make_record(kind: str, **fields: Any) -> dict[str, Any]:
    """A result record of ``kind`` with ``fields`` (every name must be in :data:`FIELDS`)."""
    record = {"format": RESULT_FORMAT, "version": RESULT_VERSION, "kind": kind, **fields}
    check_record(record)
    return record


def check_record(record: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming any top-level key of ``record`` not in :data:`FIELDS`."""
    unknown = sorted(k for k in record if k not in FIELDS)
    if unknown:
        raise ValueError(f"result fields not in aoi_opt.results.FIELDS: {', '.join(unknown)}")


def policy_score_fields(score) -> dict[str, Any]:
    """The record fields of a :class:`~aoi_opt.policy.PolicyScore`."""
    return {
        "policy": score.name,
        "episodes": score.episodes,
        "objective": score.objective,
        "objective_ci95": score.objective_ci,
        "average_aoi": score.average_aoi,
        "average_aoi_ci95": score.average_aoi_ci,
        "mean_power_term": score.power_term,
        "illegal_moves": score.illegal_moves,
    }


def plan_score_fields(score) -> dict[str, Any]:
    """The record fields of a :class:`~aoi_opt.plan.PlanScore`."""
    return {
        "objective": score.objective,
        "average_aoi": score.average_aoi,
        "mean_power_term": score.mean_power_term,
        "aoi_terms": score.aoi_terms.tolist(),
        "power_terms": score.power_terms.tolist(),
    }


def reference_fields(result) -> dict[str, Any]:
    """The record fields of a :class:`~aoi_opt.references.ReferenceResult`."""
    return result.to_dict()


def fmt(x: float | None, digits: int = 10) -> str:
    """A number for text output: ``digits`` significant digits, ``-`` for None, ``n/a`` for nan."""
    if x is None:
        return "-"
    if not math.isfinite(x):
        return "n/a"
    return f"{x:.{digits}g}"


def describe() -> str:
    """The field table as text, one ``name: meaning`` per line."""
    width = max(map(len, FIELDS))
    return "\n".join(f"{k:<{width}}  {v}" for k, v in FIELDS.items())
