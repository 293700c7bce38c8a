"""The computations a study cell can run: each a function ``task(params: dict) -> dict``.

Every task builds its instance from an *instance spec* (:func:`instance_spec`: a preset, field
overrides and a seed), so a cell carries everything it needs and nothing else, and every
objective is P1 as the simulator scores it (mean over the T frames of AoI term + power term).
Tasks run in worker processes: each imports what it needs (torch only for learners).

=====================  =========================================================================
task                   what it returns (besides ``instance_digest`` and ``n_clusters``)
=====================  =========================================================================
``policy``             a registered policy (``greedy``, ``graph``, ``mpc``, ``round-robin``,
                       ``random-walk``, ...) scored over ``episodes`` episodes: ``objective``,
                       ``average_aoi``, ``power_term`` (and their 95% CIs), optional ``plan``
``learner``            a DQN scheme trained for ``train.episodes`` episodes, then its greedy
                       policy scored like ``policy``; ``train_wall_s``, ``frames_per_s``, a
                       learning ``curve``; the cells of the seeds of one setting run as one
                       job, the seeds trained together (:data:`BATCHED`)
``milp``               the exact optimum (:func:`aoi_opt.milp.solve_milp`): ``status``,
                       ``objective``, ``bound``, ``gap``, ``nodes``, ``solve_time_s``
``lp``                 the LP relaxation's ``bound`` (:func:`aoi_opt.milp.solve_lp_relaxation`)
``scheduling-bound``   :func:`aoi_opt.bounds.scheduling_bound` on P1 (``bound``) and on the AoI
                       term alone (``bound_aoi``: the same instance with ``zeta = 0``, a valid
                       lower bound on any policy's average AoI)
``complexity``         one row of Table II (:mod:`rl.complexity`): ``macs_per_decision``,
                       ``episode_time_s``, ``signalling``
=====================  =========================================================================
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from aoi_opt.errors import AoiOptError
from aoi_opt.instance import Instance, make_instance
from aoi_opt.plan import Plan, evaluate_plan
from aoi_opt.policy import evaluate_policy, rollout_plan
from aoi_opt.registry import make_policy
from aoi_opt.scenario import Scenario

__all__ = [
    "TASKS",
    "RESULT_FIELDS",
    "instance_spec",
    "spec_scenario",
    "build_instance",
    "policy_task",
    "learner_task",
    "learner_seeds_task",
    "BATCHED",
    "milp_task",
    "lp_task",
    "bound_task",
    "complexity_task",
]


# ---------------------------------------------------------------------- instances
def instance_spec(preset: str = "small", seed: int = 0, **overrides: Any) -> dict[str, Any]:
    """JSON spec of an instance: ``Scenario.preset(preset, **overrides)`` realised with ``seed``."""
    return {"preset": preset, "overrides": dict(overrides), "seed": int(seed)}


def spec_scenario(spec: dict[str, Any], **extra_overrides: Any) -> Scenario:
    """The scenario of an :func:`instance_spec` (``extra_overrides`` applied last)."""
    return Scenario.preset(spec["preset"], **{**spec.get("overrides", {}), **extra_overrides})


def build_instance(spec: dict[str, Any], **extra_overrides: Any) -> Instance:
    """The instance of an :func:`instance_spec` (``extra_overrides`` applied last)."""
    return make_instance(spec_scenario(spec, **extra_overrides), seed=int(spec.get("seed", 0)))


def _about(inst: Instance) -> dict[str, Any]:
    s = inst.scenario
    return {
        "instance_digest": inst.digest,
        "n_clusters": int(s.n_clusters),
        "cluster_size": int(s.cluster_size),
        "uavs": int(s.uavs),
        "horizon": int(s.horizon),
    }


# ---------------------------------------------------------------------- policies
def _plan_dict(instance: Instance, plan: Plan) -> dict[str, Any]:
    score = evaluate_plan(instance, plan)
    return {
        "moves": plan.moves.tolist(),
        "clusters": plan.clusters.tolist(),
        "objective": score.objective,
        "average_aoi": score.average_aoi,
        "aoi_terms": np.asarray(score.aoi_terms).tolist(),
        "power_terms": np.asarray(score.power_terms).tolist(),
    }


def _score(policy, inst: Instance, params: dict) -> dict[str, Any]:
    t0 = time.perf_counter()
    score = evaluate_policy(
        policy,
        inst,
        episodes=int(params.get("episodes", 100)),
        batch_size=int(params.get("batch_size", 1024)),
        seed=int(params.get("eval_seed", params.get("seed", 0))),
    )
    out = {
        **score.to_dict(),
        "eval_wall_s": time.perf_counter() - t0,
    }
    out.pop("policy", None)
    if params.get("return_plan"):
        out["plan"] = _plan_dict(inst, rollout_plan(policy, inst, int(params.get("seed", 0))))
    return out


def policy_task(params: dict) -> dict:
    """Score a registered policy: ``method``, ``instance``, ``options``, ``episodes``, ``seed``."""
    inst = build_instance(params["instance"])
    policy = make_policy(params["method"], inst, **params.get("options", {}))
    return {**_about(inst), **_score(policy, inst, params)}


def learner_task(params: dict) -> dict:
    """Train a DQN scheme, then score its greedy policy.

    Parameters (keys of ``params``): ``method`` (scheme), ``instance``, ``seed`` (training
    seed), ``train`` (:class:`rl.config.TrainConfig` fields, e.g. ``episodes``, ``envs``),
    ``dqn`` (:class:`rl.config.DQNConfig` fields), ``episodes`` (evaluation episodes),
    ``eval_seed``, ``return_plan``.
    """
    return learner_seeds_task([params])[0]


def learner_seeds_task(
    params_list: list[dict],
    workspace: str | Path | None = None,
    keep: list[str | Path] | None = None,
) -> list[dict]:
    """:func:`learner_task` for cells that differ only in ``seed``, trained as one batch.

    The seeds are trained together in one process, as one stack of networks
    (:class:`rl.trainer.Trainer` with ``seeds``); each seed's networks equal those of the
    seed trained alone, so each result equals its cell's :func:`learner_task` result, but
    for the timings: ``train_wall_s`` is the batch's wall time (``train_cpu_s`` its process CPU
    time), ``frames_per_s`` each seed's share of the batch's rate, and ``seeds_together`` says
    how many seeds shared them.

    With ``workspace`` (a folder of this job's own), the run keeps its checkpoints there (every
    ``eval_every`` episodes, else every tenth of the budget) and continues from them when the
    folder already holds one: a job stopped part-way resumes, and its result equals that of
    an uninterrupted job (the trainer resumes exactly), timings counted over both parts.

    With ``keep`` (one path per cell), each seed's final networks are written there as a
    policy file (a ``policy.pt`` without the replay: ``aoi-opt evaluate --checkpoint PATH``),
    before the cell is scored.
    """
    import torch

    from rl.config import DQNConfig, TrainConfig
    from rl.train_metrics import read_metrics

    first = params_list[0]
    inst = build_instance(first["instance"])
    seeds = [int(p.get("seed", 0)) for p in params_list]
    train = {"threads": 1, **first.get("train", {})}
    config = TrainConfig(scheme=first["method"], seed=seeds[0], **train)
    dqn = DQNConfig(**first.get("dqn", {}))
    torch.set_num_threads(config.threads)
    trainer = _job_trainer(inst, config, dqn, seeds, workspace)
    # Greedy evaluations only where the cell asks for them (train.eval_every > 0).
    result = trainer.train(progress=False, evaluate=config.eval_every > 0)
    if result.interrupted:
        raise KeyboardInterrupt
    if keep is not None:
        if len(keep) != len(params_list):
            raise ValueError(f"keep: {len(keep)} paths for {len(params_list)} cells")
        for index, path in enumerate(keep):
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            trainer.save_seed(index, path, include_replay=False)
    train_wall, train_cpu = trainer.elapsed()
    out = []
    for index, (params, run) in enumerate(zip(params_list, result.runs, strict=True)):
        folder = trainer.runs[index].out_dir
        rows = run.rows if folder is None else read_metrics(folder / "metrics.csv")
        out.append(
            {
                **_about(inst),
                **_score(trainer.policy(index), inst, params),
                "train_episodes": result.episodes_done,
                "train_wall_s": train_wall,
                "train_cpu_s": train_cpu,
                "frames_per_s": result.frames_per_s / len(seeds),
                "seeds_together": len(seeds),
                "curve": _curve(rows),
            }
        )
    return out


def _job_trainer(inst, config, dqn, seeds: list[int], workspace):
    """A fresh trainer, or (``workspace`` holding checkpoints of every seed) the resumed one."""
    from rl.errors import CheckpointError
    from rl.trainer import Trainer, seed_folder

    several = len(seeds) > 1
    if workspace is None:
        return Trainer(inst, config, dqn, seeds=seeds if several else None)
    workspace = Path(workspace)
    folders = [seed_folder(workspace, s) for s in seeds] if several else [workspace]
    if all(any(f.glob("checkpoint*.pt")) for f in folders):
        try:  # only from a batch boundary: the record must equal an uninterrupted job's
            return Trainer.resume(workspace, exact_only=True)
        except CheckpointError:  # nothing exact to resume from: start over
            shutil.rmtree(workspace, ignore_errors=True)
    every = config.eval_every or max(1, config.episodes // 10)
    config = config.replace(out_dir=str(workspace), checkpoint_every=every)
    return Trainer(inst, config, dqn, seeds=seeds if several else None)


def _curve(rows: list[dict]) -> dict:
    """The training curve of a seed's metric rows: every ``len(rows) // 200``-th row (all rows
    up to 399, else 200 to 399 of them) of the training averages, the TD loss and mean Q (kept
    so that a divergence can be read from the record once the run folder is gone:
    :mod:`studies.divergence`), and every greedy evaluation with its wall and CPU time into the
    run."""
    step = max(1, len(rows) // 200)
    kept = rows[::step]
    curve = {"episodes": [int(r["episodes"]) for r in kept]}
    for column in ("train_average_aoi", "train_objective", "loss", "q_mean"):
        curve[column] = [r[column] for r in kept]
    evals = [r for r in rows if r["eval_objective"] != ""]
    if evals:
        curve.update(
            eval_episodes=[int(r["episodes"]) for r in evals],
            eval_objective=[r["eval_objective"] for r in evals],
            eval_average_aoi=[r["eval_average_aoi"] for r in evals],
            eval_wall_s=[r["wall_s"] for r in evals],
            eval_cpu_s=[r["cpu_s"] for r in evals],
        )
    return curve


# ---------------------------------------------------------------------- references
def milp_task(params: dict) -> dict:
    """Exact optimum by the MILP: ``instance``, ``time_limit``, ``rel_gap``, ``return_plan``."""
    from aoi_opt.milp import solve_milp

    inst = build_instance(params["instance"])
    res = solve_milp(
        inst,
        time_limit=params.get("time_limit"),
        rel_gap=float(params.get("rel_gap", 1e-9)),
        threads=int(params.get("threads", 1)),
    )
    out = {
        **_about(inst),
        "status": res.status,
        "objective": res.objective,
        "bound": res.bound,
        "gap": res.gap,
        "nodes": res.nodes,
        "solve_time_s": res.solve_time_s,
    }
    if res.plan is not None:
        score = evaluate_plan(inst, res.plan)
        out["average_aoi"] = score.average_aoi
        out["power_term"] = score.mean_power_term
        if params.get("return_plan"):
            out["plan"] = _plan_dict(inst, res.plan)
    return out


def lp_task(params: dict) -> dict:
    """Lower bound of the MILP's LP relaxation: ``instance``, ``time_limit``."""
    from aoi_opt.milp import solve_lp_relaxation

    inst = build_instance(params["instance"])
    res = solve_lp_relaxation(inst, time_limit=params.get("time_limit"))
    if res.bound is None:
        raise AoiOptError(f"LP relaxation proved no bound (status {res.status})")
    return {
        **_about(inst),
        "status": res.status,
        "bound": res.bound,
        "solve_time_s": res.solve_time_s,
    }


