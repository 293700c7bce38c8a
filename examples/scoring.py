"""What the examples share: their common options and the scoring against the references.

Every example trains a client on an instance, turns the trained model into an aoi_opt
policy (:func:`aoi_opt.adapter.sb3_policy` or :class:`aoi_opt.adapter.ObservationPolicy`) and
calls :func:`compare` to print and return P1 of it, of round robin and of the proven optimum
on the same instance.
"""

from __future__ import annotations

import argparse

from aoi_opt import Instance, evaluate_policy
from aoi_opt.milp import solve_milp
from aoi_opt.registry import make_policy

__all__ = ["base_parser", "add_sb3_env_options", "sb3_env", "compare", "proven_optimum"]

_OPTIMA: dict[str, float] = {}  # instance digest -> P1 optimum, solved once per process


def base_parser(doc: str, steps: int) -> argparse.ArgumentParser:
    """Options every example takes: scenario, instance seed, training frames, scoring, seed."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--scenario", default="small", help="preset name or TOML path")
    parser.add_argument("--instance-seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=steps, help="training frames")
    parser.add_argument("--episodes", type=int, default=100, help="scoring episodes")
    parser.add_argument("--seed", type=int, default=0, help="seed of the learner")
    return parser


def add_sb3_env_options(parser: argparse.ArgumentParser) -> None:
    """``--n-envs`` and ``--n-steps`` of the Stable-Baselines3 examples."""
    parser.add_argument("--n-envs", type=int, default=1, help="episodes stepped together")
    parser.add_argument("--n-steps", type=int, default=None, help="rollout length per env")


def sb3_env(args: argparse.Namespace):
    """``(env, instance, extra)`` for a Stable-Baselines3 model: the one-episode environment
    from ``gymnasium.make`` (``--n-envs 1``) or the native vector one, and the model's extra
    keyword arguments (``n_steps``)."""
    import gymnasium as gym

    from aoi_opt.envs.sb3 import make_sb3_vec_env

    env_kwargs = {"scenario": args.scenario, "instance_seed": args.instance_seed}
    if args.n_envs == 1:
        env = gym.make("aoi_opt/UAVSwarm-v1", **env_kwargs)
        instance = env.unwrapped.instance
    else:
        env = make_sb3_vec_env(args.n_envs, **env_kwargs)
        instance = env.venv.instance
    return env, instance, {} if args.n_steps is None else {"n_steps": args.n_steps}


def compare(policy, instance: Instance, episodes: int = 100, seed: int = 0) -> dict:
    """Score ``policy`` and round robin over ``episodes`` episodes and solve the MILP.

    Returns
    -------
    dict with ``policy``, ``round_robin`` and ``optimum`` (P1, objective unit),
    ``gap_to_optimum`` (``policy / optimum - 1``) and ``illegal_moves`` of the policy.
    """
    learned = evaluate_policy(policy, instance, episodes=episodes, seed=seed)
    round_robin = evaluate_policy(
        make_policy("round-robin", instance), instance, episodes=episodes, seed=seed
    )
    optimum = proven_optimum(instance)
    result = {
        "policy": learned.objective,
        "round_robin": round_robin.objective,
        "optimum": optimum,
        "gap_to_optimum": learned.objective / optimum - 1.0,
        "illegal_moves": learned.illegal_moves,
    }
    print(f"{'policy':<24} {'P1':>9}")
    print(f"{policy.name:<24} {learned.objective:9.4f}  ({learned.illegal_moves} illegal moves)")
    print(f"{'round-robin':<24} {round_robin.objective:9.4f}")
    print(f"{'proven optimum (MILP)':<24} {optimum:9.4f}")
    print(f"gap to the optimum: {100 * result['gap_to_optimum']:.2f}%")
    return result


def proven_optimum(instance: Instance) -> float:
    """P1 of the exact MILP solution (HiGHS, one thread); raises if it is not proven."""
    if instance.digest not in _OPTIMA:
        exact = solve_milp(instance, threads=1)
        if exact.objective is None or exact.status != "optimal":
            raise RuntimeError(f"the MILP did not prove an optimum: status {exact.status}")
        _OPTIMA[instance.digest] = exact.objective
    return _OPTIMA[instance.digest]
