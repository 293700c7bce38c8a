"""Benchmark: the numpy simulator against the torch one, side by side, on the paper scenario.

Run: ``python benchmarks/bench_torch_simulator.py`` (``--quick`` for a smoke run,
``--threads N`` for torch's CPU threads, 1 by default like numpy's frame).
Prints frames/s (episode-frames: B episodes advanced one frame count B) of
``SwarmSimulator`` and of ``TorchSwarmSimulator`` in float64 and float32, at B = 64 and
B = 1024 episodes, U = 10, D = 300, C = 12, on the CPU and on CUDA where torch has it.
Then the largest relative difference of the float results from numpy's, over one episode,
beside the stated bound ``sim.rtol``. Actions are drawn before timing (on the simulator's
device) and replayed, so only the frame is measured; the torch step runs with
``check=False``, as a trainer on a GPU would call it (no host sync), and CUDA timings end with
a synchronisation.

On the CPU the numpy simulator is expected to be as fast or faster: a frame is a couple of
dozen small array operations either way, and torch adds a few microseconds of dispatch to
each. The point of the torch simulator is the GPU, where it keeps the frames on the device
beside the networks, so that a trainer need not copy states and actions between host and
device.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from aoi_opt import Scenario, SwarmSimulator, make_instance
from aoi_opt.torch_simulator import TorchSwarmSimulator

FRAMES = 60  # one episode of the paper (T = 60); the batch resets after each pass


def frames_per_second(sim, batch: int, moves, clusters, budget_s: float, sync) -> float:
    """Episode-frames per second of ``sim`` replaying ``moves``/``clusters`` (FRAMES, B, U)."""
    step = sim.step if isinstance(sim, SwarmSimulator) else _unchecked(sim)
    passes = 0
    start = None
    while True:  # the first pass warms up and is not timed
        state = sim.reset(batch)
        for t in range(FRAMES):
            state = step(state, moves[t], clusters[t]).state
        sync()
        if start is None:
            start = time.perf_counter()
            continue
        passes += 1
        elapsed = time.perf_counter() - start
        if elapsed >= budget_s:
            return passes * FRAMES * batch / elapsed


def largest_difference(numpy_sim, sim, moves, clusters) -> float:
    """Largest ``|torch - numpy| / |numpy|`` of the float results over one replayed episode."""
    state, tstate = numpy_sim.reset(moves.shape[1]), sim.reset(moves.shape[1])
    worst = 0.0
    for t in range(FRAMES):
        want = numpy_sim.step(state, moves[t], clusters[t])
        out = sim.step(tstate, moves[t], clusters[t])
        got = out.numpy()
        for name in ("aoi_term", "power_term", "cost", "rewards", "uav_power", "bs_gain"):
            a, b = getattr(got, name).astype(np.float64), getattr(want, name)
            worst = max(worst, float((np.abs(a - b) / np.abs(b)).max()))
        state, tstate = want.state, out.state
    return worst


def _unchecked(sim: TorchSwarmSimulator):
    def step(state, moves, clusters):
        return sim.step(state, moves, clusters, check=False)

    return step


def _row(device: str, batch: int, numpy_rate: float, rates: dict) -> str:
    """One line; the numpy figure is printed on the CPU's line, the ratio on every line."""
    shown = f"{numpy_rate:>15,.0f}" if device == "cpu" else f"{'':>15}"
    cells = " ".join(f"{rates[k]:>15,.0f}" for k in ("f64", "f32"))
    return f"{device:>6} {batch:>6} {shown} {cells} {rates['f64'] / numpy_rate:>13.2f}"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short budgets (smoke run)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    budget = 0.2 if args.quick else 2.0
    instance = make_instance(Scenario.preset("paper"), seed=args.seed)
    s = instance.scenario
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"paper scenario: U = {s.uavs}, D = {s.devices}, C = {s.n_clusters}, T = {s.horizon};"
        f" torch {torch.__version__}, {args.threads} CPU thread(s), {os.cpu_count()} cores,"
        f" load average {load:.2f}; {budget:g} s per figure"
    )
    print(f"{'device':>6} {'B':>6} {'numpy frames/s':>15} {'torch f64':>15} {'torch f32':>15}"
          f" {'f64/numpy CPU':>13}")  # fmt: skip
    rng = np.random.default_rng(args.seed)
    numpy_sim = SwarmSimulator(instance)
    for batch in (64, 1024):
        moves = rng.integers(0, 5, size=(FRAMES, batch, s.uavs))
        clusters = rng.integers(0, s.n_clusters, size=(FRAMES, batch, s.uavs))
        numpy_rate = frames_per_second(numpy_sim, batch, moves, clusters, budget, lambda: None)
        for device in devices:
            rates = {}
            sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
            tm = torch.as_tensor(moves, device=device)
            tc = torch.as_tensor(clusters, device=device)
            for key, dtype in (("f64", torch.float64), ("f32", torch.float32)):
                sim = TorchSwarmSimulator(instance, device, dtype)
                rates[key] = frames_per_second(sim, batch, tm, tc, budget, sync)
            print(_row(device, batch, numpy_rate, rates))
    for device in devices:
        for dtype in (torch.float64, torch.float32):
            sim = TorchSwarmSimulator(instance, device, dtype)
            worst = largest_difference(numpy_sim, sim, moves, clusters)
            print(
                f"{device} {dtype}: largest relative difference from numpy {worst:.2g}"
                f" over one episode of B = {moves.shape[1]} (bound sim.rtol = {sim.rtol:.2g})"
            )


if __name__ == "__main__":
    main()
