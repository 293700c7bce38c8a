"""``fig-rate`` and ``fig-uavs``: the paper's two figures, average AoI against one parameter.

Both run on the ``paper`` preset (11 x 11 cells, 300 devices, T = 60, A_max = 30): ``fig-rate``
at U = 10 over the rate (15 to 35 Mbps, step 2.5) in half and full duplex; ``fig-uavs`` at
31.25 Mbps full duplex over U = 1..10. Seed s is one replication: instance seed s (device
positions and clusters) and training seed s, so the bands (95% confidence interval of the mean
over seeds) cover both. Every method is scored on the simulator; the y-axis is the average AoI
(the paper's), and a second figure shows the P1 objective (AoI + power term).

The bound drawn with the average AoI is the scheduling bound of the same instance with
``zeta = 0``: the least average AoI any schedule of U services per frame can reach, a valid
lower bound on every policy's average AoI. The P1 figure draws the scheduling bound on P1.

The paper's numbers (SPEC) are marked: Co-MARL's 2.6 at U = 3 and 1.9 at U = 10 (31.25 Mbps,
full duplex, also on the full-duplex panel of ``fig-rate``), and the rates above which the
paper's D-MARL beats the random walk (27.5 Mbps half duplex, 22.5 Mbps full duplex).
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aoi_opt.errors import AoiOptError
from aoi_opt.scenario import Scenario
from aoi_opt.validate import as_choice

from .base import QUICK_DQN, LearnerBudget, Study, StudyReport, quick_note
from .cells import Cell
from .methods import METHODS, check_methods, crl_runs, method
from .outputs import (
    failures_note,
    mark_quick,
    markdown_table,
    plot_mean_curve,
    save_figure,
    subplots,
)
from .stats import summary
from .tasks import instance_spec

__all__ = ["RateBudget", "UavBudget", "RateStudy", "UavStudy", "STUDIES", "PAPER_CO_MARL"]

#: The paper's Co-MARL average AoI at 31.25 Mbps full duplex, 300 devices, by U (SPEC).
PAPER_CO_MARL = {3: 2.6, 10: 1.9}
#: Rates (Mbps) above which the paper's D-MARL beats RW, by duplex (SPEC).
PAPER_D_BEATS_RW = {"half": 27.5, "full": 22.5}

_RATE_METHODS = (
    "co-marl",
    "pco-marl",
    "d-marl",
    "random-walk",
    "greedy",
    "mpc",
    "scheduling-bound",
    "certified",
)
_UAV_METHODS = (
    "c-rl",
    "co-marl",
    "pco-marl",
    "d-marl",
    "random-walk",
    "greedy",
    "graph",
    "mpc",
    "scheduling-bound",
    "certified",
)
_QUICK_MPC = {"window": 3, "replan_every": 3, "time_limit": 2.0}
#: Values of the budget's ``learner_score``: the learners' final networks, or their best evaluated.
LEARNER_SCORES = ("final", "best-evaluation")


@dataclass(frozen=True)
class _SweepBudget(LearnerBudget):
    preset: str = "paper"
    seeds: int = 3
    eval_episodes: int = 100
    mpc_options: dict = field(default_factory=dict)
    #: Seconds of ``aoi-opt certify`` per instance for the certified band (quick: 5 s).
    certify_time: float = 300.0
    #: Which network of each learner the report scores: ``"final"`` (the network at the end of
    #: training) or ``"best-evaluation"`` (the one of its best greedy evaluation during
    #: training, by P1: the network the trainer keeps as ``best.pt``). A report choice only: the
    #: cells and their keys are the same, so finished records can be reported either way.
    learner_score: str = "final"

    def validate(self) -> None:
        super().validate()
        check_methods(self.methods, allowed=self.ALLOWED)
        as_choice(self.learner_score, "budget learner_score", LEARNER_SCORES)
        if self.learner_score == "best-evaluation" and not self.eval_every:
            raise AoiOptError(
                "budget learner_score: 'best-evaluation' needs evaluations during training;"
                " set eval_every > 0 (episodes between them)"
            )
        if not self.certify_time > 0:
            raise AoiOptError(f"budget certify_time: got {self.certify_time}; must be > 0 s")
        if not isinstance(self.mpc_options, dict):
            raise AoiOptError(
                "budget mpc_options: must be a JSON object of RecedingHorizon options"
            )
        if self.mpc_options:  # built once here, so a bad option fails now, not in every cell
            from aoi_opt.instance import make_instance
            from aoi_opt.registry import make_policy

            tiny = make_instance(Scenario.preset("tiny"), seed=0)
            try:
                make_policy("mpc", tiny, **self.mpc_options)
            except (AoiOptError, TypeError) as exc:  # TypeError: an unknown option
                raise AoiOptError(f"budget mpc_options: {exc}") from None


@dataclass(frozen=True)
class RateBudget(_SweepBudget):
    """Budget of ``fig-rate`` (defaults: the paper's figure and training budget)."""

    uavs: int = 10
    rates_mbps: tuple[float, ...] = tuple(15.0 + 2.5 * k for k in range(9))
    duplex: tuple[str, ...] = ("half", "full")
    methods: tuple[str, ...] = _RATE_METHODS

    ALLOWED = _RATE_METHODS + ("c-rl", "graph", "round-robin")
    QUICK = {
        "rates_mbps": (15.0, 25.0, 35.0),
        "seeds": 2,
        "episodes": 500,
        "eval_episodes": 20,
        "mpc_options": _QUICK_MPC,
        "dqn": QUICK_DQN,
        "certify_time": 5.0,
    }

    def validate(self) -> None:
        super().validate()
        if not self.rates_mbps or any(not r > 0 for r in self.rates_mbps):
            raise AoiOptError("budget rates_mbps: need one or more rates > 0")
        for d in self.duplex:
            if d not in ("half", "full"):
                raise AoiOptError(f"budget duplex: got {d!r}; allowed: 'half', 'full'")


@dataclass(frozen=True)
class UavBudget(_SweepBudget):
    """Budget of ``fig-uavs`` (defaults: the paper's figure and training budget)."""

    uavs: tuple[int, ...] = tuple(range(1, 11))
    rate_mbps: float = 31.25
    duplex: str = "full"
    methods: tuple[str, ...] = _UAV_METHODS
    #: U at which C-RL is trained (where its joint action space also fits): at U = 3 it
    #: trains at about 70 frames/s here, so --quick leaves U = 3 out.
    crl_uavs: tuple[int, ...] = (1, 2, 3)

    ALLOWED = _UAV_METHODS + ("round-robin",)
    QUICK = {
        "uavs": (1, 2, 3, 5, 10),
        "seeds": 2,
        "episodes": 500,
        "eval_episodes": 20,
        "mpc_options": _QUICK_MPC,
        "crl_uavs": (1, 2),
        "dqn": QUICK_DQN,
        "certify_time": 5.0,
    }

    def validate(self) -> None:
        super().validate()
        if not self.uavs or any(u < 1 for u in self.uavs):
            raise AoiOptError("budget uavs: need one or more U >= 1")


class _Sweep(Study):
    """A grid of settings (the x-axis and panels) x methods x seeds."""

    x_name = "x"
    x_label = "x"
    stem = "figure"

    def settings(self, budget) -> list[tuple[str, dict[str, Any], dict[str, Any]]]:
        """``(where, scenario overrides, tags)`` of every point."""
        raise NotImplementedError

    def cells(self, budget) -> list[Cell]:
        out = []
        for where, overrides, tags in self.settings(budget):
            scenario = Scenario.preset(budget.preset, **overrides)
            for name in budget.methods:
                m = method(name)
                if name == "c-rl" and not crl_runs(
                    scenario, getattr(budget, "crl_uavs", (scenario.uavs,))
                ):
                    continue
                for s in range(budget.seeds):
                    key = f"{name}/{where}/s{s}"
                    params: dict[str, Any] = {
                        "method": name,
                        "instance": instance_spec(budget.preset, seed=s, **overrides),
                        "tags": {**tags, "instance_seed": s},
                        "seed": s,
                    }
                    if m.kind == "learner":
                        params.update(budget.learner_params(params["instance"], name, key))
                        params["episodes"] = 1  # the greedy policy is deterministic
                    elif m.kind == "policy":
                        params["episodes"] = budget.eval_episodes if m.seeded else 1
                        if name == "mpc" and budget.mpc_options:
                            params["options"] = dict(budget.mpc_options)
                    elif m.kind == "certified":
                        params["time_limit"] = float(budget.certify_time)
                    out.append(Cell.make(self.name, key, m.task, **params))
        return out

    # ------------------------------------------------------------------ report
    def panels(self, budget) -> list[tuple[str, dict]]:
        """``(title, tag filter)`` of each figure panel."""
        return [("", {})]

    def report(self, records, budget, out_dir: Path, quick: bool) -> StudyReport:
        points = _collect(records, self.x_name, budget.learner_score)
        files = []
        for metric, stem, ylabel in (
            ("average_aoi", self.stem, "average AoI (frames)"),
            ("objective", f"{self.stem}-p1", "P1 objective (AoI + power term)"),
        ):
            files += self._figure(points, budget, out_dir, quick, metric, stem, ylabel)
        table, md_tables = self._tables(points, budget)
        converged = convergence_table(points, budget.methods, self.row_tags, self._order(budget))
        if converged is not None:
            curves = self._curves_figure(points, budget, out_dir, quick)
            files += curves
            md_tables += [
                "",
                f"Convergence: each learner's P1 at its last two greedy evaluations (every"
                f" {budget.eval_every} episodes during training), mean over seeds, and the"
                " change between them:",
                "",
                converged,
                "",
                "Learning curves: each learner's greedy P1 and average AoI at its evaluations"
                " during training, mean and 95% band over seeds, a line per point of the figure:",
                "",
                *([f"![learning curves]({self.stem}-curves.png)"] if curves else []),
            ]
        if budget.learner_score == "best-evaluation":
            md_tables += [
                "",
                "Training episodes at which each learner's best evaluation came, one per seed:",
                "",
                best_episodes_table(points, budget.methods, self.row_tags, self._order(budget)),
            ]
        md = [
            f"## Average AoI against {self.x_label}",
            "",
            _doc_summary(budget),
            "",
            f"![average AoI]({self.stem}.png)",
            "",
            f"![P1 objective]({self.stem}-p1.png)",
            "",
            *md_tables,
            "",
            self._paper_section(points, budget)
            if _paper_setting(budget)
            else f"The paper's numbers apply to the `paper` preset; this run used `{budget.preset}`.",
            "",
            failures_note(records),
        ]
        return StudyReport("\n".join(md), table, files, [])

    def _least_value(self, budget) -> float:
        """The least average AoI or P1 any policy can score at any point of the sweep: where the
        bands of the mean over seeds are cut (with two seeds the t-band is 12.7 s / sqrt(2))."""
        return min(
            Scenario.preset(budget.preset, **overrides).least_aoi_term
            for _, overrides, _ in self.settings(budget)
        )

    def _figure(self, points, budget, out_dir, quick, metric, stem, ylabel) -> list[Path]:
        panels = self.panels(budget)
        floor = self._least_value(budget)
        fig, axes = subplots(
            1, len(panels), figsize=(5.6 * len(panels), 4.4), sharey=True, squeeze=False
        )
        for ax, (title, filt) in zip(axes[0], panels, strict=True):
            for name in budget.methods:
                m = METHODS[name]
                if m.kind == "certified":  # a band on P1 only: it certifies P1, not the AoI
                    if metric == "objective":
                        self._band(ax, points, name, filt)
                    continue
                field_name = metric
                label = m.label
                if m.kind == "learner" and budget.learner_score == "best-evaluation":
                    label += " (best evaluation)"
                if m.kind == "bound":
                    field_name = "bound_aoi" if metric == "average_aoi" else "bound"
                    label = m.label + (" (AoI term)" if metric == "average_aoi" else " (P1)")
                xs, mean, lo, hi = _series(points, name, field_name, filt)
                if not xs:
                    continue
                ax.plot(xs, mean, color=m.color, marker=m.marker, ls=m.linestyle, label=label, ms=5)
                if np.any(np.isfinite(lo)):
                    lo = np.maximum(lo, floor)  # nan (one seed) stays nan
                    ax.fill_between(xs, lo, hi, color=m.color, alpha=0.18, lw=0)
            if metric == "average_aoi" and _paper_setting(budget):
                self._mark_paper(ax, filt, budget)
            ax.set_ylim(bottom=0.0)
            ax.set_title(title)
            ax.set_xlabel(self.x_label)
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel(ylabel)
        handles, labels = [], []
        for ax in axes[0]:
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                if lab not in labels:
                    handles.append(h)
                    labels.append(lab)
        fig.legend(handles, labels, loc="upper center", ncol=min(5, len(labels)), fontsize=8,
                   bbox_to_anchor=(0.5, 1.0), frameon=False)  # fmt: skip
        fig.tight_layout(rect=(0, 0.05 if quick else 0, 1, 0.86))
        if quick:
            mark_quick(fig, quick_note(budget))
        return save_figure(fig, out_dir, stem)

    def _mark_paper(self, ax, filt, budget) -> None:
        pass

    def _point_label(self, key: tuple) -> str:
        """The legend label of one point of the x-axis (``key`` as :func:`_setting_key`)."""
        return f"{key[-1]:g}"

    def _curves_figure(self, points, budget, out_dir, quick) -> list[Path]:
        """The learners' learning curves: greedy P1 and average AoI against training episodes
        (mean and 95% band over seeds), a column per learner, a row per (panel, metric), a
        line per point of the x-axis. Empty where no learner was evaluated during training."""
        learners = _learners(budget.methods)
        curves = points["curves"]
        if not curves:
            return []
        keys = sorted({key for key, _ in curves}, key=self._order(budget))
        floor = self._least_value(budget)
        rows = [
            (title, filt, metric, ylabel)
            for title, filt in self.panels(budget)
            for metric, ylabel in (("eval_objective", "P1"), ("eval_average_aoi", "average AoI"))
        ]
        fig, axes = subplots(len(rows), len(learners), figsize=(4.2 * len(learners),
                             3.2 * len(rows)), squeeze=False)  # fmt: skip
        from matplotlib import colormaps  # imported when drawn, as every figure here
        from matplotlib.ticker import NullFormatter, StrMethodFormatter

        cmap = colormaps["viridis"]
        for row, (title, filt, metric, ylabel) in zip(axes, rows, strict=True):
            shown = [k for k in keys if _in_panel(k, filt)]
            for ax, name in zip(row, learners, strict=True):
                for j, key in enumerate(shown):
                    color = cmap(0.9 * j / max(1, len(shown) - 1))
                    plot_mean_curve(ax, curves.get((key, name), []), metric, floor,
                                    color=color, label=self._point_label(key))  # fmt: skip
                ax.set_yscale("log")  # points of the x-axis differ by several times in P1
                low, high = ax.get_ylim()
                ax.yaxis.set_major_formatter(StrMethodFormatter("{x:g}"))
                # minor ticks labelled too where the axis spans less than about a decade
                ax.yaxis.set_minor_formatter(
                    StrMethodFormatter("{x:g}") if high < 12 * low else NullFormatter()
                )
                ax.tick_params(axis="y", which="both", labelsize=7)
                ax.set_title(METHODS[name].label + (f", {title}" if title else ""), fontsize=9)
                ax.set_xlabel("training episodes")
                ax.set_ylabel(f"greedy {ylabel}")
                ax.grid(alpha=0.3, which="both")
            fullest = max(row, key=lambda ax: len(ax.get_legend_handles_labels()[1]))
            if fullest.get_legend_handles_labels()[1]:
                fullest.legend(fontsize=7, ncol=2)
        fig.tight_layout(rect=(0, 0.04 if quick else 0, 1, 1))
        if quick:
            mark_quick(fig, quick_note(budget))
        return save_figure(fig, out_dir, f"{self.stem}-curves")

    def _band(self, ax, points, name, filt) -> None:
        """The certified band: from the mean proven bound to the mean best plan's P1."""
        m = METHODS[name]
        xs, low, _, _ = _series(points, name, "bound", filt)
        xs_plan, high, _, _ = _series(points, name, "objective", filt)
        if not xs or xs != xs_plan:
            return
        ax.fill_between(xs, low, high, color=m.color, alpha=0.25, lw=0, label=m.label)
        ax.plot(xs, low, color=m.color, lw=0.8, ls=":")
        ax.plot(xs, high, color=m.color, lw=0.8, ls=":")

    def _tables(self, points, budget):
        """The CLI table (average AoI) and the markdown tables (average AoI, then P1)."""
        aoi = self._metric_table(points, budget, "average_aoi", "bound_aoi")
        p1 = self._metric_table(points, budget, "objective", "bound")
        md = [
            "Average AoI, mean ± 95% CI half-width over seeds (bound: scheduling bound of the"
            " AoI term):",
            "",
            aoi,
            "",
            "P1 objective (average AoI + power term), mean ± 95% CI half-width over seeds"
            " (bound: scheduling bound of P1):",
            "",
            p1,
        ]
        return aoi, md

    def _metric_table(self, points, budget, metric: str, bound_metric: str) -> str:
        rows = []
        headers = [*self.row_tags, *[METHODS[m].label for m in budget.methods]]
        for key in sorted(points["settings"], key=self._order(budget)):
            row = _setting_cells(key)
            for name in budget.methods:
                if METHODS[name].kind == "certified":
                    row.append(self._band_cell(points, key, name, metric))
                    continue
                field_name = bound_metric if METHODS[name].kind == "bound" else metric
                st = summary(points["values"].get((key, name, field_name), []))
                row.append("n/a" if st["n"] == 0 else _pm(st["mean"], st["ci95"]))
            rows.append(row)
        return markdown_table(headers, rows)

    def _band_cell(self, points, key, name, metric) -> str:
        """``[bound, plan]`` of P1 (means over seeds), or n/a (the AoI table, missing cells)."""
        low = points["values"].get((key, name, "bound"), [])
        high = points["values"].get((key, name, "objective"), [])
        if metric != "objective" or not low or not high:
            return "n/a"
        return f"[{np.mean(low):.4g}, {np.mean(high):.4g}]"

    def _paper_section(self, points, budget) -> str:
        return ""

    def _order(self, budget):
        return lambda key: key


def _pm(mean: float, ci: float) -> str:
    """``mean ± ci`` (4 and 2 significant digits); just the mean when ci is unknown."""
    if not math.isfinite(ci):
        return f"{mean:.4g}"
    if ci <= 1e-9 * max(1.0, abs(mean)):
        ci = 0.0
    return f"{mean:.4g} ± {ci:.2g}"


def _paper_setting(budget) -> bool:
    """Whether the budget is on the paper's scenario, where the paper's numbers apply."""
    return budget.preset == "paper"


_LEARNER_SCORED = {
    "final": "greedy policy of the final networks scored",
    "best-evaluation": "each scored by the networks of its best greedy evaluation during training"
    " (lowest P1, the trainer's best.pt; `learner_score` best-evaluation), not the final ones",
}


def _doc_summary(budget) -> str:
    return (
        f"Preset `{budget.preset}`; {budget.seeds} seed(s) per point (instance seed = training"
        f" seed); learners trained for {budget.episodes_note()} ({budget.envs} in parallel),"
        f" {_LEARNER_SCORED[budget.learner_score]}; random walk scored over {budget.eval_episodes} episodes."
        " Bands: 95% confidence interval of the mean over seeds. Bound: scheduling bound"
        " (with zeta = 0 for the average AoI). Certified: the optimum of P1 lies between the"
        " best proven bound of `aoi-opt certify`"
        f" ({budget.certify_time:g} s per instance) and the best plan known for the instance"
        " (certify's replayed plan, or any method's P1 here where lower), means over seeds;"
        " drawn on the P1 figure."
    )


def _collect(records, x_name: str, learner_score: str = "final") -> dict:
    """``{"values": {(setting, method, field): [values over seeds]}, "settings": set}``.

    With ``learner_score`` ``"best-evaluation"`` each learner is scored by its best greedy
    evaluation during training (:func:`best_evaluation`) instead of its final network.

    The certified band's top is the best plan known for its instance: ``certify``'s own, or the
    P1 of any policy or learner of the study on the same instance where that is lower (each is
    a policy's mean cost, so no lower than the optimum).
    """
    ok = [rec for rec in records if rec.get("status") == "ok"]
    if learner_score == "best-evaluation":
        ok = [best_evaluation(rec) if METHODS[rec["params"]["method"]].kind == "learner" else rec
              for rec in ok]  # fmt: skip
    best_plan = _best_plans(ok)
    values: dict[tuple, list[float]] = defaultdict(list)
    curves: dict[tuple, list[dict]] = defaultdict(list)
    settings = set()
    for rec in ok:
        tags = rec["params"].get("tags", {})
        key = _setting_key(tags, x_name)
        settings.add(key)
        name = rec["params"]["method"]
        result = rec.get("result") or {}
        for field_name in ("average_aoi", "objective", "bound", "bound_aoi", "best_episodes"):
            v = result.get(field_name)
            if v is None:
                continue
            if field_name == "objective" and METHODS[name].kind == "certified":
                v = min(float(v), best_plan.get(_instance_key(rec), math.inf))
            values[(key, name, field_name)].append(float(v))
        curve = result.get("curve") or {}
        evals = curve.get("eval_objective") or []
        if evals:  # a learner evaluated during training: its curve for the curves figure
            curves[(key, name)].append(curve)
        if len(evals) >= 2:  # and its last two evaluations for the convergence table
            for field_name, v in (("eval_before_last", evals[-2]), ("eval_last", evals[-1])):
                values[(key, name, field_name)].append(float(v))
    return {"values": dict(values), "curves": dict(curves), "settings": settings, "x_name": x_name}


def best_evaluation(rec: dict) -> dict:
    """A learner's record scored by its best greedy evaluation during training (lowest P1, the
    first of equals, as the trainer picks ``best.pt``): a copy whose ``result`` holds that
    evaluation's P1 and average AoI, and ``best_episodes``, the training episodes it came at.

    Each evaluation is one greedy episode, as the final score (the greedy policy is
    deterministic on these instances), so it is that network's exact P1 on the instance.

    Raises
    ------
    AoiOptError
        Where the record holds no evaluations (trained with ``eval_every`` 0).
    """
    result = rec.get("result") or {}
    curve = result.get("curve") or {}
    evals = curve.get("eval_objective") or []
    if not evals:
        raise AoiOptError(
            f"budget learner_score: cell {rec.get('key')!r} holds no evaluations during training"
            " to pick the best of (trained with eval_every 0)"
        )
    i = int(np.argmin(evals))
    best = {
        **result,
        "objective": float(evals[i]),
        "average_aoi": float(curve["eval_average_aoi"][i]),
        "power_term": float(evals[i]) - float(curve["eval_average_aoi"][i]),  # P1 = AoI + power
        "best_episodes": int(curve["eval_episodes"][i]),
    }
    return {**rec, "result": best}


#: Methods whose P1 is some policy's cost on the instance, so no lower than its optimum.
_PLAN_KINDS = ("learner", "policy", "exact")


def _instance_key(rec: dict) -> str:
    return json.dumps(rec["params"]["instance"], sort_keys=True)


def _best_plans(records) -> dict[str, float]:
    """The lowest P1 of any policy, learner or exact method, per instance."""
    best: dict[str, float] = {}
    for rec in records:
        v = (rec.get("result") or {}).get("objective")
        if v is not None and METHODS[rec["params"]["method"]].kind in _PLAN_KINDS:
            k = _instance_key(rec)
            best[k] = min(best.get(k, math.inf), float(v))
    return best


def convergence_table(points, methods, row_tags, order) -> str | None:
    """Markdown table of the learners' P1 at their last two greedy evaluations (means over
    seeds) and the relative change between them, or None where no learner was evaluated
    during training (``eval_every`` 0). A change near 0 says the learner had converged at
    this budget; a clear fall says more episodes would still pay."""
    learners = _learners(methods)
    rows = []
    for key in sorted(points["settings"], key=order):
        row = _setting_cells(key)
        seen = False
        for name in learners:
            before = points["values"].get((key, name, "eval_before_last"), [])
            last = points["values"].get((key, name, "eval_last"), [])
            if not last:
                row.append("n/a")
                continue
            seen = True
            b, a = float(np.mean(before)), float(np.mean(last))
            row.append(f"{b:.4g} -> {a:.4g} ({100 * (a - b) / b:+.1f}%)")
        if seen:
            rows.append(row)
    if not rows:
        return None
    return markdown_table([*row_tags, *[METHODS[m].label for m in learners]], rows)


def best_episodes_table(points, methods, row_tags, order) -> str:
    """Markdown table of the training episodes of each learner's best evaluation, by seed (as
    :func:`_collect` collected them with ``learner_score`` best-evaluation); n/a where none."""
    learners = _learners(methods)
    rows = []
    for key in sorted(points["settings"], key=order):
        row = _setting_cells(key)
        for name in learners:
            eps = points["values"].get((key, name, "best_episodes"), [])
            row.append(", ".join(f"{int(e)}" for e in eps) if eps else "n/a")
        rows.append(row)
    return markdown_table([*row_tags, *[METHODS[m].label for m in learners]], rows)


def _learners(methods) -> list[str]:
    """The learners among ``methods``, in their order."""
    return [m for m in methods if METHODS[m].kind == "learner"]


def _setting_cells(key: tuple) -> list[str]:
    """The first cells of a table row: the point ``key`` (as :func:`_setting_key`), as text."""
    return [f"{v:g}" if isinstance(v, float) else str(v) for v in key]


def _setting_key(tags: dict, x_name: str) -> tuple:
    if x_name == "rate_mbps":
        return (tags.get("duplex"), tags.get("rate_mbps"))
    return (tags.get("uavs"),)


def _in_panel(key: tuple, filt: dict) -> bool:
    """Whether the point ``key`` (as :func:`_setting_key`) is drawn on the panel ``filt``."""
    return "duplex" not in filt or key[0] == filt["duplex"]


def _series(points, name, field_name, filt):
    xs, mean, lo, hi = [], [], [], []
    for key in sorted(points["settings"], key=lambda k: k[-1]):
        if not _in_panel(key, filt):
            continue
        vals = points["values"].get((key, name, field_name))
        if not vals:
            continue
        st = summary(vals)
        xs.append(key[-1])
        mean.append(st["mean"])
        ci = st["ci95"]
        lo.append(st["mean"] - ci if math.isfinite(ci) else math.nan)
        hi.append(st["mean"] + ci if math.isfinite(ci) else math.nan)
    return xs, np.array(mean), np.array(lo), np.array(hi)


class RateStudy(_Sweep):
    name = "fig-rate"
    help = "average AoI against the rate, half and full duplex, U = 10 (paper Fig. Rate)"
    budget_class = RateBudget
    x_name = "rate_mbps"
    x_label = "transmission rate R_T (Mbps)"
    stem = "fig-rate"
    row_tags = ("duplex", "rate Mbps")

    def settings(self, budget: RateBudget):
        out = []
        for d in budget.duplex:
            for r in budget.rates_mbps:
                overrides = {"uavs": budget.uavs, "rate": float(r) * 1e6, "duplex": d}
                tags = {"duplex": d, "rate_mbps": float(r), "uavs": budget.uavs}
                out.append((f"{d}-R{float(r):g}", overrides, tags))
        return out

    def _order(self, budget: RateBudget):
        rank = {d: k for k, d in enumerate(budget.duplex)}
        return lambda key: (rank.get(key[0], len(rank)), key[1])

    def _point_label(self, key: tuple) -> str:
        return f"{key[1]:g} Mbps"

    def panels(self, budget: RateBudget):
        return [(f"{d} duplex, U = {budget.uavs}", {"duplex": d}) for d in budget.duplex]

    def _mark_paper(self, ax, filt, budget) -> None:
        d = filt.get("duplex")
        if d in PAPER_D_BEATS_RW:
            ax.axvline(PAPER_D_BEATS_RW[d], color="tab:green", ls=":", lw=1.0,
                       label="paper: D-MARL beats RW above this rate")  # fmt: skip
        if d == "full" and budget.uavs == 10:
            ax.plot([31.25], [PAPER_CO_MARL[10]], marker="*", ms=14, color="tab:blue",
                    mec="black", ls="none", label="paper: Co-MARL")  # fmt: skip

    def _paper_section(self, points, budget) -> str:
        vals = points["values"].get((("full", 31.25), "co-marl", "average_aoi"))
        here = "n/a" if not vals or budget.uavs != 10 else f"{summary(vals)['mean']:.4g}"
        lines = [
            "## Beside the paper",
            "",
            markdown_table(
                ["quantity", "paper", "here"],
                [["Co-MARL average AoI, full duplex, 31.25 Mbps, U = 10", "1.9", here]]
                + [
                    [
                        f"rate above which D-MARL beats RW, {d} duplex (Mbps)",
                        f"{r:g}",
                        _crossing(points, d),
                    ]
                    for d, r in PAPER_D_BEATS_RW.items()
                ],  # fmt: skip
            ),
        ]
        return "\n".join(lines)


def _crossing(points, duplex: str) -> str:
    """The lowest rate from which on D-MARL's mean AoI stays below RW's, or n/a."""
    rates = sorted(k[1] for k in points["settings"] if k[0] == duplex)
    below = []
    for r in rates:
        d = points["values"].get(((duplex, r), "d-marl", "average_aoi"))
        w = points["values"].get(((duplex, r), "random-walk", "average_aoi"))
        if not d or not w:
            return "n/a"
        below.append(np.mean(d) < np.mean(w))
    if not below:
        return "n/a"
    if all(below):
        return f"<= {rates[0]:g} (beats RW at every rate)"
    if not below[-1]:
        return "never (within the rates run)"
    k = len(below) - 1
    while k > 0 and below[k - 1]:
        k -= 1
    return f"{rates[k - 1]:g}..{rates[k]:g}"


class UavStudy(_Sweep):
    name = "fig-uavs"
    help = "average AoI against U = 1..10, full duplex, 31.25 Mbps (paper Fig. Number_UAVs)"
    budget_class = UavBudget
    x_name = "uavs"
    x_label = "number of UAVs U"
    stem = "fig-uavs"
    row_tags = ("U",)

    def settings(self, budget: UavBudget):
        out = []
        for u in budget.uavs:
            overrides = {
                "uavs": int(u),
                "rate": float(budget.rate_mbps) * 1e6,
                "duplex": budget.duplex,
            }
            tags = {"uavs": int(u), "rate_mbps": float(budget.rate_mbps), "duplex": budget.duplex}
            out.append((f"U{int(u)}", overrides, tags))
        return out

    def _point_label(self, key: tuple) -> str:
        return f"U = {key[0]}"

    def panels(self, budget: UavBudget):
        return [(f"{budget.duplex} duplex, {budget.rate_mbps:g} Mbps", {})]

    def _mark_paper(self, ax, filt, budget) -> None:
        if budget.duplex != "full" or budget.rate_mbps != 31.25:
            return
        xs = list(PAPER_CO_MARL)
        ax.plot(xs, [PAPER_CO_MARL[u] for u in xs], marker="*", ms=14, color="tab:blue",
                mec="black", ls="none", label="paper: Co-MARL")  # fmt: skip

    def _paper_section(self, points, budget) -> str:
        rows = []
        for u, paper in PAPER_CO_MARL.items():
            vals = points["values"].get(((u,), "co-marl", "average_aoi"))
            bound = points["values"].get(((u,), "scheduling-bound", "bound_aoi"))
            rows.append(
                [
                    f"Co-MARL average AoI, U = {u}",
                    f"{paper:g}",
                    "n/a" if not vals else f"{summary(vals)['mean']:.4g}",
                    "n/a" if not bound else f"{summary(bound)['mean']:.4g}",
                ]
            )
        return "\n".join(
            [
                "## Beside the paper",
                "",
                markdown_table(["quantity", "paper", "here", "AoI bound here"], rows),
                "",
                "The paper also reports the order Co-MARL < PCo-MARL < D-MARL < RW and that"
                " C-RL does not converge beyond U = 3 (here C-RL runs only where its joint"
                f" action space fits, U <= 3 at C = 12, and at U in {list(budget.crl_uavs)}).",
            ]
        )


STUDIES = {"fig-rate": RateStudy(), "fig-uavs": UavStudy()}
