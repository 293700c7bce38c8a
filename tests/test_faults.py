"""Fault tests of the study runner: a cell, a worker and the driver die; two studies share a
folder; a record on disk is damaged. Nothing finished may be lost, nothing may be left running.

The misbehaving task is :func:`fault_task.fault_task` (tests/fault_tasks.py), importable by the
worker processes because ``tests/`` is on the driver's ``sys.path``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aoi_opt.errors import AoiOptError
from studies.cells import Cell
from studies.runner import CELL_FORMAT, LocalExecutor, read_record, run_cells

TESTS = Path(__file__).resolve().parent
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def _cells(tmp: Path, n: int, action: dict | None = None) -> list[Cell]:
    (tmp / "pids").mkdir(exist_ok=True)
    common = {"log": str(tmp / "log"), "pids": str(tmp / "pids"), "hold": str(tmp / "hold")}
    return [
        Cell.make("faults", f"f/{i}", "fault_tasks:fault_task", i=i, action=action or {}, **common)
        for i in range(n)
    ]


def _run(cells, out, jobs=1):
    return run_cells(cells, out, LocalExecutor(jobs=jobs), progress=False, log=lambda s: None)


def _executions(tmp: Path) -> list[int]:
    log = tmp / "log"
    return sorted(int(x) for x in log.read_text().split()) if log.exists() else []


def _alive(pid: int) -> bool:
    """Whether ``pid`` is a running process (a zombie waiting to be reaped is not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def _children(pid: int) -> list[int]:
    """Pids of the live child processes of ``pid``."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] not in ("Z", "X"):
            out.append(int(stat.parent.name))
    return out


def _wait_until(predicate, timeout=30.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {predicate}")
        time.sleep(0.05)


def _worker_pids(tmp: Path) -> set[int]:
    return {int(p.read_text()) for p in (tmp / "pids").iterdir() if p.read_text()}


def test_a_cell_that_kills_its_process_is_recorded_even_when_it_is_the_last_one(tmp_path):
    """Kind 1: with one job, or one cell left, the cell still runs outside the driver."""
    out = tmp_path / "out"
    lone = _run(_cells(tmp_path, 1, {"0": "exit"}), out)  # the only cell
    assert [r["status"] for r in lone.records] == ["failed"]
    assert "exited with status 3" in lone.records[0]["error"]
    cells = _cells(tmp_path, 3, {"2": "exit"})  # the last of three, one job
    summary = _run(cells, out)
    assert [r["status"] for r in summary.records] == ["ok", "ok", "failed"]
    assert all(read_record(out / "cells" / c.filename, c) for c in cells)
    assert not [p for p in _worker_pids(tmp_path) if _alive(p)]


def test_a_killed_worker_costs_its_cell_only_and_is_replaced(tmp_path):
    out = tmp_path / "out"
    cells = _cells(tmp_path, 3, {"1": "kill"})
    summary = _run(cells, out)
    assert [r["status"] for r in summary.records] == ["ok", "failed", "ok"]
    assert "killed by signal 9" in summary.records[1]["error"]
    pids = _worker_pids(tmp_path)
    assert len(pids) == 2  # the killed worker, and the one that took over cell 2
    assert not [p for p in pids if _alive(p)]  # nothing left running
    again = run_cells(cells, out, LocalExecutor(jobs=1), progress=False, retry_failed=False,
                      log=lambda s: None)  # fmt: skip
    assert again.ran == 0 and again.reused == 3


_DRIVER = """
import sys
sys.path.insert(0, {tests!r})
from fault_tasks import fault_task  # noqa: F401 (importable here as in the workers)
from studies.cells import Cell
from studies.runner import LocalExecutor, run_cells
cells = [Cell(**c) for c in {cells!r}]
try:
    run_cells(cells, {out!r}, LocalExecutor(jobs=1), progress=False, log=lambda s: None)
except KeyboardInterrupt:
    sys.exit(130)
"""


@pytest.mark.parametrize("stop", ["kill -9", "Ctrl-C"])
def test_a_stopped_driver_loses_no_finished_cell_and_leaves_nothing_running(tmp_path, stop):
    """kill -9 of the driver, or Ctrl-C (SIGINT to its whole process group, as a terminal
    sends it), while its worker runs a hanging cell, after one cell has finished."""
    out = tmp_path / "out"
    hold = tmp_path / "hold"
    hold.touch()  # cell 1 hangs while it exists
    cells = _cells(tmp_path, 3, {"1": "hang"})
    script = _DRIVER.format(
        tests=str(TESTS),
        cells=[{"study": c.study, "key": c.key, "task": c.task, "config": c.config} for c in cells],
        out=str(out),
    )
    # Started as from a shell: SIGINT at its default (an ignored SIGINT is inherited through
    # exec, and Python then never raises KeyboardInterrupt; the test process may have one).
    driver = subprocess.Popen(
        [sys.executable, "-c", script],
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        _wait_until(lambda: read_record(out / "cells" / cells[0].filename, cells[0]) is not None)
        _wait_until(lambda: len(list((tmp_path / "pids").iterdir())) == 2)
        spawned = _children(driver.pid)
        assert len(spawned) >= 1  # the worker, running the hanging cell
        # Its own process group (Ctrl-C reaches the driver only), the driver's session (so the
        # driver's scheduling group holds for it).
        assert all(os.getsid(p) == os.getsid(driver.pid) for p in spawned)
        assert all(os.getpgid(p) not in (os.getpgid(driver.pid), 0) for p in spawned)
        if stop == "kill -9":
            driver.send_signal(signal.SIGKILL)
            assert driver.wait() == -signal.SIGKILL
        else:
            os.killpg(driver.pid, signal.SIGINT)
            assert driver.wait(timeout=60) == 130  # a hang guard (a loaded machine is slow)
        _wait_until(lambda: not [p for p in spawned if _alive(p)], timeout=10)
        assert not [p for p in _worker_pids(tmp_path) if _alive(p)]
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
    hold.unlink()
    # The finished cell was kept; the cut-off one and the last run now; the lock was released.
    resumed = _run(cells, out)
    assert resumed.reused == 1 and resumed.ran == 2
    assert all(r["status"] == "ok" for r in resumed.records)
    assert _executions(tmp_path) == [0, 1, 1, 2]


def test_a_second_study_on_the_same_folder_is_refused(tmp_path):
    import fcntl

    out = tmp_path / "out"
    out.mkdir()
    fd = os.open(out / ".lock", os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as another process's study holds it
        os.write(fd, b"4242\n")
        with pytest.raises(AoiOptError, match=r"in use by another study \(pid 4242"):
            _run(_cells(tmp_path, 2), out)
    finally:
        os.close(fd)
    assert _executions(tmp_path) == []  # not one cell ran
    assert _run(_cells(tmp_path, 2), out).ran == 2  # free again


def test_damaged_records_are_rerun_not_reused(tmp_path):
    from studies.runner import run_cell

    out = tmp_path / "out"
    (out / "cells").mkdir(parents=True)
    cells = _cells(tmp_path, 7)
    good = run_cell(cells[0])  # a valid record, made here (no worker needed)
    damages = [
        good,  # intact: reused
        {},  # a record with no fields
        {"format": CELL_FORMAT},  # a tag and nothing else
        {**good, "result": "garbage"},
        {**good, "status": "ok", "result": None},
        {**good, "digest": "0123456789"},  # another cell's record
        "not json",
    ]
    for cell, bad in zip(cells, damages, strict=True):
        path = out / "cells" / cell.filename
        path.write_text(bad if isinstance(bad, str) else json.dumps(bad))
    again = _run(cells, out)
    assert again.reused == 1 and again.ran == 6
    assert [read_record(out / "cells" / c.filename, c)["result"] for c in cells] == [
        {"i": i} for i in range(7)
    ]


def test_a_record_missing_what_the_report_reads_is_invalid(tmp_path):
    from studies.runner import record_problem, run_cell

    cell = Cell.make("s", "k", "fault_tasks:fault_task", i=0, log=os.devnull, pids=str(tmp_path))
    rec = run_cell(cell)
    assert rec["status"] == "ok" and record_problem(rec, cell) is None
    bad = {**rec, "task": "policy", "result": {"objective": 1.0}}
    assert "lacks field" in record_problem(bad)
    bad["result"] = {"instance_digest": "x", "n_clusters": 2, "objective": "high",
                     "average_aoi": 1.0, "power_term": 0.0}  # fmt: skip
    assert "'objective' is str" in record_problem(bad)


_LEARNER_DRIVER = """
import sys
from studies.cells import Cell
from studies.runner import LocalExecutor, run_cells
cells = [Cell(**c) for c in {cells!r}]
try:
    run_cells(cells, {out!r}, LocalExecutor(jobs=1), progress=False, log=lambda s: None)
except KeyboardInterrupt:
    sys.exit(130)
"""


def test_sigterm_to_a_study_stops_its_training_job_with_a_checkpoint_and_resumes_it(tmp_path):
    """SIGTERM to the driver (how a background study is stopped): the busy worker's training
    run stops after its batch and checkpoints the episodes played so far (not only those of
    the last periodic checkpoint); the rerun resumes there, to the uninterrupted result."""
    from studies.runner import job_workspace
    from studies.tasks import instance_spec

    cells = [
        Cell.make(
            "faults", f"learner/s{s}", "learner", method="pco-marl",
            instance=instance_spec("small", 0, horizon=6), seed=s,
            train={"episodes": 2000, "envs": 4},
            dqn={"hidden": [16, 16], "learning_starts": 40, "batch_size": 16},
            episodes=4,
        )
        for s in (0, 1)
    ]  # fmt: skip
    whole = _run(cells, tmp_path / "whole")
    out = tmp_path / "out"
    script = _LEARNER_DRIVER.format(
        cells=[{"study": c.study, "key": c.key, "task": c.task, "config": c.config} for c in cells],
        out=str(out),
    )
    driver = subprocess.Popen([sys.executable, "-c", script], start_new_session=True)
    metrics = job_workspace(out / "work", cells) / "seed-0" / "metrics.csv"
    try:
        # Past the first periodic checkpoint (every 200 episodes), then some batches more.
        _wait_until(lambda: metrics.exists() and len(metrics.read_text().splitlines()) > 60, 120)
        driver.send_signal(signal.SIGTERM)
        assert driver.wait(timeout=60) == 130
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
    assert not list((out / "cells").glob("*.json"))  # no record of the stopped job
    from rl.trainer import Trainer

    stopped = Trainer.resume(metrics.parent.parent)
    played = int(metrics.read_text().splitlines()[-1].split(",")[0])
    assert played > 200 and stopped.episodes_done == played  # the stop's own checkpoint
    resumed = _run(cells, out)
    assert resumed.ran == 2 and not resumed.failed
    for a, b in zip(whole.records, resumed.records, strict=True):
        assert a["result"]["objective"] == b["result"]["objective"]
        assert a["result"]["curve"]["train_objective"] == b["result"]["curve"]["train_objective"]
