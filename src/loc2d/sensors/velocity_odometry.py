"""Odometry from commanded velocities (v, ω): dead reckoning along exact arcs, increment noise and bounds.

Robots that log the velocity commands instead of wheel encoders (the iRobot Creates of the UTIAS
MRCLAM datasets, Leung et al., IJRR 30(8), 2011: ``RobotN_Odometry.dat`` holds ``t v ω`` at ~66 Hz)
give odometry as piecewise-constant velocities: each row holds until the next stamp and is integrated
exactly along its arc. The increment ``Δ = o(t_a)⁻¹ ⊕ o(t_b)`` between two times has an error that grows
with the distance travelled d, the angle turned θ (both ``∫|·| dt``, not the net increment: the errors
of commanded velocities accumulate along the path) and the time Δt:

- covariance (`increment_covariances`, `VelocityNoise`): σ_xy² = (a·d)² + b²·Δt,
  σ_ψ² = (c·θ)² + e²·Δt + s²·Δt_s, Δt_s the time turning on the spot (`spin_time`);
- box half-widths (`increment_bounds`, `IncrementBounds`), for set-membership trackers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.geometry.poses import compose_poses, relative_pose

__all__ = [
    "SPIN_BOUND_SIGMAS",
    "IncrementBounds",
    "VelocityIncrements",
    "VelocityNoise",
    "accumulate",
    "arc_increments",
    "dead_reckoning",
    "increment_bounds",
    "increment_covariances",
    "odometry_at",
    "spin_time",
    "turned_and_travelled",
    "velocity_increments",
]

#: The spin noise widens the heading box by this many standard deviations.
SPIN_BOUND_SIGMAS = 3.0


def _check_nonnegative(obj: object, names: tuple[str, ...]) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
            raise InputError(f"{name} must be a finite number >= 0, got {v}")


@dataclass(frozen=True)
class VelocityNoise:
    """Error model of a commanded-velocity increment (SI units, radians).

    delay : the commands take effect this long after their stamps [s] (on MRCLAM Dataset 7 the lag that
        best matches the Vicon yaw rate is 0.2 s for all five robots).
    sigma_trans_per_m, sigma_trans_per_sqrt_s : a, b of σ_xy² = (a·d)² + b²·Δt.
    sigma_rot_per_rad, sigma_rot_per_sqrt_s : c, e of σ_ψ² = (c·θ)² + e²·Δt + s²·Δt_s.
    sigma_rot_spin_per_sqrt_s : s (0: off), extra heading noise for time turning on the spot.
    spin_speed : |v| below which a turn counts as on the spot [m/s].
    """

    delay: float = 0.2
    sigma_trans_per_m: float = 0.1
    sigma_trans_per_sqrt_s: float = 0.01
    sigma_rot_per_rad: float = 0.05
    sigma_rot_per_sqrt_s: float = 0.04
    sigma_rot_spin_per_sqrt_s: float = 0.0
    spin_speed: float = 0.02

    def __post_init__(self) -> None:
        _check_nonnegative(
            self,
            (
                "delay",
                "sigma_trans_per_m",
                "sigma_trans_per_sqrt_s",
                "sigma_rot_per_rad",
                "sigma_rot_per_sqrt_s",
                "sigma_rot_spin_per_sqrt_s",
                "spin_speed",
            ),
        )


@dataclass(frozen=True)
class IncrementBounds:
    """Box bound of a commanded-velocity increment's error: half-widths
    ``b_xy = trans_per_m·d + trans_floor + trans_per_s·Δt`` and
    ``b_ψ = rot_per_rad·θ + rot_per_m·d + rot_floor + rot_per_s·Δt``."""

    trans_per_m: float = 0.3
    trans_floor: float = 0.005
    trans_per_s: float = 0.01
    rot_per_rad: float = 0.3
    rot_per_m: float = 0.3
    rot_floor: float = 0.005
    rot_per_s: float = 0.05

    def __post_init__(self) -> None:
        _check_nonnegative(
            self,
            (
                "trans_per_m",
                "trans_floor",
                "trans_per_s",
                "rot_per_rad",
                "rot_per_m",
                "rot_floor",
                "rot_per_s",
            ),
        )


def arc_increments(v: FloatArray, w: FloatArray, dt: FloatArray) -> FloatArray:
    """Exact increments (…, 3) of constant (v, ω) over dt in the robot frame."""
    dth = w * dt
    small = np.abs(dth) < 1e-9
    safe = np.where(small, 1.0, w)
    dx = np.where(small, v * dt, v / safe * np.sin(dth))
    dy = np.where(small, 0.5 * v * dt * dth, v / safe * (1.0 - np.cos(dth)))
    return np.stack([dx, dy, dth], axis=-1)


def accumulate(inc: FloatArray, gain: float = 1.0) -> FloatArray:
    """Poses (n + 1, 3) from the origin through the increments (n, 3), each in the previous pose's
    frame, with the heading increments scaled by ``gain`` (heading unwrapped)."""
    poses = np.zeros((inc.shape[0] + 1, 3))
    x = y = th = 0.0
    for i in range(inc.shape[0]):
        c, s = math.cos(th), math.sin(th)
        x += c * inc[i, 0] - s * inc[i, 1]
        y += s * inc[i, 0] + c * inc[i, 1]
        th += gain * inc[i, 2]
        poses[i + 1] = (x, y, th)
    return poses


def dead_reckoning(stamps: FloatArray, velocity: FloatArray) -> FloatArray:
    """Integrated odometry poses (n, 3) at the odometry stamps (n,), from velocities (n, 2) = (v, ω)
    held constant until the next stamp; the first pose is the origin (heading unwrapped)."""
    n = stamps.shape[0]
    if n < 2:
        return np.zeros((n, 3))
    return accumulate(arc_increments(velocity[:-1, 0], velocity[:-1, 1], np.diff(stamps)))


def _row_and_rest(stamps: FloatArray, query: FloatArray) -> tuple[IntArray, FloatArray]:
    """The odometry row in force at each query time and the time since its stamp (≥ 0)."""
    i = np.clip(np.searchsorted(stamps, query, side="right") - 1, 0, stamps.shape[0] - 1)
    return i, np.maximum(query - stamps[i], 0.0)


def odometry_at(stamps: FloatArray, velocity: FloatArray, poses: FloatArray, query: FloatArray) -> FloatArray:
    """Odometry poses (k, 3) at query times: the last row's pose advanced along its arc (unwrapped θ)."""
    i, dt = _row_and_rest(stamps, query)
    part = arc_increments(velocity[i, 0], velocity[i, 1], dt)
    out = compose_poses(poses[i], part)
    out[:, 2] = poses[i, 2] + part[:, 2]
    return out


