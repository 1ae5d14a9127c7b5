"""A simulated run of a differential-drive robot with an LRF: time-stamped wheel readings and scans.

The run is sampled on the trajectory's tick (by default the LMS200's 75 Hz mirror period, so one
wheel reading per scan). Over each tick the robot's true wheels turn at the rates that produce the
trajectory's body velocity on the *true* robot (`DiffDrive.biased` for systematic errors); the
readings add the nominal model's Gaussian wheel noise. A scan is taken every ``scan_every`` ticks,
at the tick's instant, of the true map plus optional clutter segments (boxes the localizer's map
does not contain), with the range/bearing noise of Teslić eq. (26). Everything is reproducible
from the seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._rng import RngLike, as_generator
from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.maps.linemap import LineMap
from loc2d.sensors.lrf import LaserScanner, cast_ranges
from loc2d.sensors.odometry import (
    DiffDrive,
    WheelTick,
    simulate_wheel_readings,
    wheel_rates_from_velocity,
)
from loc2d.sim.trajectory import Trajectory


@dataclass(frozen=True, eq=False)
class LrfRun:
    """A simulated run with ground truth.

    Attributes
    ----------
    stamps : ndarray, shape (N + 1,)
        Tick times [s].
    true_poses : ndarray, shape (N + 1, 3)
        Ground-truth robot poses at the ticks.
    wheel_rates : ndarray, shape (N, 2)
        Noisy wheel-rate readings ``[ω_L, ω_R]`` over each tick (what the filter gets).
    true_wheel_rates : ndarray, shape (N, 2)
    dt : ndarray, shape (N,)
        Tick lengths [s].
    scan_ticks : ndarray of int, shape (S,)
        Index into ``stamps`` / ``true_poses`` of each scan's instant.
    ranges : ndarray, shape (S, n_beams)
        Scans (``inf`` = no return).
    angles : ndarray, shape (S, n_beams) or (n_beams,)
        Beam angles in the sensor frame as reported (noisy when σθ > 0).
    scanner : LaserScanner
    drive : DiffDrive
        The nominal odometry model (what the filter should use).
    drive_true : DiffDrive
    clutter : ndarray, shape (C, 2, 2)
        Segments seen by the scanner but absent from the map.
    seed : int or None
    """

    stamps: FloatArray
    true_poses: FloatArray
    wheel_rates: FloatArray
    true_wheel_rates: FloatArray
    dt: FloatArray
    scan_ticks: IntArray
    ranges: FloatArray
    angles: FloatArray
    scanner: LaserScanner
    drive: DiffDrive
    drive_true: DiffDrive
    clutter: FloatArray
    seed: int | None

    @property
    def n_ticks(self) -> int:
        return int(self.wheel_rates.shape[0])

    @property
    def n_scans(self) -> int:
        return int(self.scan_ticks.shape[0])

    @property
    def scan_stamps(self) -> FloatArray:
        return np.asarray(self.stamps[self.scan_ticks])

    def tick(self, k: int) -> WheelTick:
        """The odometry reading of tick ``k`` (from ``stamps[k]`` to ``stamps[k + 1]``)."""
        return WheelTick(self.wheel_rates[k], float(self.dt[k]))

    def scan_angles(self, s: int) -> FloatArray:
        a = self.angles
        return np.asarray(a if a.ndim == 1 else a[s])


def simulate_lrf_run(
    line_map: LineMap,
    trajectory: Trajectory,
    scanner: LaserScanner,
    drive: DiffDrive,
    *,
    drive_true: DiffDrive | None = None,
    scan_every: int = 1,
    clutter: ArrayLike | None = None,
    rng: RngLike = None,
) -> LrfRun:
    """Simulate the wheel readings and scans of ``trajectory`` in ``line_map`` (see the module notes).

    ``drive_true`` (default ``drive``) is the real robot: the true wheel rates are those that make
    it follow the trajectory; readings are those rates plus ``drive``'s wheel noise. ``clutter``
    ``(C, 2, 2)`` are extra segments in the world that the scanner sees. Scans are taken at ticks
    ``0, scan_every, 2·scan_every, …`` (the first at t = 0).
    """
    if scan_every < 1:
        raise InputError(f"scan_every must be ≥ 1, got {scan_every}")
    seed = rng if isinstance(rng, int) else None
    gen = as_generator(rng)
    truth = drive if drive_true is None else drive_true
    n = len(trajectory)
    dt = np.full(n, trajectory.dt)
    true_rates = wheel_rates_from_velocity(trajectory.velocities, truth)
    readings = simulate_wheel_readings(true_rates, dt, drive, gen)
    extra = (
        np.zeros((0, 2, 2)) if clutter is None else np.asarray(clutter, dtype=np.float64).reshape(-1, 2, 2)
    )
    segments = np.concatenate([line_map.segments, extra], axis=0)
    ticks = np.arange(0, n + 1, scan_every, dtype=np.intp)
    ranges = cast_ranges(scanner, segments, trajectory.poses[ticks])
    if scanner.sigma_d > 0:
        ranges = ranges + gen.normal(0.0, scanner.sigma_d, ranges.shape)
    angles: FloatArray = np.asarray(scanner.angles)
    if scanner.sigma_theta > 0:
        angles = angles + gen.normal(0.0, scanner.sigma_theta, ranges.shape)
    bad = ~((ranges > 0.0) & (ranges <= scanner.max_range))
    ranges = np.where(bad, math.inf, ranges)
    return LrfRun(
        stamps=trajectory.stamps.copy(),
        true_poses=trajectory.poses.copy(),
        wheel_rates=readings,
        true_wheel_rates=true_rates,
        dt=dt,
        scan_ticks=ticks,
        ranges=ranges,
        angles=angles,
        scanner=scanner,
        drive=drive,
        drive_true=truth,
        clutter=extra,
        seed=seed,
    )


def clutter_boxes(centers: ArrayLike, half_size: float = 0.2) -> FloatArray:
    """Axis-aligned square boxes ``(C·4, 2, 2)`` centred at ``centers`` (C, 2) — clutter not in the map."""
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    h = float(half_size)
    corners = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    out = []
    for cc in c:
        pts = cc + corners
        for i in range(4):
            out.append([pts[i], pts[(i + 1) % 4]])
    return np.asarray(out, dtype=np.float64).reshape(-1, 2, 2)
