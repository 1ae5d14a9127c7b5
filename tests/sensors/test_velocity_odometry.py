"""Odometry from commanded velocities (`loc2d.sensors.velocity_odometry`): arcs, increments, noise, bounds."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.geometry.poses import relative_pose
from loc2d.sensors.velocity_odometry import (
    SPIN_BOUND_SIGMAS,
    IncrementBounds,
    VelocityNoise,
    dead_reckoning,
    increment_bounds,
    increment_covariances,
    odometry_at,
    spin_time,
    turned_and_travelled,
    velocity_increments,
)


def _arc(v: float, w: float, t: float) -> np.ndarray:
    if abs(w) > 1e-9:
        return np.array([v / w * math.sin(w * t), v / w * (1 - math.cos(w * t)), w * t])
    return np.array([v * t, 0.0, 0.0])


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(-1.0, 1.0), st.integers(2, 200))
def test_dead_reckoning_constant_velocity_is_an_arc(v: float, w: float, n: int) -> None:
    t = np.linspace(0.0, 4.0, n)
    vel = np.tile([v, w], (n, 1))
    p = dead_reckoning(t, vel)
    np.testing.assert_allclose(p[-1], _arc(v, w, 4.0), atol=1e-7)
    # between stamps: the arc continued from the last row
    q = odometry_at(t, vel, p, np.array([4.0 / 3]))
    np.testing.assert_allclose(q[0], _arc(v, w, 4.0 / 3), atol=1e-7)


def test_turn_distance_and_bounds() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    vel = np.array([[0.2, 0.5], [0.2, -0.5], [0.0, 0.0], [0.0, 0.0]])
    turn, dist = turned_and_travelled(t, vel, np.array([0.0, 1.0, 2.0, 2.5]))
    np.testing.assert_allclose(turn, [0.0, 0.5, 1.0, 1.0])  # back and forth: 1 rad turned, 0 net
    np.testing.assert_allclose(dist, [0.0, 0.2, 0.4, 0.4])
    bd = IncrementBounds()
    b = increment_bounds(np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.array([0.0, 0.0]), bd)
    assert b[0, 0] == pytest.approx(bd.trans_floor)
    assert b[1, 2] == pytest.approx(bd.rot_per_rad + bd.rot_per_m + bd.rot_floor)
    with pytest.raises(InputError, match="trans_floor"):
        IncrementBounds(trans_floor=-1.0)
    with pytest.raises(InputError, match="delay"):
        VelocityNoise(delay=math.nan)


def test_increment_covariances_follow_the_model() -> None:
    nz = VelocityNoise(sigma_rot_spin_per_sqrt_s=0.2)
    turn, dist, dt, spin = np.array([0.5]), np.array([2.0]), np.array([4.0]), np.array([1.0])
    cov = increment_covariances(turn, dist, dt, nz, spin)[0]
    assert cov[0, 0] == pytest.approx((0.1 * 2.0) ** 2 + 0.01**2 * 4.0)
    assert cov[1, 1] == cov[0, 0]
    assert cov[2, 2] == pytest.approx((0.05 * 0.5) ** 2 + 0.04**2 * 4.0 + 0.2**2 * 1.0)
    assert np.count_nonzero(cov - np.diag(np.diag(cov))) == 0


def test_velocity_increments_chain_to_the_dead_reckoning() -> None:
    """The increments between events compose to the odometry at the events; same-time events get zero
    increments; the spin noise widens the heading box by SPIN_BOUND_SIGMAS σ."""
    t = np.arange(0.0, 10.0, 0.1)
    vel = np.column_stack([0.2 + 0.1 * np.sin(t), 0.3 * np.cos(0.5 * t)])
    ev = np.array([0.5, 1.0, 1.0, 2.5, 4.0, 4.0, 7.3])
    out = velocity_increments(t, vel, ev, VelocityNoise(delay=0.0))
    rel = relative_pose(out.poses[:-1], out.poses[1:])
    np.testing.assert_allclose(out.increments[1:, :2], rel[:, :2], atol=1e-12)
    same = np.r_[True, np.diff(ev) == 0]
    assert np.all(out.increments[same] == 0)
    assert np.all(out.bounds[same] == 0)
    assert np.all(out.covariances[~same][:, [0, 1, 2], [0, 1, 2]] > 0)
    spin = velocity_increments(
        t,
        np.column_stack([np.zeros_like(t), vel[:, 1]]),
        ev,
        VelocityNoise(delay=0.0, sigma_rot_spin_per_sqrt_s=0.1),
    )
    plain = velocity_increments(
        t,
        np.column_stack([np.zeros_like(t), vel[:, 1]]),
        ev,
        VelocityNoise(delay=0.0, sigma_rot_spin_per_sqrt_s=0.0),
    )
    dspin = np.diff(ev, prepend=ev[0])
    np.testing.assert_allclose(
        spin.bounds[:, 2] - plain.bounds[:, 2], SPIN_BOUND_SIGMAS * 0.1 * np.sqrt(dspin)
    )


def test_mrclam_dead_reckoning_against_vicon(datasets_dir: Path) -> None:
    from loc2d.io.mrclam import load_dataset, load_robot
    from loc2d.io.records import interpolate_poses

    folder = datasets_dir / "mrclam_dataset7"
    ds = load_dataset(folder)
    rob = load_robot(folder, 1, ds.barcodes)
    dr = dead_reckoning(rob.odometry_stamps, rob.odometry)
    t = rob.odometry_stamps[0] + np.arange(0.0, 60.0, 2.0)
    odo = odometry_at(rob.odometry_stamps, rob.odometry, dr, t)
    gt = interpolate_poses(rob.groundtruth_stamps, rob.groundtruth, t)
    # 2-second increments of the commanded-velocity odometry against Vicon: a few cm
    a = relative_pose(gt[:-1], gt[1:])
    b = relative_pose(odo[:-1], odo[1:])
    assert np.median(np.hypot(*(a[:, :2] - b[:, :2]).T)) < 0.05


def test_odometry_delay_shifts_the_dead_reckoning() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    vel = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    p0 = odometry_at(t, vel, dead_reckoning(t, vel), np.array([0.5, 1.2]))
    p1 = odometry_at(t + 0.2, vel, dead_reckoning(t + 0.2, vel), np.array([0.5, 1.2]))
    np.testing.assert_allclose(p0[:, 0], [0.5, 1.0])
    np.testing.assert_allclose(p1[:, 0], [0.3, 1.0])


def test_spin_time_counts_turning_on_the_spot_only() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    # driving and turning, turning on the spot, standing still, turning on the spot slowly forward
    vel = np.array([[0.2, 0.5], [0.0, 0.4], [0.0, 0.0], [0.01, -0.3], [0.0, 0.0]])
    q = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 3.5, 4.0, 9.0])
    np.testing.assert_allclose(spin_time(t, vel, q, 0.02), [0, 0, 0, 0.5, 1, 1, 1.5, 2, 2])
    # a slower spin threshold no longer counts the 0.01 m/s row
    np.testing.assert_allclose(spin_time(t, vel, q, 0.005)[-1], 1.0)
