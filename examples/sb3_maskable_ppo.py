"""sb3-contrib MaskablePPO on ``aoi_opt/UAVSwarm-v1``, scored against the optimum.

    python examples/sb3_maskable_ppo.py              # 150k steps on `small`
    python examples/sb3_maskable_ppo.py --n-envs 16  # the native vector environment

MaskablePPO asks the environment for ``action_masks()`` (a mask over the whole flattened
action), so it never plays an illegal move, in training or when scored.
"""

from __future__ import annotations

from sb3_contrib import MaskablePPO

from aoi_opt.adapter import sb3_policy

try:
    from scoring import add_sb3_env_options, base_parser, compare, sb3_env
except ImportError:  # imported as examples.sb3_maskable_ppo
    from examples.scoring import add_sb3_env_options, base_parser, compare, sb3_env


def main(argv: list[str] | None = None) -> dict:
    parser = base_parser(__doc__, steps=150_000)
    add_sb3_env_options(parser)
    args = parser.parse_args(argv)
    env, instance, extra = sb3_env(args)
    model = MaskablePPO("MultiInputPolicy", env, seed=args.seed, verbose=0, **extra)
    model.learn(total_timesteps=args.steps)
    return compare(sb3_policy(model, name="maskable-ppo"), instance, args.episodes, args.seed)


if __name__ == "__main__":
    main()
