"""Stopping a study gracefully: Ctrl-C or SIGTERM to the driver reaches every busy worker once.

The workers of :class:`studies.runner.LocalExecutor` run in process groups of their own, so a
terminal's Ctrl-C (sent to the whole foreground process group) reaches only the driver, and
the driver decides what each worker is told: on the first Ctrl-C or SIGTERM it sends SIGTERM to
every busy worker, whose training run then stops after its running batch of episodes and
writes an exact checkpoint into the job's workspace (:mod:`rl.train_signals`), so the next run
of the study resumes there instead of from the last periodic checkpoint. A second signal is
passed on too (the runs stop at once). Workers that have not answered ``grace_s`` seconds after
the first signal are stopped without waiting.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable, Iterable
from contextlib import contextmanager

from aoi_opt.stop_signals import install_stop_handler

__all__ = ["StopRequest"]


class StopRequest:
    """The driver's view of Ctrl-C and SIGTERM while cells run.

    Parameters
    ----------
    busy_pids : callable
        Returns the process ids of the workers running a job now.
    grace_s : float
        Seconds the busy workers get to stop after the first signal.
    """

    def __init__(self, busy_pids: Callable[[], Iterable[int]], grace_s: float = 120.0):
        self.busy_pids = busy_pids
        self.grace_s = float(grace_s)
        self.signals = 0
        self.first_at: float | None = None

    @property
    def requested(self) -> bool:
        return self.first_at is not None

    def request(self) -> None:
        """Stop without a signal (a worker reported an interrupted job): tell the others."""
        if not self.requested:
            self._handle(signal.SIGTERM, None)

    def expired(self) -> bool:
        """Whether the grace period after the first signal is over."""
        return self.requested and time.monotonic() - self.first_at > self.grace_s

    def _handle(self, signum, frame) -> None:
        self.signals += 1
        if self.first_at is None:
            self.first_at = time.monotonic()
        for pid in self.busy_pids():
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:  # it ended just now: its answer says how
                pass

    @contextmanager
    def installed(self):
        """Handle SIGINT and SIGTERM inside the block
        (:func:`aoi_opt.stop_signals.install_stop_handler`), then put the previous handlers
        back."""
        restore = install_stop_handler(self._handle)
        try:
            yield self
        finally:
            restore()
