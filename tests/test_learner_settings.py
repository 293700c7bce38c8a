"""The learner-settings study: seeds of a setting as one job, curves, table and time to target."""

from __future__ import annotations

import json

import pytest

from aoi_opt.errors import AoiOptError
from studies.base import StudyOptions, get_study, run_study
from studies.learner_settings import _time_to


def test_quick_settings_study_writes_curves_and_a_row_per_setting(tmp_path):
    budget = (
        ("candidates", ("defaults", "1/16 double")),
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
    assert "| PCo-MARL | 2 | defaults |" in table and "| PCo-MARL | 2 | 1/16 double |" in table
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
