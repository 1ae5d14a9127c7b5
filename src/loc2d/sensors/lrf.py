"""Laser range finder (LRF): scanner spec, scans, and simulation by ray casting.

Conventions
-----------
Beam angles are in the **sensor frame**, CCW from the sensor's x-axis. The Teslić paper's Sick LMS200
reports beams at 0…180° with the robot's heading along the 90° beam, i.e. a scanner mounted with yaw
−π/2 in the robot frame (paper eq. (4) uses φ − π/2). `LaserScanner.lms200` builds exactly that.

A beam that returned nothing (no wall within ``max_range``) has ``range = inf`` and ``no_return = True``.

Noise model (Teslić eq. (26)): the true distance ``d(j)`` is cast along the true beam angle ``θ(j)``;
the scanner reports ``d_s(j) = d(j) + N(0, σd)`` and ``θ_s(j) = θ(j) + N(0, σθ)``. So with σθ > 0 the
scan's ``angles`` are the *measured* (noisy) beam angles, as in the paper's simulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from loc2d._kernels.core import readonly
from loc2d._rng import RngLike, as_generator
from loc2d._typing import ArrayLike, BoolArray, FloatArray
from loc2d.errors import InputError
from loc2d.geometry.poses import as_poses
from loc2d.maps.linemap import LineMap

_TWO_PI = 2.0 * math.pi
#: LMS200 (field of view [deg], angular resolution [deg]) combinations (Teslić §2.2).
LMS200_MODES_DEG: tuple[tuple[float, float], ...] = ((100.0, 0.25), (100.0, 0.5), (100.0, 1.0),
                                                     (180.0, 0.5), (180.0, 1.0))
#: LMS200 maximum range per measuring mode [m] (Teslić §2.2: 8 m in mm-mode, 80 m in cm-mode).
LMS200_MAX_RANGE: dict[str, float] = {"mm": 8.0, "cm": 80.0}


def _finite_float(value: object, name: str, *, positive: bool = False, nonneg: bool = False) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"LaserScanner: {name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise InputError(f"LaserScanner: {name} must be finite, got {v}")
    if positive and not v > 0:
        raise InputError(f"LaserScanner: {name} must be > 0, got {v}")
    if nonneg and v < 0:
        raise InputError(f"LaserScanner: {name} must be >= 0, got {v}")
    return v


@dataclass(frozen=True, eq=False)
class LaserScanner:
    """A 2D laser scanner spec.

    Attributes
    ----------
    start_angle : float
        Angle of the first beam in the sensor frame [rad].
    fov : float
        Field of view [rad], ``0 < fov ≤ 2π``; the last beam is at ``start_angle + fov`` (for a
        full circle the last beam is one step short of the first, so no beam repeats).
    resolution : float
        Angular step between consecutive beams [rad].
    max_range : float
        Range R_LRF [m]; walls farther away give no return.
    mounting_pose : ndarray, shape (3,)
        Pose of the sensor in the robot frame.
    sigma_d : float
        Standard deviation of the range noise [m] (eq. (26)).
    sigma_theta : float
        Standard deviation of the beam-angle noise [rad] (eq. (26)).
    """

    start_angle: float
    fov: float
    resolution: float
    max_range: float
    mounting_pose: FloatArray
    sigma_d: float = 0.0
    sigma_theta: float = 0.0

    def __post_init__(self) -> None:
        start = _finite_float(self.start_angle, "start_angle")
        fov = _finite_float(self.fov, "fov", positive=True)
        res = _finite_float(self.resolution, "resolution", positive=True)
        max_range = _finite_float(self.max_range, "max_range", positive=True)
        sigma_d = _finite_float(self.sigma_d, "sigma_d", nonneg=True)
        sigma_theta = _finite_float(self.sigma_theta, "sigma_theta", nonneg=True)
        if fov > _TWO_PI * (1 + 1e-9):
            raise InputError(f"LaserScanner: fov must be <= 2π, got {fov}")
        steps = fov / res
        if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
            raise InputError(
                f"LaserScanner: fov ({math.degrees(fov):g}°) must be a whole number of "
                f"resolution steps ({math.degrees(res):g}°)"
            )
        if round(steps) < 1:
            raise InputError("LaserScanner: fov must be at least one resolution step")
        mount = np.array(self.mounting_pose, dtype=np.float64, copy=True)
        if mount.shape != (3,) or not np.all(np.isfinite(mount)):
            raise InputError(f"LaserScanner: mounting_pose must be 3 finite numbers, got {mount!r}")
        mount.setflags(write=False)
        full = abs(fov - _TWO_PI) <= 1e-9 * _TWO_PI
        n = round(steps) if full else round(steps) + 1
        angles = start + res * np.arange(n, dtype=np.float64)
        angles.setflags(write=False)
        for name, val in (
            ("start_angle", start),
            ("fov", fov),
            ("resolution", res),
            ("max_range", max_range),
            ("mounting_pose", mount),
            ("sigma_d", sigma_d),
            ("sigma_theta", sigma_theta),
        ):
            object.__setattr__(self, name, val)
        object.__setattr__(self, "_angles", angles)
        object.__setattr__(self, "_full_circle", full)

    # ------------------------------------------------------------------ factories
    @classmethod
    def create(
        cls,
        *,
        fov_deg: float,
        resolution_deg: float,
        max_range: float,
        start_angle_deg: float | None = None,
        mounting_pose: ArrayLike = (0.0, 0.0, 0.0),
        sigma_d: float = 0.0,
        sigma_theta: float = 0.0,
    ) -> LaserScanner:
        """A scanner from degrees (I/O boundary). Without ``start_angle_deg`` the field of view is
        centred on the sensor's x-axis (``start = -fov/2``)."""
        fov = math.radians(_finite_float(fov_deg, "fov_deg", positive=True))
        start = -fov / 2 if start_angle_deg is None else math.radians(start_angle_deg)
        return cls(
            start,
            fov,
            math.radians(_finite_float(resolution_deg, "resolution_deg", positive=True)),
            max_range,
            np.asarray(mounting_pose, dtype=np.float64),
            sigma_d,
            sigma_theta,
        )

    @classmethod
    def lms200(
        cls,
        fov_deg: float = 180.0,
        resolution_deg: float = 0.5,
        mode: str = "mm",
        *,
        sigma_d: float = 0.03,
        sigma_theta: float = 0.0,
        mount_xy: ArrayLike = (0.0, 0.0),
    ) -> LaserScanner:
        """Sick LMS200 preset (Teslić §2.2).

        Modes: 100° at 0.25°/0.5°/1°, 180° at 0.5°/1°; ``mode="mm"`` → 8 m, ``"cm"`` → 80 m range.
        Beam angles follow the paper: 0…180° (a 100° field is centred, 40…140°), the sensor mounted
        at ``mount_xy`` in the robot frame with yaw −π/2 so the robot's heading is the 90° beam.
        ``sigma_d`` defaults to the paper's 30 mm (§3); ``sigma_theta`` to 0 (the paper's noise case
        uses 0.0017 rad).
        """
        key = (float(fov_deg), float(resolution_deg))
        if key not in LMS200_MODES_DEG:
            raise InputError(
                f"LMS200: no mode with fov {fov_deg}° at {resolution_deg}° "
                f"(modes: {', '.join(f'{f:g}°/{r:g}°' for f, r in LMS200_MODES_DEG)})"
            )
        if mode not in LMS200_MAX_RANGE:
            raise InputError(f"LMS200: mode must be 'mm' or 'cm', got {mode!r}")
        xy = np.asarray(mount_xy, dtype=np.float64)
        if xy.shape != (2,):
            raise InputError(f"LMS200: mount_xy must be 2 numbers, got shape {xy.shape}")
        start_deg = 90.0 - key[0] / 2
        return cls(
            math.radians(start_deg),
            math.radians(key[0]),
            math.radians(key[1]),
            LMS200_MAX_RANGE[mode],
            np.array([xy[0], xy[1], -math.pi / 2]),
            sigma_d,
            sigma_theta,
        )

    # ------------------------------------------------------------------ properties
    @property
    def angles(self) -> FloatArray:
        """Nominal beam angles in the sensor frame, shape (n_beams,), read-only."""
        a: FloatArray = self._angles  # type: ignore[attr-defined]
        return a

    @property
    def n_beams(self) -> int:
        return int(self.angles.shape[0])

    @property
    def full_circle(self) -> bool:
        """True for a 360° scanner: the last beam neighbours the first across the wrap."""
        return bool(self._full_circle)  # type: ignore[attr-defined]

    def with_noise(self, *, sigma_d: float | None = None, sigma_theta: float | None = None) -> LaserScanner:
        """A copy with other noise parameters."""
        return LaserScanner(
            self.start_angle,
            self.fov,
            self.resolution,
            self.max_range,
            self.mounting_pose,
            self.sigma_d if sigma_d is None else sigma_d,
            self.sigma_theta if sigma_theta is None else sigma_theta,
        )

    def __repr__(self) -> str:
        return (
            f"LaserScanner(fov={math.degrees(self.fov):g}°, resolution={math.degrees(self.resolution):g}°, "
            f"n_beams={self.n_beams}, max_range={self.max_range:g} m, sigma_d={self.sigma_d:g} m, "
            f"sigma_theta={self.sigma_theta:g} rad, mounting_pose={self.mounting_pose.tolist()})"
        )


