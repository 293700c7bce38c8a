"""Run a grid of cells: locally on all cores or on a Ray cluster, resumable, failure-tolerant.

Running one cell (:func:`run_cell`) calls its task and wraps the result in a *record*: the
spec (study, key, task, params), ``status`` (``"ok"``, ``"skipped"`` when the task declines a
setting by raising :class:`CellSkipped`, or ``"failed"`` with the error and its traceback
text), wall time, the package version (``aoi_opt.__version__``), Python version, host and
process. A task error never escapes :func:`run_cell`; only Ctrl-C does.

:func:`run_cells` skips every cell whose result file ``OUT/cells/<cell.filename>`` already
holds an ``ok`` or ``skipped`` record (and, unless ``retry_failed=False``, reruns failed ones),
hands the rest to an executor, and writes each record the moment it comes back, atomically
(:func:`aoi_opt.io.write_json_atomic`). A sweep that is stopped or crashes therefore resumes
where it stopped, and one failing cell costs nothing but itself. Records are written by the
driver process, so on a cluster they land on the machine that runs ``aoi-opt study``.

Executors
---------
``local`` (:class:`LocalExecutor`)
    ``jobs`` worker processes (default: every core) of a ``spawn`` process pool, one cell per
    task, each worker limited to one BLAS/torch thread; ``jobs=1`` runs the cells in this
    process, one after the other.
``ray`` (:class:`RayExecutor`)
    One Ray task (one CPU) per cell, on a local Ray instance of ``jobs`` CPUs or on the
    cluster at ``address`` (e.g. ``"auto"`` or ``"ray://head:10001"``). Ray is an optional
    extra (``pip install 'aoi-opt[ray]'``) imported only here; every node needs aoi-opt
    installed.
"""

from __future__ import annotations

import importlib
import json
import os
import platform
import socket
import sys
import time
import traceback
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from aoi_opt import __version__
from aoi_opt.errors import AoiOptError
from aoi_opt.io import write_json_atomic

from .cells import Cell, jsonable

__all__ = [
    "CELL_FORMAT",
    "CellSkipped",
    "run_cell",
    "failed_record",
    "resolve_task",
    "LocalExecutor",
    "RayExecutor",
    "make_executor",
    "EXECUTORS",
    "RunSummary",
    "run_cells",
    "read_record",
]

#: ``format`` tag of a cell record file.
CELL_FORMAT = "aoi-opt/study-cell"
CELL_VERSION = 1
#: Executor names accepted by :func:`make_executor`.
EXECUTORS = ("local", "ray")
_DONE = ("ok", "skipped")


class CellSkipped(Exception):
    """Raised by a task that does not apply to its setting (recorded as ``status="skipped"``)."""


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


