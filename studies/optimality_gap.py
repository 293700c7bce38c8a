"""``optimality-gap``: every scheme, planner and bound against the proven optimum of P1.

The suite is the ``small`` preset (5 x 5 cells, one no-fly cell, 100 devices in 4 clusters,
A_max = 6) for every U in ``uavs``, T in ``horizons`` and instance seed in ``instance_seeds``.
Each instance is solved to proven optimality by the MILP (:func:`aoi_opt.milp.solve_milp`,
relative gap 1e-9); every method is scored on P1 on the same instance and its gap to the
optimum is ``100 (value - optimum) / optimum`` percent: positive for policies (a policy can
never beat the optimum), negative for lower bounds. Learners (and the random walk) have one
cell per seed; the deterministic planners one per instance (one episode scores them exactly).
C-RL is run only where its joint action space ``(5C)^U`` fits
(:attr:`rl.config.TrainConfig.max_joint_actions`).

The table gives, per method, the mean gap over instances and seeds, its standard deviation,
the 95% confidence half-width and the worst gap (largest for a policy, most negative for a
bound). Instances without a proven optimum (MILP time limit) are left out and listed.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aoi_opt.errors import AoiOptError
from aoi_opt.scenario import Scenario

from .base import QUICK_DQN, LearnerBudget, Study, StudyReport, quick_note
from .cells import Cell
from .methods import METHODS, check_methods, crl_runs, method
from .outputs import failures_note, mark_quick, markdown_table, save_figure, subplots
from .stats import relative_gap_pct, summary
from .tasks import instance_spec

__all__ = ["GapBudget", "OptimalityGap", "STUDIES", "instance_optima", "gaps", "sanity_checks"]

_ALL = (
    "co-marl",
    "pco-marl",
    "d-marl",
    "c-rl",
    "greedy",
    "graph",
    "mpc",
    "round-robin",
    "random-walk",
    "lp",
    "scheduling-bound",
)


@dataclass(frozen=True)
class GapBudget(LearnerBudget):
    """Budget of ``optimality-gap``: the paper's 100 000 training episodes by default."""

    preset: str = "small"
    uavs: tuple[int, ...] = (1, 2, 3)
    horizons: tuple[int, ...] = (8, 12)
    instance_seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    seeds: int = 5
    eval_episodes: int = 100
    milp_time_limit: float = 3600.0
    methods: tuple[str, ...] = _ALL
    #: U at which C-RL is trained (where its joint action space also fits). At U = 3 its
    #: 20^3 joint actions cost a third of the quick run and still end above the random walk
    #: at 5 000 episodes, so --quick leaves U = 3 out.
    crl_uavs: tuple[int, ...] = (1, 2, 3)

    QUICK = {
        "dqn": QUICK_DQN,
        "crl_uavs": (1, 2),
        "horizons": (8,),
        "instance_seeds": (0, 1),
        "seeds": 2,
        "episodes": 5000,
        "eval_episodes": 50,
        "milp_time_limit": 300.0,
    }

    def validate(self) -> None:
        super().validate()
        check_methods(self.methods, allowed=_ALL)
        if not (self.uavs and self.horizons and self.instance_seeds):
            raise AoiOptError("budget uavs, horizons and instance_seeds must be non-empty")

    def describe(self) -> str:
        n = len(self.uavs) * len(self.horizons) * len(self.instance_seeds)
        return f"{n} instances, {super().describe()}"


def _setting(u: int, t: int, i: int) -> str:
    return f"U{u}-T{t}/i{i}"


