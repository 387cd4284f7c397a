"""Neighbour search through ``wp.HashGrid``.

The grid's cell size equals the search radius 2 h_max, so a query scans 3^d cells. The
hash grid's dimensions are chosen per problem dimension: a 1D rod gets all its cells along x
instead of 128 cells hashed over and over.
"""

from __future__ import annotations

import warp as wp


class NeighborGrid:
    """A hash grid for particle positions (a ``wp.array`` of 3-vectors).

    Args:
        dimension: 1, 2 or 3.
        cell_size: the grid's cell width in m (the search radius).
        grid_cells: cells per axis in 3D; 1D uses grid_cells^3 along x, 2D grid_cells^1.5 per axis.
        precision: "float32" or "float64" (the grid's coordinate type).
    """

    def __init__(self, dimension: int, cell_size: float, grid_cells: int, n: int, precision: str, device):
        total = grid_cells ** 3
        if dimension == 1:
            dims = (total, 1, 1)
        elif dimension == 2:
            side = int(round(total ** 0.5))
            dims = (side, side, 1)
        else:
            dims = (grid_cells,) * 3
        dtype = wp.float32 if precision == "float32" else wp.float64
        self.grid = wp.HashGrid(*dims, device=device, dtype=dtype)
        self.grid.reserve(n)
        self.cell_size = float(cell_size)

    @property
    def id(self):
        return self.grid.id

    def build(self, positions: wp.array) -> None:
        self.grid.build(positions, self.cell_size)
