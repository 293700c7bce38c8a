"""How a trained policy holds up under a little exploration, and how often its UAVs serve the
same cluster in the same frame.

A D-MARL UAV sees only its own services, so each learns a tour of its own, and its greedy policy
is deterministic: UAVs whose tours coincide serve the same clusters frame after frame, while
random moves, as in training, pull them apart. For each epsilon this scores the checkpoint's
epsilon-greedy policy (:class:`rl.policy.LearnedPolicy`) on its instance and reports the average
AoI, P1, the mean power term, and the *service spread*: the number of distinct clusters served
per frame divided by U (1: no two UAVs ever serve one cluster in the same frame). ``--compare``
adds registered policies (the greedy planner, the random walk) on the same instance.

    python -m studies.exploration CHECKPOINT [--epsilons 0,0.02,0.05,0.1] [--episodes 20]
        [--seed 0] [--compare greedy] [--compare random-walk]

Greedy (epsilon 0) is deterministic, so it is scored on one episode.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

import numpy as np

from aoi_opt.cli import OneLineParser, nonnegative_int, positive_int
from aoi_opt.errors import AoiOptError
from aoi_opt.instance import Instance
from aoi_opt.policy import Policy
from aoi_opt.registry import make_policy
from aoi_opt.rollout import rollout
from aoi_opt.simulator import SwarmSimulator
from rl.policy import LearnedPolicy

__all__ = ["ExplorationScore", "score_with_exploration", "main"]


@dataclass(frozen=True)
class ExplorationScore:
    """One policy's scores, means over its episodes and frames."""

    name: str
    episodes: int
    average_aoi: float
    objective: float  # P1
    power_term: float
    service_spread: float  # distinct clusters served per frame / U, in (0, 1]

    def line(self) -> str:
        return (
            f"{self.name}: average AoI {self.average_aoi:.4f}, P1 {self.objective:.4f},"
            f" power term {self.power_term:.4f}, service spread {self.service_spread:.3f}"
            f" ({self.episodes} episodes)"
        )


def score_with_exploration(
    policy: Policy, instance: Instance, episodes: int, seed: int = 0
) -> ExplorationScore:
    """Score ``policy`` on ``instance`` over ``episodes`` episodes, its randomness (a learned
    policy's exploration) drawn from ``seed``."""
    if episodes < 1:
        raise AoiOptError(f"episodes: must be an integer >= 1, got {episodes}")
    sim = SwarmSimulator(instance)
    aoi = power = 0.0
    distinct = 0
    for frame in rollout(policy, sim, episodes, np.random.default_rng(seed)):
        aoi += float(frame.result.aoi_term.sum())
        power += float(frame.result.power_term.sum())
        clusters = np.sort(np.asarray(frame.clusters), axis=1)  # (B, U)
        distinct += int((np.diff(clusters, axis=1) != 0).sum()) + clusters.shape[0]
    frames = episodes * sim.horizon
    return ExplorationScore(
        policy.name,
        episodes,
        aoi / frames,
        (aoi + power) / frames,
        power / frames,
        distinct / (frames * sim.n_uavs),
    )


def _epsilons(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected numbers separated by commas, got {text!r}"
        ) from None


def main(argv: list[str] | None = None) -> int:
    """Print one line per epsilon and compared policy; exit 2 on bad input or an unreadable
    checkpoint."""
    p = OneLineParser(
        prog="python -m studies.exploration",
        tool="studies.exploration",
        description=" ".join(__doc__.split("\n\n")[0].split()),
    )
    p.add_argument("checkpoint", help="checkpoint.pt or policy.pt of a training run")
    p.add_argument(
        "--epsilons",
        type=_epsilons,
        default=[0.0, 0.02, 0.05, 0.1],
        metavar="E,E,...",
        help="exploration rates in [0, 1], comma-separated (default 0,0.02,0.05,0.1)",
    )
    p.add_argument(
        "--episodes", type=positive_int, default=20, metavar="N", help="episodes per epsilon > 0"
    )
    p.add_argument(
        "--seed", type=nonnegative_int, default=0, metavar="S", help="seed of the exploration"
    )
    p.add_argument(
        "--compare",
        action="append",
        default=[],
        metavar="NAME",
        help="also score this registered policy (repeatable), e.g. greedy",
    )
    args = p.parse_args(argv)
    try:
        greedy = LearnedPolicy.from_checkpoint(args.checkpoint)  # read once, for every epsilon
        instance = greedy.instance
        for eps in args.epsilons:
            # The scheme's state (D-MARL's estimates) is reset by every rollout, so it is shared.
            policy = LearnedPolicy(greedy.learner, greedy.scheme, epsilon=eps)
            n = args.episodes if eps else 1  # greedy is deterministic
            print(score_with_exploration(policy, instance, n, args.seed).line(), flush=True)
        for name in args.compare:
            score = score_with_exploration(
                make_policy(name, instance), instance, args.episodes, args.seed
            )
            print(score.line(), flush=True)
    except (AoiOptError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
