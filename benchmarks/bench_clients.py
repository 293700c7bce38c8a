"""Benchmark: SB3 PPO frames/s through the native vector env against the one-episode env.

Run: ``python benchmarks/bench_clients.py`` (needs the ``clients`` extra; ``--quick`` for a
smoke run). Trains SB3 PPO on ``small`` twice with the same hyperparameters and the same
rollout size per update (``n_envs * n_steps`` frames), once on ``gymnasium.make`` of
``aoi_opt/UAVSwarm-v1`` (SB3 wraps it in its ``DummyVecEnv`` with one env) and once on the
native vector environment (:func:`aoi_opt.envs.sb3.make_sb3_vec_env`, one batched
simulator), and prints the training frames/s of each side by side, rollouts and gradient
updates both counted. Torch runs on one thread for both. The default minibatch (1024) and
epochs (4) suit the large rollouts a vector env gives; with SB3's defaults (``--batch-size 64
--epochs 10``) the gradient updates dominate both sides and the ratio is smaller.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import gymnasium as gym
import torch
from stable_baselines3 import PPO

import aoi_opt  # noqa: F401  (registers aoi_opt/UAVSwarm-v1)
from aoi_opt.envs.sb3 import make_sb3_vec_env

ROLLOUT = 4096  # frames per PPO update, both sides


def frames_per_second(env, n_envs: int, frames: int, ppo_kw: dict, seed: int = 0) -> float:
    """Training frames/s of PPO on ``env`` (``n_envs`` episodes stepped together)."""
    model = PPO("MultiInputPolicy", env, n_steps=ROLLOUT // n_envs, seed=seed, **ppo_kw)
    model.learn(ROLLOUT)  # warm-up: first allocations and torch kernels
    start = time.perf_counter()
    model.learn(frames, reset_num_timesteps=False)
    return frames / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="small")
    parser.add_argument("--n-envs", type=int, default=256, help="native vector env size")
    parser.add_argument("--frames", type=int, default=8 * ROLLOUT, help="timed frames per side")
    parser.add_argument("--batch-size", type=int, default=1024, help="PPO minibatch, both sides")
    parser.add_argument("--epochs", type=int, default=4, help="PPO epochs, both sides")
    parser.add_argument("--quick", action="store_true", help="one rollout per side")
    args = parser.parse_args()
    frames = ROLLOUT if args.quick else args.frames
    torch.set_num_threads(1)
    ppo_kw = {"batch_size": args.batch_size, "n_epochs": args.epochs, "verbose": 0}

    single_env = gym.make("aoi_opt/UAVSwarm-v1", scenario=args.scenario)
    one = frames_per_second(single_env, 1, frames, ppo_kw)
    vec_env = make_sb3_vec_env(args.n_envs, scenario=args.scenario)
    vec = frames_per_second(vec_env, args.n_envs, frames, ppo_kw)

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"# {platform.machine()}, {os.cpu_count()} cores, load average {load:.2f},"
        f" torch threads 1; PPO rollout {ROLLOUT} frames, batch {args.batch_size},"
        f" {args.epochs} epochs; {frames} timed frames per side; scenario {args.scenario}"
    )
    print(f"{'env':<34} {'frames/s':>10}")
    print(f"{'one-episode env (gymnasium.make)':<34} {one:10.0f}")
    print(f"{f'native vector env, {args.n_envs} episodes':<34} {vec:10.0f}")
    print(f"ratio: {vec / one:.1f}x")


if __name__ == "__main__":
    main()
