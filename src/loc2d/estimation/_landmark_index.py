"""The per-map index of the scalable initialisation: neighbour lists and a cell grid of the landmarks.

Two landmarks seen from one point within the detection range R are at most 2R apart, so the
candidate pairs of the search (`loc2d.estimation._landmark_index_kernel`) are the landmark pairs
closer than 2R (plus the bound margins), stored as CSR neighbour lists sorted by distance: the
kernel stops at the distance the measured subtended angle allows (d ≤ max(R, 2R sin(|γ|/2))).
A uniform grid of cells of size ≈ R finds the landmarks near a hypothesis. Memory: O(M + pairs),
pairs ≤ M(M − 1), i.e. O(M²) at worst (unlimited range) and O(M · ρπ(2R)²) at density ρ; nothing
scales with a grid over the prior. Built once per map and range (`landmark_index` caches it).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.maps.landmarks import LandmarkMap, line_of_sight

#: Cells of the lookup grid per axis at most (unlimited range: one cell).
MAX_CELLS_PER_AXIS = 256


@dataclass(frozen=True, eq=False)
class LandmarkIndex:
    """Neighbour lists and cell grid of one map for one detection range.

    Attributes
    ----------
    max_range : float
        Detection range R, m (inf: unlimited).
    margin : float
        Range margin (largest landmark bound + 1 cm), m.
    nb_ptr : ndarray of int64, shape (M + 1,)
        CSR row pointers: the neighbours of landmark j are ``nb_idx[nb_ptr[j]:nb_ptr[j + 1]]``.
    nb_idx : ndarray of int64, shape (P,)
        Neighbour landmark indices (all landmarks within 2R + 2 margin, j itself excluded), each
        row sorted by distance.
    nb_dist : ndarray, shape (P,)
        Their distances, m.
    cell_ptr : ndarray of int64, shape (C + 1,)
    cell_idx : ndarray of int64, shape (M,)
        Landmarks per cell of the lookup grid (row-major, x fastest).
    grid : ndarray, shape (5,)
        ``(origin_x, origin_y, cell_size, nx, ny)``.
    visible_counts : ndarray of int64, shape (S,)
        Sorted numbers of landmarks within range and in line of sight from S sample positions near
        the landmarks (`visible_share`: how rare a posture that sees few landmarks is in this map).
    twin_share : float
        Share of sampled landmarks whose neighbourhood has a congruent copy elsewhere in the map
        (`twin_share`): 0 in an irregular map, ≈ 1 in a periodic one.
    """

    max_range: float
    margin: float
    nb_ptr: IntArray
    nb_idx: IntArray
    nb_dist: FloatArray
    cell_ptr: IntArray
    cell_idx: IntArray
    grid: FloatArray
    visible_counts: IntArray
    twin_share: float = 0.0

    def visible_share(self, v: int) -> float:
        """Share of the sample positions that see at most ``v`` landmarks (≥ 1 / (S + 1))."""
        cnt = int(np.searchsorted(self.visible_counts, v, side="right"))
        return float((cnt + 1) / (self.visible_counts.shape[0] + 1))

    @property
    def n_pairs(self) -> int:
        """Number of stored (ordered) neighbour pairs P."""
        return int(self.nb_idx.shape[0])

    @property
    def nbytes(self) -> int:
        """Memory held by the index arrays, bytes."""
        arrs = (self.nb_ptr, self.nb_idx, self.nb_dist, self.cell_ptr, self.cell_idx, self.grid,
                self.visible_counts)
        return int(sum(a.nbytes for a in arrs))


def build_index(landmark_map: LandmarkMap, max_range: float) -> LandmarkIndex:
    """Build the index of ``landmark_map`` for detection range ``max_range`` (m, may be inf)."""
    if not max_range > 0:
        raise InputError("max_range must be positive")
    pos = landmark_map.positions
    m = pos.shape[0]
    margin = float(np.max(landmark_map.bound_radii)) + 0.01
    reach = 2.0 * (max_range + margin)
    if math.isfinite(reach):
        tree = cKDTree(pos)
        pairs = tree.query_pairs(reach, output_type="ndarray").astype(np.int64)
        src = np.concatenate([pairs[:, 0], pairs[:, 1]])
        dst = np.concatenate([pairs[:, 1], pairs[:, 0]])
    else:
        src, dst = np.nonzero(~np.eye(m, dtype=bool))
        src = src.astype(np.int64)
        dst = dst.astype(np.int64)
    dist = np.linalg.norm(pos[dst] - pos[src], axis=1)
    order = np.lexsort((dist, src))
    src, dst, dist = src[order], dst[order], dist[order]
    nb_ptr = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=m), out=nb_ptr[1:])
    grid, cell_ptr, cell_idx = _cells(pos, max_range + margin)
    counts = _visible_counts(landmark_map, max_range)
    twins = twin_share(pos, TWIN_SLACK * margin)
    return LandmarkIndex(
        float(max_range),
        margin,
        nb_ptr,
        np.ascontiguousarray(dst),
        np.ascontiguousarray(dist),
        cell_ptr,
        cell_idx,
        grid,
        counts,
        twins,
    )


#: Sample positions for `LandmarkIndex.visible_counts` (and landmarks for `twin_share`).
N_VISIBILITY_SAMPLES = 256
#: Neighbours in the signature of `twin_share`.
N_TWIN_NEIGHBOURS = 6
#: Signature tolerance of `twin_share`: the range margin (largest bound + 1 cm) of both landmarks
#: of a distance (a twin then fits within the landmarks' bounds).
TWIN_SLACK = 2.0


def twin_share(pos: FloatArray, tol: float) -> float:
    """Share of (up to `N_VISIBILITY_SAMPLES`, fixed seed) sampled landmarks with a twin: another
    landmark whose sorted distances to its `N_TWIN_NEIGHBOURS` nearest neighbours all agree
    within ``tol`` m.

    The signature is invariant to rotation and translation, so a landmark whose surroundings
    repeat elsewhere (a lattice, a repeated rack) has a twin; in a map of independently placed
    landmarks twins are vanishingly rare (six continuous distances agreeing at once). The chance
    model of the search's evidence test (`loc2d.estimation._association_evidence`) assumes the
    latter.
    """
    m = pos.shape[0]
    k = min(N_TWIN_NEIGHBOURS, m - 1)
    if k < 1:
        return 0.0
    tree = cKDTree(pos)
    dist, _ = tree.query(pos, k=k + 1)
    sig = np.ascontiguousarray(dist[:, 1:])
    g = np.random.default_rng(1)
    pick = g.choice(m, size=min(N_VISIBILITY_SAMPLES, m), replace=False)
    sig_tree = cKDTree(sig)
    near = sig_tree.query_ball_point(sig[pick], tol, p=np.inf)
    return float(np.mean([len(q) > 1 for q in near]))


def _visible_counts(landmark_map: LandmarkMap, max_range: float) -> IntArray:
    """Landmarks visible (range, walls) from positions 0.5 R from sampled landmarks (fixed seed:
    the index is a deterministic function of the map)."""
    pos = landmark_map.positions
    g = np.random.default_rng(0)
    pick = g.choice(pos.shape[0], size=min(N_VISIBILITY_SAMPLES, pos.shape[0]), replace=False)
    r = 0.5 * max_range if math.isfinite(max_range) else 0.5
    ang = g.uniform(0.0, 2.0 * math.pi, pick.size)
    origins = pos[pick] + r * np.c_[np.cos(ang), np.sin(ang)]
    tree = cKDTree(pos)
    out = np.empty(pick.size, dtype=np.int64)
    walls = landmark_map.walls
    for q, o in enumerate(origins):
        ball = tree.query_ball_point(o, max_range) if math.isfinite(max_range) else np.arange(pos.shape[0])
        near = np.asarray(ball, dtype=np.int64)
        if near.size and walls.shape[0]:
            near = near[line_of_sight(o, pos[near], walls)]
        out[q] = near.size
    return np.sort(out)


def _cells(pos: FloatArray, reach: float) -> tuple[FloatArray, IntArray, IntArray]:
    lo = pos.min(axis=0)
    span = float(np.max(pos.max(axis=0) - lo))
    cs = max(reach, span / MAX_CELLS_PER_AXIS, 1e-6) if math.isfinite(reach) else max(span, 1e-6) * 1.001
    ij = np.floor((pos - lo) / cs).astype(np.int64)
    nx = int(ij[:, 0].max()) + 1
    ny = int(ij[:, 1].max()) + 1
    cell = ij[:, 1] * nx + ij[:, 0]
    cell_idx = np.argsort(cell, kind="stable").astype(np.int64)
    cell_ptr = np.zeros(nx * ny + 1, dtype=np.int64)
    np.cumsum(np.bincount(cell, minlength=nx * ny), out=cell_ptr[1:])
    grid = np.array([lo[0], lo[1], cs, nx, ny], dtype=np.float64)
    return grid, cell_ptr, cell_idx


_CACHE: weakref.WeakKeyDictionary[LandmarkMap, dict[float, LandmarkIndex]] = weakref.WeakKeyDictionary()


def landmark_index(landmark_map: LandmarkMap, max_range: float) -> LandmarkIndex:
    """The index of ``landmark_map`` for ``max_range``, built on first use and kept with the map."""
    per_map = _CACHE.setdefault(landmark_map, {})
    key = float(max_range)
    if key not in per_map:
        per_map[key] = build_index(landmark_map, key)
    return per_map[key]