def turned_and_travelled(
    stamps: FloatArray, velocity: FloatArray, query: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Cumulative ``∫|ω| dt`` and ``∫|v| dt`` (k,) from the first odometry stamp to each query time."""
    dt = np.diff(stamps)
    turn = np.concatenate([[0.0], np.cumsum(np.abs(velocity[:-1, 1]) * dt)])
    dist = np.concatenate([[0.0], np.cumsum(np.abs(velocity[:-1, 0]) * dt)])
    i, rest = _row_and_rest(stamps, query)
    return turn[i] + np.abs(velocity[i, 1]) * rest, dist[i] + np.abs(velocity[i, 0]) * rest


def spin_time(stamps: FloatArray, velocity: FloatArray, query: FloatArray, speed: float) -> FloatArray:
    """Cumulative time (k,) from the first odometry stamp to each query time during which the robot is
    commanded to turn on the spot (|v| < ``speed``, ω ≠ 0). MRCLAM's commanded turn rates are least
    reliable there: the heading error over 1 s is 0.068–0.094 rad rms against Vicon on the spot and
    0.023–0.030 rad while driving (robots 2–5 of Dataset 7; robot 1 never turns on the spot)."""
    spin = (np.abs(velocity[:, 0]) < speed) & (velocity[:, 1] != 0.0)
    cum = np.concatenate([[0.0], np.cumsum(spin[:-1] * np.diff(stamps))])
    i, rest = _row_and_rest(stamps, query)
    out: FloatArray = cum[i] + spin[i] * rest
    return out


def increment_bounds(
    turn: FloatArray, dist: FloatArray, dt: FloatArray, bounds: IncrementBounds
) -> FloatArray:
    """Half-widths (k, 3) of the box bounding each increment's error, from the angle turned (k,),
    the distance travelled (k,) and the time (k,) of each increment."""
    b = bounds
    bxy = b.trans_per_m * dist + b.trans_floor + b.trans_per_s * dt
    bth = b.rot_per_rad * turn + b.rot_per_m * dist + b.rot_floor + b.rot_per_s * dt
    return np.stack([bxy, bxy, bth], axis=-1)


def increment_covariances(
    turn: FloatArray, dist: FloatArray, dt: FloatArray, noise: VelocityNoise, spin: FloatArray | None = None
) -> FloatArray:
    """Diagonal error covariances (k, 3, 3) of increments that turned ``turn``, travelled ``dist`` and
    took ``dt`` (each (k,)); ``spin`` (k,) the time of each spent turning on the spot (`spin_time`),
    used when ``noise.sigma_rot_spin_per_sqrt_s > 0``."""
    var_xy = (noise.sigma_trans_per_m * dist) ** 2 + noise.sigma_trans_per_sqrt_s**2 * dt
    var_th = (noise.sigma_rot_per_rad * turn) ** 2 + noise.sigma_rot_per_sqrt_s**2 * dt
    if noise.sigma_rot_spin_per_sqrt_s > 0 and spin is not None:
        var_th = var_th + noise.sigma_rot_spin_per_sqrt_s**2 * spin
    cov = np.zeros((turn.shape[0], 3, 3))
    cov[:, 0, 0] = var_xy
    cov[:, 1, 1] = var_xy
    cov[:, 2, 2] = var_th
    return cov


@dataclass(frozen=True, eq=False)
class VelocityIncrements:
    """Odometry between consecutive events: poses (K, 3) at the events (unwrapped heading, origin at the
    first odometry row), increments (K, 3) from the previous event (row 0 and rows of an event at the
    same time as the previous one are zero), their error covariances (K, 3, 3) and box half-widths (K, 3)."""

    poses: FloatArray
    increments: FloatArray
    covariances: FloatArray
    bounds: FloatArray


def velocity_increments(
    stamps: FloatArray,
    velocity: FloatArray,
    events: FloatArray,
    noise: VelocityNoise | None = None,
    bounds: IncrementBounds | None = None,
) -> VelocityIncrements:
    """Dead-reckoning increments between consecutive event times ``events`` (K,), non-decreasing, from
    commanded velocities (n, 2) at odometry ``stamps`` (n,) applied ``noise.delay`` late."""
    nz = noise or VelocityNoise()
    bd = bounds or IncrementBounds()
    ts = stamps + nz.delay
    odo = odometry_at(ts, velocity, dead_reckoning(ts, velocity), events)
    inc = relative_pose(np.vstack([odo[:1], odo[:-1]]), odo)
    inc[:, 2] = np.diff(odo[:, 2], prepend=odo[0, 2])
    turn, dist = turned_and_travelled(ts, velocity, events)
    dt = np.diff(events, prepend=events[0])
    dturn = np.diff(turn, prepend=turn[0])
    ddist = np.diff(dist, prepend=dist[0])
    box = increment_bounds(dturn, ddist, dt, bd)
    dspin = None
    if nz.sigma_rot_spin_per_sqrt_s > 0:  # turning on the spot: extra heading noise (`spin_time`)
        spun = spin_time(ts, velocity, events, nz.spin_speed)
        dspin = np.diff(spun, prepend=spun[0])
        box[:, 2] += SPIN_BOUND_SIGMAS * nz.sigma_rot_spin_per_sqrt_s * np.sqrt(dspin)
    cov = increment_covariances(dturn, ddist, dt, nz, dspin)
    same = dt <= 1e-9
    box[same] = 0.0
    inc[same] = 0.0
    cov[same] = 0.0
    return VelocityIncrements(odo, inc, cov, box)
