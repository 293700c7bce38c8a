"""Memory guards: estimate what a size will hold before allocating it, and refuse what won't fit.

A size the validator allows (a 1000 x 1000 grid, a million devices, a billion episodes) can
still need more memory than the machine has. Each place that allocates in proportion to such
a size first calls :func:`require_memory` with its estimate, which raises
:class:`ResourceError` (one CLI line, exit 2) naming the estimate, the limit and the field to
lower, instead of swapping for minutes and being killed.

The limit is ``AOI_OPT_MEMORY_LIMIT`` (bytes, or with a suffix: ``512M``, ``8G``) when that
is set, else the memory available now (``MemAvailable`` of ``/proc/meminfo``; half of the
physical memory where that cannot be read).
"""

from __future__ import annotations

import os

from .errors import AoiOptError

__all__ = [
    "ResourceError",
    "memory_limit",
    "require_memory",
    "format_bytes",
    "instance_memory",
    "require_instance_memory",
    "MEMORY_ENV",
]

#: Environment variable that sets the memory limit.
MEMORY_ENV = "AOI_OPT_MEMORY_LIMIT"
_SUFFIX = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}
_FLOAT = 8  # bytes of one float64 / int64


class ResourceError(AoiOptError):
    """A size would need more memory than the limit allows."""


def format_bytes(n: float) -> str:
    """``n`` bytes as ``"4.5 GiB"``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    raise AssertionError  # pragma: no cover


def memory_limit() -> int:
    """The memory limit in bytes (module docstring)."""
    text = os.environ.get(MEMORY_ENV, "").strip()
    if text:
        scale = _SUFFIX.get(text[-1].upper(), 1)
        number = text[:-1] if text[-1].upper() in _SUFFIX else text
        try:
            value = float(number) * scale
        except ValueError:
            raise AoiOptError(
                f"{MEMORY_ENV}: got {text!r}; must be a number of bytes, e.g. 512M or 8G"
            ) from None
        if not value > 0:
            raise AoiOptError(f"{MEMORY_ENV}: got {text!r}; must be > 0")
        return int(value)
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
    except (ValueError, OSError, AttributeError):  # pragma: no cover (no sysconf)
        return 8 << 30


def require_memory(nbytes: float, what: str, lower: str) -> None:
    """Refuse work estimated to need ``nbytes`` if that is over :func:`memory_limit`.

    Parameters
    ----------
    nbytes : float
        The estimate, in bytes.
    what : str
        What would need it (``"the instance's channel tables"``).
    lower : str
        What to lower to fit (``"grid_x, grid_y or devices"``).

    Raises
    ------
    ResourceError
    """
    limit = memory_limit()
    if nbytes > limit:
        raise ResourceError(
            f"{what} would need about {format_bytes(nbytes)} of memory (estimate), over the"
            f" limit of {format_bytes(limit)} (the memory available, or {MEMORY_ENV});"
            f" lower {lower}"
        )


def instance_memory(scenario, clustering: bool = True) -> int:
    """Peak bytes of realising ``scenario`` and building its tables (estimate).

    The balanced clustering solves a ``D x D`` assignment (left out with
    ``clustering=False``, for an instance read from a file); the channel table of every device
    from every cell is ``n_cells x D`` (with a broadcast ``n_cells x D x 2`` intermediate); the
    cluster one-hot is ``D x C``; the cluster power table ``n_cells x C``.
    """
    n, d, c = scenario.n_cells, scenario.devices, scenario.n_clusters
    tables = 3 * n * d + d * c + 2 * n * c
    return _FLOAT * max(d * d + d * c if clustering else 0, tables)


def require_instance_memory(scenario, clustering: bool = True) -> None:
    """:func:`require_memory` for an instance of ``scenario`` (:func:`instance_memory`)."""
    s = scenario
    require_memory(
        instance_memory(s, clustering),
        f"an instance of {s.devices} devices on {s.grid_x} x {s.grid_y} cells ({s.n_clusters} clusters)",
        "devices, grid_x or grid_y",
    )
