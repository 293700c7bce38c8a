"""Stopping a training run: Ctrl-C or SIGTERM.

The first asks the trainer to stop after the running batch of episodes (an exact checkpoint
follows), the second stops at once (:class:`rl.trainer.Trainer`). SIGTERM counts like Ctrl-C,
so that a run in the background (``nohup``, a study's worker, a batch scheduler's ``kill``) can
be stopped without losing the episodes since its last checkpoint."""

from __future__ import annotations

import signal
import sys

from aoi_opt.stop_signals import install_stop_handler

__all__ = ["install_stop_signals"]


def install_stop_signals(stop: dict):
    """Handle Ctrl-C and SIGTERM: the first asks to stop after the running batch (sets
    ``stop["requested"]``), the second raises KeyboardInterrupt at once. Returns a function
    that puts the previous handlers back (:func:`aoi_opt.stop_signals.install_stop_handler`:
    a signal the process was started with ignored stays ignored). The notice goes to stderr,
    so that stdout keeps only what the command prints (``--json``)."""

    def handler(signum, frame):
        if stop["requested"]:
            raise KeyboardInterrupt
        stop["requested"] = True
        name = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
        print(
            f"\n{name}: stopping after this batch of episodes (again to stop at once)",
            file=sys.stderr,
            flush=True,
        )

    return install_stop_handler(handler)
