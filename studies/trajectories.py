"""``trajectories``: where each UAV flies and whom it serves, learned schemes beside the optimum.

On one small instance (default: ``small`` preset, U = 2, T = 12, instance seed 0) the optimum
plan of the MILP, the greedy episode of each learned scheme (trained for ``episodes``
episodes, seed 0) and of the greedy planner are drawn side by side. Top row: the grid with the
no-fly cells hatched, the devices coloured by cluster, each cluster's centroid labelled, the BS
(triangle) and each UAV's path (start square, end star, arrows in the direction of flight).
Bottom row: a timeline, frame by frame, of the cluster each UAV serves (same colours).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aoi_opt.errors import AoiOptError

from .base import QUICK_DQN, LearnerBudget, Study, StudyReport, quick_note
from .cells import Cell
from .methods import METHODS, check_methods, method
from .outputs import failures_note, mark_quick, markdown_table, save_figure, subplots
from .stats import relative_gap_pct
from .tasks import build_instance, instance_spec

__all__ = ["TrajectoryBudget", "Trajectories", "STUDIES", "plan_cells"]

_ALLOWED = (
    "milp",
    "c-rl",
    "co-marl",
    "pco-marl",
    "d-marl",
    "greedy",
    "graph",
    "mpc",
    "round-robin",
)
_UAV_STYLE = [("black", "-"), ("dimgray", "--"), ("navy", "-."), ("darkred", ":")]


@dataclass(frozen=True)
class TrajectoryBudget(LearnerBudget):
    """Budget of ``trajectories`` (default: the paper's 100 000 training episodes)."""

    preset: str = "small"
    uavs: int = 2
    horizon: int = 12
    instance_seed: int = 0
    seeds: int = 1
    milp_time_limit: float = 3600.0
    methods: tuple[str, ...] = ("milp", "co-marl", "pco-marl", "d-marl", "greedy")

    QUICK = {"episodes": 5000, "dqn": QUICK_DQN}

    def validate(self) -> None:
        super().validate()
        check_methods(self.methods, allowed=_ALLOWED)
        if "milp" not in self.methods:
            raise AoiOptError("budget methods: must include 'milp' (the optimum drawn beside)")


class Trajectories(Study):
    name = "trajectories"
    help = "UAV paths and service timelines of learned schemes beside the MILP optimum"
    budget_class = TrajectoryBudget

    def _spec(self, b: TrajectoryBudget) -> dict:
        return instance_spec(b.preset, seed=b.instance_seed, uavs=b.uavs, horizon=b.horizon)

    def cells(self, b: TrajectoryBudget) -> list[Cell]:
        spec = self._spec(b)
        tags = {"preset": b.preset, "uavs": b.uavs, "horizon": b.horizon}
        tags["instance_seed"] = b.instance_seed
        out = []
        for name in b.methods:
            m = method(name)
            common = {"method": name, "instance": spec, "tags": tags, "return_plan": True}
            if m.kind == "exact":
                out.append(
                    Cell.make(self.name, "milp", "milp", time_limit=b.milp_time_limit, **common)
                )
            elif m.kind == "learner":
                for s in range(b.seeds):
                    key = f"{name}/s{s}"
                    out.append(
                        Cell.make(
                            self.name, key, "learner", seed=s, episodes=1,
                            **b.learner_params(spec, name, key), **common,
                        )
                    )  # fmt: skip
            else:
                out.append(Cell.make(self.name, name, "policy", seed=0, episodes=1, **common))
        return out

    def report(self, records, b: TrajectoryBudget, out_dir: Path, quick: bool) -> StudyReport:
        inst = build_instance(self._spec(b))
        plans = plan_cells(records)
        opt = next((p["objective"] for n, _s, p in plans if n == "milp"), None)
        rows = []
        for name, seed, p in plans:
            gap = relative_gap_pct(p["objective"], opt) if opt is not None else None
            rows.append(
                [METHODS[name].label, "" if seed is None else str(seed), p["objective"],
                 p["average_aoi"], "n/a" if gap is None else gap]
            )  # fmt: skip
        table = markdown_table(["method", "seed", "P1", "average AoI", "gap %"], rows)
        drawn = []
        for name in b.methods:  # one column per method: the first seed that finished
            hit = next(((n, s, p) for n, s, p in plans if n == name), None)
            if hit is not None:
                drawn.append(hit)
        files = _figure(inst, drawn, opt, b, out_dir, quick) if drawn else []
        s = inst.scenario
        md = [
            "## UAV trajectories and service timelines",
            "",
            f"Instance: `{b.preset}` preset, {s.grid_x} x {s.grid_y} cells, U = {s.uavs},"
            f" T = {s.horizon}, C = {s.n_clusters} clusters, instance seed {b.instance_seed},"
            f" digest {inst.digest}. Learners trained for {b.episodes} episodes.",
            "",
            table,
            "",
            "![trajectories](trajectories.png)",
            "",
            failures_note(records),
        ]
        return StudyReport("\n".join(md), table, files, [])


def plan_cells(records) -> list[tuple[str, int | None, dict]]:
    """``(method, seed, plan dict)`` of every finished record that carries a plan."""
    out = []
    for rec in records:
        plan = (rec.get("result") or {}).get("plan") if rec.get("status") == "ok" else None
        if plan:
            name = rec["params"]["method"]
            seed = rec["params"].get("seed") if METHODS[name].kind == "learner" else None
            out.append((name, seed, plan))
    return out


def _cluster_colors(n: int):
    import matplotlib

    cmap = matplotlib.colormaps.get_cmap("tab10" if n <= 10 else "tab20" if n <= 20 else "hsv")
    return [cmap(k % cmap.N) if n <= 20 else cmap(k / n) for k in range(n)]


def _path(inst, moves: np.ndarray) -> np.ndarray:
    """Cells (T + 1, U) visited: the start, then the cell after each frame's move."""
    grid = inst.grid
    cells = np.empty((moves.shape[0] + 1, moves.shape[1]), dtype=np.int64)
    cells[0] = inst.start_flat
    for t in range(moves.shape[0]):
        cells[t + 1] = grid.next_cell[cells[t], moves[t]]
    return cells


def _draw_map(ax, inst, plan, colors) -> None:
    import matplotlib.patches as mpatches

    grid = inst.grid
    L = grid.cell_side
    xs = np.unique(grid.centres[:, 0])
    ys = np.unique(grid.centres[:, 1])
    for x in np.append(xs - L / 2, xs[-1] + L / 2):
        ax.axvline(x, color="lightgray", lw=0.6, zorder=0)
    for y in np.append(ys - L / 2, ys[-1] + L / 2):
        ax.axhline(y, color="lightgray", lw=0.6, zorder=0)
    for c in np.flatnonzero(~grid.allowed):
        cx, cy = grid.centres[c]
        ax.add_patch(
            mpatches.Rectangle(
                (cx - L / 2, cy - L / 2), L, L, facecolor="0.85", edgecolor="0.4", hatch="xx",
                zorder=1, label="no-fly",
            )
        )  # fmt: skip
    dev, lab = inst.devices, inst.cluster_of_device
    ax.scatter(dev[:, 0], dev[:, 1], s=6, c=[colors[k] for k in lab], alpha=0.7, zorder=2, lw=0)
    for k in range(inst.scenario.n_clusters):
        cx, cy = dev[lab == k].mean(axis=0)
        ax.text(cx, cy, f"k{k}", ha="center", va="center", fontsize=8, weight="bold", zorder=10,
                color=colors[k], bbox={"facecolor": "white", "alpha": 0.85, "pad": 1.0, "lw": 0})  # fmt: skip
    ax.plot([0], [0], marker="^", ms=9, color="black", ls="none", zorder=6)
    cells = _path(inst, np.asarray(plan["moves"]))
    U = cells.shape[1]
    for u in range(U):
        color, ls = _UAV_STYLE[u % len(_UAV_STYLE)]
        off = (u - (U - 1) / 2) * 0.12 * L
        pts = grid.centres[cells[:, u]] + off
        ax.plot(pts[:, 0], pts[:, 1], color=color, ls=ls, lw=1.4, zorder=7, label=f"UAV {u + 1}")
        for a, b2 in zip(pts[:-1], pts[1:], strict=True):
            if np.any(a != b2):
                ax.annotate("", xy=b2, xytext=a, zorder=8,
                            arrowprops={"arrowstyle": "->", "color": color, "lw": 1.2})  # fmt: skip
        ax.plot(*pts[0], marker="s", ms=7, color=color, zorder=9)
        ax.plot(*pts[-1], marker="*", ms=11, color=color, zorder=9)
    ax.set_aspect("equal")
    ax.set_xlim(xs[0] - L / 2, xs[-1] + L / 2)
    ax.set_ylim(ys[0] - L / 2, ys[-1] + L / 2)
    ax.set_xticks([])
    ax.set_yticks([])


def _draw_timeline(ax, plan, colors) -> None:
    import matplotlib.patches as mpatches

    clusters = np.asarray(plan["clusters"])
    T, U = clusters.shape
    for u in range(U):
        for t in range(T):
            k = int(clusters[t, u])
            ax.add_patch(mpatches.Rectangle((t + 0.5, u - 0.4), 1.0, 0.8, facecolor=colors[k],
                                            edgecolor="white", lw=1.0))  # fmt: skip
            ax.text(t + 1, u, str(k), ha="center", va="center", fontsize=7, color="white",
                    weight="bold")  # fmt: skip
    ax.set_xlim(0.5, T + 0.5)
    ax.set_ylim(U - 0.5, -0.5)
    ax.set_yticks(range(U), [f"UAV {u + 1}" for u in range(U)])
    ax.set_xticks(range(1, T + 1, max(1, T // 12)))
    ax.set_xlabel("frame t (number: cluster served)")


def _figure(inst, drawn, opt, b, out_dir, quick) -> list[Path]:
    colors = _cluster_colors(inst.scenario.n_clusters)
    n = len(drawn)
    U = inst.scenario.uavs
    fig, axes = subplots(
        2, n, figsize=(3.4 * n, 3.4 + 0.35 * U + 1.0), squeeze=False,
        gridspec_kw={"height_ratios": [3.4, 0.5 + 0.3 * U]},
    )  # fmt: skip
    for col, (name, seed, plan) in enumerate(drawn):
        title = METHODS[name].label + ("" if seed is None else f" (seed {seed})")
        sub = f"P1 {plan['objective']:.4g}"
        if opt is not None and name != "milp":
            sub += f", gap {relative_gap_pct(plan['objective'], opt):+.2f}%"
        axes[0][col].set_title(f"{title}\n{sub}", fontsize=9)
        _draw_map(axes[0][col], inst, plan, colors)
        _draw_timeline(axes[1][col], plan, colors)
    from matplotlib.lines import Line2D

    handles, labels = axes[0][0].get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=True))
    for label, marker, ms in (("BS", "^", 8), ("start", "s", 7), ("end", "*", 10)):
        uniq[label] = Line2D([], [], marker=marker, ms=ms, color="black", ls="none")
    uniq["devices (colour: cluster kN)"] = Line2D(
        [], [], marker="o", ms=4, color=colors[0], ls="none"
    )
    fig.legend(uniq.values(), uniq.keys(), loc="upper center", ncol=len(uniq), fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, 1.0))  # fmt: skip
    fig.tight_layout(rect=(0, 0.06 if quick else 0, 1, 0.93))
    if quick:
        mark_quick(fig, quick_note(b))
    return save_figure(fig, out_dir, "trajectories")


STUDIES = {"trajectories": Trajectories()}
