"""A voxel occupancy grid from 3-D scans (beyond the paper): the 3-D form of
:mod:`safetrack.mapping.occupancy`.

Voxels are -1 unknown or 1 occupied (unknown counts as free for planning; the world is static,
so occupied voxels are never cleared). Each hit is binned a little beyond it along its beam (in
the voxel the beam entered). Inflation stamps a ball of voxel offsets around each new hit —
dilation distributes over union, so this is the full dilation, at the cost of the new hits only.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.mapping.occupancy import HIT_BIN_DEPTH, GridParams

UNKNOWN, OCCUPIED = -1, 1


def ball_offsets(radius_cells: float) -> np.ndarray:
    """Voxel offsets (k, 3) within ``radius_cells`` of the centre voxel (centre to centre)."""
    r = int(math.floor(radius_cells + 1e-9))
    ii, jj, kk = np.mgrid[-r : r + 1, -r : r + 1, -r : r + 1]
    keep = ii * ii + jj * jj + kk * kk <= radius_cells * radius_cells + 1e-9
    return np.column_stack([ii[keep], jj[keep], kk[keep]]).astype(np.int64)


class VoxelGrid:
    """A growing voxel grid over ``bounds`` (xmin, ymin, zmin, xmax, ymax, zmax). One per run."""

    def __init__(self, params: GridParams, bounds: tuple[float, ...]) -> None:
        if len(bounds) != 6 or not all(bounds[i + 3] > bounds[i] for i in range(3)):
            raise InvalidParameterError(
                "mapping.bounds",
                "must be (xmin, ymin, zmin, xmax, ymax, zmax) with max > min",
                bounds,
                "",
            )
        self.params = params
        res = params.resolution
        self.origin = np.array(bounds[:3], dtype=float)
        self.resolution = res
        self.shape = tuple(int(math.ceil((bounds[i + 3] - bounds[i]) / res)) for i in range(3))
        self.state = np.full(self.shape, UNKNOWN, dtype=np.int8)
        self.lethal = np.zeros(self.shape, dtype=bool)
        self.inflated = np.zeros(self.shape, dtype=bool)
        self._lethal_offsets = ball_offsets(params.lethal_radius / res)
        self._inflation_offsets = ball_offsets(max(params.inflation, params.lethal_radius) / res)

    def cells_of(self, points: np.ndarray) -> np.ndarray:
        return np.floor((np.asarray(points)[:, :3] - self.origin) / self.resolution).astype(
            np.int64
        )

    def centers_of(self, cells: np.ndarray) -> np.ndarray:
        return (np.asarray(cells, dtype=float) + 0.5) * self.resolution + self.origin

    def integrate(self, scan: object) -> np.ndarray:
        """Mark the scan's hits occupied (binned beyond each hit) and inflate around the new
        ones; returns the newly occupied voxels (k, 3)."""
        new = _mark_hits_3d(
            self.state,
            np.asarray(scan.origin, dtype=float),
            scan.directions,
            scan.ranges,
            self.origin,
            self.resolution,
        )
        if len(new):
            _stamp_3d(self.inflated, new, self._inflation_offsets)
            _stamp_3d(self.lethal, new, self._lethal_offsets)
        return new


@numba.njit(cache=True)
def _mark_hits_3d(
    state: np.ndarray,
    origin: np.ndarray,
    dirs: np.ndarray,
    ranges: np.ndarray,
    grid_origin: np.ndarray,
    res: float,
) -> np.ndarray:
    nx, ny, nz = state.shape
    new = np.empty((ranges.shape[0], 3), dtype=np.int64)
    beyond = HIT_BIN_DEPTH * res
    k = 0
    for j in range(ranges.shape[0]):
        r = ranges[j]
        if not np.isfinite(r):
            continue
        r += beyond
        ix = int(math.floor((origin[0] + r * dirs[j, 0] - grid_origin[0]) / res))
        iy = int(math.floor((origin[1] + r * dirs[j, 1] - grid_origin[1]) / res))
        iz = int(math.floor((origin[2] + r * dirs[j, 2] - grid_origin[2]) / res))
        if 0 <= ix < nx and 0 <= iy < ny and 0 <= iz < nz and state[ix, iy, iz] != 1:
            state[ix, iy, iz] = 1
            new[k, 0], new[k, 1], new[k, 2] = ix, iy, iz
            k += 1
    return new[:k].copy()


@numba.njit(cache=True)
def _stamp_3d(mask: np.ndarray, cells: np.ndarray, offsets: np.ndarray) -> None:
    nx, ny, nz = mask.shape
    for i in range(cells.shape[0]):
        for k in range(offsets.shape[0]):
            x = cells[i, 0] + offsets[k, 0]
            y = cells[i, 1] + offsets[k, 1]
            z = cells[i, 2] + offsets[k, 2]
            if 0 <= x < nx and 0 <= y < ny and 0 <= z < nz:
                mask[x, y, z] = True
