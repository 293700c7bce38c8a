"""``table-complexity``: the paper's Table II at U = 3, each row beside the paper's number.

For each scheme (and the random walk) on the paper scenario at U = 3 (C = 12), one cell per
seed measures, with :mod:`rl.complexity`: the wall time of one greedy episode of T = 60
frames at batch 1 (median of ``repeats`` runs, on this machine's CPU; the paper's ran on one
V100), the multiply-adds of one decision of the whole swarm (Q-network matrix products,
counted by torch's FLOP counter) and the signalling messages per frame (SPEC). The paper's
"computations" are printed beside our multiply-adds; its definition is not given, so the
ratio, not the digits, is what compares. Times are mean ± 95% CI over the seeds' cells.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .base import Budget, Study, StudyReport, quick_note
from .cells import Cell
from .methods import METHODS, check_methods
from .outputs import failures_note, fmt, mark_quick, markdown_table, save_figure, subplots
from .stats import summary
from .tasks import instance_spec

__all__ = ["ComplexityBudget", "TableComplexity", "STUDIES", "PAPER_TABLE_II"]

#: The paper's Table II at U = 3: (time per episode ms on a V100, computations, signalling).
PAPER_TABLE_II = {
    "c-rl": (5.85, 7.74e5, 3),
    "co-marl": (5.10, 7.32e4, 12),
    "pco-marl": (4.53, 7.26e4, 9),
    "d-marl": (4.47, 7.26e4, 6),
    "random-walk": (0.6, 0.0, 3),
}


@dataclass(frozen=True)
class ComplexityBudget(Budget):
    """Budget of ``table-complexity``."""

    preset: str = "paper"
    uavs: int = 3
    seeds: int = 3
    repeats: int = 20
    methods: tuple[str, ...] = tuple(PAPER_TABLE_II)

    QUICK = {"seeds": 1, "repeats": 3}

    def validate(self) -> None:
        super().validate()
        check_methods(self.methods, allowed=tuple(PAPER_TABLE_II))

    def describe(self) -> str:
        return f"seeds {self.seeds}, timing repeats {self.repeats}"


class TableComplexity(Study):
    name = "table-complexity"
    help = "time per episode, computations and signalling at U = 3 beside the paper's Table II"
    budget_class = ComplexityBudget

    def cells(self, b: ComplexityBudget) -> list[Cell]:
        out = []
        for name in b.methods:
            for s in range(b.seeds):
                out.append(
                    Cell.make(
                        self.name, f"{name}/s{s}", "complexity", method=name, seed=s,
                        instance=instance_spec(b.preset, seed=s, uavs=b.uavs),
                        tags={"uavs": b.uavs, "instance_seed": s}, repeats=b.repeats,
                    )
                )  # fmt: skip
        return out

    def report(self, records, b: ComplexityBudget, out_dir: Path, quick: bool) -> StudyReport:
        by = defaultdict(list)
        for rec in records:
            if rec.get("status") == "ok":
                by[rec["params"]["method"]].append(rec["result"])
        rows, measured = [], {}
        for name in b.methods:
            paper_ms, paper_ops, paper_sig = PAPER_TABLE_II[name]
            res = by.get(name, [])
            t = summary(1e3 * r["episode_time_s"] for r in res)
            macs = res[0]["macs_per_decision"] if res else None
            sig = res[0]["signalling"] if res else None
            measured[name] = (t["mean"], macs)
            t_text = "n/a" if t["n"] == 0 else fmt(t["mean"])
            if t["n"] > 1 and math.isfinite(t["ci95"]):
                t_text += f" ± {t['ci95']:.2g}"
            rows.append(
                [METHODS[name].label, t_text, fmt(paper_ms), _sci(macs), _sci(paper_ops),
                 fmt(sig), str(paper_sig)]
            )  # fmt: skip
        headers = [
            "scheme",
            "time / episode, ms (here, CPU)",
            "paper, ms (V100)",
            "multiply-adds / decision (here)",
            "computations (paper)",
            "signalling (here)",
            "signalling (paper)",
        ]
        table = markdown_table(headers, rows)
        checks = [
            f"{METHODS[n].label}: signalling {r[0]['signalling']} != paper's {PAPER_TABLE_II[n][2]}"
            for n, r in by.items()
            if r and r[0]["signalling"] != PAPER_TABLE_II[n][2] and b.uavs == 3
        ]
        files = _figure(measured, b, out_dir, quick)
        md = [
            f"## Table II at U = {b.uavs}, beside the paper",
            "",
            f"Preset `{b.preset}`, U = {b.uavs}; time per episode: median of {b.repeats} greedy"
            f" episodes at batch 1 per cell, mean ± 95% CI over {b.seeds} cell(s). Multiply-adds:"
            " the Q-network matrix products of one decision of all UAVs (rl.complexity).",
            "",
            table,
            "",
            "![complexity](table-complexity.png)",
            "",
            failures_note(records),
        ]
        return StudyReport("\n".join(md), table, files, checks)


def _sci(x) -> str:
    return "n/a" if x is None else "0" if x == 0 else f"{float(x):.3g}"


def _figure(measured, b, out_dir, quick) -> list[Path]:
    names = [n for n in b.methods if n in measured]
    fig, axes = subplots(1, 2, figsize=(10, 3.8))
    x = np.arange(len(names))
    for ax, idx, title, paper_label in (
        (axes[0], 0, "time per episode (ms)", "paper (V100)"),
        (axes[1], 1, "computations per decision", "paper"),
    ):
        here = [measured[n][idx] if measured[n][idx] is not None else np.nan for n in names]
        paper = [PAPER_TABLE_II[n][idx] for n in names]
        ax.bar(x - 0.2, here, 0.4, label="here (CPU)" if idx == 0 else "here (multiply-adds)")
        ax.bar(x + 0.2, paper, 0.4, label=paper_label, color="0.6")
        ax.set_xticks(x, [METHODS[n].label for n in names])
        ax.set_yscale("symlog" if idx == 1 else "linear")
        ax.set_title(title)
        ax.legend(fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout(rect=(0, 0.07 if quick else 0, 1, 1))
    if quick:
        mark_quick(fig, quick_note(b))
    return save_figure(fig, out_dir, "table-complexity")


STUDIES = {"table-complexity": TableComplexity()}
