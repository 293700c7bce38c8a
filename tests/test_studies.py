"""Tests of the study runner and the studies: cells, executors, resume, failures, outputs, CLI.

The counting tasks below are module-level functions so that worker processes (spawned, with
this folder on their ``sys.path``) can import them by name.
"""

from __future__ import annotations

import csv
import json
import os
import pickle
import re
from pathlib import Path

import numpy as np
import pytest

from aoi_opt import __version__
from aoi_opt import cli as aoi_cli
from aoi_opt.errors import AoiOptError
from studies.base import STUDY_MODULES, StudyOptions, get_study, run_study
from studies.cells import Cell
from studies.check import check_outputs
from studies.optimality_gap import instance_optima
from studies.runner import LocalExecutor, make_executor, run_cell, run_cells


# ---------------------------------------------------------------------- helper tasks
def counting_task(params: dict) -> dict:
    """Append one line to ``params["log"]`` per execution; fail or stop on request."""
    with open(params["log"], "a") as fh:
        fh.write(f"{params['i']}\n")
    if params["i"] in params.get("fail", []):
        raise ValueError(f"boom at {params['i']}")
    if params["i"] == 2 and Path(params.get("stop_file", "/nonexistent")).exists():
        raise KeyboardInterrupt
    if params["i"] in params.get("die", []):
        os._exit(3)
    return {"square": params["i"] ** 2}


def _cells(log: Path, n: int, **extra) -> list[Cell]:
    return [
        Cell.make("count", f"c/{i}", "test_studies:counting_task", i=i, log=str(log), **extra)
        for i in range(n)
    ]


def _executions(log: Path) -> list[int]:
    return [int(x) for x in log.read_text().split()] if log.exists() else []


# ---------------------------------------------------------------------- cells
def test_cell_is_frozen_canonical_and_picklable():
    a = Cell.make("s", "m/x", "policy", b=[1, 2], a={"y": 1.0, "x": (3, 4)})
    b = Cell.make("s", "m/x", "policy", a={"x": [3, 4], "y": 1.0}, b=(1, 2))
    assert a == b and hash(a) == hash(b) and a.digest == b.digest
    assert pickle.loads(pickle.dumps(a)) == a
    with pytest.raises(AttributeError):
        a.key = "other"  # frozen
    p = a.params
    p["a"]["y"] = 99.0  # a copy: the cell is unchanged
    assert a.params["a"]["y"] == 1.0
    c = Cell.make("s", "m/x", "policy", a={"x": [3, 4], "y": 2.0}, b=(1, 2))
    assert c.digest != a.digest and c.filename != a.filename
    with pytest.raises(ValueError, match="cell key"):
        Cell.make("s", "bad key!", "policy")


def test_run_cell_records_config_version_and_result(tmp_path):
    log = tmp_path / "log"
    rec = run_cell(_cells(log, 3)[2])
    assert rec["status"] == "ok" and rec["result"] == {"square": 4}
    assert rec["aoi_opt_version"] == __version__
    assert rec["params"]["i"] == 2 and rec["key"] == "c/2" and rec["wall_s"] >= 0
    json.dumps(rec)  # JSON-able


# ---------------------------------------------------------------------- runner
def test_resume_skips_finished_cells(tmp_path):
    log, out = tmp_path / "log", tmp_path / "out"
    first = run_cells(
        _cells(log, 4), out, LocalExecutor(jobs=1), progress=False, log=lambda s: None
    )
    assert first.ran == 4 and first.reused == 0 and _executions(log) == [0, 1, 2, 3]
    assert len(list((out / "cells").glob("*.json"))) == 4
    # A sweep grown by two cells runs only the two new ones.
    again = run_cells(
        _cells(log, 6), out, LocalExecutor(jobs=1), progress=False, log=lambda s: None
    )
    assert again.ran == 2 and again.reused == 4
    assert _executions(log) == [0, 1, 2, 3, 4, 5]
    assert [r["result"]["square"] for r in again.records] == [0, 1, 4, 9, 16, 25]


