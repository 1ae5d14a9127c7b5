"""SE(2) pose algebra on arrays ``[..., 3]`` = ``[x, y, heading]``.

``compose_poses(a, b)`` is a ⊕ b: pose ``b`` expressed in frame ``a``, mapped to the frame ``a`` is
expressed in. ``transform_points(pose, p)`` maps points from the pose's frame to its parent frame.
Jacobians are returned by ``*_jacobians`` functions, never written into arguments.
"""

from __future__ import annotations

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle


def as_poses(pose: ArrayLike, name: str = "pose") -> FloatArray:
    """Validate and return ``pose`` as float array ``[..., 3]``."""
    p = np.asarray(pose, dtype=np.float64)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise InputError(f"{name} must have shape (..., 3), got {p.shape}")
    return p


def as_points(points: ArrayLike, name: str = "points") -> FloatArray:
    """Validate and return ``points`` as float array ``[..., 2]``."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 0 or p.shape[-1] != 2:
        raise InputError(f"{name} must have shape (..., 2), got {p.shape}")
    return p


def rotation_matrix(theta: ArrayLike) -> FloatArray:
    """Rotation matrices ``[..., 2, 2]`` for angles ``theta`` ``[...]``."""
    t = np.asarray(theta, dtype=np.float64)
    c, s = np.cos(t), np.sin(t)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def compose_poses(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """a ⊕ b, broadcast over leading axes. Shapes ``[..., 3]``."""
    pa, pb = as_poses(a, "a"), as_poses(b, "b")
    c, s = np.cos(pa[..., 2]), np.sin(pa[..., 2])
    x = pa[..., 0] + c * pb[..., 0] - s * pb[..., 1]
    y = pa[..., 1] + s * pb[..., 0] + c * pb[..., 1]
    th = wrap_angle(pa[..., 2] + pb[..., 2])
    return np.stack(np.broadcast_arrays(x, y, th), axis=-1)


def compose_poses_jacobians(a: ArrayLike, b: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Jacobians of a ⊕ b with respect to ``a`` and to ``b``, each ``[..., 3, 3]``."""
    pa, pb = np.broadcast_arrays(as_poses(a, "a"), as_poses(b, "b"))
    c, s = np.cos(pa[..., 2]), np.sin(pa[..., 2])
    shape = pa.shape[:-1]
    ja = np.zeros((*shape, 3, 3))
    ja[..., 0, 0] = 1.0
    ja[..., 1, 1] = 1.0
    ja[..., 2, 2] = 1.0
    ja[..., 0, 2] = -s * pb[..., 0] - c * pb[..., 1]
    ja[..., 1, 2] = c * pb[..., 0] - s * pb[..., 1]
    jb = np.zeros((*shape, 3, 3))
    jb[..., 0, 0] = c
    jb[..., 0, 1] = -s
    jb[..., 1, 0] = s
    jb[..., 1, 1] = c
    jb[..., 2, 2] = 1.0
    return ja, jb


def inverse_pose(a: ArrayLike) -> FloatArray:
    """⊖a, such that a ⊕ (⊖a) = 0. Shape ``[..., 3]``."""
    p = as_poses(a)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    x = -c * p[..., 0] - s * p[..., 1]
    y = s * p[..., 0] - c * p[..., 1]
    return np.stack([x, y, wrap_angle(-p[..., 2])], axis=-1)


def relative_pose(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """(⊖a) ⊕ b: pose ``b`` expressed in the frame of pose ``a``. Shapes ``[..., 3]``."""
    return compose_poses(inverse_pose(a), b)


def transform_points(pose: ArrayLike, points: ArrayLike) -> FloatArray:
    """Map points from the frame of ``pose`` to its parent frame.

    Parameters
    ----------
    pose : array_like, shape (..., 3)
    points : array_like, shape (..., n, 2)
        Leading axes broadcast with the pose's leading axes.

    Returns
    -------
    ndarray, shape (..., n, 2)
    """
    p = as_poses(pose)
    q = as_points(points)
    c = np.cos(p[..., 2])[..., None]
    s = np.sin(p[..., 2])[..., None]
    x = p[..., 0][..., None] + c * q[..., 0] - s * q[..., 1]
    y = p[..., 1][..., None] + s * q[..., 0] + c * q[..., 1]
    return np.stack([x, y], axis=-1)


def inverse_transform_points(pose: ArrayLike, points: ArrayLike) -> FloatArray:
    """Map points from the parent frame into the frame of ``pose``. Shapes as `transform_points`."""
    p = as_poses(pose)
    q = as_points(points)
    c = np.cos(p[..., 2])[..., None]
    s = np.sin(p[..., 2])[..., None]
    dx = q[..., 0] - p[..., 0][..., None]
    dy = q[..., 1] - p[..., 1][..., None]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def polar_to_points(ranges: ArrayLike, angles: ArrayLike) -> FloatArray:
    """Teslić eq. (9): ``x = d cos θ``, ``y = d sin θ``. Shapes ``[...]`` → ``[..., 2]``."""
    d = np.asarray(ranges, dtype=np.float64)
    t = np.asarray(angles, dtype=np.float64)
    return np.stack(np.broadcast_arrays(d * np.cos(t), d * np.sin(t)), axis=-1)