@dataclass(frozen=True, eq=False)
class Scan:
    """One laser scan in the sensor frame.

    Attributes
    ----------
    ranges : ndarray, shape (n,)
        Measured distances [m]; ``inf`` where the beam returned nothing.
    angles : ndarray, shape (n,)
        Beam angles in the sensor frame [rad] (measured angles, see the module notes).
    no_return : ndarray of bool, shape (n,)
        True where the beam returned nothing.
    stamp : float
        Time stamp [s].
    """

    ranges: FloatArray
    angles: FloatArray
    no_return: BoolArray
    stamp: float = 0.0

    @classmethod
    def from_ranges(
        cls,
        ranges: ArrayLike,
        angles: ArrayLike,
        *,
        max_range: float = math.inf,
        min_range: float = 0.0,
        stamp: float = 0.0,
    ) -> Scan:
        """A scan from raw readings: NaN, ±inf, ``≤ min_range`` and ``> max_range`` become no-returns."""
        r = np.array(ranges, dtype=np.float64, copy=True).reshape(-1)
        a = np.array(angles, dtype=np.float64, copy=True).reshape(-1)
        if r.shape != a.shape:
            raise InputError(f"Scan: ranges {r.shape} and angles {a.shape} must have the same length")
        if not np.all(np.isfinite(a)):
            raise InputError("Scan: beam angles must be finite")
        with np.errstate(invalid="ignore"):
            bad = ~((r > min_range) & (r <= max_range))
        r[bad] = np.inf
        return cls(r, a, bad, float(stamp))

    def __len__(self) -> int:
        return int(self.ranges.shape[0])

    @property
    def n_returns(self) -> int:
        return int(len(self) - np.count_nonzero(self.no_return))

    def points_in_sensor(self) -> FloatArray:
        """Cartesian points of the beams that returned (Teslić eq. (9)), shape (k, 2)."""
        ok = ~self.no_return
        r, a = self.ranges[ok], self.angles[ok]
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