def test_only_runs_the_matching_cells_and_returns_every_finished_record(tmp_path):
    log, out = tmp_path / "log", tmp_path / "out"
    cells = _cells(log, 5)
    first = run_cells(cells, out, LocalExecutor(jobs=1), progress=False, log=lambda s: None,
                      only=["c/1", "c/[34]"])  # fmt: skip
    assert first.ran == 3 and first.missing == 2 and _executions(log) == [1, 3, 4]
    assert [r["key"] for r in first.records] == ["c/1", "c/3", "c/4"]
    # Another selection runs its own cells and returns the earlier ones with them, in order.
    second = run_cells(cells, out, LocalExecutor(jobs=1), progress=False, log=lambda s: None,
                       only=["c/0"])  # fmt: skip
    assert second.ran == 1 and second.reused == 3 and second.missing == 1
    assert [r["key"] for r in second.records] == ["c/0", "c/1", "c/3", "c/4"]
    # A failed record outside the selection is reported, not rerun.
    failing = _cells(log, 5, fail=[2])
    third = run_cells(failing, tmp_path / "f", LocalExecutor(jobs=1), progress=False,
                      log=lambda s: None, only=["c/[0-3]"])  # fmt: skip
    assert third.failed == ["c/2"]
    fourth = run_cells(failing, tmp_path / "f", LocalExecutor(jobs=1), progress=False,
                       log=lambda s: None, only=["c/4"])  # fmt: skip
    assert fourth.ran == 1 and fourth.failed == ["c/2"] and len(fourth.records) == 5
    assert fourth.missing == 0
    with pytest.raises(AoiOptError, match=r"--only: 'd/\*' matches no cell.*'c/0'"):
        run_cells(cells, out, LocalExecutor(jobs=1), progress=False, only=["d/*"])
    assert _executions(log) == [1, 3, 4, 0, 0, 1, 2, 3, 4]


def test_stopped_sweep_resumes_where_it_stopped(tmp_path):
    log, out, stop = tmp_path / "log", tmp_path / "out", tmp_path / "stop"
    cells = _cells(log, 5, stop_file=str(stop))
    stop.touch()  # cell 2 is "Ctrl-C'd" while this file exists
    with pytest.raises(KeyboardInterrupt):
        run_cells(cells, out, LocalExecutor(jobs=1), progress=False, log=lambda s: None)
    assert len(list((out / "cells").glob("*.json"))) == 2  # cells 0 and 1 were kept
    stop.unlink()
    resumed = run_cells(cells, out, LocalExecutor(jobs=1), progress=False, log=lambda s: None)
    assert resumed.reused == 2 and resumed.ran == 3
    assert _executions(log) == [0, 1, 2, 2, 3, 4]  # 0 and 1 ran once; 2 was stopped, then ran
    assert all(r["status"] == "ok" for r in resumed.records)


def test_failing_cell_is_recorded_and_the_others_finish(tmp_path):
    log, out = tmp_path / "log", tmp_path / "out"
    cells = _cells(log, 4, fail=[1])
    summary = run_cells(cells, out, LocalExecutor(jobs=2), progress=False, log=lambda s: None)
    status = {r["key"]: r["status"] for r in summary.records}
    assert status == {"c/0": "ok", "c/1": "failed", "c/2": "ok", "c/3": "ok"}
    assert summary.failed == ["c/1"]
    bad = json.loads((out / "cells" / cells[1].filename).read_text())
    assert bad["error"] == "ValueError: boom at 1"
    assert "Traceback" in bad["traceback"] and "boom at 1" in bad["traceback"]
    assert bad["result"] is None and bad["aoi_opt_version"] == __version__
    # Rerun: only the failed cell runs again (and fails again); kept when asked to.
    n = len(_executions(log))
    again = run_cells(cells, out, LocalExecutor(jobs=1), progress=False, log=lambda s: None)
    assert again.ran == 1 and len(_executions(log)) == n + 1
    kept = run_cells(cells, out, LocalExecutor(jobs=1), progress=False, retry_failed=False,
                     log=lambda s: None)  # fmt: skip
    assert kept.ran == 0 and kept.failed == ["c/1"]


def test_a_dying_worker_costs_only_its_own_cell(tmp_path):
    log, out = tmp_path / "log", tmp_path / "out"
    summary = run_cells(_cells(log, 3, die=[1]), out, LocalExecutor(jobs=2), progress=False,
                        log=lambda s: None)  # fmt: skip
    status = {r["key"]: r["status"] for r in summary.records}
    assert status == {"c/0": "ok", "c/1": "failed", "c/2": "ok"}
    died = next(r for r in summary.records if r["key"] == "c/1")
    assert "WorkerDied" in died["error"] and "status 3" in died["error"]


def test_executor_errors_are_one_clear_line(monkeypatch):
    with pytest.raises(AoiOptError, match="allowed: local, ray"):
        make_executor("slurm")
    with pytest.raises(AoiOptError, match="--address needs --executor ray"):
        make_executor("local", address="auto")
    monkeypatch.setitem(__import__("sys").modules, "ray", None)  # as if not installed
    with pytest.raises(AoiOptError, match=r"pip install 'aoi-opt\[ray\]'"):
        make_executor("ray")


