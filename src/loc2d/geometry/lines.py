"""Lines in normal form ``x cos ψ + y sin ψ = r`` (r ≥ 0, ψ wrapped) and line segments ``[..., 2, 2]``.

A segment is an array ``[..., 2, 2]``: its two end points, each ``[x, y]``.
"""

from __future__ import annotations

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import as_points, as_poses


def normalize_line(r: ArrayLike, psi: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Bring ``(r, ψ)`` to the canonical form r ≥ 0, ψ ∈ [-π, π). Shapes ``[...]``."""
    r_ = np.asarray(r, dtype=np.float64)
    p_ = np.asarray(psi, dtype=np.float64)
    neg = r_ < 0
    return np.abs(r_), wrap_angle(np.where(neg, p_ + np.pi, p_))


def line_from_points(p: ArrayLike, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The line through points ``p`` and ``q`` (each ``[..., 2]``) in normal form ``(r, ψ)``.

    For a line through the origin (r = 0) ψ is the direction of the normal ``rot90(q - p)``, so
    the result is defined there too. Coincident points raise `InputError`.
    """
    a, b = as_points(p, "p"), as_points(q, "q")
    d = b - a
    length = np.hypot(d[..., 0], d[..., 1])
    if np.any(~(length > 0)):
        raise InputError("line_from_points: the two points coincide (or are NaN)")
    psi = np.arctan2(d[..., 0], -d[..., 1])  # normal = (-dy, dx) rotated: (dy, -dx) -> angle
    r = a[..., 0] * np.cos(psi) + a[..., 1] * np.sin(psi)
    return normalize_line(r, psi)


def segments_to_lines(segments: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Normal-form parameters of segments ``[..., 2, 2]`` → ``(r, ψ)`` each ``[...]``."""
    s = np.asarray(segments, dtype=np.float64)
    if s.ndim < 2 or s.shape[-2:] != (2, 2):
        raise InputError(f"segments must have shape (..., 2, 2), got {s.shape}")
    return line_from_points(s[..., 0, :], s[..., 1, :])


def line_to_points(
    r: ArrayLike, psi: ArrayLike, t0: ArrayLike = -1.0, t1: ArrayLike = 1.0
) -> FloatArray:
    """Two points on the line ``(r, ψ)`` at signed positions ``t0``, ``t1`` along it.

    Position t = 0 is the foot of the normal from the origin, ``r (cos ψ, sin ψ)``; the direction
    is ``(-sin ψ, cos ψ)``. Returns a segment ``[..., 2, 2]``.
    """
    r_ = np.asarray(r, dtype=np.float64)
    p_ = np.asarray(psi, dtype=np.float64)
    c, s = np.cos(p_), np.sin(p_)
    foot = np.stack([r_ * c, r_ * s], axis=-1)
    direction = np.stack([-s, c], axis=-1)
    t0_ = np.asarray(t0, dtype=np.float64)[..., None]
    t1_ = np.asarray(t1, dtype=np.float64)[..., None]
    a = foot + t0_ * direction
    b = foot + t1_ * direction
    return np.stack(np.broadcast_arrays(a, b), axis=-2)


def line_direction(psi: ArrayLike) -> FloatArray:
    """Unit direction ``(-sin ψ, cos ψ)`` of lines with normal angle ψ, shape ``[..., 2]``."""
    p_ = np.asarray(psi, dtype=np.float64)
    return np.stack([-np.sin(p_), np.cos(p_)], axis=-1)


def signed_distance(points: ArrayLike, r: ArrayLike, psi: ArrayLike) -> FloatArray:
    """``x cos ψ + y sin ψ - r`` for points ``[..., n, 2]`` and lines ``[...]`` → ``[..., n]``."""
    q = as_points(points)
    r_ = np.asarray(r, dtype=np.float64)[..., None]
    p_ = np.asarray(psi, dtype=np.float64)[..., None]
    return np.asarray(q[..., 0] * np.cos(p_) + q[..., 1] * np.sin(p_) - r_)


def project_points_on_line(points: ArrayLike, r: ArrayLike, psi: ArrayLike) -> FloatArray:
    """Orthogonal projections of points ``[..., n, 2]`` on lines ``[...]`` → ``[..., n, 2]``."""
    q = as_points(points)
    d = signed_distance(q, r, psi)
    p_ = np.asarray(psi, dtype=np.float64)[..., None]
    return np.stack([q[..., 0] - d * np.cos(p_), q[..., 1] - d * np.sin(p_)], axis=-1)


def position_along_line(points: ArrayLike, psi: ArrayLike) -> FloatArray:
    """Signed position of points ``[..., n, 2]`` along lines ``[...]`` (see `line_to_points`)."""
    q = as_points(points)
    p_ = np.asarray(psi, dtype=np.float64)[..., None]
    return np.asarray(-q[..., 0] * np.sin(p_) + q[..., 1] * np.cos(p_))


def line_in_frame(
    r: ArrayLike, psi: ArrayLike, pose: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Express world lines ``(r, ψ)`` in the frame of ``pose`` (Teslić eq. (4), generalised).

    ``C = r - x cos ψ - y sin ψ``; ``r' = |C|``; ``ψ' = ψ - θ`` plus π where ``C < 0`` (the
    frame's origin is on the other side of the line). ``C = 0`` keeps ``ψ' = ψ - θ`` and r' = 0.
    Shapes broadcast: lines ``[...]``, pose ``[..., 3]``.
    """
    p = as_poses(pose)
    r_ = np.asarray(r, dtype=np.float64)
    s_ = np.asarray(psi, dtype=np.float64)
    c = r_ - p[..., 0] * np.cos(s_) - p[..., 1] * np.sin(s_)
    flip = c < 0
    return np.abs(c), wrap_angle(s_ - p[..., 2] + np.where(flip, np.pi, 0.0))


def line_in_frame_jacobian(r: ArrayLike, psi: ArrayLike, pose: ArrayLike) -> FloatArray:
    """Jacobian ∂(r', ψ')/∂pose of `line_in_frame`, shape ``[..., 2, 3]`` (Teslić eq. (6)).

    Where ``C = 0`` the derivative of |C| is taken one-sided, on the C > 0 side.
    """
    p = as_poses(pose)
    r_ = np.asarray(r, dtype=np.float64)
    s_ = np.asarray(psi, dtype=np.float64)
    c = r_ - p[..., 0] * np.cos(s_) - p[..., 1] * np.sin(s_)
    sgn = np.where(c < 0, -1.0, 1.0)
    shape = np.broadcast_shapes(c.shape, p.shape[:-1])
    jac = np.zeros((*shape, 2, 3))
    jac[..., 0, 0] = -sgn * np.cos(s_)
    jac[..., 0, 1] = -sgn * np.sin(s_)
    jac[..., 1, 2] = -1.0
    return jac


def line_to_world(
    r: ArrayLike, psi: ArrayLike, pose: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Inverse of `line_in_frame`: lines in the frame of ``pose`` → lines in its parent frame."""
    p = as_poses(pose)
    r_ = np.asarray(r, dtype=np.float64)
    s_ = np.asarray(psi, dtype=np.float64) + p[..., 2]
    rw = r_ + p[..., 0] * np.cos(s_) + p[..., 1] * np.sin(s_)
    return normalize_line(rw, s_)


def segment_lengths(segments: ArrayLike) -> FloatArray:
    """Lengths of segments ``[..., 2, 2]`` → ``[...]``."""
    s = np.asarray(segments, dtype=np.float64)
    d = s[..., 1, :] - s[..., 0, :]
    return np.asarray(np.hypot(d[..., 0], d[..., 1]))


def segment_overlap(seg_a: ArrayLike, seg_b: ArrayLike) -> FloatArray:
    """Length of the overlap of segment ``a`` projected onto the line of segment ``b``.

    Both ``[..., 2, 2]`` (broadcast). Returns ``[...]``, ≥ 0; 0 where the projections are
    disjoint. Divide by `segment_lengths` for an overlapping rate.
    """
    a = np.asarray(seg_a, dtype=np.float64)
    b = np.asarray(seg_b, dtype=np.float64)
    d = b[..., 1, :] - b[..., 0, :]
    length = np.hypot(d[..., 0], d[..., 1])
    u = d / np.where(length > 0, length, 1.0)[..., None]
    ta = np.einsum("...ki,...i->...k", a - b[..., :1, :], u)
    lo = np.maximum(np.min(ta, axis=-1), 0.0)
    hi = np.minimum(np.max(ta, axis=-1), length)
    return np.asarray(np.maximum(hi - lo, 0.0))


def ray_segment_intersection(
    origin: ArrayLike, directions: ArrayLike, segments: ArrayLike
) -> FloatArray:
    """Distance along each ray to each segment, vectorised over rays × segments.

    Parameters
    ----------
    origin : array_like, shape (2,)
        Common origin of the rays.
    directions : array_like, shape (R, 2)
        Unit ray directions.
    segments : array_like, shape (M, 2, 2)

    Returns
    -------
    ndarray, shape (R, M)
        Ray parameter t > 0 of the hit (a distance for unit directions); ``inf`` where the ray
        misses the segment, is parallel to it, or the hit lies behind the origin.
    """
    o = as_points(origin, "origin")
    d = as_points(directions, "directions")
    s = np.asarray(segments, dtype=np.float64)
    if s.ndim != 3 or s.shape[-2:] != (2, 2):
        raise InputError(f"segments must have shape (M, 2, 2), got {s.shape}")
    a = s[:, 0, :]
    e = s[:, 1, :] - a
    ao = a - o  # (M, 2)
    denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]  # (R, M)
    num_t = ao[None, :, 0] * e[None, :, 1] - ao[None, :, 1] * e[None, :, 0]  # (1, M)
    num_u = ao[None, :, 0] * d[:, None, 1] - ao[None, :, 1] * d[:, None, 0]  # (R, M)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num_t / denom
        u = num_u / denom
    hit = (denom != 0) & (t > 0) & (u >= 0) & (u <= 1)
    return np.where(hit, t, np.inf)