class OptimalityGap(Study):
    name = "optimality-gap"
    help = "every scheme, planner and bound against the proven optimum on small instances"
    budget_class = GapBudget

    def cells(self, budget: GapBudget) -> list[Cell]:
        out = []
        for u in budget.uavs:
            for t in budget.horizons:
                scenario = Scenario.preset(budget.preset, uavs=u, horizon=t)
                for i in budget.instance_seeds:
                    spec = instance_spec(budget.preset, seed=i, uavs=u, horizon=t)
                    tags = {"preset": budget.preset, "uavs": u, "horizon": t, "instance_seed": i}
                    where = _setting(u, t, i)
                    out.append(
                        Cell.make(
                            self.name,
                            f"milp/{where}",
                            "milp",
                            method="milp",
                            instance=spec,
                            tags=tags,
                            time_limit=budget.milp_time_limit,
                            rel_gap=1e-9,
                        )
                    )
                    for name in budget.methods:
                        m = method(name)
                        if name == "c-rl" and not crl_runs(scenario, budget.crl_uavs):
                            continue
                        if m.kind == "bound":
                            out.append(
                                Cell.make(
                                    self.name, f"{name}/{where}", m.task, method=name,
                                    instance=spec, tags=tags,
                                )
                            )  # fmt: skip
                        elif m.kind == "policy" and not m.seeded:
                            out.append(
                                Cell.make(
                                    self.name, f"{name}/{where}", "policy", method=name,
                                    instance=spec, tags=tags, episodes=1, seed=0,
                                )
                            )  # fmt: skip
                        else:
                            for s in range(budget.seeds):
                                params = {
                                    "method": name,
                                    "instance": spec,
                                    "tags": tags,
                                    "seed": s,
                                    "episodes": budget.eval_episodes,
                                }
                                key = f"{name}/{where}/s{s}"
                                if m.kind == "learner":
                                    params.update(
                                        budget.learner_params(params["instance"], name, key)
                                    )
                                    params["episodes"] = 1  # the greedy policy is deterministic
                                out.append(Cell.make(self.name, key, m.task, **params))
        return out

    def report(self, records, budget: GapBudget, out_dir: Path, quick: bool) -> StudyReport:
        optima, missing = instance_optima(records)
        g = gaps(records, optima)
        checks = sanity_checks(records, optima)
        order = [m for m in budget.methods if m in g]
        rows = []
        for name in order:
            vals = [x["gap_pct"] for x in g[name]]
            st = summary(vals)
            worst = st["min"] if METHODS[name].kind == "bound" else st["max"]
            rows.append(
                [
                    _label(name, budget),
                    st["n"],
                    st["mean"],
                    st["std"],
                    st["ci95"],
                    worst,
                    summary(x["value"] for x in g[name])["mean"],
                ]
            )
        headers = ["method", "n", "mean gap %", "std %", "95% CI ±", "worst %", "mean P1"]
        table = markdown_table(headers, rows)
        files = _figure(g, order, budget, out_dir, quick)
        md = [
            "## Gap to the proven optimum of P1",
            "",
            f"Suite: `{budget.preset}` preset, U in {list(budget.uavs)}, T in"
            f" {list(budget.horizons)}, instance seeds {list(budget.instance_seeds)}"
            f" ({len(optima)} instances with a proven optimum). Gap = 100 (value - optimum) /"
            " optimum: positive for a policy, negative for a lower bound; n counts instances x"
            " seeds. Learners: "
            f"{budget.episodes} training episodes, {budget.envs} parallel episodes, greedy policy"
            f" scored; C-RL at U in {list(budget.crl_uavs)} (where its joint action space"
            f" fits); random walk: {budget.eval_episodes} episodes per seed.",
            "",
            table,
            "",
            "![gap to the optimum](optimality-gap.png)",
            "",
            "## Mean gap % by setting",
            "",
            _by_setting(g, order, optima),
            "",
            "## Instances",
            "",
            _instances(records, optima),
        ]
        if missing:
            md += ["", "Instances without a proven optimum (left out): " + ", ".join(missing)]
        md += ["", failures_note(records)]
        return StudyReport("\n".join(md), table, files, checks)


# ---------------------------------------------------------------------- analysis
def _instance_id(rec: dict) -> tuple:
    tags = rec["params"].get("tags", {})
    return (tags.get("uavs"), tags.get("horizon"), tags.get("instance_seed"))


def instance_optima(records) -> tuple[dict[tuple, float], list[str]]:
    """Proven optimum of each instance ``(U, T, instance_seed)``, and the keys without one."""
    optima, missing = {}, []
    for rec in records:
        if rec["params"].get("method") != "milp":
            continue
        res = rec.get("result") or {}
        if rec.get("status") == "ok" and res.get("status") == "optimal":
            optima[_instance_id(rec)] = float(res["objective"])
        else:
            missing.append(rec["key"])
    return optima, missing


def _value(rec: dict) -> float | None:
    res = rec.get("result") or {}
    if METHODS[rec["params"]["method"]].kind == "bound":
        return res.get("bound")
    return res.get("objective")


def _scored(records, optima):
    """``(record, method, instance id, value)`` of every ok non-MILP cell whose instance has an
    optimum and which reports a value (P1, or the bound for a bound)."""
    for rec in records:
        name = rec["params"].get("method")
        if name == "milp" or rec.get("status") != "ok":
            continue
        inst = _instance_id(rec)
        value = _value(rec)
        if inst in optima and value is not None:
            yield rec, name, inst, value


def gaps(records, optima) -> dict[str, list[dict]]:
    """Per method, ``{"instance", "seed", "value", "gap_pct"}`` of every ok cell with an optimum."""
    out: dict[str, list[dict]] = defaultdict(list)
    for rec, name, inst, value in _scored(records, optima):
        out[name].append(
            {
                "instance": inst,
                "seed": rec["params"].get("seed"),
                "value": float(value),
                "gap_pct": relative_gap_pct(float(value), optima[inst]),
            }
        )
    return dict(out)


