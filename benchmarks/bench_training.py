"""Benchmark: training frames per second of each MARL scheme at paper scale, batched vs reference.

Run: ``python benchmarks/bench_training.py`` (``--quick`` for a smoke run, ``--threads N``).

Paper scale: U = 10 UAVs, D = 300 devices, 31.25 Mbps full duplex (the ``paper`` preset),
T = 60 frames. For each of Co-MARL, PCo-MARL and D-MARL it measures, with learning on:

* batched: :class:`rl.trainer.Trainer` with the default settings (B = 64 parallel episodes,
  stacked networks, ``updates_per_frame`` gradient steps of 128 transitions per learner);
* reference: :class:`rl.reference_trainer.ReferenceTrainer`, the same networks and targets
  trained the way the authors' code does: one environment, the U networks called one after
  another, one gradient step per agent per frame;

and prints frames/s of both, their ratio, and the wall time the paper's full budget (100 000
episodes of 60 frames) would take at the batched rate. A frame is one frame of one episode
(all U UAVs act once). Timing starts after the replay holds ``learning_starts`` frames.
"""

from __future__ import annotations

import argparse
import time

import torch

from aoi_opt import Scenario, make_instance
from rl.config import DQNConfig, TrainConfig
from rl.reference_trainer import ReferenceTrainer
from rl.trainer import Trainer

SCHEMES = ("co-marl", "pco-marl", "d-marl")
PAPER_FRAMES = 100_000 * 60


def batched_rate(
    instance, scheme: str, dqn: DQNConfig, envs: int, budget_s: float
) -> tuple[float, int]:
    """Frames/s of the batched trainer (after one warm-up batch that starts learning)."""
    tr = Trainer(instance, TrainConfig(scheme=scheme, episodes=100_000, envs=envs), dqn)
    while len(tr.replay) < dqn.learning_starts:
        tr.play_batch(envs)
    tr.play_batch(envs)  # learning on from here
    frames0, updates0, start = tr.frames, tr.learner.updates, time.perf_counter()
    while time.perf_counter() - start < budget_s:
        tr.play_batch(envs)
    elapsed = time.perf_counter() - start
    return (tr.frames - frames0) / elapsed, tr.learner.updates - updates0


def reference_rate(instance, scheme: str, dqn: DQNConfig, frames: int) -> float:
    """Frames/s of the agent-by-agent reference (after filling one minibatch per agent)."""
    ref = ReferenceTrainer(instance, scheme, dqn.replace(learning_starts=dqn.batch_size), seed=0)
    ref.train_frames(dqn.batch_size)
    return ref.train_frames(frames)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short budgets (smoke run)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default: 1)")
    parser.add_argument("--envs", type=int, default=TrainConfig().envs, help="parallel episodes B")
    parser.add_argument("--seconds", type=float, default=None, help="timing budget per batched run")
    parser.add_argument(
        "--reference-frames", type=int, default=None, help="frames per reference run"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    budget = args.seconds if args.seconds is not None else (3.0 if args.quick else 20.0)
    ref_frames = args.reference_frames or (120 if args.quick else 600)

    instance = make_instance(Scenario.preset("paper"), seed=0)
    s = instance.scenario
    dqn = DQNConfig()
    print(
        f"paper scenario: U = {s.uavs}, D = {s.devices}, C = {s.n_clusters}, T = {s.horizon}, "
        f"{s.rate / 1e6:g} Mbps {s.duplex} duplex; torch threads {args.threads}; "
        f"B = {args.envs}, batch {dqn.batch_size}, updates/frame {dqn.updates_per_frame:g}"
    )
    header = f"{'scheme':<9} {'batched frames/s':>17} {'reference frames/s':>19} {'ratio':>7} {'100k episodes':>14}"
    print(header)
    print("-" * len(header))
    for scheme in SCHEMES:
        fast, _ = batched_rate(instance, scheme, dqn, args.envs, budget)
        slow = reference_rate(instance, scheme, dqn, ref_frames)
        minutes = PAPER_FRAMES / fast / 60
        print(
            f"{scheme:<9} {fast:>17,.0f} {slow:>19,.0f} {fast / slow:>7.1f} {minutes:>11.1f} min",
            flush=True,
        )


if __name__ == "__main__":
    main()
