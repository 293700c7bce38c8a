"""Run a grid of cells: locally on all cores or on a Ray cluster, resumable, failure-tolerant.

Running one cell (:func:`run_cell`) calls its task and wraps the result in a *record*: the
spec (study, key, task, params), ``status`` (``"ok"``, ``"skipped"`` when the task declines a
setting by raising :class:`CellSkipped`, or ``"failed"`` with the error and its traceback
text), wall time, the package version (``aoi_opt.__version__``), Python version, host and
process. A task error never escapes :func:`run_cell`; only Ctrl-C does.

:func:`run_cells` skips every cell whose result file ``OUT/cells/<cell.filename>`` already
holds a valid ``ok`` or ``skipped`` record of that very cell (:func:`record_problem`: the
schema, the cell's digest, and the result fields its task promises; an invalid record is
rerun), and, unless ``retry_failed=False``, reruns failed ones. It hands the rest to an
executor as *jobs* (:func:`group_jobs`): the cells of the seeds of one learner setting are
one job, trained together as one stack of networks (:func:`run_job`; each seed's result is
the one it gets alone), every other cell a job of its own. Every record is written atomically (:func:`aoi_opt.io.write_json_atomic`) the
moment its cell finishes, so a sweep that is stopped, crashes or is killed resumes where it
stopped, and one failing cell costs nothing but itself. The study folder is locked
(:func:`study_lock`) while cells run: a second study on the same folder is refused.

Executors
---------
``local`` (:class:`LocalExecutor`)
    ``jobs`` worker processes (default: every core), each running cells one by one and
    writing each record itself; no cell ever runs in the driver, so a cell that kills its
    process costs only itself. Each worker is limited to one BLAS/torch thread and dies with
    the driver (:mod:`studies.worker`).
``ray`` (:class:`RayExecutor`)
    One Ray task (one CPU) per cell, on a local Ray instance of ``jobs`` CPUs or on the
    cluster at ``address`` (e.g. ``"auto"`` or ``"ray://head:10001"``); the driver writes the
    records, on the machine that runs ``aoi-opt study``. Ray is an optional extra
    (``pip install 'aoi-opt[ray]'``) imported only here; every node needs aoi-opt installed.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import hashlib
import importlib
import json
import math
import os
import platform
import shutil
import socket
import subprocess
import sys
import time
import traceback
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from aoi_opt import __version__
from aoi_opt.errors import AoiOptError
from aoi_opt.io import write_json_atomic

from .cells import INTERRUPTED_STATUS, Cell, canonical_json, jsonable
from .stopping import StopRequest

__all__ = [
    "CELL_FORMAT",
    "CellSkipped",
    "run_cell",
    "run_job",
    "job_workspace",
    "WORK_FOLDER",
    "POLICIES_FOLDER",
    "kept_policy_path",
    "group_jobs",
    "job_key",
    "failed_record",
    "resolve_task",
    "LocalExecutor",
    "RayExecutor",
    "make_executor",
    "EXECUTORS",
    "RunSummary",
    "run_cells",
    "select_cells",
    "read_record",
    "record_problem",
    "result_problem",
    "study_lock",
    "WorkerDied",
]

#: ``format`` tag of a cell record file.
CELL_FORMAT = "aoi-opt/study-cell"
CELL_VERSION = 1
#: Executor names accepted by :func:`make_executor`.
EXECUTORS = ("local", "ray")
_DONE = ("ok", "skipped")


class CellSkipped(Exception):
    """Raised by a task that does not apply to its setting (recorded as ``status="skipped"``)."""


#: Subfolder of a study's output where running jobs keep their checkpoints.
WORK_FOLDER = "work"
#: Subfolder of a study's output where ``--keep-policies`` keeps the trained networks.
POLICIES_FOLDER = "policies"


# ---------------------------------------------------------------------- one cell
def resolve_task(name: str):
    """The function a cell's ``task`` names: a :data:`studies.tasks.TASKS` entry or ``module:fn``."""
    if ":" in name:
        module, _, attr = name.partition(":")
        obj: Any = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
        return obj
    from .tasks import TASKS

    if name not in TASKS:
        raise AoiOptError(f"unknown task {name!r}; allowed: {', '.join(sorted(TASKS))}")
    return TASKS[name]


