"""Study tasks that misbehave on request, for the fault tests (importable by worker processes).

Each run appends the cell's index to ``params["log"]`` and writes the worker's pid to
``params["pids"]/<i>``, then does what ``params["action"]`` asks: ``"exit"`` (``os._exit(3)``),
``"kill"`` (SIGKILL to itself), ``"hang"`` (sleep while the file ``params["hold"]`` exists, at
most a minute) or nothing.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path


def fault_task(params: dict) -> dict:
    i = params["i"]
    with open(params["log"], "a") as fh:
        fh.write(f"{i}\n")
    Path(params["pids"], str(i)).write_text(str(os.getpid()))
    action = params.get("action", {}).get(str(i))
    if action == "exit":
        os._exit(3)
    if action == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    if action == "hang":
        deadline = time.monotonic() + 60
        while Path(params["hold"]).exists() and time.monotonic() < deadline:
            time.sleep(0.05)
    return {"i": i}