def sanity_checks(records, optima, rtol: float = 1e-6) -> list[str]:
    """Violations of ``bound <= optimum <= policy`` (relative tolerance ``rtol``)."""
    bad = []
    for rec, name, inst, value in _scored(records, optima):
        opt = optima[inst]
        tol = rtol * max(1.0, abs(opt))
        if METHODS[name].kind == "bound" and value > opt + tol:
            bad.append(f"{rec['key']}: bound {value:.9g} > optimum {opt:.9g}")
        if METHODS[name].kind != "bound" and value < opt - tol:
            bad.append(f"{rec['key']}: objective {value:.9g} < optimum {opt:.9g}")
    return bad


def _label(name: str, budget: GapBudget) -> str:
    """A method's label in the summary table and figure: C-RL names the U it ran at when
    that is not all of the suite's (its mean is then over those instances only)."""
    label = METHODS[name].label
    if name == "c-rl" and not set(budget.uavs) <= set(budget.crl_uavs):
        kept = [u for u in budget.uavs if u in budget.crl_uavs]
        label += f" (U = {', '.join(map(str, kept))})"
    return label


def _by_setting(g, order, optima) -> str:
    settings = sorted({(u, t) for (u, t, _i) in optima})
    rows = []
    for name in order:
        row = [METHODS[name].label]
        for u, t in settings:
            vals = [x["gap_pct"] for x in g[name] if x["instance"][:2] == (u, t)]
            row.append(summary(vals)["mean"] if vals else "n/a")
        rows.append(row)
    return markdown_table(["method", *[f"U={u}, T={t}" for u, t in settings]], rows)


def _instances(records, optima) -> str:
    by = {}
    for rec in records:
        if rec.get("status") == "ok":
            by[(_instance_id(rec), rec["params"]["method"])] = rec["result"]
    rows = []
    for inst in sorted(optima):
        milp = by.get((inst, "milp"), {})
        lp = by.get((inst, "lp"), {})
        sb = by.get((inst, "scheduling-bound"), {})
        opt = optima[inst]
        rows.append(
            [
                *[str(v) for v in inst],
                milp.get("n_clusters"),
                opt,
                milp.get("solve_time_s"),
                milp.get("nodes"),
                relative_gap_pct(lp["bound"], opt) if lp.get("bound") is not None else "n/a",
                relative_gap_pct(sb["bound"], opt) if sb.get("bound") is not None else "n/a",
            ]
        )
    headers = ["U", "T", "seed", "C", "optimum P1", "MILP s", "nodes", "LP gap %", "sched. gap %"]
    return markdown_table(headers, rows)


def _figure(g, order, budget, out_dir, quick) -> list[Path]:
    shown = [m for m in order if g.get(m)]
    fig, ax = subplots(figsize=(7.5, 0.45 * max(len(shown), 3) + 1.4))
    rng = np.random.default_rng(0)
    for row, name in enumerate(shown):
        m = METHODS[name]
        vals = np.array([x["gap_pct"] for x in g[name]])
        jitter = rng.uniform(-0.18, 0.18, size=vals.size)
        ax.scatter(vals, row + jitter, s=12, color=m.color, alpha=0.55, lw=0)
        st = summary(vals)
        ci = 0.0 if math.isnan(st["ci95"]) else st["ci95"]
        ax.errorbar(st["mean"], row, xerr=ci, fmt="D", color="black", ms=5, capsize=3, lw=1.2)
    ax.axvline(0.0, color="black", lw=0.8)
    lo, hi = ax.get_xlim()
    ax.set_xlim(lo * 1.3 if lo < 0 else lo, hi * 1.3 if hi > 0 else hi)  # room for the points
    from matplotlib.ticker import FuncFormatter, SymmetricalLogLocator

    ax.set_xscale("symlog", linthresh=1.0)
    ax.xaxis.set_major_locator(SymmetricalLogLocator(base=10, linthresh=1.0))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    ax.set_yticks(range(len(shown)), [_label(m, budget) for m in shown])
    ax.invert_yaxis()
    ax.set_xlabel("gap to the proven optimum of P1, %  (symlog; bounds < 0 < policies)")
    ax.set_title(
        f"Gap to the optimum, '{budget.preset}' instances\n(points: instances x seeds;"
        " ◆ mean ± 95% CI)",
        fontsize=10,
    )
    ax.grid(axis="x", alpha=0.3, which="both")
    fig.tight_layout(rect=(0, 0.06 if quick else 0, 1, 1))
    if quick:
        mark_quick(fig, quick_note(budget))
    return save_figure(fig, out_dir, "optimality-gap")


STUDIES = {"optimality-gap": OptimalityGap()}
