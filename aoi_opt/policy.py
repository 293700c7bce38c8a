"""The one interface by which every policy, planner and learned scheme is run and scored.

A policy is anything with ``name``, ``reset``, ``act`` and ``observe`` (:class:`Policy`). It
is handed the full batched state each frame and is trusted to use only the information its
scheme may know (a decentralised learner keeps its own AoI estimate, for instance).
:func:`evaluate_policy` runs N episodes in batches through the simulator and scores them on P1;
:func:`check_policy` is the conformance check that every policy must pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .errors import AoiOptError
from .geometry import N_MOVES
from .instance import Instance
from .plan import Plan
from .resources import require_memory
from .rollout import PlanReplay, rollout
from .simulator import StepResult, SwarmSimulator, SwarmState

__all__ = [
    "Policy",
    "BasePolicy",
    "PlanPolicy",
    "Planner",
    "PolicyScore",
    "evaluate_policy",
    "check_policy",
    "mean_ci",
    "rollout_plan",
]


@runtime_checkable
class Policy(Protocol):
    """What acts in the simulator.

    ``reset`` is called before each batch of episodes, ``act`` once per frame, and
    ``observe`` after each frame with its result.
    """

    name: str

    def reset(self, sim: SwarmSimulator, batch: int, rng: np.random.Generator) -> None:
        """Prepare for ``batch`` new episodes of ``sim``; draw any randomness from ``rng``."""

    def act(self, state: SwarmState) -> tuple[np.ndarray, np.ndarray]:
        """Moves and clusters, each of shape (B, U) and dtype int."""

    def observe(self, result: StepResult) -> None:
        """See the outcome of the frame just played."""


class BasePolicy:
    """Convenience base: the instance rule, and the simulator, batch and generator kept.

    Every policy is built for an instance (``factory(instance, **options)``, as the registry
    calls it). One rule holds for all of them: run on another instance, ``reset`` hands it to
    :meth:`fit` first. A policy that only reads the simulator (random walk, round robin)
    takes it as it is, a planner rebuilds its tables, and a learned policy refuses it (its
    networks were trained on one instance). ``observe`` does nothing.
    """

    name = "base"

    def __init__(self, instance: Instance | None = None):
        self.instance = instance

    def fit(self, instance: Instance) -> None:
        """Adapt to ``instance`` (default: keep it; override to rebuild tables or refuse)."""
        self.instance = instance

    def reset(self, sim: SwarmSimulator, batch: int, rng: np.random.Generator) -> None:
        mine = getattr(self, "instance", None)
        if mine is None or (sim.instance is not mine and sim.instance.digest != mine.digest):
            self.fit(sim.instance)
        self.sim = sim
        self.batch = batch
        self.rng = rng

    def act(self, state: SwarmState) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def observe(self, result: StepResult) -> None:
        pass


class Planner(BasePolicy):
    """A deterministic policy, hence an open-loop plan in disguise: adds :meth:`plan`.

    A planner with tables takes the instance it plans for first (checked by
    :meth:`_planned_instance`) and rebuilds its tables in :meth:`fit` when run on another.
    """

    def _planned_instance(self, instance) -> Instance:
        """``instance`` if it is an :class:`Instance`, else an error naming the planner."""
        if not isinstance(instance, Instance):
            raise AoiOptError(f"{type(self).__name__} needs an Instance")
        return instance

    def plan(self, instance: Instance | None = None) -> Plan:
        """One episode on ``instance`` (default: the one it was built for), as a Plan."""
        instance = self.instance if instance is None else instance
        if instance is None:
            raise AoiOptError(f"{self.name}.plan() needs an instance: pass one, or build with one")
        return rollout_plan(self, instance)


class PlanPolicy(PlanReplay):
    """Replays one open-loop :class:`~aoi_opt.plan.Plan` in every episode of the batch."""

    def __init__(self, plan: Plan, name: str = "plan"):
        super().__init__(plan.moves, plan.clusters)
        self.plan = plan
        self.name = name

    def reset(self, sim, batch, rng):
        if self.plan.moves.shape != (sim.horizon, sim.n_uavs):
            raise ValueError(
                f"plan shape {self.plan.moves.shape} does not fit (T, U) = ({sim.horizon}, {sim.n_uavs})"
            )
        super().reset(sim, batch, rng)


def mean_ci(x: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Mean and half-width of the Student-t confidence interval of the mean (nan for n < 2)."""
    from scipy import stats  # scipy.stats: imported when used

    x = np.asarray(x, dtype=float)
    if x.size < 2:
        return float(x.mean()) if x.size else math.nan, math.nan
    half = stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)
    return float(x.mean()), float(half)


@dataclass(frozen=True)
class PolicyScore:
    """Score of a policy over N episodes, with 95% confidence half-widths.

    Per-episode arrays have shape (N,): ``objectives`` is P1 of each episode,
    ``average_aois`` its mean AoI term, ``power_terms`` its mean power term.
    """

    name: str
    episodes: int
    objective: float
    objective_ci: float
    average_aoi: float
    average_aoi_ci: float
    power_term: float
    illegal_moves: int
    objectives: np.ndarray
    average_aois: np.ndarray
    power_terms: np.ndarray

    def to_dict(self) -> dict:
        """JSON-ready summary (without per-episode arrays)."""
        return {
            "policy": self.name,
            "episodes": self.episodes,
            "objective": self.objective,
            "objective_ci95": self.objective_ci,
            "average_aoi": self.average_aoi,
            "average_aoi_ci95": self.average_aoi_ci,
            "power_term": self.power_term,
            "illegal_moves": self.illegal_moves,
        }


