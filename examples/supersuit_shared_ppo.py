"""SB3 PPO with parameter sharing over the PettingZoo env through SuperSuit, scored.

    python examples/supersuit_shared_ppo.py          # 150k agent-steps on `small`

SuperSuit turns ``uav_swarm_v1`` (one agent per UAV) into a vector environment with one
slot per agent, so one PPO network acts for every UAV; the one-hot ``"agent"`` entry of each
observation lets it act differently per UAV. The trained network is scored on the joint
swarm through the agent view of :func:`aoi_opt.adapter.sb3_policy`.
"""

from __future__ import annotations

import supersuit as ss
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

from aoi_opt.adapter import sb3_policy
from aoi_opt.envs import parallel_env

try:
    from scoring import base_parser, compare
except ImportError:  # imported as examples.supersuit_shared_ppo
    from examples.scoring import base_parser, compare


def main(argv: list[str] | None = None) -> dict:
    parser = base_parser(__doc__, steps=150_000)
    parser.add_argument("--copies", type=int, default=4, help="copies of the PettingZoo env")
    parser.add_argument("--n-steps", type=int, default=256, help="rollout length per slot")
    args = parser.parse_args(argv)

    env = parallel_env(scenario=args.scenario, instance_seed=args.instance_seed)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, args.copies, num_cpus=0, base_class="stable_baselines3")
    # SuperSuit's vector env has no seed(); PPO(seed=...) would call it. SB3's own helper
    # seeds what PPO(seed=...) seeds (python, numpy and torch generators).
    set_random_seed(args.seed)
    model = PPO("MultiInputPolicy", venv, n_steps=args.n_steps, verbose=0)
    model.learn(total_timesteps=args.steps)
    return compare(sb3_policy(model, name="ppo-shared"), env.instance, args.episodes, args.seed)


if __name__ == "__main__":
    main()