# ---------------------------------------------------------------------- studies
def test_every_study_builds_unique_cells_at_both_budgets():
    for name in STUDY_MODULES:
        study = get_study(name)
        for quick in (True, False):
            cells = study.cells(study.budget(StudyOptions(quick=quick)))
            keys = [c.key for c in cells]
            assert cells and len(set(keys)) == len(keys), name
            assert all(c.study == name for c in cells)
    gap = get_study("optimality-gap")
    cells = gap.cells(gap.budget(StudyOptions(quick=True)))
    # quick: 3 U x 1 T x 2 instances; C-RL fits the small preset's 4 clusters up to U = 3,
    # and --quick trains it at U = 1, 2 only
    assert sum(c.params["method"] == "milp" for c in cells) == 6
    crl = [c for c in cells if c.params["method"] == "c-rl"]
    assert len(crl) == 2 * 2 * 2 and {c.params["tags"]["uavs"] for c in crl} == {1, 2}
    full = gap.cells(gap.budget(StudyOptions()))
    assert {c.params["tags"]["uavs"] for c in full if c.params["method"] == "c-rl"} == {1, 2, 3}
    assert sum(c.params["method"] == "greedy" for c in cells) == 6  # deterministic: no seeds
    uavs = get_study("fig-uavs")
    crl = [c for c in uavs.cells(uavs.budget(StudyOptions())) if c.params["method"] == "c-rl"]
    assert {c.params["tags"]["uavs"] for c in crl} == {1, 2, 3}  # (5C)^U fits only to U = 3


def test_gap_labels_name_the_uavs_crl_ran_at():
    from studies.optimality_gap import _label

    gap = get_study("optimality-gap")
    assert _label("c-rl", gap.budget(StudyOptions(quick=True))) == "C-RL (U = 1, 2)"
    assert _label("c-rl", gap.budget(StudyOptions())) == "C-RL"
    assert _label("co-marl", gap.budget(StudyOptions(quick=True))) == "Co-MARL"


def test_budget_overrides_are_checked():
    study = get_study("optimality-gap")
    b = study.budget(StudyOptions(quick=True, seeds=3, episodes=7, budget=(("uavs", [2]),)))
    assert (b.seeds, b.episodes, b.uavs, b.horizons) == (3, 7, (2,), (8,))
    with pytest.raises(AoiOptError, match="unknown budget field"):
        study.budget(StudyOptions(budget=(("nope", 1),)))
    with pytest.raises(AoiOptError, match="unknown method"):
        study.budget(StudyOptions(budget=(("methods", ["magic"]),)))


_TINY_GAP = StudyOptions(
    quick=True,
    episodes=40,
    seeds=2,
    budget=(
        ("preset", "tiny"),
        ("uavs", [1]),
        ("horizons", [4]),
        ("instance_seeds", [0, 1]),
        ("eval_episodes", 8),
        ("methods", ["pco-marl", "greedy", "round-robin", "random-walk", "lp", "scheduling-bound"]),
    ),
)


def test_tiny_optimality_gap_end_to_end(tmp_path, capsys, study_cli):
    out = tmp_path / "gap"
    outcome = run_study(
        "optimality-gap", _TINY_GAP, out, jobs=2, progress=False, log=lambda s: None
    )
    n = len(outcome.summary.records)
    assert n == 2 * (1 + 2 + 1 + 1 + 2 + 1 + 1) and not outcome.summary.failed
    assert len(list((out / "cells").glob("*.json"))) == n
    for stem in ("optimality-gap",):
        assert (out / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / f"{stem}.pdf").read_bytes()[:5] == b"%PDF-"
    rows = list(csv.DictReader((out / "cells.csv").open()))
    assert len(rows) == n and all(r["aoi_opt_version"] == __version__ for r in rows)
    assert all(json.loads(r["config"])["instance"]["preset"] == "tiny" for r in rows)
    body = json.loads((out / "cells.json").read_text())
    assert body["aoi_opt_version"] == __version__ and len(body["cells"]) == n
    md = (out / "results.md").read_text()
    assert "QUICK RUN" in md and "| method | n | mean gap %" in md and "Scheduling bound" in md
    # Sane values: bound <= optimum <= every policy, on every instance.
    optima, missing = instance_optima(outcome.summary.records)
    assert len(optima) == 2 and not missing and not outcome.report.checks
    for rec in outcome.summary.records:
        res, m = rec["result"], rec["params"]["method"]
        opt = optima[(1, 4, rec["params"]["tags"]["instance_seed"])]
        if m in ("lp", "scheduling-bound"):
            assert res["bound"] <= opt + 1e-9
        elif m != "milp":
            assert res["objective"] >= opt - 1e-9
    assert check_outputs(out) == []
    # The CLI reports on the finished cells without running any.
    argv = ["optimality-gap", "--report-only", "--out", str(out), "--quick", "--episodes", "40",
            "--seeds", "2"] + [f"--budget={k}={json.dumps(v)}" for k, v in _TINY_GAP.budget]  # fmt: skip
    assert study_cli(argv) == 0
    printed = capsys.readouterr().out
    assert "QUICK RUN" in printed and "| Greedy | 2 |" in printed and "0 run" in printed
    assert "no record yet" not in printed
    # A cell without its record is named as left out, not passed over in silence.
    greedy = next(r for r in outcome.summary.records if r["params"]["method"] == "greedy")
    shelved = tmp_path / "shelved.json"
    cells = sorted((out / "cells").glob("*.json"))
    cell_file = next(f for f in cells if json.loads(f.read_text())["key"] == greedy["key"])
    cell_file.rename(shelved)
    assert study_cli(argv) == 0
    n = len(outcome.summary.records)
    assert f"1 of the study's {n} cells have no record yet" in capsys.readouterr().out
    shelved.rename(cell_file)
    assert study_cli(argv) == 0 and "no record yet" not in capsys.readouterr().out
    (out / "optimality-gap.pdf").unlink()
    assert any("optimality-gap.pdf" in p for p in check_outputs(out))
    # Nothing to report on: one line naming the option, status 2, no outputs written.
    empty = tmp_path / "empty"
    assert study_cli([*argv[:2], "--out", str(empty), *argv[4:]]) == 2
    err = capsys.readouterr().err
    assert "--report-only: no finished cell" in err and len(err.strip().splitlines()) == 1
    assert not (empty / "results.md").exists() and not (empty / "study.json").exists()


