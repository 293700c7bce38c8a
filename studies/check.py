"""Check a finished study folder: its outputs exist and its values are sane.

``python -m studies.check OUT [OUT ...]`` prints one line per problem and exits 1 if there is
any, else prints ``ok`` lines and exits 0. Checked: ``study.json``, ``cells.csv``,
``cells.json``, ``results.md`` and at least one figure in PNG and PDF; every cell of the study
has a record and none failed; and, for ``optimality-gap``, that every lower bound <= the
proven optimum <= every policy's objective on each instance. CI runs it after a quick study.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

__all__ = ["check_outputs", "main"]


def check_outputs(out_dir: str | Path) -> list[str]:
    """Problems found in the study folder ``out_dir`` (empty when all is well)."""
    out = Path(out_dir)
    problems = []
    try:
        meta = json.loads((out / "study.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        return [f"{out}/study.json: {exc}"]
    for name in ("cells.csv", "cells.json", "results.md"):
        if not (out / name).is_file() or (out / name).stat().st_size == 0:
            problems.append(f"{out}/{name}: missing or empty")
    pngs = sorted(out.glob("*.png"))
    if not pngs:
        problems.append(f"{out}: no figure (*.png)")
    for png in pngs:
        if png.read_bytes()[:8] != b"\x89PNG\r\n\x1a\n":
            problems.append(f"{png}: not a PNG file")
        pdf = png.with_suffix(".pdf")
        if not pdf.is_file() or pdf.read_bytes()[:5] != b"%PDF-":
            problems.append(f"{pdf}: missing or not a PDF file")
    if problems:
        return problems
    records = json.loads((out / "cells.json").read_text())["cells"]
    keys = {r["key"] for r in records}
    missing = [k for k in meta.get("cells", []) if k not in keys]
    if missing:
        problems.append(f"{out}: {len(missing)} cell(s) without a record, e.g. {missing[0]}")
    failed = [r["key"] for r in records if r.get("status") == "failed"]
    if failed:
        problems.append(f"{out}: {len(failed)} cell(s) failed, e.g. {failed[0]}")
    with (out / "cells.csv").open() as fh:
        n_rows = sum(1 for _ in csv.DictReader(fh))
    if n_rows != len(records):
        problems.append(f"{out}/cells.csv: {n_rows} rows for {len(records)} records")
    if meta.get("study") == "optimality-gap":
        from .optimality_gap import instance_optima, sanity_checks

        optima, no_opt = instance_optima(records)
        if not optima:
            problems.append(f"{out}: no instance has a proven optimum")
        problems += [f"{out}: no proven optimum for {k}" for k in no_opt]
        problems += [f"{out}: {p}" for p in sanity_checks(records, optima)]
    return problems


def main(argv=None) -> int:
    """Check each folder in ``argv``; 0 if every check holds, else 1."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        print("usage: python -m studies.check OUT [OUT ...]", file=sys.stderr)
        return 2
    status = 0
    for out in argv:
        problems = check_outputs(out)
        for p in problems:
            print(f"check: {p}", file=sys.stderr)
        if problems:
            status = 1
        else:
            print(f"ok: {out}")
    return status


if __name__ == "__main__":
    sys.exit(main())
