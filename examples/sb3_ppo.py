"""Stable-Baselines3 PPO (or A2C) on ``aoi_opt/UAVSwarm-v1``, scored against the optimum.

    python examples/sb3_ppo.py                       # PPO, 150k steps on `small`
    python examples/sb3_ppo.py --n-envs 16           # the native vector environment
    python examples/sb3_ppo.py --algo a2c --steps 20000

With ``--n-envs 1`` SB3 steps the one-episode environment from ``gymnasium.make``; with
more, the native vector environment over the batched simulator
(:func:`aoi_opt.envs.sb3.make_sb3_vec_env`). No wrapper either way.
"""

from __future__ import annotations

import gymnasium as gym
from stable_baselines3 import A2C, PPO

import aoi_opt  # noqa: F401  (registers aoi_opt/UAVSwarm-v1)
from aoi_opt.adapter import sb3_policy
from aoi_opt.envs.sb3 import make_sb3_vec_env

try:
    from scoring import base_parser, compare
except ImportError:  # imported as examples.sb3_ppo
    from examples.scoring import base_parser, compare

ALGOS = {"ppo": PPO, "a2c": A2C}


def main(argv: list[str] | None = None) -> dict:
    parser = base_parser(__doc__, steps=150_000)
    parser.add_argument("--algo", choices=sorted(ALGOS), default="ppo")
    parser.add_argument("--n-envs", type=int, default=1, help="episodes stepped together")
    parser.add_argument("--n-steps", type=int, default=None, help="rollout length per env")
    args = parser.parse_args(argv)

    env_kwargs = {"scenario": args.scenario, "instance_seed": args.instance_seed}
    if args.n_envs == 1:
        env = gym.make("aoi_opt/UAVSwarm-v1", **env_kwargs)
        instance = env.unwrapped.instance
    else:
        env = make_sb3_vec_env(args.n_envs, **env_kwargs)
        instance = env.venv.instance
    extra = {} if args.n_steps is None else {"n_steps": args.n_steps}
    model = ALGOS[args.algo]("MultiInputPolicy", env, seed=args.seed, verbose=0, **extra)
    model.learn(total_timesteps=args.steps)

    return compare(sb3_policy(model, name=f"sb3-{args.algo}"), instance, args.episodes, args.seed)


if __name__ == "__main__":
    main()