# ---------------------------------------------------------------------- ray casting
@njit(cache=True)
def _cast_kernel(
    poses_robot: FloatArray, mount: FloatArray, angles: FloatArray, seg: FloatArray, max_range: float
) -> FloatArray:  # pragma: no cover - compiled
    """Ranges (K, n) from robot poses (K, 3) ⊕ ``mount`` (3,) along beams ``angles`` (n,) to
    segments (M, 2, 2).

    Beams are assumed evenly spaced and increasing (a scanner's grid); each segment is tested
    only against the beams inside its angular extent seen from the origin (plus one beam of
    margin), the exact ray/segment test deciding the hit.
    """
    k_poses = poses_robot.shape[0]
    n = angles.shape[0]
    m = seg.shape[0]
    out = np.full((k_poses, n), math.inf)
    if n == 0:
        return out
    a0 = angles[0]
    step = (angles[n - 1] - a0) / (n - 1) if n > 1 else 1.0
    two_pi = 2.0 * math.pi
    cb = np.empty(n)
    sb = np.empty(n)
    for k in range(k_poses):
        c0 = math.cos(poses_robot[k, 2])
        s0 = math.sin(poses_robot[k, 2])
        ox = poses_robot[k, 0] + c0 * mount[0] - s0 * mount[1]
        oy = poses_robot[k, 1] + s0 * mount[0] + c0 * mount[1]
        th = poses_robot[k, 2] + mount[2]
        for i in range(n):
            cb[i] = math.cos(th + angles[i])
            sb[i] = math.sin(th + angles[i])
        base = th + a0
        row = out[k]
        for j in range(m):
            ax = seg[j, 0, 0] - ox
            ay = seg[j, 0, 1] - oy
            bx = seg[j, 1, 0] - ox
            by = seg[j, 1, 1] - oy
            ex = bx - ax
            ey = by - ay
            pa = math.atan2(ay, ax) - base
            pa -= two_pi * math.floor(pa / two_pi)  # [0, 2π)
            span = math.atan2(ax * by - ay * bx, ax * bx + ay * by)  # signed angle a -> b
            if span < 0.0:
                pa += span
                span = -span
                if pa < 0.0:
                    pa += two_pi
            if span > math.pi - 1e-9:  # origin on the segment: test every beam
                lo_list = (0, 0)
                hi_list = (n - 1, -1)
            else:
                i0 = math.floor(pa / step) - 1
                i1 = math.ceil((pa + span) / step) + 1
                w0 = math.floor((pa - two_pi) / step) - 1
                w1 = math.ceil((pa + span - two_pi) / step) + 1
                lo_list = (max(i0, 0), max(w0, 0))
                hi_list = (min(i1, n - 1), min(w1, n - 1))
            for q in range(2):
                for i in range(lo_list[q], hi_list[q] + 1):
                    dx = cb[i]
                    dy = sb[i]
                    den = dx * ey - dy * ex
                    if den == 0.0:
                        continue
                    t = (ax * ey - ay * ex) / den
                    if t <= 0.0 or t >= row[i]:
                        continue
                    u = (ax * dy - ay * dx) / den
                    if u >= 0.0 and u <= 1.0:
                        row[i] = t
        for i in range(n):
            if row[i] > max_range:
                row[i] = math.inf
    return out