@pytest.mark.parametrize(
    "name, budget",
    [
        ("fig-uavs", (("preset", "tiny"), ("uavs", [1, 2]),
                      ("methods", ["round-robin", "random-walk", "greedy", "scheduling-bound"]))),
        ("fig-rate", (("preset", "tiny"), ("uavs", 1), ("rates_mbps", [25, 35]),
                      ("methods", ["random-walk", "greedy", "scheduling-bound"]))),
        ("trajectories", (("preset", "tiny"), ("uavs", 1), ("horizon", 4),
                          ("methods", ["milp", "greedy", "round-robin"]))),
        ("table-complexity", (("preset", "tiny"), ("uavs", 1), ("repeats", 1),
                              ("methods", ["pco-marl", "random-walk"]))),
    ],
)  # fmt: skip
def test_every_study_writes_its_outputs(tmp_path, name, budget):
    options = StudyOptions(quick=True, seeds=2, budget=(*budget, ("eval_episodes", 4))
                           if name in ("fig-uavs", "fig-rate") else budget)  # fmt: skip
    outcome = run_study(name, options, tmp_path, jobs=1, progress=False, log=lambda s: None)
    assert not outcome.summary.failed, outcome.summary.failed
    pngs = list(tmp_path.glob("*.png"))
    assert pngs and all(p.with_suffix(".pdf").exists() for p in pngs)
    assert (tmp_path / "cells.csv").exists() and (tmp_path / "results.md").exists()
    assert outcome.report.table.startswith("| ")


def test_sweep_report_tables_the_mean_aoi_and_p1_of_each_point(tmp_path):
    budget = (("preset", "tiny"), ("uavs", 1), ("rates_mbps", [25]), ("duplex", ["full"]),
              ("methods", ["random-walk", "greedy"]), ("eval_episodes", 3))  # fmt: skip
    outcome = run_study("fig-rate", StudyOptions(quick=True, seeds=2, budget=budget), tmp_path,
                        jobs=1, progress=False, log=lambda s: None)  # fmt: skip
    rows = [r for r in csv.DictReader((tmp_path / "cells.csv").open()) if r["method"] == "greedy"]
    assert len(rows) == 2
    md = outcome.report.markdown
    aoi_part, p1_part = md.split("P1 objective (average AoI + power term)")
    for part, field in ((aoi_part, "average_aoi"), (p1_part, "objective")):
        mean = np.mean([float(r[field]) for r in rows])
        line = next(x for x in part.splitlines() if x.startswith("| full | 25 |"))
        greedy_cell = line.strip("|").split("|")[3].split("±")[0]
        assert float(greedy_cell) == pytest.approx(mean, rel=1e-3), field
    assert outcome.report.table in md  # the CLI prints the AoI table


