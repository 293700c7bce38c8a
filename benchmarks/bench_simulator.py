"""Benchmark: batched simulator against the plain loop version, on the paper scenario.

Run: ``python benchmarks/bench_simulator.py`` (add ``--quick`` for a fast smoke run).
Prints UAV-steps per second of both implementations for B in {1, 64, 1024} episodes at
U = 10, D = 300, and the ratio batched / loop. Actions are drawn before timing, so only the
frame itself is measured; both implementations replay the same actions.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from reference_loop import LoopSimulator  # noqa: E402

from aoi_opt import Scenario, SwarmSimulator, make_instance  # noqa: E402


def time_steps(sim, batch: int, moves: np.ndarray, clusters: np.ndarray, budget_s: float) -> float:
    """UAV-steps per second of ``sim`` replaying ``moves``/``clusters`` of shape (steps, B, U)."""
    state = sim.reset(batch)
    n_uavs = moves.shape[2]
    done = 0
    start = time.perf_counter()
    while True:
        for t in range(moves.shape[0]):
            out = sim.step(state, moves[t], clusters[t])
            state = out.state
            done += 1
            if t % 60 == 59:
                state = sim.reset(batch)
        elapsed = time.perf_counter() - start
        if elapsed >= budget_s:
            return done * batch * n_uavs / elapsed


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short budgets (smoke run)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    budget = 0.2 if args.quick else 2.0

    instance = make_instance(Scenario.preset("paper"), seed=args.seed)
    s = instance.scenario
    rng = np.random.default_rng(args.seed)
    fast, loop = SwarmSimulator(instance), LoopSimulator(instance)
    print(f"paper scenario: U = {s.uavs}, D = {s.devices}, C = {s.n_clusters}, T = {s.horizon}")
    print(f"{'B':>6} {'batched UAV-steps/s':>21} {'loop UAV-steps/s':>18} {'ratio':>8}")
    for batch in (1, 64, 1024):
        steps = 60
        moves = rng.integers(0, 5, size=(steps, batch, s.uavs))
        clusters = rng.integers(0, s.n_clusters, size=(steps, batch, s.uavs))
        fast_rate = time_steps(fast, batch, moves, clusters, budget)
        loop_steps = max(1, min(steps, 2000 // batch))
        loop_rate = time_steps(loop, batch, moves[:loop_steps], clusters[:loop_steps], budget)
        print(f"{batch:>6} {fast_rate:>21,.0f} {loop_rate:>18,.0f} {fast_rate / loop_rate:>8.1f}")


if __name__ == "__main__":
    main()