def _is_even_grid(angles: FloatArray) -> bool:
    if angles.shape[0] < 3:
        return True
    d = np.diff(angles)
    return bool(d[0] > 0 and np.all(np.abs(d - d[0]) <= 1e-9 * max(1.0, abs(float(d[0])))))


def _segments_of(line_map: LineMap | ArrayLike) -> FloatArray:
    seg = line_map.segments if isinstance(line_map, LineMap) else np.asarray(line_map, dtype=np.float64)
    seg = np.ascontiguousarray(seg, dtype=np.float64)
    if seg.ndim != 3 or seg.shape[1:] != (2, 2):
        raise InputError(f"map segments must have shape (M, 2, 2), got {seg.shape}")
    return seg


def cast_ranges(
    scanner: LaserScanner,
    line_map: LineMap | ArrayLike,
    pose_robot_in_world: ArrayLike,
    *,
    angles: ArrayLike | None = None,
) -> FloatArray:
    """Noise-free ranges by ray casting, batched over poses.

    Parameters
    ----------
    scanner : LaserScanner
    line_map : LineMap or array_like, shape (M, 2, 2)
    pose_robot_in_world : array_like, shape (..., 3)
    angles : array_like, shape (n,), optional
        Beam angles in the sensor frame; default ``scanner.angles``.

    Returns
    -------
    ndarray, shape (..., n)
        Distance to the first wall along each beam; ``inf`` beyond ``max_range`` or with no hit.
    """
    pose = as_poses(pose_robot_in_world, "pose_robot_in_world")
    if not np.isfinite(pose).all():
        raise InputError("pose_robot_in_world must be finite")
    beam = scanner.angles if angles is None else np.ascontiguousarray(angles, dtype=np.float64).reshape(-1)
    if angles is not None and not _is_even_grid(beam):
        raise InputError("cast_ranges: angles must be evenly spaced and increasing")
    seg = _segments_of(line_map)
    out = _cast_kernel(
        np.ascontiguousarray(pose.reshape(-1, 3)),
        readonly(scanner.mounting_pose),
        readonly(beam),
        readonly(seg),
        scanner.max_range,
    )
    return out.reshape(*pose.shape[:-1], beam.shape[0])


def simulate(
    scanner: LaserScanner,
    line_map: LineMap | ArrayLike,
    pose_robot_in_world: ArrayLike,
    rng: RngLike = None,
    *,
    stamp: float = 0.0,
) -> Scan:
    """Simulate one scan of ``line_map`` from a robot pose (ray casting + Teslić eq. (26) noise).

    Parameters
    ----------
    scanner : LaserScanner
    line_map : LineMap or array_like, shape (M, 2, 2)
        Walls in the world frame.
    pose_robot_in_world : array_like, shape (3,)
    rng : numpy Generator, int or None
    stamp : float
        Time stamp of the scan [s].

    Returns
    -------
    Scan
        ``ranges = d + N(0, σd)`` along the true beams, ``angles = θ + N(0, σθ)``; beams whose wall
        is beyond ``max_range`` (or none) are no-returns (``inf``). A noisy range that falls to ≤ 0
        or beyond ``max_range`` is a no-return too.
    """
    pose = as_poses(pose_robot_in_world, "pose_robot_in_world")
    if pose.shape != (3,):
        raise InputError(f"simulate: pose_robot_in_world must have shape (3,), got {pose.shape}")
    d = cast_ranges(scanner, line_map, pose)
    n = d.shape[0]
    angles = scanner.angles
    if scanner.sigma_d > 0 or scanner.sigma_theta > 0:
        gen = as_generator(rng)
        if scanner.sigma_d > 0:
            d += gen.normal(0.0, scanner.sigma_d, n)
        if scanner.sigma_theta > 0:
            angles = angles + gen.normal(0.0, scanner.sigma_theta, n)
    no_return = ~((d > 0.0) & (d <= scanner.max_range))
    d[no_return] = np.inf
    return Scan(d, angles, no_return, float(stamp))
