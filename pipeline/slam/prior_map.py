"""A saved floor map that a new session tracks against and extends only where it is new.

A site keeps one map per floor (issue 12). A later session localizes in it and matches every
scan against it; what that session sees is inserted into the same grid, but only into cells the
saved map did not know: walls, free space and sub-cell hit positions that were observed before
stay exactly as saved. People walking past, a door left open, furniture moved since cannot
erode or rewrite the map every earlier survey was labelled in; a new room entered through a
door is added.

`PriorMapGrid(grid)` wraps a copy of a saved `OccupancyGrid`; `grid_from_pixels` makes one from
a map_server trinary image (a map without the matcher's own data: no sub-cell positions).
"""

from __future__ import annotations

import numpy as np

from pipeline.grid import GridSpec
from pipeline.slam.occupancy import OccupancyGrid

__all__ = ["PriorMapGrid", "grid_from_pixels"]


class PriorMapGrid(OccupancyGrid):
    """An occupancy grid seeded with a saved map whose known cells never change.

    Args:
        prior: the saved map (copied; the original is not modified).
    """

    def __init__(self, prior: OccupancyGrid) -> None:
        super().__init__(prior.resolution, prior.l_occ, prior.l_free, prior.l_min, prior.l_max,
                         prior.grow_m, prior.free_margin)
        self.x0, self.y0 = prior.x0, prior.y0
        self.log = prior.log.copy()
        self._hit_sum = prior._hit_sum.copy()
        self._hit_n = prior._hit_n.copy()
        self._prior = prior.known()
        self._freeze()
        self.revision = prior.revision + 1

    def _freeze(self) -> None:
        """Remember the saved values of the prior's cells (after every growth of the grid)."""
        self._prior_idx = np.flatnonzero(self._prior)
        self._prior_log = self.log.reshape(-1)[self._prior_idx].copy()
        self._prior_sum = self._hit_sum.reshape(-1, 2)[self._prior_idx].copy()
        self._prior_n = self._hit_n.reshape(-1)[self._prior_idx].copy()

    def prior_known(self) -> np.ndarray:
        """(ny, nx) bool: the cells the saved map knew (never changed by `insert`)."""
        return self._prior.copy()

    def new_cells(self) -> np.ndarray:
        """(ny, nx) bool: cells this session added (known now, unknown to the saved map)."""
        return self.known() & ~self._prior

    def ensure(self, xmin: float, ymin: float, xmax: float, ymax: float) -> None:
        x0, y0, shape = self.x0, self.y0, self.log.shape
        super().ensure(xmin, ymin, xmax, ymax)
        if self.log.shape == shape:
            return
        left = round((x0 - self.x0) / self.resolution)
        bottom = round((y0 - self.y0) / self.resolution)
        ny, nx = shape
        prior = np.zeros(self.log.shape, dtype=bool)
        prior[bottom : bottom + ny, left : left + nx] = self._prior
        self._prior = prior
        self._freeze()

    def insert(
        self, origin: np.ndarray, hits: np.ndarray, free_rays: np.ndarray | None = None, tail: float = 0.0
    ) -> None:
        super().insert(origin, hits, free_rays, tail)
        idx = self._prior_idx
        self.log.reshape(-1)[idx] = self._prior_log
        self._hit_sum.reshape(-1, 2)[idx] = self._prior_sum
        self._hit_n.reshape(-1)[idx] = self._prior_n


def grid_from_pixels(spec: GridSpec, pixels: np.ndarray) -> OccupancyGrid:
    """An `OccupancyGrid` over exactly the image of a map_server trinary map (`mapio.read_map`:
    rows y-up).

    Occupied pixels get the grid's highest log-odds, free ones its lowest, unknown stay 0; there
    are no sub-cell hit positions (a PGM does not hold them), so walls sit at cell centres.
    """
    from pipeline.slam.mapio import PIX_FREE, PIX_OCCUPIED

    grid = OccupancyGrid(resolution=spec.cell)
    grid.x0, grid.y0 = spec.x0, spec.y0
    log = np.zeros(pixels.shape, dtype=np.float32)
    log[pixels == PIX_OCCUPIED] = grid.l_max
    log[pixels == PIX_FREE] = grid.l_min
    grid.log = log
    grid._hit_sum = np.zeros((*pixels.shape, 2), dtype=np.float32)
    grid._hit_n = np.zeros(pixels.shape, dtype=np.float32)
    grid.revision += 1
    return grid
