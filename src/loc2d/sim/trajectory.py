"""Trajectories through waypoints: drive straight at a given speed, turn in place at the corners.

A `Trajectory` is sampled on a fixed tick ``dt``: over each tick the body velocity ``[v, ω]`` is
constant and the poses are the exact integral (an arc; here straight legs and turns in place). A
leg's duration is rounded up to whole ticks and its speed lowered to fit, so every tick is a pure
drive or a pure turn and the path passes exactly through the waypoints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import as_points, compose_poses


def arc_increment(v: ArrayLike, w: ArrayLike, dt: ArrayLike) -> FloatArray:
    """The exact pose increment ``[..., 3]`` (robot frame) of constant ``v``, ``ω`` over ``dt``."""
    v_ = np.asarray(v, dtype=np.float64)
    w_ = np.asarray(w, dtype=np.float64)
    t = np.asarray(dt, dtype=np.float64)
    dth = w_ * t
    ds = v_ * t
    small = np.abs(dth) < 1e-9
    safe = np.where(small, 1.0, dth)
    sinc = np.where(small, 1.0 - dth**2 / 6.0, np.sin(safe) / safe)
    cosc = np.where(small, dth / 2.0, (1.0 - np.cos(safe)) / safe)
    return np.stack(np.broadcast_arrays(ds * sinc, ds * cosc, dth), axis=-1)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A sampled trajectory.

    Attributes
    ----------
    stamps : ndarray, shape (N + 1,)
        Tick times [s], ``stamps[0] = 0``.
    poses : ndarray, shape (N + 1, 3)
        True poses at the ticks.
    velocities : ndarray, shape (N, 2)
        ``[v, ω]`` (m/s, rad/s), constant over ``[stamps[k], stamps[k + 1])``.
    dt : float
        Tick length [s].
    """

    stamps: FloatArray
    poses: FloatArray
    velocities: FloatArray
    dt: float

    def __len__(self) -> int:
        return int(self.velocities.shape[0])

    @property
    def duration(self) -> float:
        return float(self.stamps[-1])

    @property
    def length(self) -> float:
        """Distance driven [m]."""
        return float(np.sum(np.abs(self.velocities[:, 0])) * self.dt)

    def pose_at(self, t: ArrayLike) -> FloatArray:
        """Exact poses ``[..., 3]`` at times ``t`` ``[...]`` (clipped to the trajectory's span)."""
        tt = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.duration)
        k = np.minimum((tt / self.dt).astype(np.intp), len(self) - 1) if len(self) else np.zeros_like(tt, int)
        if len(self) == 0:
            return np.broadcast_to(self.poses[0], (*tt.shape, 3)).copy()
        tau = tt - self.stamps[k]
        vel = self.velocities[k]
        return compose_poses(self.poses[k], arc_increment(vel[..., 0], vel[..., 1], tau))


def _check_drive(
    wp: FloatArray, speed: float, turn_rate: float, dt: float, duration: float | None, closed: bool
) -> None:
    if wp.ndim != 2 or wp.shape[0] < 2:
        raise InputError(f"waypoints must have shape (K ≥ 2, 2), got {wp.shape}")
    for name, val in (("speed", speed), ("turn_rate", turn_rate), ("dt", dt)):
        if not (math.isfinite(val) and val > 0):
            raise InputError(f"{name} must be a positive number, got {val!r}")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise InputError(f"duration must be a positive number, got {duration!r}")
    if duration is not None and not closed:
        raise InputError("duration needs a closed loop (closed=True)")


def waypoint_trajectory(
    waypoints: ArrayLike,
    *,
    speed: float = 0.5,
    turn_rate: float = 0.8,
    dt: float = 1.0 / 75.0,
    duration: float | None = None,
    closed: bool = True,
    start_heading: float | None = None,
) -> Trajectory:
    """Drive through ``waypoints`` (K, 2): turn in place towards the next one, then drive straight.

    Parameters
    ----------
    waypoints : array_like, shape (K, 2), K ≥ 2
    speed : float
        Driving speed [m/s] (a leg is slowed slightly to end on a tick).
    turn_rate : float
        Turning rate in place [rad/s].
    dt : float
        Tick [s].
    duration : float, optional
        Total time [s]; a closed loop is repeated until it is reached (the trajectory is cut there).
        Default: one pass.
    closed : bool
        Return from the last waypoint to the first.
    start_heading : float, optional
        Initial heading [rad]; default the direction of the first leg (no initial turn).
    """
    wp = as_points(waypoints, "waypoints")
    _check_drive(wp, speed, turn_rate, dt, duration, closed)
    legs = list(range(wp.shape[0] if closed else wp.shape[0] - 1))
    seg_len = [float(np.hypot(*(wp[(i + 1) % wp.shape[0]] - wp[i]))) for i in legs]
    if any(s == 0 for s in seg_len):
        raise InputError("waypoints: two consecutive waypoints coincide")
    first = wp[1] - wp[0]
    heading = math.atan2(first[1], first[0]) if start_heading is None else float(start_heading)
    n_target = None if duration is None else round(duration / dt)
    vel: list[tuple[float, float, int]] = []  # (v, ω, n_ticks)
    total = 0
    while True:
        for i in legs:
            d = wp[(i + 1) % wp.shape[0]] - wp[i]
            target = math.atan2(d[1], d[0])
            turn = float(wrap_angle(target - heading))
            if abs(turn) > 1e-12:
                n = math.ceil(abs(turn) / (turn_rate * dt) - 1e-9)
                vel.append((0.0, turn / (n * dt), n))
                total += n
            heading = target
            n = math.ceil(seg_len[i] / (speed * dt) - 1e-9)
            vel.append((seg_len[i] / (n * dt), 0.0, n))
            total += n
        if n_target is None or total >= n_target:
            break
    v = np.concatenate([np.full(n, a) for a, _, n in vel])
    w = np.concatenate([np.full(n, b) for _, b, n in vel])
    if n_target is not None:
        v, w = v[:n_target], w[:n_target]
    velocities = np.stack([v, w], axis=-1)
    inc = arc_increment(v, w, dt)
    th0 = math.atan2(first[1], first[0]) if start_heading is None else float(start_heading)
    th = th0 + np.concatenate([[0.0], np.cumsum(inc[:, 2])])
    c, s = np.cos(th[:-1]), np.sin(th[:-1])
    dx = c * inc[:, 0] - s * inc[:, 1]
    dy = s * inc[:, 0] + c * inc[:, 1]
    poses = np.stack(
        [
            wp[0, 0] + np.concatenate([[0.0], np.cumsum(dx)]),
            wp[0, 1] + np.concatenate([[0.0], np.cumsum(dy)]),
            wrap_angle(th),
        ],
        axis=-1,
    )
    stamps = np.arange(v.shape[0] + 1) * dt
    return Trajectory(stamps, poses, velocities, float(dt))
