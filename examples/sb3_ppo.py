"""Stable-Baselines3 PPO (or A2C) on ``aoi_opt/UAVSwarm-v1``, scored against the optimum.

    python examples/sb3_ppo.py                       # PPO, 150k steps on `small`
    python examples/sb3_ppo.py --n-envs 16           # the native vector environment
    python examples/sb3_ppo.py --algo a2c --steps 20000

With ``--n-envs 1`` SB3 steps the one-episode environment from ``gymnasium.make``; with
more, the native vector environment over the batched simulator
(:func:`aoi_opt.envs.sb3.make_sb3_vec_env`). No wrapper either way.
"""

from __future__ import annotations

from stable_baselines3 import A2C, PPO

from aoi_opt.adapter import sb3_policy

try:
    from scoring import add_sb3_env_options, base_parser, compare, sb3_env
except ImportError:  # imported as examples.sb3_ppo
    from examples.scoring import add_sb3_env_options, base_parser, compare, sb3_env

ALGOS = {"ppo": PPO, "a2c": A2C}


def main(argv: list[str] | None = None) -> dict:
    parser = base_parser(__doc__, steps=150_000)
    parser.add_argument("--algo", choices=sorted(ALGOS), default="ppo")
    add_sb3_env_options(parser)
    args = parser.parse_args(argv)
    env, instance, extra = sb3_env(args)
    model = ALGOS[args.algo]("MultiInputPolicy", env, seed=args.seed, verbose=0, **extra)
    model.learn(total_timesteps=args.steps)

    return compare(sb3_policy(model, name=f"sb3-{args.algo}"), instance, args.episodes, args.seed)


if __name__ == "__main__":
    main()
