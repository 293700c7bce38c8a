"""The learner-settings study: seeds of a setting as one job, curves, table and time to target."""

from __future__ import annotations

import json

import pytest

from aoi_opt.errors import AoiOptError
from studies.base import StudyOptions, get_study, run_study
from studies.learner_settings import _time_to, is_defaults, paper_aoi
from studies.rekey import rekey_folder


def test_quick_settings_study_writes_curves_and_a_row_per_setting(tmp_path):
    budget = (
        ("candidates", ("1/64", "1/16 double")),
        ("episodes", 64),
        ("envs", 16),
        ("eval_every", 32),
        ("eval_episodes", 4),
    )
    options = StudyOptions(quick=True, seeds=2, budget=budget)
    outcome = run_study(
        "learner-settings", options, tmp_path, jobs=1, progress=False, log=lambda s: None
    )
    assert not outcome.summary.failed and outcome.summary.ran == 4
    records = [json.loads(p.read_text()) for p in (tmp_path / "cells").glob("*.json")]
    assert {r["job_cells"] for r in records} == {2}  # the two seeds of a setting: one job
    for r in records:
        curve = r["result"]["curve"]
        assert curve["eval_episodes"] == [32, 64]
        assert len(curve["eval_objective"]) == len(curve["eval_wall_s"]) == 2
        assert (
            len(curve["eval_cpu_s"]) == 2 and 0 < curve["eval_cpu_s"][0] <= curve["eval_cpu_s"][1]
        )
        assert 0 < r["result"]["train_cpu_s"]
    table = outcome.report.table
    assert "| PCo-MARL | 2 | 1/64 |" in table and "| PCo-MARL | 2 | 1/16 double |" in table
    assert (tmp_path / "learner-settings-objective.png").exists()
    assert (tmp_path / "learner-settings-average_aoi.png").exists()


def test_time_to_target_is_the_first_evaluation_at_or_below_it():
    result = {"curve": {"eval_average_aoi": [3.0, 2.5, 1.8, 2.0], "eval_wall_s": [10, 20, 30, 40]}}
    assert _time_to(result, 2.6) == 20
    assert _time_to(result, 1.0) is None
    result["curve"]["eval_cpu_s"] = [8, 16, 24, 32]  # CPU time is preferred where recorded
    assert _time_to(result, 2.6) == 16


def test_unknown_candidates_are_refused_before_any_cell():
    study = get_study("learner-settings")
    with pytest.raises(AoiOptError, match="candidates"):
        study.budget(StudyOptions(budget=(("candidates", ("fastest",)),)))


def _paper_budget(**fields):
    budget = tuple({"episodes": 20000, "uavs": (3,), "methods": ("pco-marl",), **fields}.items())
    return get_study("learner-settings").budget(StudyOptions(budget=budget))


def test_cells_write_out_the_settings_that_follow_the_budget(monkeypatch):
    # A cell's key must change when a budget rule changes, or an old record passes as new.
    study = get_study("learner-settings")
    budget = _paper_budget(candidates=("batch 512 double",))
    cell = study.cells(budget)[0]
    dqn = cell.params["dqn"]
    assert dqn["updates_per_frame"] == 1 / 64 and dqn["learning_starts"] == 2000
    assert cell.params["train"]["envs"] == 64
    import rl.config

    monkeypatch.setattr(rl.config, "MAX_LEARNING_STARTS", 1000)
    moved = study.cells(budget)[0]
    assert moved.params["dqn"]["learning_starts"] == 1000 and moved.filename != cell.filename


def test_scenario_overrides_reach_the_cells_and_leave_the_presets_cells_alone():
    study = get_study("learner-settings")
    plain = study.cells(_paper_budget(candidates=("1/16 double p1-reward",)))[0]
    # The preset's own cells keep the instance spec (and so the records) they had before.
    assert plain.params["instance"] == {"preset": "paper", "overrides": {"uavs": 3}, "seed": 0}
    half = _paper_budget(
        candidates=("1/16 double p1-reward",), scenario={"rate": 15e6, "duplex": "half"}
    )
    cell = study.cells(half)[0]
    assert cell.params["instance"]["overrides"] == {"rate": 15e6, "duplex": "half", "uavs": 3}
    assert cell.filename != plain.filename
    assert paper_aoi(_paper_budget(), 3) == 2.6 and paper_aoi(half, 3) is None
    assert "rate = 15 Mbps, duplex = half" in half.describe()
    with pytest.raises(AoiOptError, match="budget scenario: .*'rate'"):
        _paper_budget(scenario={"rate": -1.0})
    with pytest.raises(AoiOptError, match="budget field uavs"):
        _paper_budget(scenario={"uavs": 5})


def test_the_defaults_are_marked_among_the_candidates():
    budget = _paper_budget()
    decay = "1/16 double p1-reward decay"
    assert [c for c in budget.candidates if is_defaults(c, budget, 3, "pco-marl")] == [decay]
    # On the paper scenario (12 clusters) the candidate that leaves the replay and the step's
    # decay to the defaults is the defaults too; the one that names a constant step is not.
    follow = ("size-following double p1-reward", "size-following replay double p1-reward")
    assert [is_defaults(c, budget, 3, "pco-marl") for c in follow] == [False, True]
    # With 50 clusters (half duplex, 15 Mbps) the steps per frame, the replay and the step's
    # decay follow the cluster count; the candidates that name a replay of 100 000 frames and a
    # constant step keep them.
    names = ("1/16 double p1-reward", "1/4 double p1-reward", *follow)
    many = _paper_budget(candidates=names, scenario={"rate": 15e6, "duplex": "half"})
    assert [c for c in names if is_defaults(c, many, 3, "pco-marl")] == [follow[1]]
    cells = {
        c.key.split("/")[0]: c.params["dqn"] for c in get_study("learner-settings").cells(many)
    }
    steps = [(d["updates_per_frame"], d["replay_size"], d["lr_decay_to"]) for d in cells.values()]
    assert steps == [
        (1 / 16, 100_000, 1.0),
        (1 / 4, 100_000, 1.0),
        (1 / 4, 100_000, 1.0),
        (1 / 4, 400_000, 0.1),
    ]


def test_legacy_records_move_to_their_written_out_keys(tmp_path):
    # A record made when cells left the budget's settings at None and named the then defaults
    # "defaults" lands on the file of today's "1/64" cell; a current record stays put.
    study = get_study("learner-settings")
    cells = {c.key: c for c in study.cells(_paper_budget(candidates=("1/64", "1/16 double")))}
    current, legacy_of = cells["1-16_double/pco-marl/U3/s0"], cells["1-64/pco-marl/U3/s0"]
    params = legacy_of.params
    params["dqn"].update(updates_per_frame=None, learning_starts=None, double=False)
    del params["dqn"]["reward"], params["dqn"]["lr_decay_to"]  # settings added since
    params["tags"]["candidate"] = "defaults"
    legacy = {"study": study.name, "key": "defaults/pco-marl/U3/s0", "task": "learner"}
    for rec, name in ((legacy | {"params": params}, "old.json"),
                      (current.to_dict() | {"digest": current.digest}, current.filename)):  # fmt: skip
        (tmp_path / name).write_text(json.dumps({**rec, "status": "ok", "result": {"x": 1}}))
    assert rekey_folder(tmp_path) == [("old.json", legacy_of.filename)]
    moved = json.loads((tmp_path / legacy_of.filename).read_text())
    assert moved["params"] == legacy_of.params and moved["key"] == legacy_of.key
    assert moved["digest"] == legacy_of.digest and moved["result"] == {"x": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [legacy_of.filename, current.filename]
    )