def test_tiny_study_on_local_ray(tmp_path):
    pytest.importorskip("ray")
    options = StudyOptions(
        quick=True,
        seeds=1,
        budget=(("preset", "tiny"), ("uavs", [1]), ("horizons", [4]), ("instance_seeds", [0]),
                ("methods", ["round-robin", "random-walk", "scheduling-bound"]), ("eval_episodes", 4)),
    )  # fmt: skip
    outcome = run_study("optimality-gap", options, tmp_path, executor="ray", jobs=1,
                        progress=False, log=lambda s: None)  # fmt: skip
    recs = outcome.summary.records
    assert len(recs) == 4 and all(r["status"] == "ok" for r in recs)
    assert not outcome.report.checks
    assert len({r["pid"] for r in recs}) >= 1 and (tmp_path / "optimality-gap.png").exists()


# ---------------------------------------------------------------------- CLI
@pytest.fixture
def study_cli(monkeypatch):
    """``aoi-opt study ...`` through the real CLI (entry point, or added for this test)."""
    from studies.__main__ import main

    monkeypatch.setattr(aoi_cli, "BUILTIN_COMMANDS", aoi_cli.BUILTIN_COMMANDS)  # undo at teardown
    return main


def test_cli_unknown_study_is_one_line_error(capsys, study_cli):
    status = study_cli(["no-such-study"])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and err.startswith("aoi-opt: error: unknown study 'no-such-study'")
    assert "optimality-gap" in err and "Traceback" not in err


def test_sweep_draws_the_certified_band_on_p1(tmp_path):
    budget = (("preset", "tiny"), ("uavs", [1, 2]), ("methods", ["greedy", "certified"]),
              ("eval_episodes", 2))  # fmt: skip
    outcome = run_study("fig-uavs", StudyOptions(quick=True, seeds=1, budget=budget), tmp_path,
                        jobs=1, progress=False, log=lambda s: None)  # fmt: skip
    assert not outcome.summary.failed, outcome.summary.failed
    rows = {r["method"]: r for r in csv.DictReader((tmp_path / "cells.csv").open())}
    band = [
        r for r in csv.DictReader((tmp_path / "cells.csv").open()) if r["method"] == "certified"
    ]
    assert len(band) == 2 and rows
    for r in band:  # the band brackets the optimum: bound <= plan, and greedy is above it
        assert float(r["bound"]) <= float(r["objective"]) + 1e-9
    _, p1_part = outcome.report.markdown.split("P1 objective (average AoI + power term)")
    line = next(x for x in p1_part.splitlines() if x.startswith("| 1 |"))
    cell = line.strip("|").split("|")[2].strip()
    low, high = (float(v) for v in cell.strip("[]").split(","))
    assert low <= high
    assert (tmp_path / "fig-uavs-p1.png").exists()
    assert not (tmp_path / "fig-uavs-curves.png").exists()  # no learner, so no curves


def test_the_certified_band_tops_at_the_best_plan_known_for_its_instance():
    from studies.sweeps import _collect

    def rec(method, seed, **result):
        params = {"method": method, "instance": {"preset": "tiny", "seed": seed},
                  "tags": {"uavs": 2, "instance_seed": seed}}  # fmt: skip
        return {"status": "ok", "params": params, "result": result}

    records = [
        rec("certified", 0, objective=5.0, bound=4.0),
        rec("certified", 1, objective=5.0, bound=4.0),
        rec("mpc", 0, objective=4.5, average_aoi=3.0),  # a policy below certify's plan
        rec("random-walk", 1, objective=6.0, average_aoi=2.0),  # above it: no change
        rec("scheduling-bound", 0, objective=3.9, bound=3.9),  # a bound is no plan
        {**rec("co-marl", 1, objective=4.7), "status": "failed"},  # a failed cell: no plan
    ]
    points = _collect(records, "uavs")
    assert points["values"][((2,), "certified", "objective")] == [4.5, 5.0]
    assert points["values"][((2,), "certified", "bound")] == [4.0, 4.0]


