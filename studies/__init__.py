"""Experiments, sweeps and figures that reproduce the paper and go past it.

``aoi-opt study NAME`` (or ``python -m studies NAME``) runs one study: ``optimality-gap``,
``trajectories``, ``fig-rate``, ``fig-uavs`` or ``table-complexity``. A study is a grid of
independent cells (:mod:`studies.cells`) run by :mod:`studies.runner` on all local cores or on
Ray, resumable cell by cell; :func:`studies.base.run_study` runs one end to end.
"""

from .base import StudyOptions, run_study, study_names
from .cells import Cell
from .runner import CellSkipped, run_cell, run_cells

__all__ = [
    "Cell",
    "CellSkipped",
    "StudyOptions",
    "run_cell",
    "run_cells",
    "run_study",
    "study_names",
]
