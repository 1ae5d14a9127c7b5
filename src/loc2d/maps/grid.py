"""Occupancy grids (the ROS ``nav_msgs/OccupancyGrid`` layout) and rendering a line map into one.

A grid is ``(H, W)`` int8 cells in the ROS message's order: row 0 is the row at the origin's y (the
bottom of the map as drawn), column 0 at the origin's x; values ``-1`` unknown, ``0`` free, ``100``
occupied (0–100 is an occupancy probability in percent). Cell (i, j) covers
``origin + R(yaw) · [(j, j+1) × (i, i+1)] · resolution``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError, MapFormatError
from loc2d.maps._grid_kernel import cast_rays_kernel
from loc2d.maps.linemap import LineMap

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "OccupancyGrid",
    "cast_rays_into",
    "grid_from_counts",
    "render_line_map",
]

UNKNOWN = -1
FREE = 0
OCCUPIED = 100


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """An occupancy grid.

    Attributes
    ----------
    cells : ndarray of int8, shape (H, W)
        ``-1`` unknown, ``0``–``100`` occupancy in percent; row 0 at the origin (ROS order).
    resolution : float
        Cell size [m].
    origin : ndarray, shape (3,)
        Pose of the lower-left corner of cell (0, 0) in the world: x [m], y [m], yaw [rad].
    """

    cells: np.ndarray
    resolution: float
    origin: FloatArray

    @classmethod
    def create(
        cls, cells: ArrayLike, resolution: float, origin: ArrayLike = (0.0, 0.0, 0.0)
    ) -> OccupancyGrid:
        """Validate and freeze: a 2-D grid of values in {-1} ∪ [0, 100], a positive finite resolution."""
        c = np.array(cells, dtype=np.int16, copy=True)
        if c.ndim != 2 or c.size == 0:
            raise MapFormatError(f"occupancy grid: cells must be a non-empty 2-D array, got shape {c.shape}")
        if np.any((c < -1) | (c > 100)):
            raise MapFormatError("occupancy grid: cell values must be -1 (unknown) or 0..100")
        if not (math.isfinite(resolution) and resolution > 0):
            raise MapFormatError(f"occupancy grid: resolution must be positive, got {resolution}")
        o = np.array(origin, dtype=np.float64, copy=True).reshape(-1)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise MapFormatError("occupancy grid: origin must be 3 finite numbers (x, y, yaw)")
        c8 = c.astype(np.int8)
        c8.setflags(write=False)
        o.setflags(write=False)
        return cls(c8, float(resolution), o)

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.cells.shape[0]), int(self.cells.shape[1]))

    def occupied(self, threshold: int = 65) -> BoolArray:
        """(H, W) cells with occupancy ≥ ``threshold`` percent (map_server's default 0.65)."""
        return np.asarray(self.cells >= threshold)

    def free(self, threshold: int = 20) -> BoolArray:
        """(H, W) known cells with occupancy ≤ ``threshold`` percent (map_server's default 0.196)."""
        return np.asarray((self.cells >= 0) & (self.cells <= threshold))

    def world_to_cell(self, points: ArrayLike) -> tuple[IntArray, IntArray]:
        """Row and column indices ``(...,)`` of world points ``(..., 2)`` (may lie outside the grid)."""
        p = np.asarray(points, dtype=np.float64)
        c, s = math.cos(self.origin[2]), math.sin(self.origin[2])
        dx, dy = p[..., 0] - self.origin[0], p[..., 1] - self.origin[1]
        u, v = c * dx + s * dy, -s * dx + c * dy
        return (
            np.floor(v / self.resolution).astype(np.intp),
            np.floor(u / self.resolution).astype(np.intp),
        )

    def cell_centers(self) -> FloatArray:
        """World coordinates of every cell centre, (H, W, 2)."""
        h, w = self.shape
        jj, ii = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        u, v = jj * self.resolution, ii * self.resolution
        c, s = math.cos(self.origin[2]), math.sin(self.origin[2])
        return np.stack([self.origin[0] + c * u - s * v, self.origin[1] + s * u + c * v], axis=-1)

    def inside(self, rows: IntArray, cols: IntArray) -> BoolArray:
        h, w = self.shape
        return np.asarray((rows >= 0) & (rows < h) & (cols >= 0) & (cols < w))


def render_line_map(line_map: LineMap, resolution: float, *, margin: float = 1.0) -> OccupancyGrid:
    """Render a line map as a grid: cells a segment passes through are occupied, all others free.

    The grid is axis-aligned (yaw 0) and covers the segments' bounding box plus ``margin`` [m] on each
    side. Each segment is sampled every ``resolution / 4`` along its length, so every cell it crosses
    is marked (a segment of length L marks about L / resolution + 1 cells).
    """
    if not (math.isfinite(resolution) and resolution > 0):
        raise MapFormatError(f"resolution must be positive, got {resolution}")
    if len(line_map) == 0:
        raise MapFormatError(f"map {line_map.name!r} has no segments to render")
    seg = line_map.segments
    lo = seg.reshape(-1, 2).min(axis=0) - margin
    hi = seg.reshape(-1, 2).max(axis=0) + margin
    w, h = (np.ceil((hi - lo) / resolution).astype(int) + 1).tolist()
    cells = np.zeros((h, w), dtype=np.int8)
    lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=-1)
    n = np.maximum(np.ceil(lengths / (0.25 * resolution)).astype(int), 1) + 1
    t = np.concatenate([np.linspace(0.0, 1.0, k) for k in n])
    k = np.repeat(np.arange(len(seg)), n)
    pts = seg[k, 0] + t[:, None] * (seg[k, 1] - seg[k, 0])
    grid = OccupancyGrid.create(cells, resolution, (lo[0], lo[1], 0.0))
    rows, cols = grid.world_to_cell(pts)
    keep = grid.inside(rows, cols)
    out = np.zeros((h, w), dtype=np.int8)
    out[rows[keep], cols[keep]] = OCCUPIED
    return OccupancyGrid.create(out, resolution, grid.origin)


