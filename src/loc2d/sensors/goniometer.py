"""A rotating laser goniometer: bearings to indistinguishable landmarks, each at its own instant.

Hanebeck & Schmidt §2 and §5: a beam sweeps 360° counter-clockwise at ``rate_hz`` scans per second
and reports the bearing ``α̂ = α̃ + Δα`` of every retro-reflective landmark it crosses, with
amplitude-bounded noise ``|Δα| ≤ δα`` (``bound_alpha``, default 0.02°). Bearings are measured in the
robot frame (the goniometer sits at the robot's origin), counter-clockwise from the robot's x-axis,
wrapped to [-π, π). Since a fast robot moves during a scan, each landmark is detected at the instant
the beam crosses it: the crossing time is solved by fixed-point iteration on the robot's true pose.
Walls occlude, landmarks beyond ``max_range`` are not seen, detections are missed with probability
``p_miss`` and false bearings (uniform in angle) are added.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from loc2d._rng import RngLike, as_generator
from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.landmarks import LandmarkMap, line_of_sight

_TWO_PI = 2.0 * np.pi

PoseAt = Callable[[FloatArray], ArrayLike]


@dataclass(frozen=True)
class Goniometer:
    """Configuration of the rotating bearing sensor.

    Attributes
    ----------
    rate_hz : float
        Scans per second (the beam turns at 2π·rate_hz rad/s, counter-clockwise).
    bound_alpha : float
        Amplitude bound δα of the bearing noise, rad (noise uniform in [-δα, δα]).
    max_range, min_range : float
        Landmarks farther than ``max_range`` or nearer than ``min_range`` (m) are not detected.
    p_miss : float
        Probability that a visible landmark is not reported.
    false_rate : float
        Expected number of false bearings per scan, as a fraction of the landmarks detected in that
        scan (Poisson); 0.05 gives about 5 % false bearings. False bearings have landmark id −1.
    start_angle : float
        Beam direction (robot frame, rad) at the start of each scan.
    """

    rate_hz: float = 20.0
    bound_alpha: float = float(np.deg2rad(0.02))
    max_range: float = 30.0
    min_range: float = 0.05
    p_miss: float = 0.0
    false_rate: float = 0.0
    start_angle: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise InputError("Goniometer: rate_hz must be positive")
        if not (np.isfinite(self.bound_alpha) and self.bound_alpha >= 0):
            raise InputError("Goniometer: bound_alpha must be ≥ 0")
        if not (self.max_range > self.min_range >= 0):
            raise InputError("Goniometer: need max_range > min_range ≥ 0")
        if not (0.0 <= self.p_miss <= 1.0):
            raise InputError("Goniometer: p_miss must lie in [0, 1]")
        if not (np.isfinite(self.false_rate) and self.false_rate >= 0):
            raise InputError("Goniometer: false_rate must be ≥ 0")
        if not np.isfinite(self.start_angle):
            raise InputError("Goniometer: start_angle must be finite")

    @property
    def period(self) -> float:
        """Duration of one scan, s."""
        return 1.0 / self.rate_hz

    @property
    def angular_rate(self) -> float:
        """Beam angular velocity, rad/s."""
        return _TWO_PI * self.rate_hz

    def beam_angle(self, t: ArrayLike, t_start: float) -> FloatArray:
        """Beam direction in the robot frame at instants ``t`` of the scan that began at ``t_start``."""
        return wrap_angle(self.start_angle + self.angular_rate * (np.asarray(t, dtype=np.float64) - t_start))


@dataclass(frozen=True, eq=False)
class BearingScan:
    """The bearings of one goniometer scan, in the order they were taken.

    Attributes
    ----------
    stamps : ndarray, shape (k,)
        Instant of each bearing, s (ascending, in [t_start, t_end)).
    bearings : ndarray, shape (k,)
        Measured bearings, rad, CCW from the robot's x-axis at that instant, wrapped to [-π, π).
    landmark_ids : ndarray of int, shape (k,)
        Ground truth for scoring only: the landmark that caused each bearing, −1 for a false bearing.
    t_start, t_end : float
        The scan's time span, s.
    """

    stamps: FloatArray
    bearings: FloatArray
    landmark_ids: IntArray
    t_start: float
    t_end: float

    def __len__(self) -> int:
        return int(self.bearings.shape[0])

    @property
    def n_false(self) -> int:
        return int(np.count_nonzero(self.landmark_ids < 0))


def _poses(pose_at: PoseAt, t: FloatArray) -> FloatArray:
    p = np.asarray(pose_at(t), dtype=np.float64)
    if p.shape != (*t.shape, 3):
        p = np.broadcast_to(p, (*t.shape, 3)) if p.shape == (3,) else p
    if p.shape != (*t.shape, 3):
        raise InputError(f"pose_at must return poses of shape ({t.shape[0]}, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError("pose_at returned non-finite poses")
    return p


def crossing_times(
    gonio: Goniometer,
    landmarks_xy: ArrayLike,
    pose_at: PoseAt,
    t_start: float,
    *,
    iterations: int = 6,
) -> tuple[FloatArray, FloatArray]:
    """Instants at which the sweeping beam crosses each landmark, by fixed-point iteration.

    Solves ``t = t_start + mod(φ(t) − start_angle, 2π) / ω`` where φ(t) is the landmark's direction
    in the robot frame at the robot's pose at ``t`` and ω = 2π·rate_hz. Converges in a few steps
    because the robot turns and moves slowly compared with the beam.

    Returns
    -------
    t : ndarray, shape (M,)
        Crossing instants in [t_start, t_start + period).
    residual : ndarray, shape (M,)
        ``|wrap(beam(t) − φ(t))|`` at the returned instants, rad (≈ 0 when converged; large for the
        rare landmark at the seam of the sweep, which the caller should drop).
    """
    lm = np.asarray(landmarks_xy, dtype=np.float64).reshape(-1, 2)
    omega = gonio.angular_rate
    t = np.full(lm.shape[0], float(t_start))
    for _ in range(iterations):
        p = _poses(pose_at, t)
        phi = np.arctan2(lm[:, 1] - p[:, 1], lm[:, 0] - p[:, 0]) - p[:, 2]
        t = t_start + np.mod(phi - gonio.start_angle, _TWO_PI) / omega
        t = np.minimum(t, t_start + gonio.period * (1.0 - 1e-12))
    p = _poses(pose_at, t)
    phi = np.arctan2(lm[:, 1] - p[:, 1], lm[:, 0] - p[:, 0]) - p[:, 2]
    residual = np.abs(wrap_angle(gonio.beam_angle(t, t_start) - phi))
    return t, residual


def simulate_scan(
    gonio: Goniometer,
    true_landmark_map: LandmarkMap,
    pose_at: PoseAt,
    t_start: float = 0.0,
    rng: RngLike = None,
) -> BearingScan:
    """Simulate one 360° scan that starts at ``t_start``.

    Parameters
    ----------
    gonio : Goniometer
    true_landmark_map : LandmarkMap
        The true landmark positions (e.g. ``nominal.perturbed(rng)``) and the walls.
    pose_at : callable
        ``pose_at(t (k,)) -> (k, 3)``: the robot's true pose in the world at each instant.
    t_start : float
    rng : Generator, int or None

    Returns
    -------
    BearingScan
        Sorted by time. Each true bearing is the landmark's direction in the robot frame at its
        crossing instant plus uniform noise in [-δα, δα].
    """
    g = as_generator(rng)
    if not np.isfinite(t_start):
        raise InputError("simulate_scan: t_start must be finite")
    lm = true_landmark_map.positions
    t, residual = crossing_times(gonio, lm, pose_at, t_start)
    p = _poses(pose_at, t)
    d = np.linalg.norm(lm - p[:, :2], axis=1)
    seen = (residual < 1e-9) & (d <= gonio.max_range) & (d >= gonio.min_range)
    seen &= line_of_sight(p[:, :2], lm, true_landmark_map.walls)
    if gonio.p_miss > 0:
        seen &= g.uniform(size=seen.shape) >= gonio.p_miss
    ids = np.flatnonzero(seen)
    phi = np.arctan2(lm[ids, 1] - p[ids, 1], lm[ids, 0] - p[ids, 0]) - p[ids, 2]
    noise = g.uniform(-gonio.bound_alpha, gonio.bound_alpha, ids.size)
    stamps = t[ids]
    bearings = wrap_angle(phi + noise)
    n_false = int(g.poisson(gonio.false_rate * ids.size)) if gonio.false_rate > 0 else 0
    if n_false:
        tf = t_start + g.uniform(0.0, gonio.period, n_false)
        stamps = np.concatenate([stamps, tf])
        bearings = np.concatenate([bearings, gonio.beam_angle(tf, t_start)])
        ids = np.concatenate([ids, np.full(n_false, -1, dtype=np.intp)])
    order = np.argsort(stamps, kind="stable")
    out_t = np.ascontiguousarray(stamps[order])
    out_b = np.ascontiguousarray(bearings[order])
    out_i = np.ascontiguousarray(ids[order].astype(np.intp))
    for arr in (out_t, out_b, out_i):
        arr.setflags(write=False)
    return BearingScan(out_t, out_b, out_i, float(t_start), float(t_start + gonio.period))


def simulate_static_scan(
    gonio: Goniometer,
    true_landmark_map: LandmarkMap,
    pose_robot_in_world: ArrayLike,
    t_start: float = 0.0,
    rng: RngLike = None,
) -> BearingScan:
    """`simulate_scan` for a robot standing still at ``pose_robot_in_world`` (3,)."""
    pose = np.asarray(pose_robot_in_world, dtype=np.float64)
    if pose.shape != (3,):
        raise InputError(f"pose_robot_in_world must have shape (3,), got {pose.shape}")

    def pose_at(tt: FloatArray) -> FloatArray:
        return np.broadcast_to(pose, (*np.shape(tt), 3))

    return simulate_scan(gonio, true_landmark_map, pose_at, t_start, rng)
