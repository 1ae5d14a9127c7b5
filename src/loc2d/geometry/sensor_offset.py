"""A sensor mounted at an offset o = (o_x, o_y, 0) in the robot frame: its pose ``c = p ⊕ o`` and its
odometry increments ``u_c = o⁻¹ ⊕ u ⊕ o`` (the conjugation of the robot's increment u by the mounting).

A tracker that estimates the sensor's pose (bearings locate the camera, not the point a motion-capture
system tracks) takes the conjugated increments, their covariances ``J Q Jᵀ`` and box half-widths
``|J| b``, J = ∂u_c/∂u.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.geometry.poses import compose_poses

__all__ = ["SensorIncrements", "from_sensor", "sensor_increment_jacobian", "sensor_increments", "to_sensor"]


def _offset(offset: ArrayLike) -> FloatArray:
    o = np.asarray(offset, dtype=np.float64).reshape(-1)
    if o.shape != (2,) or not np.all(np.isfinite(o)):
        raise InputError(f"the sensor offset must be two finite numbers (x, y) [m], got {o.tolist()}")
    return o


def to_sensor(poses: ArrayLike, offset: ArrayLike) -> FloatArray:
    """Sensor poses (…, 3) ``p ⊕ (o_x, o_y, 0)`` of robot poses (…, 3)."""
    o = _offset(offset)
    return compose_poses(poses, np.array([o[0], o[1], 0.0]))


def from_sensor(poses: ArrayLike, offset: ArrayLike) -> FloatArray:
    """Robot poses (…, 3) of sensor poses (…, 3) (the inverse of `to_sensor`)."""
    return to_sensor(poses, -_offset(offset))


def sensor_increment_jacobian(increments: ArrayLike, offset: ArrayLike) -> FloatArray:
    """J = ∂u_c/∂u (K, 3, 3) of the conjugated increments at the robot's increments (K, 3)."""
    u = np.asarray(increments, dtype=np.float64).reshape(-1, 3)
    ox, oy = (float(v) for v in _offset(offset))
    c, s = np.cos(u[:, 2]), np.sin(u[:, 2])
    jac = np.broadcast_to(np.eye(3), (u.shape[0], 3, 3)).copy()
    jac[:, 0, 2] = -s * ox - c * oy
    jac[:, 1, 2] = c * ox - s * oy
    return jac


@dataclass(frozen=True, eq=False)
class SensorIncrements:
    """The sensor's increments (K, 3), their covariances (K, 3, 3) and box half-widths (K, 3)."""

    increments: FloatArray
    covariances: FloatArray
    bounds: FloatArray


def sensor_increments(
    increments: ArrayLike, covariances: ArrayLike, bounds: ArrayLike, offset: ArrayLike
) -> SensorIncrements:
    """Increments of the sensor's pose from the robot's: ``u_c = o⁻¹ ⊕ u ⊕ o`` (K, 3), covariances
    ``J Q Jᵀ`` (K, 3, 3) and box half-widths ``|J| b`` (K, 3) (each a bound of the linearised error)."""
    u = np.asarray(increments, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(covariances, dtype=np.float64)
    b = np.asarray(bounds, dtype=np.float64)
    if q.shape != (u.shape[0], 3, 3) or b.shape != u.shape:
        raise InputError(
            f"increments (K, 3), covariances (K, 3, 3) and bounds (K, 3) expected, got "
            f"{u.shape}, {q.shape}, {b.shape}"
        )
    ox, oy = (float(v) for v in _offset(offset))
    c, s = np.cos(u[:, 2]), np.sin(u[:, 2])
    out = u.copy()
    out[:, 0] += c * ox - s * oy - ox
    out[:, 1] += s * ox + c * oy - oy
    jac = sensor_increment_jacobian(u, (ox, oy))
    cov_c = jac @ q @ np.swapaxes(jac, 1, 2)
    b_c = np.einsum("kij,kj->ki", np.abs(jac), b)
    return SensorIncrements(out, cov_c, b_c)