def bound_task(params: dict) -> dict:
    """Scheduling bound on P1 and on the AoI term alone (``zeta = 0``): ``instance``."""
    from aoi_opt.bounds import scheduling_bound

    inst = build_instance(params["instance"])
    t0 = time.perf_counter()
    p1 = scheduling_bound(inst)
    aoi = scheduling_bound(build_instance(params["instance"], zeta=0.0))
    return {
        **_about(inst),
        "status": p1.status,
        "bound": p1.bound,
        "bound_aoi": aoi.bound,
        "solve_time_s": time.perf_counter() - t0,
    }


def certify_task(params: dict) -> dict:
    """Certified band of P1: best plan and best proven bound, ``instance``, ``time_limit``.

    ``objective`` and ``bound`` bracket the optimum of P1; ``plan_average_aoi`` is the best
    plan's average AoI (a value some plan reaches, not a bound, so not named ``average_aoi``).
    """
    from aoi_opt.certify import certify

    inst = build_instance(params["instance"])
    res = certify(
        inst,
        time_limit=float(params.get("time_limit", 600.0)),
        threads=int(params.get("threads", 1)),
    )
    return {
        **_about(inst),
        "status": res.status,
        "objective": res.objective,
        "bound": res.bound,
        "gap": res.gap,
        "plan_method": res.extra["plan_method"],
        "bound_method": res.extra["bound_method"],
        "plan_average_aoi": evaluate_plan(inst, res.plan).average_aoi,
        "solve_time_s": res.solve_time_s,
    }


