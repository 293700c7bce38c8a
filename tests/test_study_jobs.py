"""Study jobs: the cells of the seeds of one learner setting run as one batch, with the same results."""

from __future__ import annotations

import json

import pytest

from rl.trainer import Trainer
from studies.cells import Cell
from studies.runner import (
    LocalExecutor,
    group_jobs,
    job_workspace,
    run_cell,
    run_cells,
    run_job,
)
from studies.tasks import instance_spec, learner_seeds_task

TRAIN = {"episodes": 16, "envs": 4}
DQN = {"hidden": [16, 16], "learning_starts": 40, "batch_size": 16, "updates_per_frame": 0.25}


def _learner(seed, method="pco-marl", **extra):
    return Cell.make(
        "jobs",
        f"{method}/s{seed}",
        "learner",
        method=method,
        instance=instance_spec("small", 0, horizon=6),
        seed=seed,
        train=TRAIN,
        dqn=DQN,
        episodes=8,
        **extra,
    )


def _policy():
    return Cell.make(
        "jobs", "rr", "policy", method="round-robin", instance=instance_spec("small", 0), episodes=4
    )


def test_cells_that_differ_only_in_the_seed_form_one_job():
    cells = [_learner(0), _policy(), _learner(1), _learner(0, "d-marl"), _learner(2)]
    jobs = group_jobs(cells)
    assert [[c.key for c in job] for job in jobs] == [
        ["pco-marl/s0", "pco-marl/s1", "pco-marl/s2"],
        ["rr"],
        ["d-marl/s0"],
    ]


def test_a_job_gives_each_cell_the_result_it_gets_alone():
    cells = [_learner(0), _learner(3)]
    together = run_job(cells)
    for cell, record in zip(cells, together, strict=True):
        alone = run_cell(cell)
        assert record["status"] == alone["status"] == "ok"
        assert record["job_cells"] == 2 and record["result"]["seeds_together"] == 2
        for field in ("objective", "average_aoi", "power_term", "train_episodes"):
            assert record["result"][field] == alone["result"][field], field
        assert record["result"]["curve"] == alone["result"]["curve"]
    assert together[0]["result"]["objective"] != together[1]["result"]["objective"]


def test_jobs_run_through_the_workers_and_resume_per_cell(tmp_path):
    cells = [_learner(0), _learner(1), _policy()]
    summary = run_cells(cells, tmp_path, LocalExecutor(jobs=1), progress=False, log=lambda s: None)
    assert not summary.failed and summary.ran == 3
    records = {p.stem: p for p in (tmp_path / "cells").glob("*.json")}
    assert len(records) == 3
    # A lost record of one seed reruns that seed alone, to the same result.
    lost = next(p for p in records.values() if "s1" in p.name)
    before = lost.read_text()
    lost.unlink()
    again = run_cells(cells, tmp_path, LocalExecutor(jobs=1), progress=False, log=lambda s: None)
    assert again.ran == 1 and again.reused == 2 and not again.failed
    assert (
        json.loads(lost.read_text())["result"]["objective"]
        == json.loads(before)["result"]["objective"]
    )


def test_a_job_stopped_part_way_resumes_from_its_workspace(tmp_path, monkeypatch):
    cells = [_learner(0), _learner(1)]
    params = [cell.params for cell in cells]
    whole = learner_seeds_task(params)
    workspace = job_workspace(tmp_path / "work", cells)
    original = Trainer.train
    monkeypatch.setattr(
        Trainer, "train", lambda self, **kw: original(self, **{**kw, "stop_after": 8})
    )
    with pytest.raises(KeyboardInterrupt):  # stopped after 8 of 16 episodes
        learner_seeds_task(params, workspace=workspace)
    assert (workspace / "seed-0" / "checkpoint.pt").exists()
    monkeypatch.setattr(Trainer, "train", original)
    resumed = learner_seeds_task(params, workspace=workspace)
    for a, b in zip(whole, resumed, strict=True):
        for field in ("objective", "average_aoi", "power_term", "train_episodes"):
            assert a[field] == b[field], field
        assert a["curve"]["episodes"] == b["curve"]["episodes"] == [4, 8, 12, 16]
        assert a["curve"]["train_objective"] == pytest.approx(b["curve"]["train_objective"])
    # Through run_job, the workspace is gone once the records are made.
    records = run_job(cells, tmp_path / "work")
    assert [r["status"] for r in records] == ["ok", "ok"] and not workspace.exists()
    assert records[0]["result"]["objective"] == whole[0]["objective"]


def test_kept_policies_score_as_their_records_and_change_no_record(tmp_path):
    from aoi_opt.policy import evaluate_policy
    from rl.policy import make_learned_policy
    from studies.runner import kept_policy_path
    from studies.tasks import build_instance

    cells = [_learner(0), _learner(1), _policy()]
    kept = run_cells(
        cells,
        tmp_path / "kept",
        LocalExecutor(jobs=1, keep_policies=True),
        progress=False,
        log=lambda s: None,
    )
    plain = run_cells(cells, tmp_path / "plain", LocalExecutor(jobs=1), progress=False)
    assert not kept.failed and not plain.failed
    assert not (tmp_path / "plain" / "policies").exists()
    files = sorted(p.name for p in (tmp_path / "kept" / "policies").iterdir())
    assert files == sorted(kept_policy_path(".", c).name for c in cells[:2])
    assert not any((tmp_path / "kept" / "work").iterdir())  # the workspaces went
    for cell, record, other in zip(cells, kept.records, plain.records, strict=True):
        assert record["key"] == other["key"]
        assert record["result"]["objective"] == other["result"]["objective"]
        if cell.task != "learner":
            continue
        inst = build_instance(cell.params["instance"])
        policy = make_learned_policy(
            inst, cell.params["method"], str(kept_policy_path(tmp_path / "kept/policies", cell))
        )
        score = evaluate_policy(policy, inst, episodes=8, seed=cell.params["seed"])
        assert score.objective == record["result"]["objective"]
        assert score.average_aoi == record["result"]["average_aoi"]


def test_run_job_keeps_a_policy_without_a_workspace(tmp_path):
    from studies.runner import kept_policy_path

    cell = _learner(2)
    [record] = run_job([cell], keep_dir=tmp_path)
    assert record["status"] == "ok"
    assert [p.name for p in tmp_path.iterdir()] == [kept_policy_path(tmp_path, cell).name]
