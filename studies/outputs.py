"""Study outputs: every cell as tidy CSV and JSON, markdown tables, figures as PNG and PDF.

``cells.csv`` has one row per cell: ``study``, ``key``, ``method``, ``status``, the cell's
setting tags (``uavs``, ``horizon``, ``rate_mbps``, ... as the study names them), ``seed``,
every scalar of the result (``objective``, ``average_aoi``, ``bound``, ...), ``wall_s``,
``error``, ``aoi_opt_version`` and ``config`` (the cell's full parameters as JSON).
``cells.json`` holds the study's metadata and the full records (plans and curves included).
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from aoi_opt import __version__
from aoi_opt.io import atomic_write_bytes, write_csv_atomic, write_json_atomic
from aoi_opt.policy import mean_ci

from .cells import canonical_json

__all__ = [
    "CSV_LEAD",
    "tidy_rows",
    "write_cells_csv",
    "write_cells_json",
    "markdown_table",
    "fmt",
    "save_figure",
    "subplots",
    "failures_note",
    "mark_quick",
]

#: The first columns of ``cells.csv``, in order.
CSV_LEAD = ("study", "key", "method", "status")
_TAIL = ("wall_s", "error", "aoi_opt_version", "config")


def tidy_rows(records: Sequence[dict]) -> list[dict[str, Any]]:
    """One flat row per record: lead columns, tags, seed, result scalars, tail columns."""
    rows = []
    for rec in records:
        params = rec.get("params", {})
        row: dict[str, Any] = {
            "study": rec.get("study"),
            "key": rec.get("key"),
            "method": params.get("method"),
            "status": rec.get("status"),
        }
        row.update(params.get("tags", {}))
        if "seed" in params:
            row["seed"] = params["seed"]
        for k, v in (rec.get("result") or {}).items():
            if v is None or isinstance(v, (bool, int, float, str)):
                row.setdefault(k, v)
        row.update(
            wall_s=rec.get("wall_s"),
            error=rec.get("error"),
            aoi_opt_version=rec.get("aoi_opt_version"),
            config=canonical_json(params),
        )
        rows.append(row)
    return rows


def write_cells_csv(records: Sequence[dict], path: str | Path) -> Path:
    """Write :func:`tidy_rows` of ``records`` to ``path`` (columns: union, in first-seen order)."""
    rows = tidy_rows(records)
    tags: list[str] = []
    results: list[str] = []
    for rec in records:
        for k in rec.get("params", {}).get("tags", {}):
            if k not in tags:
                tags.append(k)
    for row in rows:
        for k in row:
            if k not in CSV_LEAD and k not in _TAIL and k not in tags and k != "seed":
                if k not in results:
                    results.append(k)
    columns = [*CSV_LEAD, *tags, "seed", *results, *_TAIL]
    path = Path(path)
    write_csv_atomic(path, columns, rows)
    return path


def write_cells_json(records: Sequence[dict], path: str | Path, meta: dict[str, Any]) -> Path:
    """Write ``{"format": "aoi-opt/study", ..., **meta, "cells": records}`` to ``path``."""
    body = {
        "format": "aoi-opt/study",
        "version": 1,
        "aoi_opt_version": __version__,
        **meta,
        "cells": list(records),
    }
    json.dumps(body)  # fail here, not half-way through the file
    write_json_atomic(path, body)
    return Path(path)


def fmt(x: Any, digits: int = 4) -> str:
    """A number for a table: ``digits`` significant digits; missing or non-finite -> ``n/a``."""
    if x is None:
        return "n/a"
    if isinstance(x, (int,)) and not isinstance(x, bool):
        return str(x)
    if isinstance(x, float):
        if not math.isfinite(x):
            return "n/a"
        return f"{x:.{digits}g}"
    return str(x)


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub markdown table; cells are passed through :func:`fmt` unless already text."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(c if isinstance(c, str) else fmt(c) for c in row) + " |")
    return "\n".join(lines)


def mark_quick(fig, note: str) -> None:
    """Stamp a figure with a visible note (e.g. the reduced budgets of a ``--quick`` run)."""
    fig.text(
        0.5,
        0.005,
        note,
        ha="center",
        va="bottom",
        fontsize=8,
        color="darkred",
        bbox={"facecolor": "mistyrose", "edgecolor": "darkred", "boxstyle": "round,pad=0.2"},
    )


def subplots(nrows: int = 1, ncols: int = 1, figsize=None, **kwargs):
    """A new figure and its axes, ``(fig, axes)`` as ``pyplot.subplots`` gives them.

    Built with matplotlib's Figure API, so it needs no pyplot state and leaves the caller's
    backend alone; ``kwargs`` go to :meth:`matplotlib.figure.Figure.subplots`.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def plot_mean_curve(ax, curves: Sequence[dict], metric: str, floor: float | None = None,
                    **line_kwargs):  # fmt: skip
    """Draw the mean over ``curves`` of ``metric`` against ``eval_episodes``, with the 95%
    confidence band of the mean where there are two or more; return the line, or None.

    ``floor`` (optional) is the least value the metric can take (for average AoI and P1,
    :attr:`aoi_opt.scenario.Scenario.least_aoi_term`): the band is cut there, since with few
    seeds the t-interval reaches below what any policy can score.

    ``curves`` are learners' training curves (``result["curve"]`` of a learner cell: lists
    ``eval_episodes`` and ``metric``, one entry per greedy evaluation); curves of different
    lengths are cut to the shortest, so every point averages the same runs.
    """
    curves = [c for c in curves if c.get(metric)]
    if not curves:
        return None
    n = min(len(c[metric]) for c in curves)
    x = np.array(curves[0]["eval_episodes"][:n], dtype=float)
    y = np.array([c[metric][:n] for c in curves], dtype=float)
    mean = y.mean(axis=0)
    line = ax.plot(x, mean, **line_kwargs)[0]
    if len(curves) > 1:
        ci = np.array([mean_ci(y[:, i])[1] for i in range(n)])
        low = mean - ci if floor is None else np.maximum(mean - ci, floor)
        ax.fill_between(x, low, mean + ci, color=line.get_color(), alpha=0.2, lw=0)
    return line


def save_figure(fig, out_dir: str | Path, stem: str) -> list[Path]:
    """Save ``fig`` as ``stem.png`` (150 dpi) and ``stem.pdf`` in ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf"):
        buf = io.BytesIO()
        fig.savefig(buf, format=ext, dpi=150, bbox_inches="tight")
        path = out_dir / f"{stem}.{ext}"
        atomic_write_bytes(path, buf.getvalue())
        paths.append(path)
    return paths


def failures_note(records) -> str:
    """Markdown lines naming the failed cells of ``records`` (at most 30), for a report."""
    bad = [r for r in records if r.get("status") == "failed"]
    if not bad:
        return "No cell failed."
    lines = [f"{len(bad)} cell(s) failed (rerun the same command to retry them):", ""]
    for r in bad[:30]:
        lines.append(f"- `{r['key']}`: {(r.get('error') or '')[:300]}")
    if len(bad) > 30:
        lines.append(f"- ... and {len(bad) - 30} more (see cells.csv)")
    return "\n".join(lines)
