"""The one episode loop: a policy acting in the simulator, frame by frame.

:func:`rollout` is the only place where ``act -> step -> observe`` is written. Scoring
(:func:`aoi_opt.policy.evaluate_policy`), recording a plan (:func:`aoi_opt.policy.rollout_plan`),
the conformance check, plan replay (:func:`aoi_opt.plan.evaluate_plan`, :func:`replay`), the
planners' look-ahead and the studies' timings all iterate over its frames and keep what they
need.

Examples
--------
>>> import numpy as np
>>> from aoi_opt import Scenario, SwarmSimulator, make_instance
>>> from aoi_opt.policy import BasePolicy
>>> class Hover(BasePolicy):
...     name = "hover"
...     def act(self, state):
...         b, u = state.cells.shape
...         return np.full((b, u), 4), np.zeros((b, u), dtype=int)
>>> sim = SwarmSimulator(make_instance(Scenario.preset("tiny"), seed=0))
>>> costs = [f.result.cost[0] for f in rollout(Hover(), sim, rng=np.random.default_rng(0))]
>>> len(costs) == sim.horizon
True
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from .simulator import StepResult, SwarmSimulator, SwarmState

__all__ = ["Frame", "rollout", "PlanReplay", "replay"]


@dataclass(frozen=True)
class Frame:
    """One frame of a rollout.

    Attributes
    ----------
    state : SwarmState
        The state the policy acted on (batch B).
    moves, clusters : ndarray of int, shape (B, U)
        What the policy returned.
    result : StepResult
        The simulator's outcome of the frame (``result.state`` is the next state).
    """

    state: SwarmState
    moves: np.ndarray
    clusters: np.ndarray
    result: StepResult


def rollout(
    policy,
    sim: SwarmSimulator,
    batch: int = 1,
    rng: np.random.Generator | None = None,
    start: SwarmState | None = None,
    frames: int | None = None,
) -> Iterator[Frame]:
    """Play ``policy`` in ``sim`` and yield every frame.

    Parameters
    ----------
    policy : Policy
        Reset once with ``(sim, batch, rng)``, then ``act`` and ``observe`` each frame.
    sim : SwarmSimulator
    batch : int
        Episodes played side by side (ignored when ``start`` is given: its batch is used).
    rng : numpy.random.Generator, optional
        Handed to ``policy.reset``; default a generator seeded 0.
    start : SwarmState, optional
        The state to play from; default ``sim.reset(batch)``, the start of an episode.
    frames : int, optional
        Frames to play; default the rest of the horizon from ``start``'s first frame.
    """
    state = sim.reset(batch) if start is None else start
    policy.reset(sim, state.batch, np.random.default_rng(0) if rng is None else rng)
    frames = sim.horizon - int(state.frame[0]) if frames is None else frames
    for _ in range(frames):
        moves, clusters = policy.act(state)
        result = sim.step(state, moves, clusters)
        policy.observe(result)
        yield Frame(state, moves, clusters, result)
        state = result.state


class PlanReplay:
    """Plays fixed moves and clusters ``(T, U)``: row ``t - first`` at frame t, every episode.

    ``first`` is the frame of the replay's first row (0: a whole-episode plan).
    """

    name = "plan"

    def __init__(self, moves: np.ndarray, clusters: np.ndarray, first: int = 0):
        self.moves = np.asarray(moves)
        self.clusters = np.asarray(clusters)
        self.first = first

    def reset(self, sim: SwarmSimulator, batch: int, rng: np.random.Generator) -> None:
        self.batch_shape = (batch, self.moves.shape[1])

    def act(self, state: SwarmState) -> tuple[np.ndarray, np.ndarray]:
        t = int(state.frame[0]) - self.first
        return (
            np.broadcast_to(self.moves[t], self.batch_shape).copy(),
            np.broadcast_to(self.clusters[t], self.batch_shape).copy(),
        )

    def observe(self, result: StepResult) -> None:
        pass


def replay(plan, sim: SwarmSimulator, frames: int | None = None) -> Iterator[Frame]:
    """The frames of ``plan`` (anything with ``moves`` and ``clusters`` of shape (T, U)) played
    from the start of an episode at batch 1: its first ``frames`` rows (default all T)."""
    frames = plan.moves.shape[0] if frames is None else frames
    return rollout(PlanReplay(plan.moves, plan.clusters), sim, frames=frames)