def cast_rays_into(
    hits: np.ndarray,
    visits: np.ndarray,
    corner: ArrayLike,
    resolution: float,
    start: ArrayLike,
    ends: ArrayLike,
    hit: ArrayLike,
) -> None:
    """Add the rays ``start`` (2,) → ``ends`` (B, 2) [m] to the counts ``hits``, ``visits`` (H, W)
    int32 of the axis-aligned grid whose cell (0, 0) has its lower-left corner at ``corner`` (2,).

    Every cell a ray passes through is visited; the end cell of a ray with ``hit`` (B,) True is
    also hit (a beam that returned nothing is passed with ``hit`` False, cut where it should stop).
    Ray parts outside the grid are dropped."""
    for name, arr in (("hits", hits), ("visits", visits)):
        if not (isinstance(arr, np.ndarray) and arr.dtype == np.int32 and arr.ndim == 2):
            raise InputError(f"cast_rays_into: {name} must be a 2-D int32 array")
    if hits.shape != visits.shape:
        raise InputError(f"cast_rays_into: hits {hits.shape} and visits {visits.shape} differ")
    if not (math.isfinite(resolution) and resolution > 0):
        raise InputError(f"cast_rays_into: resolution must be positive, got {resolution}")
    e = np.ascontiguousarray(ends, dtype=np.float64).reshape(-1, 2)
    hb = np.ascontiguousarray(hit, dtype=np.bool_).reshape(-1)
    st = np.ascontiguousarray(start, dtype=np.float64).reshape(2)
    if hb.shape[0] != e.shape[0]:
        raise InputError(f"cast_rays_into: {e.shape[0]} ends but {hb.shape[0]} hit flags")
    c = np.asarray(corner, dtype=np.float64).reshape(2)
    good = np.all(np.isfinite(e), axis=1)
    if not np.all(np.isfinite(st)) or not np.all(np.isfinite(c)):
        raise InputError("cast_rays_into: start and corner must be finite")
    geometry = np.array([c[0], c[1], float(resolution)])
    e, hb = np.ascontiguousarray(e[good]), np.ascontiguousarray(hb[good])
    cast_rays_kernel(hits, visits, geometry, st, e, hb)


def grid_from_counts(
    hits: np.ndarray, visits: np.ndarray, resolution: float, corner: ArrayLike, occupied_ratio: float = 0.25
) -> OccupancyGrid:
    """A trinary grid from hit / visit counts, as a SLAM package publishes one: a visited cell is
    occupied (100) when ``hits / visits ≥ occupied_ratio`` (gmapping's ``occ_thresh`` 0.25), else
    free (0); a cell no ray reached is unknown (−1)."""
    if not (0.0 < occupied_ratio <= 1.0):
        raise InputError(f"occupied_ratio must be in (0, 1], got {occupied_ratio}")
    h = np.asarray(hits)
    v = np.asarray(visits)
    cells = np.full(v.shape, UNKNOWN, dtype=np.int8)
    seen = v > 0
    cells[seen] = FREE
    ratio = np.zeros(v.shape)
    ratio[seen] = h[seen] / v[seen]
    cells[seen & (ratio >= occupied_ratio)] = OCCUPIED
    c = np.asarray(corner, dtype=np.float64).reshape(2)
    return OccupancyGrid.create(cells, resolution, (c[0], c[1], 0.0))