def test_sweep_records_learner_evaluations_and_reports_convergence(tmp_path):
    # eval_every puts greedy evaluations into each learner cell's key and record, and the
    # report compares each learner's last two of them.
    budget = (("preset", "tiny"), ("uavs", [2]), ("methods", ["pco-marl", "random-walk"]),
              ("episodes", 64), ("envs", 16), ("eval_every", 32), ("eval_episodes", 2))  # fmt: skip
    options = StudyOptions(quick=True, seeds=1, budget=budget)
    plain = get_study("fig-uavs").cells(
        get_study("fig-uavs").budget_class.resolve(StudyOptions(quick=True, seeds=1))
    )
    assert all("eval_every" not in c.params.get("train", {}) for c in plain)
    outcome = run_study("fig-uavs", options, tmp_path, jobs=1, progress=False,
                        log=lambda s: None)  # fmt: skip
    assert not outcome.summary.failed, outcome.summary.failed
    records = [json.loads(p.read_text()) for p in (tmp_path / "cells").glob("*.json")]
    learner = next(r for r in records if r["params"]["method"] == "pco-marl")
    assert learner["params"]["train"]["eval_every"] == 32
    curve = learner["result"]["curve"]
    assert curve["eval_episodes"] == [32, 64]
    assert curve["eval_objective"][-1] == pytest.approx(learner["result"]["objective"])
    md = outcome.report.markdown
    assert "Convergence: each learner's P1 at its last two greedy evaluations (every 32" in md
    before, last = curve["eval_objective"]
    assert f"{before:.4g} -> {last:.4g} ({100 * (last - before) / before:+.1f}%)" in md
    assert "![learning curves](fig-uavs-curves.png)" in md
    assert (tmp_path / "fig-uavs-curves.png").exists()

    # The same records reported at each learner's best evaluation: no cell runs again.
    best = StudyOptions(quick=True, seeds=1, budget=(*budget, ("learner_score", "best-evaluation")))
    again = run_study("fig-uavs", best, tmp_path, jobs=1, progress=False, report_only=True,
                      log=lambda s: None)  # fmt: skip
    assert again.summary.ran == 0
    i = int(np.argmin(curve["eval_objective"]))
    line = next(x for x in again.report.table.splitlines() if x.startswith("| 2 |"))
    pco_cell = line.strip("|").split("|")[1]
    assert float(pco_cell) == pytest.approx(curve["eval_average_aoi"][i], rel=1e-3)
    assert "each scored by the networks of its best greedy evaluation" in again.report.markdown
    assert f"| 2 | {curve['eval_episodes'][i]} |" in again.report.markdown


def test_best_evaluation_scores_a_learner_by_its_lowest_evaluated_p1():
    from studies.sweeps import _collect, best_evaluation

    curve = {"eval_episodes": [10, 20, 30], "eval_objective": [3.0, 2.5, 2.5],
             "eval_average_aoi": [2.0, 1.8, 1.7]}  # fmt: skip
    params = {"method": "pco-marl", "instance": {"preset": "tiny", "seed": 0},
              "tags": {"uavs": 2, "instance_seed": 0}}  # fmt: skip
    rec = {
        "status": "ok",
        "key": "pco-marl/U2/s0",
        "params": params,
        "result": {"objective": 2.9, "average_aoi": 1.9, "power_term": 1.0, "curve": curve},
    }
    best = best_evaluation(rec)["result"]
    # the first of equal P1s, as the trainer keeps best.pt (a strict improvement replaces it)
    assert (best["objective"], best["average_aoi"], best["best_episodes"]) == (2.5, 1.8, 20)
    assert best["power_term"] == pytest.approx(0.7)
    assert rec["result"]["objective"] == 2.9  # the record itself is left as it was
    policy = {**rec, "params": {**params, "method": "greedy"}}  # a policy keeps its own score
    points = _collect([rec, policy], "uavs", "best-evaluation")
    assert points["values"][((2,), "pco-marl", "objective")] == [2.5]
    assert points["values"][((2,), "greedy", "objective")] == [2.9]
    assert _collect([rec], "uavs")["values"][((2,), "pco-marl", "objective")] == [2.9]
    with pytest.raises(AoiOptError, match="holds no evaluations during training"):
        best_evaluation({**rec, "result": {"objective": 2.9}})


def test_plot_mean_curve_averages_the_common_evaluations_with_a_band():
    from studies.outputs import plot_mean_curve, subplots

    _, axes = subplots(1, 1, squeeze=False)
    ax = axes[0][0]
    curves = [
        {"eval_episodes": [10, 20, 30], "eval_objective": [4.0, 3.0, 2.0]},
        {"eval_episodes": [10, 20], "eval_objective": [6.0, 5.0]},  # stopped early: cut to 2
        {"eval_episodes": [10, 20], "eval_average_aoi": [1.0, 1.0]},  # no such metric: left out
    ]
    line = plot_mean_curve(ax, curves, "eval_objective", label="x")
    assert list(line.get_xdata()) == [10.0, 20.0]
    assert list(line.get_ydata()) == [5.0, 4.0]
    (band,) = ax.collections  # the 95% band of two runs: t(0.975, 1) * s / sqrt(2)
    half = 12.706204736 * np.std([4.0, 6.0], ddof=1) / np.sqrt(2)
    ys = band.get_paths()[0].vertices[:, 1]
    assert ys.min() == pytest.approx(4.0 - half) and ys.max() == pytest.approx(5.0 + half)
    assert plot_mean_curve(ax, curves[2:], "eval_objective") is None


