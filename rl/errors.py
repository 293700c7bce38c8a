"""Errors of the learning side; each is an :class:`aoi_opt.errors.AoiOptError` naming its field."""

from __future__ import annotations

from aoi_opt.errors import AoiOptError, FieldError

__all__ = ["RLConfigError", "ActionSpaceTooLarge", "CheckpointError"]


class RLConfigError(FieldError):
    """A learner or training setting is unknown or out of its allowed range."""

    kind = "setting"


class ActionSpaceTooLarge(RLConfigError):
    """C-RL's joint action space ``(5C)^U`` is larger than this machine is allowed to hold."""


class CheckpointError(AoiOptError):
    """A checkpoint file is missing, malformed, or does not fit the instance it is used on."""
