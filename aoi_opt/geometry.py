"""The grid world: cells, the five moves, and the tables that make moves array lookups.

Cell ``(i, j)`` with ``0 <= i < grid_x`` and ``0 <= j < grid_y`` has its centre at
``((i - (grid_x - 1) / 2) * L_c, (j - (grid_y - 1) / 2) * L_c)`` metres. North is ``+j``,
east is ``+i``. Cells are numbered ``flat = i * grid_y + j``.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

__all__ = [
    "MOVES",
    "MOVE_NAMES",
    "HOVER",
    "N_MOVES",
    "Grid",
]

#: Move names in the order of the paper's eq. (directions): north, south, east, west, hover.
MOVE_NAMES: tuple[str, ...] = ("N", "S", "E", "W", "H")
#: Cell offsets ``(di, dj)`` of each move, shape ``(5, 2)``.
MOVES = np.array([(0, 1), (0, -1), (1, 0), (-1, 0), (0, 0)], dtype=np.int64)
HOVER = 4
N_MOVES = 5


class Grid:
    """Cells of a ``grid_x`` x ``grid_y`` world minus a no-fly set, with move tables.

    Parameters
    ----------
    grid_x, grid_y : int
        Number of cells along x (east) and y (north).
    cell_side : float
        Side ``L_c`` of a cell, metres.
    no_fly : iterable of (i, j)
        Cells that no UAV may enter.

    Attributes
    ----------
    n_cells : int
        ``grid_x * grid_y``.
    centres : ndarray, shape (n_cells, 2)
        Cell centres, metres.
    next_cell : ndarray of int64, shape (n_cells, 5)
        Flat cell reached by each move; an illegal move maps to the cell itself (hover).
    legal : ndarray of bool, shape (n_cells, 5)
        Whether each move stays on the grid and out of the no-fly set. Hover is always legal.
    allowed : ndarray of bool, shape (n_cells,)
        Cells outside the no-fly set.
    """

    def __init__(self, grid_x: int, grid_y: int, cell_side: float, no_fly: Iterable = ()):
        self.grid_x = int(grid_x)
        self.grid_y = int(grid_y)
        self.cell_side = float(cell_side)
        self.n_cells = self.grid_x * self.grid_y
        ii, jj = np.meshgrid(np.arange(self.grid_x), np.arange(self.grid_y), indexing="ij")
        self.coords = np.stack([ii.ravel(), jj.ravel()], axis=1)  # (n_cells, 2), (i, j)
        offset = np.array([(self.grid_x - 1) / 2, (self.grid_y - 1) / 2])
        self.centres = (self.coords - offset) * self.cell_side
        self.allowed = np.ones(self.n_cells, dtype=bool)
        for cell in no_fly:
            self.allowed[self.flat(cell)] = False

        target = self.coords[:, None, :] + MOVES[None, :, :]  # (n_cells, 5, 2)
        on_grid = (
            (target[..., 0] >= 0)
            & (target[..., 0] < self.grid_x)
            & (target[..., 1] >= 0)
            & (target[..., 1] < self.grid_y)
        )
        target_flat = np.where(
            on_grid, target[..., 0] * self.grid_y + target[..., 1], np.arange(self.n_cells)[:, None]
        )
        self.legal = on_grid & self.allowed[target_flat]
        self.legal[:, HOVER] = True
        self.next_cell = np.where(self.legal, target_flat, np.arange(self.n_cells)[:, None])

    def flat(self, cell) -> int:
        """Flat index of cell ``(i, j)``."""
        i, j = int(cell[0]), int(cell[1])
        return i * self.grid_y + j

    def cell(self, flat: int) -> tuple[int, int]:
        """``(i, j)`` of a flat cell index."""
        return int(flat) // self.grid_y, int(flat) % self.grid_y

    def contains(self, cell) -> bool:
        """Whether ``(i, j)`` lies on the grid (no-fly cells included)."""
        return 0 <= cell[0] < self.grid_x and 0 <= cell[1] < self.grid_y

    def bs_cell(self) -> tuple[int, int]:
        """The cell holding the BS at ``(0, 0)``: the centre cell, ``floor((n - 1) / 2)`` if even."""
        return (self.grid_x - 1) // 2, (self.grid_y - 1) // 2

    def steps_from(self, cells) -> np.ndarray:
        """Fewest moves from the nearest of ``cells`` to every cell, shape (n_cells,).

        The one shortest-path computation on the grid: a breadth-first search through legal
        moves (so never into a no-fly cell), one vectorised layer per move. ``cells`` are flat
        indices; a cell no path reaches gets ``inf``. The graph planner keeps networkx for its
        paths, where whole paths rather than their lengths are wanted.
        """
        steps = np.full(self.n_cells, np.inf)
        frontier = np.unique(np.asarray(cells, dtype=np.int64))
        steps[frontier] = 0.0
        depth = 0
        while frontier.size:
            depth += 1
            reached = self.next_cell[frontier][self.legal[frontier]]
            frontier = np.unique(reached[np.isinf(steps[reached])])
            steps[frontier] = depth
        return steps

    def is_connected(self) -> bool:
        """Whether every allowed cell can reach every other one through allowed cells."""
        free = np.flatnonzero(self.allowed)
        if free.size == 0:
            return False
        # Moves are symmetric and never enter a no-fly cell: one search from any free cell.
        return bool(np.isfinite(self.steps_from(free[:1])[free]).all())
