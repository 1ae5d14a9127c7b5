"""Line-map building: merge collinear, overlapping world-frame segments observed over many scans.

Each observed segment stands for a uniform density of ``weight`` points along it (its mean is the mid
point, its scatter ``L²/12`` along the direction). Segments that are nearly parallel (direction
difference ≤ ``max_angle``), close to the merged line (both end points within ``max_distance``) and
overlapping or separated by at most ``max_gap`` along it are merged greedily, longest first; the
merged line is the total-least-squares fit of the pooled moments (principal axis of the pooled
scatter), its extent the span of the members' end points projected on it. Merging repeats over the
merged segments until nothing changes. Segments supported by fewer than ``min_support`` observations or
shorter than ``min_length`` are dropped; the map keeps each segment's support count.

The extraction of the segments from scans (features layer) lives in the pipeline that calls this
(`loc2d.experiments.logs.build_map_from_log`): maps sit below features in the layering.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.carving import CarveConfig
from loc2d.maps.linemap import LineMap

__all__ = ["MapBuildConfig", "MergedSegments", "merge_segments", "merged_to_map"]


@dataclass(frozen=True)
class MapBuildConfig:
    """Thresholds of the segment merge (SI units, radians).

    Attributes
    ----------
    max_angle : float
        Largest direction difference [rad] of two segments on one line.
    max_distance : float
        Largest distance [m] of a segment's end points from the line it joins.
    max_gap : float
        Largest gap [m] along the line between a segment and the merged extent.
    min_support : int
        Merged segments seen fewer times are dropped.
    min_length : float
        Merged segments shorter than this [m] are dropped.
    max_passes : int
        Merge passes over the merged segments.
    carve : CarveConfig
        Free-space carving after the merge (`loc2d.maps.carving`: the parts of segments the mapping
        scans' beams went through are cut out); applied by the log pipeline, which has the beams.
    """

    max_angle: float = math.radians(4.0)
    max_distance: float = 0.06
    max_gap: float = 0.25
    min_support: int = 3
    min_length: float = 0.3
    max_passes: int = 6
    carve: CarveConfig = field(default_factory=CarveConfig)

    def __post_init__(self) -> None:
        for name in ("max_angle", "max_distance", "max_gap", "min_length"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InputError(f"MapBuildConfig.{name} must be a finite number >= 0, got {v!r}")
        if not (self.max_angle < math.pi / 2):
            raise InputError("MapBuildConfig.max_angle must be < π/2")
        if int(self.min_support) < 1 or int(self.max_passes) < 1:
            raise InputError("MapBuildConfig.min_support and max_passes must be >= 1")


@dataclass(frozen=True, eq=False)
class MergedSegments:
    """The merge result before filtering.

    Attributes
    ----------
    segments : (M, 2, 2) end points on the fitted lines
    support : (M,) observations merged into each
    weight : (M,) pooled point weight
    rms_distance : (M,) RMS scatter [m] of the pooled points across the line
    """

    segments: FloatArray
    support: IntArray
    weight: FloatArray
    rms_distance: FloatArray


@dataclass
class _Items:
    """Pooled moments of segment groups (struct of arrays)."""

    w: FloatArray  # (n,)
    s1: FloatArray  # (n, 2) Σ w·mean
    s2: FloatArray  # (n, 2, 2) Σ w·(cov + mean meanᵀ)
    ends: FloatArray  # (n, 2, 2) extreme end points
    support: IntArray  # (n,)


def _fit(
    w: FloatArray, s1: FloatArray, s2: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Centroid (n,2), unit direction (n,2), unit normal (n,2), variance across (n,)."""
    c = s1 / w[:, None]
    cov = s2 / w[:, None, None] - c[:, :, None] * c[:, None, :]
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    evals, evecs = np.linalg.eigh(cov)
    d = evecs[:, :, 1]
    nrm = evecs[:, :, 0]
    return c, d, nrm, np.maximum(evals[:, 0], 0.0)


def _from_segments(segments: FloatArray, weights: FloatArray) -> _Items:
    p, q = segments[:, 0, :], segments[:, 1, :]
    m = 0.5 * (p + q)
    dv = q - p
    cov = dv[:, :, None] * dv[:, None, :] / 12.0
    w = weights
    s2 = w[:, None, None] * (cov + m[:, :, None] * m[:, None, :])
    return _Items(w.copy(), w[:, None] * m, s2, segments.copy(), np.ones(len(w), dtype=np.intp))


@njit(cache=True)
def _line_of(w: float, s1: FloatArray, s2: FloatArray) -> tuple[float, float, float, float, float, float]:
    """Centroid (cx, cy), direction (dx, dy), normal (nx, ny) of pooled moments (closed-form 2×2 eigen)."""
    cx = s1[0] / w
    cy = s1[1] / w
    a = s2[0, 0] / w - cx * cx
    b = 0.5 * (s2[0, 1] + s2[1, 0]) / w - cx * cy
    c = s2[1, 1] / w - cy * cy
    phi = 0.5 * math.atan2(2.0 * b, a - c)
    dx = math.cos(phi)
    dy = math.sin(phi)
    return cx, cy, dx, dy, -dy, dx


@njit(cache=True)
def _greedy_kernel(
    order: IntArray,
    w_in: FloatArray,
    s1_in: FloatArray,
    s2_in: FloatArray,
    ends_in: FloatArray,
    sup_in: IntArray,
    cos_tol: float,
    max_distance: float,
    max_gap: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, IntArray]:  # pragma: no cover - jitted
    """Greedy merge of the segments in ``order`` (see `merge_segments`): each joins the first merged
    segment within ``cos_tol`` / ``max_distance`` / ``max_gap``, else starts a new one. One function
    on purpose (~90 lines): the running sums and the geometry cache are updated in the same loop."""
    n = order.shape[0]
    w = np.zeros(n)
    s1 = np.zeros((n, 2))
    s2 = np.zeros((n, 2, 2))
    ends = np.zeros((n, 2, 2))
    sup = np.zeros(n, dtype=np.intp)
    geo = np.zeros((n, 8))  # cx cy dx dy nx ny tmin tmax
    k = 0
    for oi in range(n):
        i = order[oi]
        e0x = ends_in[i, 0, 0]
        e0y = ends_in[i, 0, 1]
        e1x = ends_in[i, 1, 0]
        e1y = ends_in[i, 1, 1]
        el = math.hypot(e1x - e0x, e1y - e0y)
        best = -1
        best_d = np.inf
        if el > 0.0:
            ux = (e1x - e0x) / el
            uy = (e1y - e0y) / el
            for j in range(k):
                cx, cy, dx, dy, nx, ny = geo[j, 0], geo[j, 1], geo[j, 2], geo[j, 3], geo[j, 4], geo[j, 5]
                if abs(dx * ux + dy * uy) < cos_tol:
                    continue
                d0 = abs((e0x - cx) * nx + (e0y - cy) * ny)
                d1 = abs((e1x - cx) * nx + (e1y - cy) * ny)
                if d0 > max_distance or d1 > max_distance:
                    continue
                t0 = (e0x - cx) * dx + (e0y - cy) * dy
                t1 = (e1x - cx) * dx + (e1y - cy) * dy
                lo = min(t0, t1)
                hi = max(t0, t1)
                gap = max(lo - geo[j, 7], geo[j, 6] - hi)
                if gap > max_gap:
                    continue
                if d0 + d1 < best_d:
                    best_d = d0 + d1
                    best = j
        if best >= 0:
            j = best
            w[j] += w_in[i]
            s1[j] += s1_in[i]
            s2[j] += s2_in[i]
            sup[j] += sup_in[i]
            cx, cy, dx, dy, nx, ny = _line_of(w[j], s1[j], s2[j])
            pts = np.empty((4, 2))
            pts[0] = ends[j, 0]
            pts[1] = ends[j, 1]
            pts[2] = ends_in[i, 0]
            pts[3] = ends_in[i, 1]
            tmin = np.inf
            tmax = -np.inf
            imin = 0
            imax = 0
            for q in range(4):
                t = (pts[q, 0] - cx) * dx + (pts[q, 1] - cy) * dy
                if t < tmin:
                    tmin = t
                    imin = q
                if t > tmax:
                    tmax = t
                    imax = q
            ends[j, 0] = pts[imin]
            ends[j, 1] = pts[imax]
            geo[j, 0], geo[j, 1], geo[j, 2], geo[j, 3], geo[j, 4], geo[j, 5] = cx, cy, dx, dy, nx, ny
            geo[j, 6] = tmin
            geo[j, 7] = tmax
        else:
            w[k] = w_in[i]
            s1[k] = s1_in[i]
            s2[k] = s2_in[i]
            ends[k] = ends_in[i]
            sup[k] = sup_in[i]
            cx, cy, dx, dy, nx, ny = _line_of(w[k], s1[k], s2[k])
            t0 = (e0x - cx) * dx + (e0y - cy) * dy
            t1 = (e1x - cx) * dx + (e1y - cy) * dy
            geo[k, 0], geo[k, 1], geo[k, 2], geo[k, 3], geo[k, 4], geo[k, 5] = cx, cy, dx, dy, nx, ny
            geo[k, 6] = min(t0, t1)
            geo[k, 7] = max(t0, t1)
            k += 1
    return w[:k].copy(), s1[:k].copy(), s2[:k].copy(), ends[:k].copy(), sup[:k].copy()


def _greedy(items: _Items, cfg: MapBuildConfig) -> _Items:
    """One greedy merge pass, longest first (`_greedy_kernel`)."""
    lengths = np.hypot(*(items.ends[:, 1] - items.ends[:, 0]).T)
    order = np.argsort(-lengths, kind="stable").astype(np.intp)
    w, s1, s2, ends, sup = _greedy_kernel(
        order, np.ascontiguousarray(items.w), np.ascontiguousarray(items.s1), np.ascontiguousarray(items.s2),
        np.ascontiguousarray(items.ends), np.ascontiguousarray(items.support, dtype=np.intp),
        math.cos(cfg.max_angle), float(cfg.max_distance), float(cfg.max_gap),
    )  # fmt: skip
    return _Items(w, s1, s2, ends, sup)


def merge_segments(
    segments: ArrayLike, weights: ArrayLike | None = None, config: MapBuildConfig | None = None
) -> MergedSegments:
    """Merge world-frame segments ``(K, 2, 2)`` with point weights ``(K,)`` (default: 1 each).

    Returns every merged segment (no filtering; see `merged_to_map`).
    """
    cfg = config or MapBuildConfig()
    s = np.asarray(segments, dtype=np.float64)
    if s.size == 0:
        s = s.reshape(0, 2, 2)
    if s.ndim != 3 or s.shape[1:] != (2, 2):
        raise InputError(f"segments must have shape (K, 2, 2), got {s.shape}")
    wts = np.ones(len(s)) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if wts.shape[0] != s.shape[0]:
        raise InputError(f"weights ({wts.shape[0]}) and segments ({s.shape[0]}) differ in length")
    lengths = np.hypot(*(s[:, 1] - s[:, 0]).T) if len(s) else np.zeros(0)
    good = np.all(np.isfinite(s), axis=(1, 2)) & np.isfinite(wts) & (wts > 0) & (lengths > 0)
    s, wts = s[good], wts[good]
    if len(s) == 0:
        z = np.zeros(0)
        return MergedSegments(np.zeros((0, 2, 2)), np.zeros(0, dtype=np.intp), z, z)
    items = _from_segments(s, wts)
    for _ in range(int(cfg.max_passes)):
        n_before = len(items.w)
        items = _greedy(items, cfg)
        if len(items.w) == n_before:
            break
    c, d, _, var = _fit(items.w, items.s1, items.s2)
    t = np.einsum("kej,kj->ke", items.ends - c[:, None, :], d)
    t.sort(axis=1)
    segs = c[:, None, :] + t[:, :, None] * d[:, None, :]
    return MergedSegments(segs, items.support.copy(), items.w.copy(), np.sqrt(var))


def merged_to_map(
    merged: MergedSegments,
    config: MapBuildConfig | None = None,
    *,
    name: str = "map",
    meta: dict[str, object] | None = None,
    extraction: dict[str, Any] | None = None,
) -> LineMap:
    """Drop rarely seen or short merged segments and return the `LineMap` (with support counts and the
    extraction config the segments were cut with, as plain data)."""
    cfg = config or MapBuildConfig()
    lengths = (
        np.hypot(*(merged.segments[:, 1] - merged.segments[:, 0]).T) if len(merged.support) else np.zeros(0)
    )
    keep = (merged.support >= int(cfg.min_support)) & (lengths >= cfg.min_length) & (lengths > 0)
    info: dict[str, object] = {
        "n_merged": len(merged.support),
        "n_kept": int(np.count_nonzero(keep)),
        "min_support": int(cfg.min_support),
        "min_length": float(cfg.min_length),
    }
    info.update(meta or {})
    return LineMap.from_segments(
        merged.segments[keep], name=name, support=merged.support[keep], meta=info, extraction=extraction
    )


def direction_difference(psi_a: ArrayLike, psi_b: ArrayLike) -> FloatArray:
    """Difference of two undirected line directions, in [0, π/2]."""
    d = np.abs(wrap_angle(np.asarray(psi_a, dtype=np.float64) - np.asarray(psi_b, dtype=np.float64)))
    return np.minimum(d, np.pi - d)
