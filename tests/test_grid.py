"""Grid.steps_from, the one shortest-path computation on the grid, against networkx."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from aoi_opt.geometry import Grid


@pytest.mark.parametrize("seed", range(6))
def test_steps_from_equals_networkx_lengths(seed):
    rng = np.random.default_rng(seed)
    gx, gy = rng.integers(1, 8, size=2)
    no_fly = [(int(i), int(j)) for i, j in np.argwhere(rng.random((gx, gy)) < 0.25)]
    grid = Grid(gx, gy, 100.0, no_fly)
    free = np.flatnonzero(grid.allowed)
    if free.size == 0:
        assert not grid.is_connected()
        return
    sources = rng.choice(free, size=min(2, free.size), replace=False)
    graph = nx.grid_2d_graph(gx, gy)
    graph.remove_nodes_from(no_fly)
    want = np.full(grid.n_cells, np.inf)
    for src in sources:
        lengths = nx.single_source_shortest_path_length(graph, grid.cell(src))
        for cell, n in lengths.items():
            want[grid.flat(cell)] = min(want[grid.flat(cell)], n)
    np.testing.assert_array_equal(grid.steps_from(sources), want)
    assert grid.is_connected() == nx.is_connected(graph)
