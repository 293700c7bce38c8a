"""Ctrl-C during training: the first asks the trainer to stop after the running batch of
episodes (an exact checkpoint follows), the second stops at once (:class:`rl.trainer.Trainer`)."""

from __future__ import annotations

import signal
import sys
import threading

__all__ = ["install_sigint"]


def install_sigint(stop: dict):
    """First Ctrl-C asks to stop after the running batch; the second interrupts at once.

    A process started with SIGINT ignored (``nohup``, a background job of a script) keeps
    ignoring it, as Python itself does. The notice goes to stderr, so that stdout keeps
    only what the command prints (``--json``)."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        return lambda: None

    def handler(signum, frame):
        if stop["requested"]:
            raise KeyboardInterrupt
        stop["requested"] = True
        print(
            "\nstopping after this batch of episodes (Ctrl-C again to stop at once)",
            file=sys.stderr,
            flush=True,
        )

    previous = signal.signal(signal.SIGINT, handler)
    return lambda: signal.signal(signal.SIGINT, previous)
