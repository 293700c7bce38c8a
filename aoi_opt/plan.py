"""Plans (a move and a cluster per UAV per frame), their files, and their exact score on P1.

File format (``format = "aoi-opt/plan"``, ``version = 1``)::

    {"format": "aoi-opt/plan", "version": 1,
     "instance_digest": "7e97fff295b63a52",   # optional: Instance.digest it was made for
     "moves": [["H", "N"], ...],              # T rows of U letters from N, S, E, W, H
     "clusters": [[0, 3], ...],               # T rows of U cluster indices in [0, C)
     "meta": {...}}                           # optional, free-form (method, objective, ...)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import IllegalPlanError, InstanceFileError
from .geometry import MOVE_NAMES, N_MOVES
from .instance import Instance
from .io import VersionedFile, integer_array
from .rollout import replay
from .simulator import SwarmSimulator
from .validate import FieldError, as_list

__all__ = ["Plan", "PlanScore", "evaluate_plan", "PLAN_FORMAT", "PLAN_VERSION"]

PLAN_FORMAT = "aoi-opt/plan"
PLAN_VERSION = 1


@dataclass(frozen=True, eq=False)
class Plan(VersionedFile):
    """An open-loop plan for one episode.

    Attributes
    ----------
    moves : ndarray of int64, shape (T, U)
        Move index per frame and UAV (0..4 = N, S, E, W, H).
    clusters : ndarray of int64, shape (T, U)
        Served cluster per frame and UAV.
    instance_digest : str or None
        Digest of the instance the plan was made for; checked by :func:`evaluate_plan`.
    meta : dict
        Free-form provenance (solver, status, ...).
    """

    file_format = PLAN_FORMAT
    file_version = PLAN_VERSION

    moves: np.ndarray
    clusters: np.ndarray
    instance_digest: str | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        moves = integer_array(self.moves, "moves")
        clusters = integer_array(self.clusters, "clusters")
        if moves.ndim != 2 or moves.shape != clusters.shape:
            raise ValueError(
                f"moves and clusters must both have shape (T, U); got {moves.shape}, {clusters.shape}"
            )
        object.__setattr__(self, "moves", moves)
        object.__setattr__(self, "clusters", clusters)

    @property
    def horizon(self) -> int:
        return self.moves.shape[0]

    @property
    def n_uavs(self) -> int:
        return self.moves.shape[1]

    def to_dict(self) -> dict:
        return {
            "format": PLAN_FORMAT,
            "version": PLAN_VERSION,
            "instance_digest": self.instance_digest,
            "moves": [[MOVE_NAMES[m] for m in row] for row in self.moves.tolist()],
            "clusters": self.clusters.tolist(),
            "meta": self.meta,
        }

    @classmethod
    def from_dict(cls, data: dict, source: str = "plan") -> Plan:
        """Build from a plan file body (:meth:`to_dict`); ``source`` names it in errors."""
        path = source
        if not isinstance(data, dict) or data.get("format", PLAN_FORMAT) != PLAN_FORMAT:
            raise InstanceFileError(f"{path}: not an {PLAN_FORMAT} body")
        try:
            rows = as_list(data["moves"], f"{path}: field 'moves'", "T rows of U move letters")
            for row in rows:  # a row that is a string ("NSNS") is not U letters
                as_list(row, f"{path}: field 'moves'", "T rows of U move letters")
            moves = [[MOVE_NAMES.index(m) for m in row] for row in rows]
            return cls(
                moves=np.array(moves, dtype=np.int64).reshape(len(moves), -1),
                clusters=data["clusters"],
                instance_digest=data.get("instance_digest"),
                meta=dict(data.get("meta") or {}),
            )
        except KeyError as exc:
            raise InstanceFileError(f"{path}: missing field {exc}") from None
        except FieldError as exc:
            raise InstanceFileError(str(exc)) from None
        except (TypeError, ValueError, OverflowError) as exc:
            raise InstanceFileError(
                f"{path}: field 'moves' must hold letters from {', '.join(MOVE_NAMES)} and"
                f" field 'clusters' integers, in T rows of U ({exc})"
            ) from None


@dataclass(frozen=True)
class PlanScore:
    """Exact score of one plan on P1.

    Attributes
    ----------
    objective : float
        P1: mean over the T frames of (AoI term + power term).
    average_aoi : float
        Mean over frames of the AoI term (the figures' y-axis).
    mean_power_term : float
        Mean over frames of the power term.
    aoi_terms, power_terms : ndarray, shape (T,)
        Per-frame terms.
    """

    objective: float
    average_aoi: float
    mean_power_term: float
    aoi_terms: np.ndarray
    power_terms: np.ndarray


def evaluate_plan(instance: Instance, plan: Plan, check_digest: bool = True) -> PlanScore:
    """Replay ``plan`` in the simulator and score it on P1.

    Raises
    ------
    IllegalPlanError
        At the first frame and UAV whose move is illegal or whose cluster is out of range.
    InstanceFileError
        If the plan's shape does not match the instance, or (with ``check_digest``) it was
        made for another instance.
    """
    s = instance.scenario
    if plan.moves.shape != (s.horizon, s.uavs):
        raise InstanceFileError(
            f"plan has shape (T, U) = {plan.moves.shape}; the instance needs ({s.horizon}, {s.uavs})"
        )
    if check_digest and plan.instance_digest not in (None, instance.digest):
        raise InstanceFileError(
            f"plan was made for instance {plan.instance_digest}, not {instance.digest}"
        )
    # Frames up to the first index out of range are replayed; the first error in frame order
    # (an illegal move, else that index) is the one reported.
    bad = (plan.moves < 0) | (plan.moves >= N_MOVES) | (plan.clusters < 0)
    bad |= plan.clusters >= s.n_clusters
    playable = int(np.argmax(bad.any(axis=1))) if bad.any() else s.horizon
    aoi, power = np.empty(s.horizon), np.empty(s.horizon)
    for t, frame in enumerate(replay(plan, SwarmSimulator(instance), playable)):
        out = frame.result
        if out.illegal.any():
            u = int(np.flatnonzero(out.illegal[0])[0])
            cell = instance.grid.cell(frame.state.cells[0, u])
            raise IllegalPlanError(
                t,
                u,
                f"move {MOVE_NAMES[plan.moves[t, u]]} from cell {cell} leaves the grid or enters the no-fly zone",
            )
        aoi[t], power[t] = out.aoi_term[0], out.power_term[0]
    if playable < s.horizon:
        t = playable
        u = int(np.argmax(bad[t]))
        move, cluster = plan.moves[t, u], plan.clusters[t, u]
        if not 0 <= move < N_MOVES:
            raise IllegalPlanError(t, u, f"move index {move} not in [0, {N_MOVES})")
        raise IllegalPlanError(t, u, f"cluster {cluster} not in [0, {s.n_clusters})")
    return PlanScore(
        objective=float(np.mean(aoi + power)),
        average_aoi=float(aoi.mean()),
        mean_power_term=float(power.mean()),
        aoi_terms=aoi,
        power_terms=power,
    )
