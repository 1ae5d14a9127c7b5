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
(`loc2d.experiments.intel.build_map_from_log`): maps sit below features in the layering.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle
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
    """

    max_angle: float = math.radians(4.0)
    max_distance: float = 0.06
    max_gap: float = 0.25
    min_support: int = 3
    min_length: float = 0.3
    max_passes: int = 6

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


def _greedy(items: _Items, cfg: MapBuildConfig) -> _Items:
    """One greedy merge pass, longest first."""
    n = len(items.w)
    lengths = np.hypot(*(items.ends[:, 1] - items.ends[:, 0]).T)
    order = np.argsort(-lengths, kind="stable")
    cap = max(n, 1)
    w = np.zeros(cap)
    s1 = np.zeros((cap, 2))
    s2 = np.zeros((cap, 2, 2))
    ends = np.zeros((cap, 2, 2))
    sup = np.zeros(cap, dtype=np.intp)
    cen = np.zeros((cap, 2))
    dirs = np.zeros((cap, 2))
    nrms = np.zeros((cap, 2))
    tmin = np.zeros(cap)
    tmax = np.zeros(cap)
    k = 0
    cos_tol = math.cos(cfg.max_angle)
    for i in order:
        e = items.ends[i]
        ed = e[1] - e[0]
        el = math.hypot(ed[0], ed[1])
        merged = False
        if k and el > 0:
            u = ed / el
            cosang = np.abs(dirs[:k] @ u)
            dist0 = np.abs(np.einsum("kj,kj->k", e[0][None, :] - cen[:k], nrms[:k]))
            dist1 = np.abs(np.einsum("kj,kj->k", e[1][None, :] - cen[:k], nrms[:k]))
            t0 = np.einsum("kj,kj->k", e[0][None, :] - cen[:k], dirs[:k])
            t1 = np.einsum("kj,kj->k", e[1][None, :] - cen[:k], dirs[:k])
            lo, hi = np.minimum(t0, t1), np.maximum(t0, t1)
            gap = np.maximum(lo - tmax[:k], tmin[:k] - hi)
            ok = (
                (cosang >= cos_tol)
                & (dist0 <= cfg.max_distance)
                & (dist1 <= cfg.max_distance)
                & (gap <= cfg.max_gap)
            )
            if np.any(ok):
                cand = np.flatnonzero(ok)
                j = int(cand[np.argmin((dist0 + dist1)[cand])])
                w[j] += items.w[i]
                s1[j] += items.s1[i]
                s2[j] += items.s2[i]
                sup[j] += items.support[i]
                c, d, nr, _ = _fit(w[j : j + 1], s1[j : j + 1], s2[j : j + 1])
                pts = np.concatenate([ends[j], e])
                t = (pts - c[0]) @ d[0]
                ends[j] = pts[[int(np.argmin(t)), int(np.argmax(t))]]
                cen[j], dirs[j], nrms[j] = c[0], d[0], nr[0]
                tmin[j], tmax[j] = float(t.min()), float(t.max())
                merged = True
        if not merged:
            w[k], s1[k], s2[k], ends[k], sup[k] = items.w[i], items.s1[i], items.s2[i], e, items.support[i]
            c, d, nr, _ = _fit(w[k : k + 1], s1[k : k + 1], s2[k : k + 1])
            cen[k], dirs[k], nrms[k] = c[0], d[0], nr[0]
            t = (e - c[0]) @ d[0]
            tmin[k], tmax[k] = float(t.min()), float(t.max())
            k += 1
    return _Items(w[:k], s1[:k], s2[:k], ends[:k], sup[:k])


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
) -> LineMap:
    """Drop rarely seen or short merged segments and return the `LineMap` (with support counts)."""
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
    return LineMap.from_segments(merged.segments[keep], name=name, support=merged.support[keep], meta=info)


def direction_difference(psi_a: ArrayLike, psi_b: ArrayLike) -> FloatArray:
    """Difference of two undirected line directions, in [0, π/2]."""
    d = np.abs(wrap_angle(np.asarray(psi_a, dtype=np.float64) - np.asarray(psi_b, dtype=np.float64)))
    return np.minimum(d, np.pi - d)
