"""sb3-contrib MaskablePPO on ``aoi_opt/UAVSwarm-v1``, scored against the optimum.

    python examples/sb3_maskable_ppo.py              # 150k steps on `small`
    python examples/sb3_maskable_ppo.py --n-envs 16  # the native vector environment

MaskablePPO asks the environment for ``action_masks()`` (a mask over the whole flattened
action), so it never plays an illegal move, in training or when scored.
"""

from __future__ import annotations

import gymnasium as gym
from sb3_contrib import MaskablePPO

import aoi_opt  # noqa: F401  (registers aoi_opt/UAVSwarm-v1)
from aoi_opt.adapter import sb3_policy
from aoi_opt.envs.sb3 import make_sb3_vec_env

try:
    from scoring import base_parser, compare
except ImportError:  # imported as examples.sb3_maskable_ppo
    from examples.scoring import base_parser, compare


def main(argv: list[str] | None = None) -> dict:
    parser = base_parser(__doc__, steps=150_000)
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
    model = MaskablePPO("MultiInputPolicy", env, seed=args.seed, verbose=0, **extra)
    model.learn(total_timesteps=args.steps)
    return compare(sb3_policy(model, name="maskable-ppo"), instance, args.episodes, args.seed)


if __name__ == "__main__":
    main()