def test_plot_mean_curve_cuts_the_band_at_the_floor_only_below_it():
    from studies.outputs import plot_mean_curve, subplots

    _, axes = subplots(1, 1, squeeze=False)
    ax = axes[0][0]
    curves = [
        {"eval_episodes": [10, 20], "eval_average_aoi": [1.1, 4.0]},
        {"eval_episodes": [10, 20], "eval_average_aoi": [3.1, 4.2]},
    ]
    plot_mean_curve(ax, curves, "eval_average_aoi", floor=1.0)
    (band,) = ax.collections
    ys = band.get_paths()[0].vertices[:, 1]
    t = 12.706204736 / np.sqrt(2)  # t(0.975, 1) / sqrt(n)
    first, second = t * np.std([1.1, 3.1], ddof=1), t * np.std([4.0, 4.2], ddof=1)
    # at 10 episodes the lower edge (2.1 - 12.7) is cut at 1 and the upper one is not; at 20
    # episodes the band (4.1 -/+ 1.27) lies above 1, untouched
    assert ys.min() == pytest.approx(1.0)
    assert ys.max() == pytest.approx(2.1 + first)
    assert np.isclose(ys, 4.1 - second).any() and np.isclose(ys, 4.1 + second).any()


def test_least_aoi_term_is_the_sum_of_the_weights():
    from aoi_opt.scenario import Scenario

    s = Scenario.preset("small")
    assert s.least_aoi_term == 1.0
    weighted = Scenario.preset("small", weights=tuple([0.5] * s.devices))
    assert weighted.least_aoi_term == pytest.approx(0.5 * s.devices)


def test_sweep_figure_cuts_the_seed_band_at_the_least_aoi(tmp_path, monkeypatch):
    import studies.sweeps as sweeps

    study = get_study("fig-uavs")
    budget = study.budget_class.resolve(StudyOptions(quick=True, seeds=2, budget=(
        ("preset", "tiny"), ("uavs", [2]), ("methods", ["random-walk"]))))  # fmt: skip
    records = [
        {
            "status": "ok",
            "result": {"objective": 1.5 + s, "average_aoi": 1.1 + 2 * s},
            "params": {
                "method": "random-walk",
                "instance": {"preset": "tiny", "seed": s},
                "tags": {"uavs": 2, "instance_seed": s},
            },
        }
        for s in (0, 1)
    ]
    figures = []
    monkeypatch.setattr(sweeps, "save_figure", lambda fig, out, stem: figures.append(fig) or [])
    study._figure(sweeps._collect(records, "uavs"), budget, tmp_path, True, "average_aoi",
                  "fig-uavs", "average AoI")  # fmt: skip
    (band,) = figures[0].axes[0].collections
    ys = band.get_paths()[0].vertices[:, 1]
    half = 12.706204736 * np.std([1.1, 3.1], ddof=1) / np.sqrt(2)  # 2.1 -/+ 12.7: below 1
    assert ys.min() == pytest.approx(1.0) and ys.max() == pytest.approx(2.1 + half)


def test_learner_cells_carry_their_schemes_target_period():
    # C-RL over a joint action (U >= 2) updates its target every 1 000 steps in a long run; the
    # per-UAV learners and C-RL at U = 1 on the paper scenario's 12 clusters keep 250
    # (rl.config.default_target_period). The key says which, so a change of the rule re-keys
    # exactly the cells it changes.
    study = get_study("fig-uavs")
    budget = study.budget_class.resolve(
        StudyOptions(
            seeds=1,
            episodes=20_000,
            budget=(("uavs", [1, 2]), ("crl_uavs", [1, 2]), ("methods", ["c-rl", "co-marl"])),
        )
    )
    periods = {c.key: c.params["dqn"]["target_period"] for c in study.cells(budget)}
    assert periods == {
        "c-rl/U1/s0": 250,
        "c-rl/U2/s0": 1_000,
        "co-marl/U1/s0": 250,
        "co-marl/U2/s0": 250,
    }
    short = study.budget_class.resolve(
        StudyOptions(seeds=1, episodes=400, budget=(("uavs", [2]), ("methods", ["c-rl"])))
    )
    assert [c.params["dqn"]["target_period"] for c in study.cells(short)] == [250]


