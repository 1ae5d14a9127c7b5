"""Wall line segments from an occupancy grid: boundary chains, the scans' split-and-merge, line fits.

Pipeline (`extract_grid_lines`)
-------------------------------
1. Boundary cells: occupied cells (≥ ``occupied_threshold`` %) with a free edge neighbour
   (≤ ``free_threshold`` %). Cells beside unknown cells only (the back of a wall no beam reached)
   are not boundary.
2. Chains: the boundary cells ordered into chains of 8-connected neighbours, each step to an edge
   neighbour before a corner one and, among those, straight ahead
   (`loc2d.features._grid_lines_kernel.trace_chains_kernel`); the chain points are the cells'
   centres. Every boundary cell belongs to exactly one chain; a chain that ends beside another
   also takes up to ``through_cells`` of the other's cells straight ahead as its end points (a wall
   reaches the wall it ends on, a door frame crosses a wall two cells thick).
3. Split-and-merge of each chain by the scans' own iterative end-point fit and ΔRSS merge
   (`loc2d.features.segmentation`, Teslić 2010 §2.2) with ``split_distance = split_cells ·
   resolution`` and the merge's σ floor the cell's quantisation noise; parts of fewer than
   ``n_min`` points are dropped.
4. Line fits: the orthogonal LSQ of Teslić eqs. (13)–(14) (`loc2d.features.linefit`, the same
   kernel as the scans') without ``trim_points`` at each end, end points the extreme points
   projected on the line.
5. The pieces (both halves of a chain that ran out and back along a two-cell-thick wall, a wall cut
   by a junction) are merged by `loc2d.maps.build.merge_segments` (pooled total LSQ, points as
   weights); segments shorter than ``min_length`` go.

Which line a wall gives: the boundary CELLS (not the cell edges) carry the points, so a wall one cell
thick, boundary from both sides, gives one segment through the cells' centres: the centre line,
where a line map rendered by `loc2d.maps.grid.render_line_map` had its segment and where the
surface hits of a ray-cast grid fall (the hit lies in its cell, uniformly). A thick wall gives one
segment per side, each through the centres of its surface cells (half a cell inside the occupied
region, as the hits were). Cell edges would put every wall half a cell (2.5 cm at 5 cm) into the
free space.

Covariance: each boundary point's position is the cell centre, off the true surface by a uniform
error in the cell, σ = resolution / √12 per axis. For n points spread uniformly over a length L the
total LSQ line has ``var(offset at the centroid) = σ²/n`` and ``var(ψ) = σ² / S_tt`` with
``S_tt = n L² / 12``; ``r = c · n̂(ψ)`` moves by ``t_c δψ`` (t_c the centroid's coordinate along the
line) so ``C = [[σ²/n + t_c² σ²/S_tt, t_c σ²/S_tt], [t_c σ²/S_tt, σ²/S_tt]]`` in (r, ψ) order.
This treats the quantisation errors as independent, which they are not along a straight staircase:
it is the covariance of the points' scatter, not a bound on a systematic offset (which is below half
a cell by construction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from loc2d._kernels.core import readonly
from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.features._grid_lines_kernel import split_chains_kernel, trace_chains_kernel
from loc2d.features._linefit_kernel import MODE_LINE_ONLY, OK, fit_ranges_kernel
from loc2d.features.linefit import method_code
from loc2d.geometry.lines import segments_to_lines
from loc2d.maps.build import MapBuildConfig, merge_segments
from loc2d.maps.grid import OccupancyGrid
from loc2d.maps.linemap import LineMap

__all__ = [
    "GridLines",
    "GridLinesConfig",
    "boundary_cells",
    "extract_grid_lines",
    "quantisation_covariance",
    "trace_chains",
]


@dataclass(frozen=True)
class GridLinesConfig:
    """Parameters of the wall-line extraction from a grid (lengths in cells where they scale with it).

    Attributes
    ----------
    occupied_threshold : int
        Cells with at least this occupancy [%] are walls (map_server's 0.65).
    free_threshold : int
        Cells with at most this occupancy [%] are free (map_server's 0.196).
    n_min : int
        Fewest points of a chain and of a part (as the scans' N_min).
    split_cells : float
        Split distance of the iterative end-point fit, in cells (2 cells = the scans' 10 cm at 5 cm).
    merge_chi2 : float
        Adjacent parts merge while ``ΔRSS ≤ merge_chi2 · σ̂²`` (as the scans').
    max_angle : float
        Largest direction difference [rad] of two pieces merged into one segment.
    merge_cells : float
        Largest distance of a piece's end points from the line it joins, in cells.
    gap_cells : float
        Largest gap along the line between merged pieces, in cells.
    min_length : float
        Segments shorter than this [m] are dropped.
    trim_points : int
        Points left out of each part's line fit at each end, as the scans' ``trim_points``: the end
        cell of a short door frame is often the wall's it meets, or a corner's, and tilts it.
    through_cells : int
        A chain ending beside another takes up to this many of its cells straight ahead (a wall
        reaches the wall it ends on; a door frame crosses a wall two cells thick).
    extend_cells : float
        Each segment is lengthened by this at both ends, in cells (negative: shortened). Default 0:
        the end points are the centres of the end cells (on the Intel map lengthening by half a
        cell made the localization match walls beyond their ends, and lose itself).
    """

    occupied_threshold: int = 65
    free_threshold: int = 19
    n_min: int = 4
    split_cells: float = 2.0
    merge_chi2: float = 30.0
    max_angle: float = math.radians(2.0)
    merge_cells: float = 0.85
    gap_cells: float = 3.0
    min_length: float = 0.15
    trim_points: int = 1
    through_cells: int = 1
    extend_cells: float = 0.0

    def __post_init__(self) -> None:
        for key in ("occupied_threshold", "free_threshold"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 100:
                raise InputError(f"GridLinesConfig.{key} must be an integer percent 0..100, got {v!r}")
        if self.free_threshold >= self.occupied_threshold:
            raise InputError("GridLinesConfig.free_threshold must be below occupied_threshold")
        if isinstance(self.n_min, bool) or not isinstance(self.n_min, int) or self.n_min < 3:
            raise InputError(f"GridLinesConfig.n_min must be an integer >= 3, got {self.n_min!r}")
        for key in (
            "split_cells", "merge_chi2", "merge_cells", "gap_cells", "min_length", "max_angle"
        ):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v >= 0):
                raise InputError(f"GridLinesConfig.{key} must be a finite number >= 0, got {v!r}")
        if isinstance(self.extend_cells, bool) or not isinstance(self.extend_cells, int | float) or not (
            math.isfinite(self.extend_cells) and self.extend_cells > -self.n_min / 2
        ):
            raise InputError(
                f"GridLinesConfig.extend_cells must be a finite number > -n_min/2, got {self.extend_cells!r}"
            )
        tp = self.trim_points
        if isinstance(tp, bool) or not isinstance(tp, int) or tp < 0:
            raise InputError(f"GridLinesConfig.trim_points must be an integer >= 0, got {tp!r}")
        tc = self.through_cells
        if isinstance(tc, bool) or not isinstance(tc, int) or not 0 <= tc <= 8:
            raise InputError(f"GridLinesConfig.through_cells must be an integer in 0..8, got {tc!r}")
        if not (self.split_cells > 0 and self.merge_chi2 > 0):
            raise InputError("GridLinesConfig.split_cells and merge_chi2 must be > 0")
        if not self.max_angle < math.pi / 2:
            raise InputError("GridLinesConfig.max_angle must be < π/2")


@dataclass(frozen=True, eq=False)
class GridLines:
    """The wall lines of a grid.

    Attributes
    ----------
    line_map : LineMap
        M segments; ``support`` = boundary points per segment; ``meta`` records the grid
        (resolution, origin, shape, source) and ``cov_line``.
    cov : ndarray, shape (M, 2, 2)
        Covariance of each segment's (r, ψ) from the cell quantisation (module notes).
    n_boundary : int
        Boundary cells.
    n_chains : int
        Chains they were ordered into.
    n_parts : int
        Split-and-merge parts before merging.
    """

    line_map: LineMap
    cov: FloatArray
    n_boundary: int
    n_chains: int
    n_parts: int

    def summary(self) -> dict[str, Any]:
        return {
            "segments": len(self.line_map),
            "total_length_m": float(self.line_map.lengths.sum()) if len(self.line_map) else 0.0,
            "boundary_cells": self.n_boundary,
            "chains": self.n_chains,
            "parts": self.n_parts,
            "resolution_m": self.line_map.meta.get("resolution"),
        }


def boundary_cells(grid: OccupancyGrid, config: GridLinesConfig | None = None) -> np.ndarray:
    """(H, W) bool: occupied cells with a free edge neighbour (step 1 of the module notes)."""
    cfg = config or GridLinesConfig()
    occ = grid.occupied(cfg.occupied_threshold)
    free = grid.free(cfg.free_threshold)
    near = np.zeros_like(free)
    near[1:, :] |= free[:-1, :]
    near[:-1, :] |= free[1:, :]
    near[:, 1:] |= free[:, :-1]
    near[:, :-1] |= free[:, 1:]
    return np.asarray(occ & near)


def trace_chains(mask: np.ndarray, through: int = 1) -> tuple[IntArray, IntArray, IntArray]:
    """Order the True cells of ``mask`` (H, W) into 8-connected chains (step 2); a chain ending
    beside an earlier chain takes up to ``through`` of its cells straight ahead as end points.

    Returns ``rows``, ``cols`` (N,) in chain order and ``starts`` (C + 1,): chain k is
    ``starts[k]:starts[k + 1]``."""
    if isinstance(through, bool) or not isinstance(through, int) or not 0 <= through <= 8:
        raise InputError(f"through must be an integer in 0..8, got {through!r}")
    m = np.ascontiguousarray(mask, dtype=np.bool_)
    if m.ndim != 2:
        raise InputError(f"mask must be 2-D, got shape {m.shape}")
    m = m.view()
    m.setflags(write=False)  # one kernel specialisation (read-only input, as `readonly` gives)
    cells, starts = trace_chains_kernel(m, through)
    return cells[0], cells[1], starts


def _cell_points(grid: OccupancyGrid, rows: IntArray, cols: IntArray) -> tuple[FloatArray, FloatArray]:
    u = (cols + 0.5) * grid.resolution
    v = (rows + 0.5) * grid.resolution
    c, s = math.cos(grid.origin[2]), math.sin(grid.origin[2])
    return grid.origin[0] + c * u - s * v, grid.origin[1] + s * u + c * v


def _fit_parts(
    x: FloatArray, y: FloatArray, ss: IntArray, trim: int
) -> tuple[FloatArray, FloatArray]:
    """Total-LSQ segments (K, 2, 2) of parts ``ss`` (2, K) and their point counts (K,): each line
    fitted without ``trim`` points at each end (kept where fewer than 3 would be left), its extent
    that of all its points."""
    k = ss.shape[1]
    r, psi = np.empty(k), np.empty(k)
    cov = np.empty((k, 2, 2))
    status = np.empty(k, dtype=np.int64)
    zeros = np.zeros(k)
    s0 = np.ascontiguousarray(ss[0], dtype=np.int64)
    s1 = np.ascontiguousarray(ss[1], dtype=np.int64)
    t = np.where(s1 - s0 - 2 * trim >= 3, trim, 0).astype(np.int64)
    f0, f1 = np.ascontiguousarray(s0 + t), np.ascontiguousarray(s1 - t)
    fit_ranges_kernel(x, y, f0, f1, method_code("olsq"), MODE_LINE_ONLY, zeros, zeros, r, psi, cov, status)
    ok = status == OK
    s0, s1, r, psi = s0[ok], s1[ok], r[ok], psi[ok]
    n = s1 - s0
    part = np.repeat(np.arange(len(n)), n)
    ranges = [np.arange(a, b) for a, b in zip(s0.tolist(), s1.tolist(), strict=True)]
    idx = np.concatenate(ranges) if ranges else np.zeros(0, dtype=np.intp)
    t = -x[idx] * np.sin(psi[part]) + y[idx] * np.cos(psi[part])
    first = np.concatenate([[0], np.cumsum(n)[:-1]]).astype(np.intp) if len(n) else np.zeros(0, np.intp)
    t_lo = np.minimum.reduceat(t, first) if len(n) else np.zeros(0)
    t_hi = np.maximum.reduceat(t, first) if len(n) else np.zeros(0)
    nrm = np.stack([np.cos(psi), np.sin(psi)], axis=-1)
    d = np.stack([-np.sin(psi), np.cos(psi)], axis=-1)
    foot = r[:, None] * nrm
    segs = np.stack([foot + t_lo[:, None] * d, foot + t_hi[:, None] * d], axis=1)
    return segs, n.astype(np.float64)


def quantisation_covariance(segments: FloatArray, n_points: FloatArray, sigma: float) -> FloatArray:
    """(r, ψ) covariances (M, 2, 2) of segments (M, 2, 2) of ``n_points`` (M,) uniformly spread
    points with isotropic noise ``sigma`` [m] per axis (the module notes' formula)."""
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
    n = np.asarray(n_points, dtype=np.float64).reshape(-1)
    dv = seg[:, 1] - seg[:, 0]
    length = np.hypot(dv[:, 0], dv[:, 1])
    _, psi = segments_to_lines(seg) if len(seg) else (np.zeros(0), np.zeros(0))
    mid = 0.5 * (seg[:, 0] + seg[:, 1])
    tc = -mid[:, 0] * np.sin(psi) + mid[:, 1] * np.cos(psi)  # along the direction (−sin ψ, cos ψ)
    var_o = sigma * sigma / n
    var_psi = 12.0 * sigma * sigma / (n * np.maximum(length, 1e-12) ** 2)
    cov = np.empty((len(n), 2, 2))
    cov[:, 0, 0] = var_o + tc * tc * var_psi
    cov[:, 0, 1] = cov[:, 1, 0] = tc * var_psi
    cov[:, 1, 1] = var_psi
    return cov


def extract_grid_lines(
    grid: OccupancyGrid,
    config: GridLinesConfig | None = None,
    *,
    name: str = "grid",
    meta: dict[str, Any] | None = None,
) -> GridLines:
    """The wall line segments of ``grid`` as a `LineMap` (the module notes' pipeline).

    ``meta`` is added to the map's meta (e.g. ``{"source": "map.yaml"}``); the map records the
    grid's resolution, origin and shape, the quantisation σ and each segment's covariance."""
    if not isinstance(grid, OccupancyGrid):
        raise InputError(f"extract_grid_lines: grid must be an OccupancyGrid, got {type(grid).__name__}")
    cfg = config or GridLinesConfig()
    res = grid.resolution
    sigma = res / math.sqrt(12.0)
    rows, cols, starts = trace_chains(boundary_cells(grid, cfg), cfg.through_cells)
    x, y = _cell_points(grid, rows, cols)
    x, y = readonly(np.ascontiguousarray(x)), readonly(np.ascontiguousarray(y))
    params = readonly(np.array([cfg.n_min, cfg.split_cells * res, cfg.merge_chi2, sigma], dtype=np.float64))
    ss = split_chains_kernel(x, y, starts, params)
    parts, n_pts = _fit_parts(x, y, ss, cfg.trim_points)
    build = MapBuildConfig(
        max_angle=cfg.max_angle,
        max_distance=cfg.merge_cells * res,
        max_gap=cfg.gap_cells * res,
        min_support=1,
        min_length=0.0,
    )
    merged = merge_segments(parts, n_pts, build)
    keep = (np.hypot(*(merged.segments[:, 1] - merged.segments[:, 0]).T) >= cfg.min_length) & (
        merged.weight >= cfg.n_min
    ) if len(merged.weight) else np.zeros(0, dtype=bool)
    segs, weight = merged.segments[keep], merged.weight[keep]
    if cfg.extend_cells != 0 and len(segs):
        dv = segs[:, 1] - segs[:, 0]
        dv *= (cfg.extend_cells * res / np.hypot(dv[:, 0], dv[:, 1]))[:, None]
        segs = np.stack([segs[:, 0] - dv, segs[:, 1] + dv], axis=1)
    cov = quantisation_covariance(segs, weight, sigma)
    info: dict[str, Any] = {
        "from": "occupancy grid",
        "resolution": res,
        "origin": [float(v) for v in grid.origin],
        "grid_shape": list(grid.shape),
        "sigma_cell_m": sigma,
        "boundary_cells": int(rows.shape[0]),
        **(meta or {}),
        "cov_line": [[[float(c[0, 0]), float(c[0, 1])], [float(c[1, 0]), float(c[1, 1])]] for c in cov],
    }
    line_map = LineMap.from_segments(segs, name=name, support=np.rint(weight).astype(np.intp), meta=info)
    cov.setflags(write=False)
    return GridLines(line_map, cov, int(rows.shape[0]), int(starts.shape[0] - 1), int(ss.shape[1]))
