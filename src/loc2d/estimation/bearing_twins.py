"""Look-alike ("twin") poses of a landmark map and the bearing evidence that separates a pose from them.

A landmark layout with a near symmetry — a rigid motion T that maps most landmarks onto landmarks — has
for every pose a twin pose ``T ∘ x``. The twin of a whole trajectory is the trajectory moved rigidly,
so it agrees with the odometry exactly; only the bearings of the landmarks that T does not map onto
landmarks tell the two apart. A tracker that locked onto one of them has no evidence against the
other until such bearings come (the hypotheses' weights cannot say so once the rival was pruned).

`map_twins` finds the near symmetries: for every ordered pair of landmark pairs with equal distances
(within ``tol``), the rigid motion taking one pair onto the other, kept when it maps at least
``min_share`` of the landmarks within ``tol`` of a landmark (the identity excluded; motions closer than
``tol`` / 1° merged). `twin_evidence` is the log-likelihood ratio of a window of bearings under a
trajectory against its twin: per bearing the best explanation, a landmark's Gaussian density or the
clutter density, whichever is larger (the max-association likelihood of the multi-hypothesis bank).
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._typing import FloatArray
from loc2d.errors import InputError

__all__ = ["apply_twin", "bearing_log_likelihood", "map_twins", "twin_evidence"]


def _wrap(a: FloatArray) -> FloatArray:
    out: FloatArray = np.remainder(a + math.pi, 2.0 * math.pi) - math.pi
    return out


def apply_twin(transform: FloatArray, poses: FloatArray) -> FloatArray:
    """Poses (N, 3) moved by the rigid motion ``transform`` = (θ, tx, ty): p ↦ R(θ) p + t, ψ ↦ ψ + θ."""
    th, tx, ty = (float(v) for v in transform)
    c, s = math.cos(th), math.sin(th)
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    out = np.empty_like(p)
    out[:, 0] = c * p[:, 0] - s * p[:, 1] + tx
    out[:, 1] = s * p[:, 0] + c * p[:, 1] + ty
    out[:, 2] = _wrap(p[:, 2] + th)
    return out


def map_twins(
    landmarks: FloatArray, tol: float, min_share: float = 0.5, min_shift: float = 1.0
) -> FloatArray:
    """Near symmetries (T, 3) of the landmarks (M, 2) as (θ, tx, ty), most landmarks mapped first; see
    the module docstring. Motions that move the landmarks by less than ``min_shift`` [m] RMS are not
    twins (a pose that close is not a wrong one); motions whose images of the landmarks are within
    ``tol`` RMS of a better one's are the same twin."""
    lm = np.asarray(landmarks, dtype=np.float64)
    if lm.ndim != 2 or lm.shape[1] != 2 or not np.all(np.isfinite(lm)):
        raise InputError(f"landmarks must be finite (M, 2), got {lm.shape}")
    if not (math.isfinite(tol) and tol > 0 and 0.0 < min_share <= 1.0 and min_shift >= 0):
        raise InputError("twin tol must be > 0, min_share in (0, 1] and min_shift >= 0")
    m = lm.shape[0]
    need = max(3, math.ceil(min_share * m))
    i, j = np.triu_indices(m, 1)
    d = np.hypot(*(lm[j] - lm[i]).T)
    cands: list[tuple[int, FloatArray, FloatArray]] = []
    pad = np.c_[lm, np.zeros(m)]
    for a in range(i.size):
        if d[a] < 2.0 * tol:  # too short to fix a rotation
            continue
        for b in np.flatnonzero(np.abs(d - d[a]) <= tol).tolist():
            for dst in (lm[[i[b], j[b]]], lm[[j[b], i[b]]]):
                tr = _motion(lm[[i[a], j[a]]], dst)
                moved = apply_twin(tr, pad)[:, :2]
                if _rms(moved - lm) < min_shift:
                    continue
                gap = np.hypot(moved[:, None, 0] - lm[None, :, 0], moved[:, None, 1] - lm[None, :, 1])
                near = gap.min(axis=1)
                hits = int(np.count_nonzero(near <= tol))
                if hits >= need:
                    cands.append((hits, tr, moved))
    cands.sort(key=lambda c: -c[0])
    kept: list[tuple[int, FloatArray, FloatArray]] = []
    for c in cands:
        if all(_rms(c[2] - k[2]) >= tol for k in kept):
            kept.append(c)
    return np.array([k[1] for k in kept], dtype=np.float64).reshape(-1, 3)


def _rms(d: FloatArray) -> float:
    return math.sqrt(float(np.mean(np.sum(d * d, axis=1))))


def _motion(src: FloatArray, dst: FloatArray) -> FloatArray:
    """The rigid motion (θ, tx, ty) taking the segment src (2, 2) onto the direction and midpoint of dst."""
    a0 = math.atan2(src[1, 1] - src[0, 1], src[1, 0] - src[0, 0])
    a1 = math.atan2(dst[1, 1] - dst[0, 1], dst[1, 0] - dst[0, 0])
    th = float(_wrap(np.array(a1 - a0)))
    c, s = math.cos(th), math.sin(th)
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    return np.array([th, md[0] - (c * ms[0] - s * ms[1]), md[1] - (s * ms[0] + c * ms[1])])


def bearing_log_likelihood(
    poses: FloatArray, bearings: FloatArray, landmarks: FloatArray, sigma: float, log_clutter: float,
    fov: float, max_range: float,
) -> FloatArray:  # fmt: skip
    """Per bearing (N,) at poses (N, 3): max(log_clutter, max over the landmarks in view of
    log N(β − h; 0, σ²))."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    dx = landmarks[None, :, 0] - p[:, 0:1]
    dy = landmarks[None, :, 1] - p[:, 1:2]
    h = _wrap(np.arctan2(dy, dx) - p[:, 2:3])
    view = (np.abs(h) <= fov) & (np.hypot(dx, dy) <= max_range)
    nu = _wrap(np.asarray(bearings, dtype=np.float64)[:, None] - h)
    ll = np.where(view, -0.5 * (nu / sigma) ** 2 - math.log(math.sqrt(2.0 * math.pi) * sigma), -np.inf)
    out: FloatArray = np.maximum(ll.max(axis=1, initial=-np.inf), log_clutter)
    return out


def twin_evidence(
    poses: FloatArray, bearings: FloatArray, landmarks: FloatArray, transforms: FloatArray, sigma: float,
    log_clutter: float, fov: float, max_range: float,
) -> FloatArray:  # fmt: skip
    """Log-likelihood ratio (T,) of the bearings (N,) seen from poses (N, 3) against each twin trajectory
    (``transforms`` (T, 3) applied to the poses); large: the bearings separate the poses from that twin."""
    own = float(bearing_log_likelihood(poses, bearings, landmarks, sigma, log_clutter, fov, max_range).sum())
    out = np.empty(transforms.shape[0])
    for t, tr in enumerate(transforms):
        twin = apply_twin(tr, poses)
        out[t] = own - float(bearing_log_likelihood(twin, bearings, landmarks, sigma, log_clutter, fov,
                                                     max_range).sum())  # fmt: skip
    return out