def complexity_task(params: dict) -> dict:
    """One Table II row: ``method`` (a scheme or ``random-walk``), ``instance``, ``repeats``."""
    import torch

    from rl import complexity

    torch.set_num_threads(int(params.get("threads", 1)))
    inst = build_instance(params["instance"])
    repeats = int(params.get("repeats", 20))
    name = params["method"]
    if name == "random-walk":
        policy = make_policy("random-walk", inst)
        seconds = complexity.episode_time(policy, inst, repeats, seed=int(params.get("seed", 0)))
        row = {"macs_per_decision": 0, "episode_time_s": seconds}
        row["signalling"] = complexity.signalling("rw", inst.scenario.uavs)
    else:
        row = complexity.scheme_complexity(name, inst, repeats=repeats).to_dict()
        row.pop("scheme", None)
    return {**_about(inst), **row}


_NUMBER = (float, int)
_ABOUT = {"instance_digest": (str,), "n_clusters": (int,)}
_SCORE = {**_ABOUT, "objective": _NUMBER, "average_aoi": _NUMBER, "power_term": _NUMBER}
#: Task name -> the result fields it always returns and their JSON types: what a cell record
#: must hold to be reused on resume (studies.runner.record_problem) and what reports read.
RESULT_FIELDS: dict[str, dict[str, tuple[type, ...]]] = {
    "policy": _SCORE,
    "learner": {**_SCORE, "train_episodes": (int,)},
    "milp": {**_ABOUT, "status": (str,), "objective": (*_NUMBER, type(None))},
    "lp": {**_ABOUT, "status": (str,), "bound": _NUMBER},
    "scheduling-bound": {**_ABOUT, "bound": (*_NUMBER, type(None))},
    "complexity": {
        **_ABOUT,
        "episode_time_s": _NUMBER,
        "macs_per_decision": _NUMBER,
        "signalling": _NUMBER,
    },
}

#: Task name -> function, as cells name them.
#: Tasks whose cells that differ only in one parameter run as one job: task -> (that
#: parameter, the function taking the list of those cells' parameters, returning their results).
BATCHED = {"learner": ("seed", learner_seeds_task)}

TASKS = {
    "policy": policy_task,
    "learner": learner_task,
    "milp": milp_task,
    "lp": lp_task,
    "scheduling-bound": bound_task,
    "certified": certify_task,
    "complexity": complexity_task,
}