def _base_record(cell: Cell) -> dict[str, Any]:
    return {
        "format": CELL_FORMAT,
        "version": CELL_VERSION,
        **cell.to_dict(),
        "digest": cell.digest,
        "aoi_opt_version": __version__,
        "python": platform.python_version(),
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "started_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def run_cell(cell: Cell) -> dict[str, Any]:
    """Run one cell and return its JSON-ready record (never raises for a task error).

    Returns
    -------
    dict
        The fields of :func:`_base_record` plus ``status``, ``result`` (the task's dict, or
        None), ``error`` and ``traceback`` (text, or None) and ``wall_s`` (seconds).
    """
    record = _base_record(cell)
    t0 = time.perf_counter()
    result = error = tb = None
    try:
        result = jsonable(resolve_task(cell.task)(cell.params))
        if not isinstance(result, dict):
            raise TypeError(f"task {cell.task!r} returned {type(result).__name__}, not a dict")
        problem = result_problem(cell.task, result)
        if problem is not None:  # a record that resume would refuse is a failed one now
            raise TypeError(problem)
        status = "ok"
    except CellSkipped as exc:
        status, error, result = "skipped", str(exc), None
    except Exception as exc:  # the record keeps it; the sweep goes on
        status, error, tb, result = "failed", _error_text(exc), traceback.format_exc(), None
    record.update(
        status=status, result=result, error=error, traceback=tb, wall_s=time.perf_counter() - t0
    )
    return record


def failed_record(cell: Cell, exc: BaseException, wall_s: float = float("nan")) -> dict[str, Any]:
    """The record of a cell whose worker died or whose executor lost it."""
    record = _base_record(cell)
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    record.update(
        status="failed",
        result=None,
        error=_error_text(exc),
        traceback=tb,
        wall_s=jsonable(wall_s),
    )
    return record


def job_key(cell: Cell) -> str | None:
    """Cells with one job key run together as one job (the seeds of one learner setting: a
    :data:`studies.tasks.BATCHED` task, the same parameters but for its varying one)."""
    if ":" in cell.task:
        return None
    from .tasks import BATCHED

    if cell.task not in BATCHED:
        return None
    params = cell.params
    params.pop(BATCHED[cell.task][0], None)
    return cell.task + canonical_json(params)


def group_jobs(cells: Iterable[Cell]) -> list[list[Cell]]:
    """The cells as jobs: those sharing a :func:`job_key` together, in order of first
    appearance; every other cell alone."""
    jobs: list[list[Cell]] = []
    by_key: dict[str, list[Cell]] = {}
    for cell in cells:
        key = job_key(cell)
        if key is None:
            jobs.append([cell])
        elif key in by_key:
            by_key[key].append(cell)
        else:
            by_key[key] = [cell]
            jobs.append(by_key[key])
    return jobs


def job_workspace(work_dir: str | Path, cells: Sequence[Cell]) -> Path:
    """The folder where a job of a :data:`studies.tasks.BATCHED` task keeps its checkpoints
    while it runs (``WORK/<digest of the cells' keys>``), so that a job stopped part-way (a
    killed study, the end of a session) resumes there instead of starting over."""
    digest = hashlib.sha256("\n".join(cell.digest for cell in cells).encode()).hexdigest()
    return Path(work_dir) / digest[:20]


def kept_policy_path(policies_dir: str | Path, cell: Cell) -> Path:
    """Where ``--keep-policies`` keeps a learner cell's final networks: the cell's record
    name (:attr:`Cell.filename`) with ``.pt`` for ``.json``, under ``policies_dir``."""
    return Path(policies_dir) / Path(cell.filename).with_suffix(".pt").name


def job_folders(cell_dir: str | Path, keep_policies: bool) -> tuple[str, str | None]:
    """The ``work_dir`` and ``keep_dir`` of :func:`run_job` for a study whose records go to
    ``cell_dir`` (``OUT/cells``): ``OUT/work``, and ``OUT/policies`` or None."""
    out = Path(cell_dir).parent
    return str(out / WORK_FOLDER), str(out / POLICIES_FOLDER) if keep_policies else None


def run_job(
    cells: Sequence[Cell],
    work_dir: str | Path | None = None,
    keep_dir: str | Path | None = None,
) -> list[dict[str, Any]]:
    """Run one job (:func:`group_jobs`) and return its cells' records, in order.

    A job of one cell is :func:`run_cell`. A larger one calls its task's batch function once
    for all cells; each record's ``wall_s`` is its share of the job's time (``job_wall_s``
    the whole, ``job_cells`` how many shared it). A task error fails every cell of the job.
    With ``work_dir``, the batch function keeps its checkpoints in :func:`job_workspace` and
    resumes from them; the folder is removed once the job's records are made. With
    ``keep_dir``, it also writes each cell's trained networks to :func:`kept_policy_path`
    (the batch function's ``keep``), which stay when the workspace goes.
    """
    if len(cells) == 1 and (job_key(cells[0]) is None or (work_dir is None and keep_dir is None)):
        return [run_cell(cells[0])]
    from .tasks import BATCHED

    records = [_base_record(cell) for cell in cells]
    t0 = time.perf_counter()
    workspace = None if work_dir is None else job_workspace(work_dir, cells)
    try:
        batch = BATCHED[cells[0].task][1]
        params = [cell.params for cell in cells]
        kwargs: dict[str, Any] = {} if workspace is None else {"workspace": workspace}
        if keep_dir is not None:
            kwargs["keep"] = [kept_policy_path(keep_dir, cell) for cell in cells]
        results = batch(params, **kwargs)
        outcome = []
        for cell, result in zip(cells, results, strict=True):
            result = jsonable(result)
            problem = (
                result_problem(cell.task, result) if isinstance(result, dict) else "not a dict"
            )
            outcome.append(
                ("ok", result, None, None)
                if problem is None
                else ("failed", None, f"TypeError: {problem}", None)
            )
    except CellSkipped as exc:
        outcome = [("skipped", None, str(exc), None)] * len(cells)
    except Exception as exc:
        outcome = [("failed", None, _error_text(exc), traceback.format_exc())] * len(cells)
    wall = time.perf_counter() - t0
    if workspace is not None:
        shutil.rmtree(workspace, ignore_errors=True)
    for record, (status, result, error, tb) in zip(records, outcome, strict=True):
        record.update(
            status=status,
            result=result,
            error=error,
            traceback=tb,
            wall_s=wall / len(cells),
            job_wall_s=wall,
            job_cells=len(cells),
        )
    return records


def _error_text(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# ---------------------------------------------------------------------- executors
class WorkerDied(RuntimeError):
    """The worker process running a cell ended before writing the cell's record."""


#: Memory of one worker process that has imported torch (its resident size, rounded up).
_WORKER_BYTES = 300 << 20


class _Worker:
    """One ``python -m studies.worker`` child and the job it is running (None when idle)."""

    def __init__(self):
        env = dict(os.environ)
        # One thread per worker: the cells are the parallelism. Set before BLAS/torch load.
        env.update({v: "1" for v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")})
        # The driver's import path, so that a "module:function" task imports as it does here.
        env["PYTHONPATH"] = os.pathsep.join(
            [str(Path(__file__).resolve().parents[1]), *(p for p in sys.path if p)]
        )
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "studies.worker", str(os.getpid())],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            text=True,
            bufsize=1,
            # Its own process group (in the driver's session, so that the driver's scheduling
            # group and priority still hold for it): a terminal's Ctrl-C reaches the driver
            # only, which passes it on once to each busy worker (studies.stopping).
            **({"preexec_fn": os.setpgrp} if os.name == "posix" else {}),
        )
        self.job: list[Cell] | None = None
        self.paths: list[Path] = []
        self.t0 = 0.0

    def send(self, job: list[Cell], cell_dir: Path, keep_policies: bool = False) -> None:
        self.paths = [Path(cell_dir) / cell.filename for cell in job]
        for path in self.paths:  # a stale (failed or invalid) record must not pass as new
            path.unlink(missing_ok=True)
        self.job, self.t0 = job, time.perf_counter()
        work, keep = job_folders(cell_dir, keep_policies)
        msg = {
            "cells": [dataclasses.asdict(cell) for cell in job],
            "paths": [str(p) for p in self.paths],
            "work": work,
            "keep": keep,
        }
        self.proc.stdin.write(json.dumps(msg) + "\n")
        self.proc.stdin.flush()

    def stop(self, timeout: float = 5.0) -> None:
        """End the worker: close its input (idle) or terminate it (busy), then reap it."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        if self.job is not None and self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc.stdout.close()


class LocalExecutor:
    """Cells on this machine, each in a worker process: ``jobs`` of them at a time.

    Every cell runs in a child process (``python -m studies.worker``), never in the driver,
    so a cell that crashes, runs out of memory or calls ``os._exit`` costs only its own cell,
    even when it is the only one left. A worker runs cells one after the other and writes
    each record to ``cell_dir`` itself, the moment the cell finishes, so no finished cell is
    lost if the driver dies; a worker that dies is replaced. Workers die with the driver
    (:func:`studies.worker.die_with_parent`).

    Parameters
    ----------
    jobs : int, optional
        Worker processes; default ``os.cpu_count()``.
    keep_policies : bool
        Keep each learner cell's final networks under ``OUT/policies/``
        (:func:`kept_policy_path`); the cells' keys and records do not change.
    """

    name = "local"

    def __init__(self, jobs: int | None = None, keep_policies: bool = False):
        if jobs is not None and jobs < 1:
            raise AoiOptError(f"--jobs: got {jobs}; must be >= 1")
        self.jobs = jobs or os.cpu_count() or 1
        self.keep_policies = keep_policies

    def run(self, cells: Sequence[Cell], cell_dir: Path) -> Iterator[tuple[Cell, dict]]:
        """Yield ``(cell, record)`` as each cell finishes (in completion order).

        Raises
        ------
        KeyboardInterrupt
            When Ctrl-C or SIGTERM stopped the study, or a job reported that it was stopped
            (:mod:`studies.stopping`: every busy worker is told once and answers after its
            training run has written an exact checkpoint, or is ended after the grace period).
        """
        import selectors

        from aoi_opt.resources import require_memory

        queue = group_jobs(cells)
        workers = min(self.jobs, len(queue))
        # A worker holds about 100 MiB once aoi-opt is imported, 280 MiB with torch (measured).
        require_memory(workers * _WORKER_BYTES, f"{workers} worker processes", "--jobs")
        idle: list[_Worker] = []
        everyone: list[_Worker] = []
        sel = selectors.DefaultSelector()
        stop = StopRequest(lambda: [w.proc.pid for w in everyone if w.job is not None])

        def drop(worker: _Worker) -> None:  # stop it and forget it (a new one may start)
            worker.job = None
            sel.unregister(worker.proc.stdout)
            everyone.remove(worker)
            worker.stop()

        try:
            with stop.installed():
                while (queue and not stop.requested) or len(everyone) > len(idle):
                    while queue and not stop.requested and (idle or len(everyone) < self.jobs):
                        if idle:
                            worker = idle.pop()
                        else:
                            worker = _Worker()
                            everyone.append(worker)
                            sel.register(worker.proc.stdout, selectors.EVENT_READ, worker)
                        job = queue.pop(0)
                        try:
                            worker.send(job, Path(cell_dir), self.keep_policies)
                        except OSError:  # it died while idle: the job never reached it
                            queue.insert(0, job)
                            drop(worker)
                    if stop.expired():
                        break
                    # Wake each second while stopping, to end the grace period on time.
                    for key, _ in sel.select(timeout=1.0 if stop.requested else None):
                        worker = key.data
                        job, paths = worker.job, worker.paths
                        answer = _answer(worker.proc.stdout.readline())
                        if job is None:  # an idle worker ended (killed from outside): drop it
                            idle.remove(worker)
                            drop(worker)
                            continue
                        if answer.get("interrupted"):  # its job stopped: so does the study
                            drop(worker)
                            stop.request()
                            continue
                        records = [read_record(p, c) for p, c in zip(paths, job, strict=True)]
                        if answer and all(r is not None for r in records):
                            worker.job = None  # done; it waits for the next job
                            idle.append(worker)
                            yield from zip(job, records, strict=True)
                            continue
                        # It died, or answered without valid records: drop it (a new one
                        # starts). While stopping, its cells are left to the next run.
                        drop(worker)
                        if worker.proc.returncode == INTERRUPTED_STATUS or stop.requested:
                            stop.request()
                            continue
                        yield from _lost_records(worker, job, paths, records, answer)
            if stop.requested:
                raise KeyboardInterrupt
        finally:
            sel.close()
            for worker in everyone:
                worker.stop()


def _lost_records(worker, job, paths, records, answer) -> Iterator[tuple[Cell, dict]]:
    """``(cell, record)`` of a job whose worker was dropped: a failed record where none came."""
    status = worker.proc.returncode
    wall = time.perf_counter() - worker.t0
    for cell, path, record in zip(job, paths, records, strict=True):
        if record is None:
            why = _death(status) if not answer else f"wrote no valid record to {path}"
            record = failed_record(cell, WorkerDied(why), wall)
        yield cell, record


def _answer(line: str) -> dict:
    """A worker's answer line as a dict; ``{}`` at end of file or for a garbled line."""
    try:
        answer = json.loads(line) if line else {}
    except ValueError:
        return {}
    return answer if isinstance(answer, dict) else {}


def _death(status: int | None) -> str:
    how = (
        f"was killed by signal {-status}"
        if status is not None and status < 0
        else f"exited with status {status}"
    )
    return (
        f"the worker process running this cell {how} (crash, out of memory or exit)"
        " before writing its record"
    )


class RayExecutor:
    """Cells as Ray tasks on a local Ray instance or an existing cluster.

    Parameters
    ----------
    address : str, optional
        Cluster address for ``ray.init`` (``"auto"``, ``"ray://host:10001"``); None starts a
        local instance of ``jobs`` CPUs.
    jobs : int, optional
        CPUs of the local instance (default: every core); ignored with ``address``.
    keep_policies : bool
        As :class:`LocalExecutor`'s; the files are written on the node that ran the job.
    """

    name = "ray"

    def __init__(
        self, address: str | None = None, jobs: int | None = None, keep_policies: bool = False
    ):
        try:
            import ray  # noqa: F401
        except ImportError:
            raise AoiOptError(
                "the ray executor needs Ray, which is not installed:"
                " pip install 'aoi-opt[ray]' (or pip install ray), or use --executor local"
            ) from None
        if jobs is not None and jobs < 1:
            raise AoiOptError(f"--jobs: got {jobs}; must be >= 1")
        self.address = address
        self.jobs = jobs
        self.keep_policies = keep_policies

    def run(self, cells: Sequence[Cell], cell_dir: Path) -> Iterator[tuple[Cell, dict]]:
        """Yield ``(cell, record)`` as each Ray task finishes (the driver writes the records)."""
        if not cells:
            return
        import ray

        started_here = not ray.is_initialized()
        if started_here:
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if self.address is not None:
                kwargs["address"] = self.address
            else:
                kwargs["num_cpus"] = self.jobs or os.cpu_count() or 1
                env = {var: "1" for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
                kwargs["runtime_env"] = {"env_vars": env}
            ray.init(**kwargs)
        remote = ray.remote(num_cpus=1, max_retries=0)(run_job)
        work, keep = job_folders(cell_dir, self.keep_policies)  # on the node that runs the job
        t0 = time.perf_counter()
        pending: dict = {}
        try:
            pending = {remote.remote(job, work, keep): job for job in group_jobs(cells)}
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    job = pending.pop(ref)
                    try:
                        records = ray.get(ref)
                    except Exception as exc:  # worker crashed, node lost, ...
                        wall = time.perf_counter() - t0
                        records = [failed_record(cell, exc, wall) for cell in job]
                    yield from zip(job, records, strict=True)
        finally:
            for ref in pending:  # left only when stopped early (Ctrl-C)
                ray.cancel(ref, force=True)
            if started_here:
                ray.shutdown()


def make_executor(
    name: str, jobs: int | None = None, address: str | None = None, keep_policies: bool = False
):
    """The executor called ``name`` (:data:`EXECUTORS`)."""
    if name == "local":
        if address is not None:
            raise AoiOptError("--address needs --executor ray")
        return LocalExecutor(jobs, keep_policies=keep_policies)
    if name == "ray":
        return RayExecutor(address=address, jobs=jobs, keep_policies=keep_policies)
    raise AoiOptError(f"--executor: got {name!r}; allowed: {', '.join(EXECUTORS)}")


# ---------------------------------------------------------------------- the grid
@dataclass
class RunSummary:
    """What :func:`run_cells` did.

    Attributes
    ----------
    records : list of dict
        One record per cell, in the order of the cells given.
    ran : int
        Cells executed in this call.
    reused : int
        Cells whose finished record was found and kept.
    failed : list of str
        Keys of the cells whose record is ``failed``.
    wall_s : float
    missing : int
        Cells with no record after this call (not selected by ``only``, or stopped before
        they ran); a report over these records leaves them out.
    """

    records: list[dict]
    ran: int
    reused: int
    failed: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    missing: int = 0


_STATUSES = ("ok", "skipped", "failed")
#: Fields every record holds, with the JSON types allowed (``float`` also admits an integer).
_RECORD_FIELDS: dict[str, tuple[type, ...]] = {
    "study": (str,),
    "key": (str,),
    "task": (str,),
    "params": (dict,),
    "digest": (str,),
    "status": (str,),
    "error": (str, type(None)),
    "wall_s": (float, int, type(None)),
}


def record_problem(data: Any, cell: Cell | None = None) -> str | None:
    """Why ``data`` is not a valid record (of ``cell``, if given), or None when it is.

    A valid record has the format tag and version, every field of ``_RECORD_FIELDS`` with its
    type, a known status, a dict ``result`` when ``ok`` (holding the fields its task promises:
    :data:`studies.tasks.RESULT_FIELDS`) and a null one otherwise; given a cell, its digest,
    key and task must be the cell's.
    """
    if not isinstance(data, dict) or data.get("format") != CELL_FORMAT:
        return f"not a {CELL_FORMAT} record"
    if data.get("version") != CELL_VERSION:
        return f"record version {data.get('version')!r}; this aoi-opt reads {CELL_VERSION}"
    for name, kinds in _RECORD_FIELDS.items():
        if name not in data:
            return f"record field {name!r} is missing"
        if not isinstance(data[name], kinds) or isinstance(data[name], bool):
            return f"record field {name!r} is {type(data[name]).__name__}"
    if data["status"] not in _STATUSES:
        return f"record status {data['status']!r}; allowed: {', '.join(_STATUSES)}"
    if cell is not None:
        for name, want in (("digest", cell.digest), ("key", cell.key), ("task", cell.task)):
            if data[name] != want:
                return f"record {name} {data[name]!r} is not this cell's ({want!r})"
    result = data.get("result")
    if data["status"] != "ok":
        return None if result is None else "a record that is not ok must have a null result"
    if not isinstance(result, dict):
        return "an ok record must have a result object"
    return result_problem(data["task"], result)


def result_problem(task: str, result: dict) -> str | None:
    """Why ``result`` does not hold what ``task`` promises (:data:`studies.tasks.RESULT_FIELDS`)."""
    from .tasks import RESULT_FIELDS

    for name, kinds in RESULT_FIELDS.get(task, {}).items():
        if name not in result:
            return f"task {task!r} result lacks field {name!r}"
        value = result[name]
        if isinstance(value, bool) or not isinstance(value, kinds):
            return f"task {task!r} result field {name!r} is {type(value).__name__}"
        if isinstance(value, float) and not math.isfinite(value):
            return f"task {task!r} result field {name!r} is {value}"
    return None


def read_record(path: Path, cell: Cell | None = None) -> dict | None:
    """The valid record (of ``cell``, if given) at ``path``, or None (missing or invalid)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    return data if record_problem(data, cell) is None else None


_HELD: dict[Path, tuple[int, int]] = {}  # folder -> (open lock file descriptor, depth)


@contextmanager
def study_lock(out_dir: str | Path):
    """Hold the lock of study folder ``out_dir`` (``out_dir/.lock``) for the ``with`` body.

    Two studies on one folder would both run every cell and interleave their records; the
    second is refused at once. The kernel drops the lock when its holder dies (``flock``),
    so a killed study never leaves the folder locked. Re-entrant within one process.

    Raises
    ------
    AoiOptError
        If another process holds the lock.
    """
    folder = Path(out_dir).resolve()
    if folder in _HELD:
        fd, depth = _HELD[folder]
        _HELD[folder] = (fd, depth + 1)
        try:
            yield
        finally:
            fd, depth = _HELD[folder]
            _HELD[folder] = (fd, depth - 1)
        return
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / ".lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        _flock(fd, path)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        _HELD[folder] = (fd, 1)
        try:
            yield
        finally:
            del _HELD[folder]
    finally:
        os.close(fd)  # releases the lock


def _flock(fd: int, path: Path) -> None:
    try:
        import fcntl
    except ImportError:  # pragma: no cover (Windows): no lock, as before
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            holder = path.read_text().strip() or "?"
        except OSError:
            holder = "?"
        raise AoiOptError(
            f"study folder {path.parent} is in use by another study (pid {holder}, lock {path});"
            " wait for it to finish or use another --out"
        ) from None


def run_cells(
    cells: Iterable[Cell],
    out_dir: str | Path,
    executor=None,
    progress: bool = True,
    retry_failed: bool = True,
    log=None,
    only: Sequence[str] = (),
) -> RunSummary:
    """Run every cell that has no finished record under ``out_dir/cells`` and return all records.

    Parameters
    ----------
    cells : iterable of Cell
        Keys must be unique.
    out_dir : path
        Study folder; records go to ``out_dir/cells/<cell.filename>``.
    executor : LocalExecutor or RayExecutor, optional
        Default: ``LocalExecutor()`` (every core).
    progress : bool
        A tqdm bar over the cells on stderr.
    retry_failed : bool
        Rerun cells whose record says ``failed`` (default); False keeps those records.
    log : callable, optional
        Called with one line per finished cell (default: printed on stderr, through tqdm).
    only : sequence of str
        Key patterns (:func:`fnmatch.fnmatchcase`, e.g. ``"co-marl/*/s1"``): when given, only
        the cells whose key matches one of them run; the others' finished records are still
        returned (:func:`select_cells`).
    """
    cells = list(cells)
    keys = [c.key for c in cells]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})
        raise AoiOptError(f"duplicate cell keys: {', '.join(dup[:5])}")
    runnable = select_cells(cells, only)
    with study_lock(out_dir):
        return _run_cells(cells, runnable, Path(out_dir), executor, progress, retry_failed, log)


def select_cells(cells: Sequence[Cell], only: Sequence[str]) -> set[str]:
    """Keys of the ``cells`` that match one of the key patterns ``only`` (all when empty).

    Raises
    ------
    AoiOptError
        When a pattern matches no cell (naming it and an example key).
    """
    if not only:
        return {c.key for c in cells}
    chosen: set[str] = set()
    for pattern in only:
        hits = {c.key for c in cells if fnmatch.fnmatchcase(c.key, pattern)}
        if not hits:
            example = f"; keys look like {cells[0].key!r}" if cells else ""
            raise AoiOptError(f"--only: {pattern!r} matches no cell of this study{example}")
        chosen |= hits
    return chosen


def _run_cells(cells, runnable, out_dir, executor, progress, retry_failed, log) -> RunSummary:
    cell_dir = out_dir / "cells"
    cell_dir.mkdir(parents=True, exist_ok=True)
    executor = executor if executor is not None else LocalExecutor()
    records: dict[str, dict] = {}
    todo: list[Cell] = []
    for cell in cells:
        rec = read_record(cell_dir / cell.filename, cell)  # an invalid record reruns
        # A failed record is kept where it is not retried: by choice, or outside ``only``.
        keep_failed = not retry_failed or cell.key not in runnable
        if rec is not None and (
            rec.get("status") in _DONE or (rec.get("status") == "failed" and keep_failed)
        ):
            records[cell.key] = rec
        elif cell.key in runnable:
            todo.append(cell)
    reused = len(records)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=reused + len(todo),
            initial=reused,
            unit="cell",
            desc=cells[0].study if cells else "",
        )
    if log is None:

        def log(line: str) -> None:
            if bar is not None:
                bar.write(line, file=sys.stderr)
            else:
                print(line, file=sys.stderr)

    if reused:
        log(f"resuming: {reused} of {len(cells)} cells already done")
    if len(runnable) < len(cells):
        log(f"--only: {len(todo)} of the {len(cells) - reused} cells left to run are selected")
    t0 = time.perf_counter()
    n = reused
    try:
        for cell, rec in executor.run(todo, cell_dir):
            write_json_atomic(cell_dir / cell.filename, rec)
            records[cell.key] = rec
            n += 1
            line = f"[{n}/{len(cells)}] {rec['status']:<7} {cell.key}  {_secs(rec.get('wall_s'))}"
            if rec["status"] != "ok" and rec.get("error"):
                line += f"  ({rec['error'][:200]})"
            log(line)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    ordered = [records[c.key] for c in cells if c.key in records]
    failed = [r["key"] for r in ordered if r.get("status") == "failed"]
    missing = len(cells) - len(ordered)
    return RunSummary(ordered, n - reused, reused, failed, time.perf_counter() - t0, missing)


def _secs(x) -> str:
    return "?" if not isinstance(x, (int, float)) else f"{x:.1f}s"
