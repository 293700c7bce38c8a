"""Ctrl-C and SIGTERM, the two signals that ask long work to stop: one place that installs a
handler for both and puts the previous ones back.

A signal the process was started with ignored (a background job of a script ignores SIGINT,
``nohup`` SIGHUP) stays ignored, as Python itself does; handlers are set in the main thread
only (Python allows no other)."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable

__all__ = ["STOP_SIGNALS", "install_stop_handler"]

#: The signals that ask long work (a training run, a study) to stop.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def install_stop_handler(handler: Callable) -> Callable[[], None]:
    """Make ``handler(signum, frame)`` handle every signal of :data:`STOP_SIGNALS` that is not
    ignored; returns the function that puts the previous handlers back (a no-op outside the
    main thread, where nothing is installed)."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = {
        signum: signal.signal(signum, handler)
        for signum in STOP_SIGNALS
        if signal.getsignal(signum) is not signal.SIG_IGN
    }

    def restore() -> None:
        for signum, old in previous.items():
            signal.signal(signum, old)

    return restore