def evaluate_policy(
    policy: Policy,
    instance: Instance,
    episodes: int = 100,
    batch_size: int = 1024,
    seed: int | np.random.Generator | None = 0,
    progress: bool = False,
) -> PolicyScore:
    """Run ``episodes`` episodes of ``policy`` on ``instance`` and score them on P1.

    Episodes run in batches of at most ``batch_size``; one generator made from ``seed``
    feeds the policy across batches, so the same seed and batch size give the same scores.
    ``progress`` shows a bar in episodes.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    s = instance.scenario
    # Per-episode scores (3 float arrays of N) and one batch's state and temporaries.
    batch = min(batch_size, episodes)
    require_memory(
        8 * (3 * episodes + 16 * batch * (s.n_clusters + 5 * s.uavs)),
        f"scoring {episodes} episodes in batches of {batch}",
        "the episodes or the batch size",
    )
    rng = np.random.default_rng(seed)
    sim = SwarmSimulator(instance)
    horizon = sim.horizon
    aoi = np.zeros(episodes)
    power = np.zeros(episodes)
    illegal = 0
    bar = _progress(episodes, horizon, policy.name) if progress else None
    try:
        for start in range(0, episodes, batch_size):
            b = min(batch_size, episodes - start)
            for frame in rollout(policy, sim, b, rng):
                aoi[start : start + b] += frame.result.aoi_term
                power[start : start + b] += frame.result.power_term
                illegal += int(frame.result.illegal.sum())
                if bar is not None:
                    bar.update(b)  # counted in episode-frames, shown in episodes
    finally:
        if bar is not None:
            bar.close()
    aoi /= horizon
    power /= horizon
    objectives = aoi + power
    obj, obj_ci = mean_ci(objectives)
    a, a_ci = mean_ci(aoi)
    return PolicyScore(
        name=policy.name,
        episodes=episodes,
        objective=obj,
        objective_ci=obj_ci,
        average_aoi=a,
        average_aoi_ci=a_ci,
        power_term=float(power.mean()),
        illegal_moves=illegal,
        objectives=objectives,
        average_aois=aoi,
        power_terms=power,
    )


def rollout_plan(policy: Policy, instance: Instance, seed: int = 0) -> Plan:
    """Run ``policy`` for one episode of ``instance`` and return what it did as a Plan.

    A deterministic planner is an open-loop plan in disguise: this writes its moves and
    clusters down, so that plan files, the MILP's warm start and
    :func:`~aoi_opt.plan.evaluate_plan` replay it exactly.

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
    horizon, uavs = sim.horizon, sim.n_uavs
    moves = np.empty((horizon, uavs), dtype=np.int64)
    clusters = np.empty((horizon, uavs), dtype=np.int64)
    aoi = power = 0.0
    for t, frame in enumerate(rollout(policy, sim, 1, np.random.default_rng(seed))):
        moves[t], clusters[t] = np.asarray(frame.moves)[0], np.asarray(frame.clusters)[0]
        aoi += float(frame.result.aoi_term[0])
        power += float(frame.result.power_term[0])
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


def _progress(episodes: int, horizon: int, name: str):
    from tqdm.auto import tqdm

    # Integer episode-frames keep the count exact; unit_scale shows them as episodes.
    return tqdm(
        total=episodes * horizon,
        desc=name,
        unit="episode",
        unit_scale=1 / horizon,
        bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} episodes [{elapsed}<{remaining}, {rate_fmt}]",
    )


def check_policy(policy: Policy, instance: Instance, batch: int = 3, seed: int = 0) -> None:
    """Conformance check: raise ``AssertionError`` where ``policy`` breaks the interface.

    Checks that it has a name, returns integer arrays of shape (B, U) in range, never asks
    for an illegal move, leaves the state untouched, and gives the same actions for the
    same seed.
    """
    assert isinstance(policy, Policy), f"{policy!r} lacks name/reset/act/observe"
    assert isinstance(policy.name, str) and policy.name, "policy.name must be a non-empty string"
    sim = SwarmSimulator(instance)

    def actions():
        out = []
        frames = rollout(_Checked(policy, sim), sim, batch, np.random.default_rng(seed))
        for t, frame in enumerate(frames):
            assert not frame.result.illegal.any(), f"illegal move at frame {t}"
            out.append((frame.moves.copy(), frame.clusters.copy()))
        return out

    first, second = actions(), actions()
    for t, ((m1, c1), (m2, c2)) in enumerate(zip(first, second, strict=True)):
        assert np.array_equal(m1, m2) and np.array_equal(c1, c2), (
            f"same seed, other action at frame {t}"
        )


class _Checked:
    """``policy`` with every ``act`` checked as :func:`check_policy` states it."""

    def __init__(self, policy: Policy, sim: SwarmSimulator):
        self.policy, self.sim = policy, sim
        self.name = policy.name

    def reset(self, sim, batch, rng):
        self.batch = batch
        self.policy.reset(sim, batch, rng)

    def act(self, state):
        t = int(state.frame[0])
        before = (state.cells.copy(), state.ages.copy())
        moves, clusters = self.policy.act(state)
        moves, clusters = np.asarray(moves), np.asarray(clusters)
        assert np.array_equal(state.cells, before[0]) and np.array_equal(state.ages, before[1]), (
            "act() must not modify the state"
        )
        limits = (("moves", moves, N_MOVES), ("clusters", clusters, self.sim.n_clusters))
        for name, arr, hi in limits:
            assert arr.shape == (self.batch, self.sim.n_uavs), f"{name} shape {arr.shape}"
            assert np.issubdtype(arr.dtype, np.integer), f"{name} dtype {arr.dtype}"
            assert arr.min() >= 0 and arr.max() < hi, f"{name} out of [0, {hi}) at frame {t}"
        return moves, clusters

    def observe(self, result):
        self.policy.observe(result)
