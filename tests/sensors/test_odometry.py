"""Differential-drive and increment odometry: models, Jacobians by finite differences, Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.geometry.poses import compose_poses
from loc2d.sensors.odometry import (
    DiffDrive,
    IncrementNoise,
    PoseIncrement,
    WheelTick,
    body_velocity,
    dead_reckoning,
    diff_drive_cov_process,
    diff_drive_jacobians,
    diff_drive_motion,
    increment_covariance,
    increment_from_poses,
    predict_increment,
    predict_motion,
    predict_wheels,
    simulate_wheel_readings,
    wheel_rate_variance,
    wheel_rates_from_velocity,
)
from loc2d.testing import assert_jacobian

DRIVE = DiffDrive(0.1, 0.11, 0.5, 0.02, 2e-4)

finite = st.floats(-5, 5)


@settings(max_examples=40, deadline=None)
@given(finite, finite, st.floats(-3, 3), st.floats(-20, 20), st.floats(-20, 20), st.floats(0.001, 0.5))
def test_diff_drive_jacobians_match_finite_differences(
    x: float, y: float, th: float, wl: float, wr: float, dt: float
) -> None:
    pose = np.array([x, y, th])
    u = np.array([wl, wr])
    a, b = diff_drive_jacobians(pose, u, dt, DRIVE)
    assert_jacobian(lambda p: diff_drive_motion(p, u, dt, DRIVE), a, pose, angle_outputs=(2,), atol=1e-6)
    assert_jacobian(lambda v: diff_drive_motion(pose, v, dt, DRIVE), b, u, angle_outputs=(2,), atol=1e-6)


def test_diff_drive_straight_and_turn_in_place() -> None:
    drive = DiffDrive.create(wheel_radius=0.1, axle_length=0.5)
    # straight: both wheels 10 rad/s for 1 s → 1 m forward along heading π/2
    p = diff_drive_motion([1.0, 2.0, np.pi / 2], [10.0, 10.0], 1.0, drive)
    np.testing.assert_allclose(p, [1.0, 3.0, np.pi / 2], atol=1e-12)
    # turn in place: ω = r (ωR − ωL)/L = 0.1·2/0.5 = 0.4 rad/s
    p = diff_drive_motion([0.0, 0.0, 0.0], [-1.0, 1.0], 1.0, drive)
    np.testing.assert_allclose(p, [0.0, 0.0, 0.4], atol=1e-12)
    vel = body_velocity([[-1.0, 1.0], [10.0, 10.0]], drive)
    np.testing.assert_allclose(vel, [[0.0, 0.4], [1.0, 0.0]])
    np.testing.assert_allclose(wheel_rates_from_velocity(vel, drive), [[-1.0, 1.0], [10.0, 10.0]])


def test_midpoint_model_close_to_exact_arc() -> None:
    drive = DiffDrive.create()
    v, w, dt = 0.5, 1.0, 1 / 75
    u = wheel_rates_from_velocity([v, w], drive)
    p = diff_drive_motion([0.0, 0.0, 0.0], u, dt, drive)
    exact = np.array([v / w * np.sin(w * dt), v / w * (1 - np.cos(w * dt)), w * dt])
    np.testing.assert_allclose(p, exact, atol=1e-7)  # O(Δs Δθ²) mid-point error


def test_process_covariance_monte_carlo() -> None:
    """Q = B Σu Bᵀ agrees with the scatter of the motion under simulated readings (first order)."""
    rng = np.random.default_rng(0)
    drive = DiffDrive.create(sigma_rate_density=0.05, var_slip_per_rad=1e-3)
    pose = np.array([1.0, -2.0, 0.7])
    u_true = np.array([4.0, 6.0])
    dt = 0.05
    reads = simulate_wheel_readings(np.broadcast_to(u_true, (40000, 2)), dt, drive, rng)
    poses = diff_drive_motion(pose, reads, dt, drive)
    q = diff_drive_cov_process(pose, u_true, dt, drive)
    emp = np.cov(poses.T)
    np.testing.assert_allclose(emp, q, rtol=0.05, atol=1e-3 * np.max(np.abs(q)))


def test_wheel_variance_consistent_under_splitting() -> None:
    """A tick of 2T carries the variance of two ticks of T (rotation angle variance adds)."""
    drive = DiffDrive.create()
    u = np.array([3.0, -2.0])
    var1 = wheel_rate_variance(u, 0.01, drive) * 0.01**2
    var2 = wheel_rate_variance(u, 0.02, drive) * 0.02**2
    np.testing.assert_allclose(var2, 2 * var1)
    assert np.all(wheel_rate_variance(u, 0.0, drive) == 0.0)


def test_predict_wheels_and_dispatch() -> None:
    tick = WheelTick(np.array([5.0, 5.5]), 1 / 75)
    m = predict_wheels([0.0, 0.0, 0.3], tick, DRIVE)
    np.testing.assert_allclose(
        m.mean_pred, diff_drive_motion([0.0, 0.0, 0.3], tick.wheel_rates, tick.dt, DRIVE)
    )
    np.testing.assert_allclose(
        m.cov_process, diff_drive_cov_process([0, 0, 0.3], tick.wheel_rates, tick.dt, DRIVE)
    )
    assert np.all(np.linalg.eigvalsh(m.cov_process) >= -1e-18)
    m2 = predict_motion([0.0, 0.0, 0.3], tick, DRIVE)
    np.testing.assert_allclose(m2.jac_state, m.jac_state)
    with pytest.raises(InputError):
        predict_motion([0.0, 0.0, 0.3], tick, None)


@settings(max_examples=30, deadline=None)
@given(finite, finite, st.floats(-3, 3), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))
def test_increment_model(x: float, y: float, th: float, dx: float, dy: float, dth: float) -> None:
    mean = np.array([x, y, th])
    delta = np.array([dx, dy, dth])
    inc = PoseIncrement(delta, increment_covariance(delta, IncrementNoise()))
    m = predict_increment(mean, inc)
    np.testing.assert_allclose(m.mean_pred, compose_poses(mean, delta))
    assert_jacobian(lambda p: compose_poses(p, delta), m.jac_state, mean, angle_outputs=(2,))
    # Q is J_Δ cov J_Δᵀ: rotation-invariant trace for the isotropic xy part
    assert np.trace(m.cov_process) == pytest.approx(np.trace(inc.cov))
    m2 = predict_motion(mean, inc, None)
    np.testing.assert_allclose(m2.cov_process, m.cov_process)


def test_increment_from_odometry_poses_round_trip() -> None:
    a = np.array([1.0, 2.0, 0.5])
    b = np.array([1.5, 2.4, 0.9])
    d = increment_from_poses(a, b)
    np.testing.assert_allclose(compose_poses(a, d), b, atol=1e-12)
    inc = PoseIncrement.from_odometry_poses(a, b, IncrementNoise(0.1, 0.1, 0.0, 0.0, 0.0))
    dist = np.hypot(d[0], d[1])
    np.testing.assert_allclose(np.diag(inc.cov), [(0.1 * dist) ** 2, (0.1 * dist) ** 2, (0.1 * 0.4) ** 2])


def test_dead_reckoning_matches_stepwise_motion() -> None:
    rng = np.random.default_rng(3)
    u = rng.uniform(-5, 8, (50, 2))
    dt = rng.uniform(0.005, 0.05, 50)
    traj = dead_reckoning([0.5, 0.1, -1.0], u, dt, DRIVE)
    p = np.array([0.5, 0.1, -1.0])
    for k in range(50):
        p = diff_drive_motion(p, u[k], dt[k], DRIVE)
        np.testing.assert_allclose(traj[k + 1], p, atol=1e-9)


def test_biased_drive_and_validation() -> None:
    b = DRIVE.biased(radius_left_scale=1.01, axle_scale=0.99)
    assert b.radius_left == pytest.approx(0.101)
    assert b.axle_length == pytest.approx(0.495)
    assert b.radius_right == DRIVE.radius_right
    with pytest.raises(InputError):
        DiffDrive(0.1, 0.1, -0.5)
    with pytest.raises(InputError):
        DiffDrive(0.1, 0.1, 0.5, sigma_rate_density=float("nan"))
    with pytest.raises(InputError):
        diff_drive_motion([0, 0, 0], [1.0], 0.1, DRIVE)
    with pytest.raises(InputError):
        diff_drive_motion([0, 0, 0], [1.0, 1.0], -0.1, DRIVE)


@settings(max_examples=30, deadline=None)
@given(finite, finite, st.floats(-3, 3), st.floats(-20, 20), st.floats(-20, 20), st.floats(0.0, 0.5))
def test_fused_prediction_equals_model_plus_ekf_predict(
    x: float, y: float, th: float, wl: float, wr: float, dt: float
) -> None:
    from loc2d.estimation.ekf import predict
    from loc2d.sensors.odometry import predict_wheels_fused

    rng = np.random.default_rng(0)
    a = rng.normal(size=(3, 3)) * 0.1
    cov = a @ a.T
    tick = WheelTick(np.array([wl, wr]), dt)
    mean = np.array([x, y, th])
    m = predict_wheels(mean, tick, DRIVE)
    g = predict(m.mean_pred, cov, m.jac_state, m.cov_process)
    xf, pf = predict_wheels_fused(mean, cov, tick, DRIVE)
    np.testing.assert_allclose(xf, g.mean, atol=1e-12)
    np.testing.assert_allclose(pf, g.cov, rtol=1e-10, atol=1e-15)


def test_a_step_of_a_subnormal_duration_is_predicted() -> None:
    """The process noise of a 2.2e-313 s step is subnormal; the covariance check is scale-free."""
    from loc2d.estimation.ekf import predict

    m = predict_wheels(np.zeros(3), WheelTick(np.array([1.0, 2.0]), 2.2e-313), DRIVE)
    assert 0.0 < float(np.abs(m.cov_process).max()) < 1e-300
    g = predict(m.mean_pred, np.eye(3) * 1e-4, m.jac_state, m.cov_process)
    np.testing.assert_allclose(g.cov, np.eye(3) * 1e-4, atol=1e-12)


def test_a_rank_deficient_subnormal_process_noise_is_accepted() -> None:
    """No turn, a 2.2e-313 s step: the (rank-deficient) process noise is subnormal, where round-off
    is absolute (5e-324), not relative; the covariance check tolerates it and still refuses a
    clearly indefinite subnormal matrix."""
    from loc2d.estimation.ekf import FilterInputError, predict

    m = predict_wheels(np.array([0.0, 0.0, 1.0]), WheelTick(np.array([0.0, 0.0]), 2.2250738585e-313), DRIVE)
    assert 0.0 < float(np.abs(m.cov_process).max()) < 1e-300
    g = predict(m.mean_pred, np.eye(3) * 1e-4, m.jac_state, m.cov_process)
    np.testing.assert_allclose(g.cov, np.eye(3) * 1e-4, atol=1e-12)
    bad = np.diag([1e-318, -1e-318, 1e-318])
    with pytest.raises(FilterInputError, match="positive semi-definite"):
        predict(m.mean_pred, np.eye(3) * 1e-4, m.jac_state, bad)