def _error_text(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# ---------------------------------------------------------------------- executors
def _worker_init() -> None:  # pragma: no cover (runs in the worker processes)
    # One thread per worker: the cells are the parallelism. Set before torch/numpy BLAS load.
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _wait_first(futures):
    from concurrent.futures import FIRST_COMPLETED, wait

    return wait(list(futures), return_when=FIRST_COMPLETED)


class LocalExecutor:
    """Cells on this machine: a process pool of ``jobs`` workers, or in-process for ``jobs=1``.

    Parameters
    ----------
    jobs : int, optional
        Worker processes; default ``os.cpu_count()``.
    """

    name = "local"

    def __init__(self, jobs: int | None = None):
        if jobs is not None and jobs < 1:
            raise AoiOptError(f"--jobs: got {jobs}; must be >= 1")
        self.jobs = jobs or os.cpu_count() or 1

    def run(self, cells: Sequence[Cell]) -> Iterator[tuple[Cell, dict]]:
        """Yield ``(cell, record)`` as each cell finishes (in completion order)."""
        if not cells:
            return
        if self.jobs == 1 or len(cells) == 1:
            for cell in cells:
                yield cell, run_cell(cell)
            return
        from concurrent.futures.process import BrokenProcessPool

        pool = self._pool(min(self.jobs, len(cells)))
        unfinished: list[Cell] = []
        try:
            pending = {pool.submit(run_cell, cell): cell for cell in cells}
            while pending:
                done, _ = _wait_first(pending)
                for fut in done:
                    cell = pending.pop(fut)
                    try:
                        record = fut.result()
                    except BrokenProcessPool:
                        # A worker died (segfault, out of memory, os._exit): every cell in
                        # flight fails with it, so run those again one process each.
                        unfinished = [cell, *pending.values()]
                        pending = {}
                        break
                    except Exception as exc:  # e.g. a result that cannot be pickled
                        record = failed_record(cell, exc)
                    yield cell, record
        finally:
            pool.shutdown(wait=False, cancel_futures=True)
        if unfinished:
            yield from self._isolated(unfinished)

    def _pool(self, workers: int):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        return ProcessPoolExecutor(
            max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_worker_init
        )

    def _isolated(self, cells: Sequence[Cell]) -> Iterator[tuple[Cell, dict]]:
        """Each cell in a fresh one-worker pool (``jobs`` at a time): a crash costs one cell."""
        from concurrent.futures.process import BrokenProcessPool

        queue = list(cells)
        running: dict = {}
        try:
            while queue or running:
                while queue and len(running) < self.jobs:
                    cell = queue.pop(0)
                    pool = self._pool(1)
                    running[pool.submit(run_cell, cell)] = (cell, pool, time.perf_counter())
                done, _ = _wait_first(running)
                for fut in done:
                    cell, pool, t0 = running.pop(fut)
                    try:
                        record = fut.result()
                    except BrokenProcessPool:
                        died = BrokenProcessPool(
                            "the worker process running this cell died (crash, out of memory or"
                            " exit) before returning a result"
                        )
                        record = failed_record(cell, died, time.perf_counter() - t0)
                    except Exception as exc:
                        record = failed_record(cell, exc, time.perf_counter() - t0)
                    pool.shutdown(wait=False)
                    yield cell, record
        finally:
            for _cell, pool, _t0 in running.values():
                pool.shutdown(wait=False, cancel_futures=True)


class RayExecutor:
    """Cells as Ray tasks on a local Ray instance or an existing cluster.

    Parameters
    ----------
    address : str, optional
        Cluster address for ``ray.init`` (``"auto"``, ``"ray://host:10001"``); None starts a
        local instance of ``jobs`` CPUs.
    jobs : int, optional
        CPUs of the local instance (default: every core); ignored with ``address``.
    """

    name = "ray"

    def __init__(self, address: str | None = None, jobs: int | None = None):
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

    def run(self, cells: Sequence[Cell]) -> Iterator[tuple[Cell, dict]]:
        """Yield ``(cell, record)`` as each Ray task finishes."""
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
        remote = ray.remote(num_cpus=1, max_retries=0)(run_cell)
        t0 = time.perf_counter()
        pending: dict = {}
        try:
            pending = {remote.remote(cell): cell for cell in cells}
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    cell = pending.pop(ref)
                    try:
                        record = ray.get(ref)
                    except Exception as exc:  # worker crashed, node lost, ...
                        record = failed_record(cell, exc, time.perf_counter() - t0)
                    yield cell, record
        finally:
            for ref in pending:  # left only when stopped early (Ctrl-C)
                ray.cancel(ref, force=True)
            if started_here:
                ray.shutdown()


def make_executor(name: str, jobs: int | None = None, address: str | None = None):
    """The executor called ``name`` (:data:`EXECUTORS`)."""
    if name == "local":
        if address is not None:
            raise AoiOptError("--address needs --executor ray")
        return LocalExecutor(jobs)
    if name == "ray":
        return RayExecutor(address=address, jobs=jobs)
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
    """

    records: list[dict]
    ran: int
    reused: int
    failed: list[str] = field(default_factory=list)
    wall_s: float = 0.0


def read_record(path: Path) -> dict | None:
    """The cell record at ``path``, or None if it is missing or not a record."""
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    if not isinstance(data, dict) or data.get("format") != CELL_FORMAT:
        return None
    return data


def run_cells(
    cells: Iterable[Cell],
    out_dir: str | Path,
    executor=None,
    progress: bool = True,
    retry_failed: bool = True,
    log=None,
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
    """
    cells = list(cells)
    keys = [c.key for c in cells]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})
        raise AoiOptError(f"duplicate cell keys: {', '.join(dup[:5])}")
    cell_dir = Path(out_dir) / "cells"
    cell_dir.mkdir(parents=True, exist_ok=True)
    executor = executor if executor is not None else LocalExecutor()
    records: dict[str, dict] = {}
    todo: list[Cell] = []
    for cell in cells:
        rec = read_record(cell_dir / cell.filename)
        if rec is not None and (
            rec.get("status") in _DONE or (rec.get("status") == "failed" and not retry_failed)
        ):
            records[cell.key] = rec
        else:
            todo.append(cell)
    reused = len(records)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=len(cells), initial=reused, unit="cell", desc=cells[0].study if cells else ""
        )
    if log is None:

        def log(line: str) -> None:
            if bar is not None:
                bar.write(line, file=sys.stderr)
            else:
                print(line, file=sys.stderr)

    if reused:
        log(f"resuming: {reused} of {len(cells)} cells already done")
    t0 = time.perf_counter()
    n = reused
    try:
        for cell, rec in executor.run(todo):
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
    return RunSummary(ordered, n - reused, reused, failed, time.perf_counter() - t0)


def _secs(x) -> str:
    return "?" if not isinstance(x, (int, float)) else f"{x:.1f}s"
