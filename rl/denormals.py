"""Float32 denormals flushed to zero while training: the same steps, without the slow path.

Adam's first moment of a weight whose gradient is zero for a while (a ReLU unit that no
sample of the batch activates) decays by beta_1 = 0.9 per step and passes through the
float32 denormal range (below 1.18e-38) on its way to zero. On x86 CPUs an arithmetic
operation on a denormal takes a microcode path tens of times slower than a normal one, so
a few thousand such entries make the fused Adam step several times longer: measured on
this project's machine, the authors' setting (256-256, batch 32) spent half of its time in
Adam (1.1 ms per step instead of 0.14), and Co-MARL at U = 10 with the defaults ran 1.36
times faster with denormals flushed (``python benchmarks/bench_training.py`` prints both).

Flushing (x86's FTZ and DAZ flags, :func:`torch.set_flush_denormal`) treats those values
as zero. A value below 1.18e-38 changes an update by less than ``lr * 1.18e-38 / eps``
(about 1e-34 at the defaults), so the learning is the same; the bits of a run differ from
an unflushed one where a denormal occurred (a run is still reproducible with either
setting: :attr:`rl.config.TrainConfig.flush_denormals`).

The flags belong to a CPU thread: :func:`denormals_flushed` sets them on the calling thread
for the duration of a block and restores what was there. torch's intra-op worker threads
take the flags of the thread that creates them and keep them: ``aoi-opt train`` flushes
from its start, before torch starts them, so that all its threads flush; a program that
started torch's threads before training with several threads gets the speed-up only on the
work its own thread runs (with one thread, the default, that is all of it).
:func:`flush_denormals_for_new_threads` switches flushing on for good (the benchmarks).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch

__all__ = ["denormals_flushed", "flush_denormals_for_new_threads", "flushing_denormals"]

#: A float32 denormal: zero on a thread that flushes them, itself elsewhere.
_PROBE = 1e-39


def flushing_denormals() -> bool:
    """Whether the calling thread flushes float32 denormals to zero (a one-element probe:
    torch has no getter for the flags)."""
    return torch.tensor([_PROBE], dtype=torch.float32).mul_(1.0).item() == 0.0


@contextmanager
def denormals_flushed(on: bool = True) -> Iterator[None]:
    """Flush float32 denormals on the calling thread inside the block (``on``; ``False``: a
    block without flushing), then restore the thread's previous setting."""
    before = flushing_denormals()
    if on != before:
        torch.set_flush_denormal(on)
    try:
        yield
    finally:
        if on != before:
            torch.set_flush_denormal(before)


def flush_denormals_for_new_threads() -> bool:
    """Switch flushing on for the calling thread and the threads it creates from now on
    (torch's worker pool, when it does not exist yet). Returns whether the CPU supports it."""
    return bool(torch.set_flush_denormal(True))