def test_rate_cells_on_many_clusters_take_their_own_settings_and_only_they_are_rekeyed():
    # Half duplex at 25 Mbps has 30 clusters, at 30 Mbps 25: from 26 clusters on the learners
    # update their target every 1 000 steps in a long run, and PCo-MARL keeps epsilon at 0.1. A
    # study run with the old settings given explicitly has the old cells (same key digest), so
    # earlier records stay reachable.
    study = get_study("fig-rate")
    rates = (("rates_mbps", [25, 30]), ("duplex", ["half"]), ("methods", ["pco-marl", "d-marl"]))

    def cells(*extra):
        budget = study.budget_class.resolve(
            StudyOptions(
                seeds=1,
                episodes=20_000,
                budget=rates + extra,
            )
        )
        budget.validate()
        return {c.key: c for c in study.cells(budget)}

    now = cells()
    old = cells(("dqn", {"target_period": 250, "eps_end": 0.05}))
    slow_target = cells(("dqn", {"eps_end": 0.05}))  # the defaults of sessions 35-36
    assert {
        k: (c.params["dqn"]["target_period"], c.params["dqn"]["eps_end"]) for k, c in now.items()
    } == {
        "pco-marl/half-R25/s0": (1_000, 0.1),
        "d-marl/half-R25/s0": (1_000, 0.05),
        "pco-marl/half-R30/s0": (250, 0.05),
        "d-marl/half-R30/s0": (250, 0.05),
    }
    many = {"pco-marl/half-R25/s0", "d-marl/half-R25/s0"}
    assert {k for k in now if now[k].digest != old[k].digest} == many
    assert {k for k in now if now[k].digest != slow_target[k].digest} == {"pco-marl/half-R25/s0"}
    assert {k for k in old if old[k].digest != slow_target[k].digest} == many


def test_a_setting_added_since_keeps_the_cells_of_its_neutral_value():
    # lr_decay_end came after the fig-rate-100k cells were made: at 1 (the step's decay to the
    # last frame, as before) a cell's key leaves it out, so the committed record is still that
    # cell's; at another value the cell is a new one that says so.
    study = get_study("fig-rate")
    rate = (
        ("rates_mbps", [20]),
        ("duplex", ["half"]),
        ("methods", ["co-marl"]),
        ("episodes", 100_000),
        ("certify_time", 60),
        ("eval_every", 5_000),
    )

    def cell(*extra):
        budget = study.budget_class.resolve(StudyOptions(seeds=1, budget=rate + extra))
        budget.validate()
        (only,) = [c for c in study.cells(budget) if c.key == "co-marl/half-R20/s0"]
        return only

    committed = Path(__file__).parent.parent / "results/fig-rate-100k/cells"
    today = cell()
    assert (committed / today.filename).is_file() and "lr_decay_end" not in today.params["dqn"]
    assert cell(("dqn", {"lr_decay_end": 1.0})).filename == today.filename
    early = cell(("dqn", {"lr_decay_end": 0.55}))
    assert early.filename != today.filename and early.params["dqn"]["lr_decay_end"] == 0.55


#: A small fig-uavs budget with both kinds of C-RL cell (U = 1, 2) and a per-UAV learner.
_FIG_UAVS_SMALL = (("uavs", [1, 2]), ("crl_uavs", [1, 2]), ("methods", ["c-rl", "co-marl"]))


def _fig_uavs_cells(*budget):
    study = get_study("fig-uavs")
    b = study.budget_class.resolve(StudyOptions(seeds=1, budget=_FIG_UAVS_SMALL + budget))
    b.validate()
    return {c.key: c for c in study.cells(b)}


def test_episodes_for_trains_the_matching_cells_at_their_own_budget():
    # C-RL at U = 2 converges later than the rest: episodes_for trains only its cells longer,
    # and each such cell is the very cell (same key digest) of a study run at that budget.
    mixed = _fig_uavs_cells(("episodes", 20_000), ("episodes_for", {"c-rl/U2/*": 100_000}))
    short = _fig_uavs_cells(("episodes", 20_000))
    long = _fig_uavs_cells(("episodes", 100_000))
    assert {k: c.params["train"]["episodes"] for k, c in mixed.items()} == {
        "c-rl/U1/s0": 20_000,
        "c-rl/U2/s0": 100_000,
        "co-marl/U1/s0": 20_000,
        "co-marl/U2/s0": 20_000,
    }
    assert mixed["c-rl/U2/s0"].digest == long["c-rl/U2/s0"].digest
    assert all(mixed[k].digest == short[k].digest for k in mixed if k != "c-rl/U2/s0")


@pytest.mark.parametrize(
    ("episodes_for", "message"),
    [
        ({"c-rl/U9/*": 100_000}, "pattern 'c-rl/U9/*' matches no learner cell"),
        ({"c-rl/U2/*": 0}, "episodes_for['c-rl/U2/*']: got 0"),
        ({"c-rl/U2/*": "many"}, "episodes_for['c-rl/U2/*']"),
    ],
)
def test_episodes_for_refuses_a_pattern_or_budget_it_cannot_use(episodes_for, message, tmp_path):
    options = StudyOptions(seeds=1, budget=_FIG_UAVS_SMALL + (("episodes_for", episodes_for),))
    with pytest.raises(AoiOptError, match=re.escape(message)):
        run_study("fig-uavs", options, out_dir=tmp_path, report_only=True, progress=False)
