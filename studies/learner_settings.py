"""``learner-settings``: which DQN settings make the learners reproduce the paper, and at what cost.

For each candidate setting (:data:`CANDIDATES`: the defaults before the study, more gradient
steps per frame, Double DQN, the Huber loss, a larger batch with fewer steps, a shorter
exploration schedule, 3-step returns, four times more steps again, the own powers of each
UAV's reward at P1's weight, and with it a larger step size or twice the steps), each scheme (Co-, PCo-, D-MARL) and each swarm size U on the
paper scenario (instance seed 0), the training seeds of one setting are one job, trained
together as one stack of networks (:func:`studies.tasks.learner_seeds_task`), with greedy
evaluations every ``eval_every`` episodes. The report gives:

* learning curves of P1 and of the average AoI against episodes, mean and 95% band over the
  seeds, one panel per (scheme, U), one line per candidate, the paper's AoI marked;
* a table per (scheme, U, candidate): final P1 and average AoI (the final networks, scored
  on ``eval_episodes`` episodes), the best evaluation, the wall time of the job, and the wall
  time each seed first needs to reach the paper's average AoI (2.6 at U = 3, 1.9 at U = 10;
  a cheap setting that gets there is worth more than a slow one that gets a little further).

Compute (this 2-core machine, measured before the long run is started; see the README): one
U = 10 learner at the paper's 100 000 episodes is tens of minutes, so the candidates run at
a reduced ``episodes`` and the finalists at 100 000 (``--budget candidates=[...]``).
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aoi_opt.errors import AoiOptError

from .base import Budget, Study, StudyReport, learner_cell_params, quick_note
from .cells import Cell
from .methods import METHODS, check_methods
from .outputs import fmt, mark_quick, markdown_table, plot_mean_curve, save_figure, subplots
from .stats import summary
from .tasks import instance_spec, spec_scenario

__all__ = [
    "CANDIDATES",
    "PAPER_AOI",
    "paper_aoi",
    "SettingsBudget",
    "LearnerSettings",
    "STUDIES",
    "is_defaults",
]

#: What the study made the defaults: 1/16 step per frame, Double DQN, the P1 reward.
_P1_DEFAULTS: dict[str, Any] = {"updates_per_frame": 1 / 16, "double": True, "reward": "p1"}

#: The candidate that leaves the steps per frame to the budget rule, and the one that leaves
#: the replay to it too (see CANDIDATES).
SIZE_FOLLOWING = "size-following double p1-reward"
SIZE_FOLLOWING_REPLAY = "size-following replay double p1-reward"

#: Candidate DQN settings: name -> :class:`rl.config.DQNConfig` fields changed from the defaults.
#: Each names every setting it stands for (``double``, the steps per frame and the reward too),
#: so that a candidate keeps its meaning when a default changes. ``1/64`` is the defaults before
#: this study (1/64 gradient step per frame at the paper's budget, no Double DQN, the paper's
#: reward); ``1/16 double p1-reward`` is what the study made the defaults
#: (:data:`rl.config.MIN_UPDATES_PER_FRAME`, ``double``, ``reward`` 'p1').
CANDIDATES: dict[str, dict[str, Any]] = {
    "1/64": {"updates_per_frame": 1 / 64, "double": False, "reward": "paper"},
    "1/16": {"updates_per_frame": 1 / 16, "double": False, "reward": "paper"},
    "1/16 double": {"updates_per_frame": 1 / 16, "double": True, "reward": "paper"},
    "1/16 double huber": {
        "updates_per_frame": 1 / 16,
        "double": True,
        "loss": "huber",
        "reward": "paper",
    },
    "batch 512 double": {
        "batch_size": 512,
        "double": True,
        "updates_per_frame": 1 / 64,
        "reward": "paper",
    },
    "1/16 double eps 0.25": {
        "updates_per_frame": 1 / 16,
        "double": True,
        "eps_decay": 0.25,
        "reward": "paper",
    },
    "1/16 double 3-step": {
        "updates_per_frame": 1 / 16,
        "double": True,
        "n_step": 3,
        "reward": "paper",
    },
    "1/4 double": {"updates_per_frame": 1 / 4, "double": True, "reward": "paper"},
    "1/16 double p1-reward": dict(_P1_DEFAULTS),
    "1/64 double p1-reward": {**_P1_DEFAULTS, "updates_per_frame": 1 / 64},
    # Probes past the defaults at U = 10, where their P1 is still falling at 20 000 episodes:
    # three times the step size, or twice the gradient steps.
    "1/16 double p1-reward lr 3e-4": {**_P1_DEFAULTS, "lr": 3e-4},
    "1/8 double p1-reward": {**_P1_DEFAULTS, "updates_per_frame": 1 / 8},
    # Probes for many clusters (half duplex at 15 Mbps: C = 50), where the defaults' greedy
    # policy stays above the random walk at 20 000 episodes: four times the steps, or ten
    # times the step size.
    "1/4 double p1-reward": {**_P1_DEFAULTS, "updates_per_frame": 1 / 4},
    "1/16 double p1-reward lr 1e-3": {**_P1_DEFAULTS, "lr": 1e-3},
    # The step size falling linearly to a tenth over the second half of the run (lr_decay_to
    # 0.1): the defaults since the probes at 20 000 episodes (results/decay-u10-probes,
    # decay-u3-probes) lowered Co- and PCo-MARL's final P1 with it on the paper scenario.
    "1/16 double p1-reward decay": {**_P1_DEFAULTS, "lr_decay_to": 0.1},
    # The candidate that leaves the steps per frame to the budget rule (1/16 up to 25
    # clusters, (C / 25)^2 times more above: rl.config.min_updates_per_frame), to check that
    # rule where it departs from 1/16; its cells write the filled-in value out, as all do.
    SIZE_FOLLOWING: {"double": True, "reward": "p1"},
}
# Every candidate above runs with a replay of 100 000 frames and, but the decay, a constant
# step size: the defaults before the replay came to grow with the cluster count
# (rl.config.default_replay_size) and the step to decay (rl.config.DEFAULT_LR_DECAY_TO);
# naming them keeps their meaning. The last candidate leaves the steps, the replay and the
# step's decay to the defaults: the defaults at every cluster count.
for _settings in CANDIDATES.values():
    _settings.setdefault("replay_size", 100_000)
    _settings.setdefault("lr_decay_to", 1.0)
CANDIDATES[SIZE_FOLLOWING_REPLAY] = {"double": True, "reward": "p1"}

#: The paper's average AoI of Co-MARL (Fig. Number_UAVs), the target of every scheme here.
PAPER_AOI = {3: 2.6, 10: 1.9}


def paper_aoi(b: SettingsBudget, u: int) -> float | None:
    """The paper's average AoI at ``u`` UAVs where ``b`` trains on the paper's scenario (the
    `paper` preset, no overrides), else None: the paper gives no AoI for other scenarios."""
    return PAPER_AOI.get(u) if b.preset == "paper" and not b.scenario else None


@dataclass(frozen=True)
class SettingsBudget(Budget):
    """Budget of ``learner-settings``."""

    preset: str = "paper"
    #: Scenario fields to change from the preset (e.g. ``{"rate": 15e6, "duplex": "half"}``:
    #: C = 50 clusters at U = 10); empty: the preset itself.
    scenario: dict = field(default_factory=dict)
    instance_seed: int = 0
    uavs: tuple[int, ...] = (3, 10)
    methods: tuple[str, ...] = ("co-marl", "pco-marl", "d-marl")
    #: Every candidate but the size-following ones, which on the paper scenario (12 clusters)
    #: train exactly as "1/16 double p1-reward" (SIZE_FOLLOWING) and "1/16 double p1-reward
    #: decay" (SIZE_FOLLOWING_REPLAY, the defaults) do.
    candidates: tuple[str, ...] = tuple(
        c for c in CANDIDATES if c not in (SIZE_FOLLOWING, SIZE_FOLLOWING_REPLAY)
    )
    seeds: int = 3
    episodes: int = 100_000
    envs: int = 64
    eval_every: int = 5_000
    eval_episodes: int = 100

    QUICK = {
        "preset": "small",
        "uavs": (2,),
        "methods": ("pco-marl",),
        "candidates": ("1/64", "1/16 double"),
        "seeds": 2,
        "episodes": 400,
        "eval_every": 100,
        "eval_episodes": 20,
    }

    def validate(self) -> None:
        super().validate()
        check_methods(self.methods, allowed=("co-marl", "pco-marl", "d-marl"))
        if "uavs" in self.scenario:
            raise AoiOptError("budget scenario: 'uavs' is set by the budget field uavs")
        try:  # the cells' own scenarios, so that a bad field or value fails now, not in every cell
            for u in self.uavs:
                spec_scenario(self.instance(u))
        except (AoiOptError, TypeError) as exc:  # TypeError: an unknown field
            raise AoiOptError(f"budget scenario: {exc}") from None
        unknown = [c for c in self.candidates if c not in CANDIDATES]
        if unknown:
            raise AoiOptError(
                f"budget candidates: unknown {unknown[0]!r}; allowed: {', '.join(CANDIDATES)}"
            )
        from rl.config import DQNConfig, TrainConfig

        for name in self.candidates:
            DQNConfig.from_dict(CANDIDATES[name])
        TrainConfig(episodes=self.episodes, envs=self.envs, eval_every=self.eval_every)

    def describe(self) -> str:
        where = "".join(
            f", rate = {v / 1e6:g} Mbps" if k == "rate" else f", {k} = {v}"
            for k, v in self.scenario.items()
        )
        return (
            f"episodes {self.episodes}, seeds {self.seeds}, evaluations every "
            f"{self.eval_every} episodes on {self.eval_episodes}{where}"
        )

    def instance(self, u: int) -> dict[str, Any]:
        """Instance spec of the cells at ``u`` UAVs. The overrides go in only when given, so
        that the cells of the preset itself keep their keys and records."""
        return instance_spec(self.preset, self.instance_seed, **{**self.scenario, "uavs": u})


class LearnerSettings(Study):
    name = "learner-settings"
    help = (
        "DQN settings against the paper's AoI: learning curves, final/best values, time to reach it"
    )
    budget_class = SettingsBudget

    def cells(self, b: SettingsBudget) -> list[Cell]:
        """The cells, candidate by candidate in the budget's order (so a run stopped part-way
        holds whole candidates) and, within one, the largest swarm first (the longest jobs
        start first, so that the workers finish together)."""
        out = []
        for cand in b.candidates:
            for u in sorted(b.uavs, reverse=True):
                inst = b.instance(u)
                for method in b.methods:
                    for s in range(b.seeds):
                        out.append(
                            Cell.make(
                                self.name,
                                f"{_slug(cand)}/{method}/U{u}/s{s}",
                                "learner",
                                method=method,
                                instance=inst,
                                seed=s,
                                **learner_cell_params(
                                    {
                                        "episodes": b.episodes,
                                        "envs": b.envs,
                                        "eval_every": b.eval_every,
                                        "eval_episodes": b.eval_episodes,
                                    },
                                    CANDIDATES[cand],
                                    inst,
                                    method,
                                ),
                                episodes=b.eval_episodes,
                                tags={"candidate": cand, "uavs": u},
                            )
                        )
        return out

    def report(self, records, b: SettingsBudget, out_dir: Path, quick: bool) -> StudyReport:
        runs = defaultdict(list)  # (method, U, candidate) -> results of its seeds
        for rec in records:
            if rec.get("status") == "ok":
                p = rec["params"]
                runs[(p["method"], p["tags"]["uavs"], p["tags"]["candidate"])].append(rec["result"])
        rows = []
        for u in b.uavs:
            for method in b.methods:
                for cand in b.candidates:
                    rows.append(_row(method, u, cand, runs.get((method, u, cand), []), b))
        headers = [
            "scheme",
            "U",
            "setting",
            "final P1",
            "final avg AoI",
            "best P1 (evaluations)",
            "job wall, min",
            "job CPU, min",
            "CPU min to paper's AoI (seeds reaching it)",
        ]
        table = markdown_table(headers, rows)
        files = []
        for metric, label in (("eval_objective", "P1"), ("eval_average_aoi", "average AoI")):
            files += _curves(runs, b, out_dir, quick, metric, label)
        md = [
            "## Learner settings",
            "",
            f"Scenario preset `{b.preset}`, instance seed {b.instance_seed}; "
            f"{b.describe()}. Final values: the final networks, mean ± 95% CI over the seeds; "
            "best: the lowest greedy evaluation, mean over seeds; job wall: the seeds trained "
            "together, wall clock and process CPU time (one thread per job: the CPU time is the wall "
            "time the job takes on a core of its own, whatever else ran beside it); time to the "
            "paper's AoI: CPU time into the job of a seed's first evaluation at or below it, "
            "mean over the seeds that reach it.",
            "",
            table,
            "",
            *[f"![{f.stem}]({f.name})" for f in files if f.suffix == ".png"],
        ]
        if quick:
            md.insert(2, f"**{quick_note(b)}**\n")
        missing = [f"{'/'.join(map(str, k))}: no finished seed" for k in runs if not runs[k]]
        return StudyReport("\n".join(md) + "\n", table, files, missing)


def _slug(name: str) -> str:
    return name.replace("/", "-").replace(" ", "_").replace(".", "p")


def _row(method: str, u: int, cand: str, res: list[dict], b: SettingsBudget) -> list[str]:
    final = summary(r["objective"] for r in res)
    aoi = summary(r["average_aoi"] for r in res)
    best = summary(
        min(_finite(r.get("curve", {}).get("eval_objective", [])), default=math.nan) for r in res
    )
    wall = summary(r["train_wall_s"] / 60 for r in res)
    cpu = summary(r.get("train_cpu_s", math.nan) / 60 for r in res)
    target = paper_aoi(b, u)
    reach = [t for t in (_time_to(r, target) for r in res) if t is not None] if target else []
    reach_text = "n/a" if target is None else (
        f"{fmt(float(np.mean(reach)) / 60, 3)} ({len(reach)}/{len(res)})" if reach else f"- (0/{len(res)})"
    )  # fmt: skip
    return [
        METHODS[method].label,
        str(u),
        cand + (" (the defaults)" if is_defaults(cand, b, u, method) else ""),
        _pm(final),
        _pm(aoi),
        fmt(best["mean"]),
        fmt(wall["mean"], 3),
        fmt(cpu["mean"], 3),
        reach_text,
    ]


def is_defaults(cand: str, b: SettingsBudget, u: int, method: str) -> bool:
    """Whether candidate ``cand`` trains ``method`` with the defaults under budget ``b`` at
    ``u`` UAVs (every setting equal once the budget-following ones are filled in)."""
    train = {"episodes": b.episodes, "envs": b.envs}
    inst = b.instance(u)
    return learner_cell_params(train, CANDIDATES[cand], inst, method) == learner_cell_params(
        train, {}, inst, method
    )


def _pm(s: dict) -> str:
    if s["n"] == 0:
        return "n/a"
    text = fmt(s["mean"])
    return text + (f" ± {s['ci95']:.2g}" if s["n"] > 1 and math.isfinite(s["ci95"]) else "")


def _finite(values):
    return [v for v in values if v is not None and isinstance(v, (int, float)) and math.isfinite(v)]


def _time_to(result: dict, target: float) -> float | None:
    """Seconds into training (process CPU time; wall time for records made before it was
    recorded) of the first evaluation with average AoI <= ``target``."""
    curve = result.get("curve", {})
    times = curve.get("eval_cpu_s") or curve.get("eval_wall_s", [])
    for aoi, seconds in zip(curve.get("eval_average_aoi", []), times, strict=False):
        if aoi is not None and math.isfinite(aoi) and aoi <= target:
            return float(seconds)
    return None


def _curves(runs, b: SettingsBudget, out_dir: Path, quick: bool, metric: str, label: str):
    panels = [(m, u) for u in b.uavs for m in b.methods]
    fig, axes = subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False)
    for ax, (method, u) in zip(axes[0], panels, strict=True):
        floor = spec_scenario(b.instance(u)).least_aoi_term
        for cand in b.candidates:
            res = runs.get((method, u, cand), [])
            plot_mean_curve(ax, [r.get("curve", {}) for r in res], metric, floor, label=cand)
        target = paper_aoi(b, u)
        if metric == "eval_average_aoi" and target is not None:
            ax.axhline(target, color="k", ls="--", lw=1, label="paper (Co-MARL)")
        ax.set_title(f"{METHODS[method].label}, U = {u}")
        ax.set_xlabel("training episodes")
        ax.set_ylabel(f"greedy {label}")
    # The legend goes on the panel with the most curves (a panel may still wait for its cells).
    fullest = max(axes[0], key=lambda ax: len(ax.get_legend_handles_labels()[1]))
    if fullest.get_legend_handles_labels()[1]:
        fullest.legend(fontsize=7)
    fig.suptitle(f"learner-settings: {label} ({b.describe()})", fontsize=9)
    if quick:
        mark_quick(fig, quick_note(b))
    return save_figure(fig, out_dir, f"learner-settings-{metric.replace('eval_', '')}")


STUDIES = {"learner-settings": LearnerSettings()}
