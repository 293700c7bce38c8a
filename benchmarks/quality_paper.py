"""Quality at paper scale: train a scheme for the paper's budget and score it beside references.

Run: ``python benchmarks/quality_paper.py --scheme co-marl --uavs 10`` (100 000 episodes:
about 18 minutes for Co-MARL at U = 10 on 2 cores). Trains with the documented defaults of
``rl/config.py`` (the same run as ``aoi-opt train --scheme co-marl --scenario paper --uavs 10
--episodes 100000 --eval-every 10000``), then prints the greedy policy's P1 and average AoI
beside the paper's Co-MARL figure, round robin, the greedy planner and the scheduling bound,
and the greedy evaluation every tenth of training.
"""

from __future__ import annotations

import argparse
import time

from aoi_opt import Scenario, evaluate_policy, make_instance
from aoi_opt.bounds import scheduling_bound
from aoi_opt.registry import make_policy
from rl.config import SCHEMES, DQNConfig, TrainConfig
from rl.trainer import Trainer

#: The paper's Co-MARL average AoI (Fig. Number_UAVs, 300 devices, full duplex, 31.25 Mbps).
PAPER_CO_MARL_AOI = {3: 2.6, 10: 1.9}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scheme", default="co-marl", choices=SCHEMES)
    parser.add_argument("--uavs", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0, help="training seed (instance seed 0)")
    parser.add_argument("--out", default=None, help="run folder (metrics, checkpoints)")
    args = parser.parse_args(argv)

    inst = make_instance(Scenario.preset("paper", uavs=args.uavs), seed=0)
    config = TrainConfig(
        scheme=args.scheme,
        episodes=args.episodes,
        seed=args.seed,
        eval_every=max(1, args.episodes // 10),
        out_dir=args.out,
    )
    t0 = time.perf_counter()
    result = Trainer(inst, config, DQNConfig()).train(progress=True)
    wall = time.perf_counter() - t0
    learned = result.final_eval
    print(
        f"{args.scheme}, U = {args.uavs}, {args.episodes} episodes: {wall:.0f} s, "
        f"{result.frames_per_s:,.0f} frames/s"
    )
    for row in result.rows:
        if row["eval_objective"] != "":
            print(
                f"  after {row['episodes']:>7} episodes: P1 {row['eval_objective']:.4f}, "
                f"average AoI {row['eval_average_aoi']:.4f}"
            )
    rr = evaluate_policy(make_policy("round-robin", inst), inst, 1)
    greedy = evaluate_policy(make_policy("greedy", inst), inst, 1)
    bound = scheduling_bound(inst).bound
    paper = PAPER_CO_MARL_AOI.get(args.uavs)
    print(f"{'':<14} {'P1':>8} {'average AoI':>12}")
    print(f"{args.scheme:<14} {learned.objective:>8.4f} {learned.average_aoi:>12.4f}")
    if args.scheme == "co-marl" and paper is not None:
        print(f"{'paper':<14} {'-':>8} {paper:>12.4f}")
    print(f"{'round robin':<14} {rr.objective:>8.4f} {rr.average_aoi:>12.4f}")
    print(f"{'greedy':<14} {greedy.objective:>8.4f} {greedy.average_aoi:>12.4f}")
    print(f"{'sched. bound':<14} {bound:>8.4f} {'-':>12}")


if __name__ == "__main__":
    main()
