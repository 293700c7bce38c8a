"""Errors that aoi-opt raises for bad input.

Every error names the offending field and what is allowed, so that the CLI can print it as
one line and exit with status 2.
"""

from __future__ import annotations

__all__ = ["AoiOptError", "FieldError", "ScenarioError", "InstanceFileError", "IllegalPlanError"]


class AoiOptError(ValueError):
    """Base class of every input error raised by aoi-opt."""


class FieldError(AoiOptError):
    """A value is of the wrong type or out of its allowed range.

    The message reads ``field: message``; a subclass for one kind of field sets ``kind`` and
    reads ``kind 'field': message``.

    Attributes
    ----------
    field : str
        Name of the field, option or setting at fault.
    """

    kind = ""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(
            f"{self.kind} '{field}': {message}" if self.kind else f"{field}: {message}"
        )


class ScenarioError(FieldError):
    """A scenario field is unknown or out of its allowed range."""

    kind = "scenario field"


class InstanceFileError(AoiOptError):
    """An instance or plan file is missing, malformed, or of an unknown format version."""


class IllegalPlanError(AoiOptError):
    """A plan asks a UAV for an illegal move or an unknown cluster.

    Attributes
    ----------
    frame : int
        Zero-based frame index of the first illegal decision.
    uav : int
        Zero-based UAV index.
    """

    def __init__(self, frame: int, uav: int, message: str):
        self.frame = frame
        self.uav = uav
        super().__init__(f"plan frame {frame}, UAV {uav}: {message}")
