"""The child side of :class:`studies.runner.LocalExecutor`: a process that runs jobs one by one.

The driver starts ``python -m studies.worker PARENT_PID`` with pipes on stdin and stdout and
sends one JSON line per job (one cell, or the cells that run together, see
:func:`studies.runner.group_jobs`)::

    {"cells": [{"study": ..., "key": ..., "task": ..., "config": ...}, ...],
     "paths": ["OUT/cells/F.json", ...], "work": "OUT/work", "keep": "OUT/policies" or null}

The worker runs the job (:func:`studies.runner.run_job`; a job of seeds trained together keeps
its checkpoints under ``work`` while it runs and resumes from them, and writes its trained
networks under ``keep`` when that is given), writes each record to its path atomically
*itself*, so that a finished job survives the death of the driver, and answers
one JSON line ``{"keys": [KEY, ...]}`` (with ``"interrupted": true`` when the job was
stopped by SIGTERM or Ctrl-C, after which it exits with status 130 and writes no record; a
training run stopped so has written an exact checkpoint first). End of input
ends it. Whatever a cell prints goes to stderr: stdout is kept for the answers.

The worker dies with its driver: on Linux the kernel sends it SIGKILL when the driver exits
(``prctl(PR_SET_PDEATHSIG)``), and everywhere a watchdog thread exits it when its parent
process changes, so a ``kill -9`` of ``aoi-opt study`` leaves no worker running.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time

from .cells import INTERRUPTED_STATUS

__all__ = ["main", "die_with_parent"]

_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent_pid: int, poll_s: float = 0.5) -> None:
    """Make this process exit as soon as process ``parent_pid`` is gone."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover (no libc prctl): the watchdog stays
            pass
    if os.getppid() != parent_pid:  # the parent died before the line above took effect
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Serve cells from stdin until it closes (module docstring)."""
    argv = sys.argv[1:] if argv is None else argv
    die_with_parent(int(argv[0]))
    # SIGTERM (from the driver, studies.stopping) stops a job as Ctrl-C does; a training run
    # replaces this handler while it runs, to stop after its batch with a checkpoint.
    signal.signal(signal.SIGTERM, _interrupt)
    # Answers go to the original stdout; anything a cell prints goes to stderr.
    answers = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)

    from aoi_opt.io import write_json_atomic

    from .cells import Cell
    from .runner import run_job

    for line in sys.stdin:
        msg = json.loads(line)
        job = [Cell(**cell) for cell in msg["cells"]]
        keys = [cell.key for cell in job]
        try:
            records = run_job(job, msg.get("work"), msg.get("keep"))
        except KeyboardInterrupt:
            answers.write(json.dumps({"keys": keys, "interrupted": True}) + "\n")
            return INTERRUPTED_STATUS
        for path, record in zip(msg["paths"], records, strict=True):
            write_json_atomic(path, record)
        answers.write(json.dumps({"keys": keys}) + "\n")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # Ctrl-C between cells: the driver reports it
        sys.exit(INTERRUPTED_STATUS)
