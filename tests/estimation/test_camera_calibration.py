"""The self-calibrating bearing EKF: Jacobians by finite differences, NEES by Monte Carlo, recovery of
a camera offset and yaw from simulated bearings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.camera_calibration import (
    CalibrationConfig,
    bearing_model_calibrated,
    initial_state,
    pose_rate,
    predict_calibrated,
    robot_bearing_correction,
    track_calibrated,
)
from loc2d.testing import assert_jacobian

LANDMARKS = np.array([[4.0, 0.0], [0.0, 4.0], [-4.0, 0.0], [0.0, -4.0], [3.0, 3.0], [-3.0, -3.0]])
STATE = np.array([0.3, -0.2, 0.7, 0.93, 0.9, 0.08, 0.03, 0.01, 0.03])
RATE = np.array([0.12, -0.05, 0.4])


def test_bearing_jacobian_matches_finite_differences() -> None:
    for lm in LANDMARKS:
        _, jac = bearing_model_calibrated(STATE, lm, RATE)
        assert_jacobian(
            lambda s, lm=lm: bearing_model_calibrated(s, lm, RATE)[0], jac, STATE, angle_outputs=(0,)
        )


def test_predict_jacobian_matches_finite_differences() -> None:
    cfg = CalibrationConfig()
    inc = np.array([0.2, 0.01, 0.15])
    cov = np.eye(9) * 0.01
    _, _, f = predict_calibrated(STATE, cov, inc, np.eye(3) * 1e-4, 0.25, cfg)
    assert_jacobian(lambda s: predict_calibrated(s, cov, inc, np.eye(3) * 1e-4, 0.25, cfg)[0], f, STATE)


def test_pose_rate_is_the_rotated_scaled_increment_per_second() -> None:
    mean = STATE.copy()
    inc = np.array([0.2, 0.02, -0.1])
    rate = pose_rate(mean, inc, 0.5)
    nxt, _, _ = predict_calibrated(
        mean, np.eye(9) * 0.0, inc * 1e-6, np.zeros((3, 3)), 0.0, CalibrationConfig()
    )
    # the rate of an infinitesimal step along the same increment
    np.testing.assert_allclose(rate * 0.5 * 1e-6, nxt[:3] - mean[:3], rtol=1e-6, atol=1e-15)
    assert np.all(pose_rate(mean, inc, 0.0) == 0.0)


def test_correction_reexpresses_the_camera_bearing_at_the_robot() -> None:
    # z + δ must equal the bearing from the robot's point along ψ when z is the camera's exact bearing
    for lm in LANDMARKS:
        z, _ = bearing_model_calibrated(STATE, lm, RATE)
        robot = math.atan2(lm[1] - STATE[1], lm[0] - STATE[0]) - STATE[2]
        assert math.remainder(
            z + robot_bearing_correction(STATE, lm, RATE) - robot, 2 * math.pi
        ) == pytest.approx(0.0, abs=1e-12)


def _simulate(rng: np.random.Generator, n: int, truth: np.ndarray, sigma: float):
    """A robot driving with varied commanded increments (true gain/scale in ``truth``), bearings from a
    camera at (o, β) with latency τ to every landmark within ±0.6 rad each step."""
    pose = np.array([0.0, -1.0, 0.0])
    stamps, bearings, known, incs = [], [], [], []
    poses = []
    t = 0.0
    for i in range(n):
        t += 0.5
        cmd = np.array([0.1 + 0.08 * math.cos(i / 7.0), 0.0, 0.35 * math.sin(i / 11.0)])  # varied turns
        g, k = truth[3], truth[4]
        u = np.array([k * cmd[0], k * cmd[1], g * cmd[2]])
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pose = np.array([pose[0] + c * u[0] - s * u[1], pose[1] + s * u[0] + c * u[1], pose[2] + u[2]])
        state = truth.copy()
        state[:3] = pose
        rate = pose_rate(state, cmd, 0.5)  # the filter's model of the latency: the pose's rate
        seen = [(j, bearing_model_calibrated(state, lm, rate)[0]) for j, lm in enumerate(LANDMARKS)]
        seen = [(j, h) for j, h in seen if abs(h) < 0.6] or [(-1, 0.0)]  # -1: an event without identity
        for m, (j, h) in enumerate(seen):
            stamps.append(t)
            bearings.append(h + sigma * rng.standard_normal())
            known.append(j)
            incs.append(cmd if m == 0 else np.zeros(3))
            poses.append(pose)
    inc = np.array(incs)
    covs = np.array([np.diag([1e-6, 1e-6, 1e-6]) if np.any(d) else np.zeros((3, 3)) for d in inc])
    return np.array(stamps), np.array(bearings), np.array(known), inc, covs, np.array(poses)


def test_recovers_camera_offset_yaw_latency_gain_and_scale() -> None:
    rng = np.random.default_rng(3)
    truth = np.array([0.0, 0.0, 0.0, 0.92, 0.9, 0.08, -0.04, 0.012, 0.03])
    t, z, ids, inc, covs, poses = _simulate(rng, 200, truth, 0.005)
    cfg = CalibrationConfig(sigma_bearing=0.005, gain_walk=0.0, scale_walk=0.0)
    out = track_calibrated(poses[0], np.eye(3) * 1e-4, t, z, ids, inc, covs, LANDMARKS, cfg)
    final, sig = out.states[-1], out.sigmas[-1]
    err = final[3:] - truth[3:]
    assert np.all(np.abs(err) < 4 * sig[3:] + 1e-4), (err, sig[3:])
    assert abs(err[2]) < 0.01
    assert abs(err[3]) < 0.01
    assert abs(err[4]) < 0.003
    assert abs(err[5]) < 0.01  # latency [s]
    # without the calibration the same bearings leave a larger position error
    plain = track_calibrated(poses[0], np.eye(3) * 1e-4, t, z, ids, inc, covs, LANDMARKS,
                             CalibrationConfig(sigma_bearing=0.005, estimate_camera=False))  # fmt: skip
    e_cal = np.median(np.hypot(*(out.poses[:, :2] - poses[:, :2]).T))
    e_plain = np.median(np.hypot(*(plain.poses[:, :2] - poses[:, :2]).T))
    assert e_cal < 0.5 * e_plain


def test_nees_is_consistent_by_monte_carlo() -> None:
    # truths drawn from the filter's prior; the calibration states' NEES averaged over the runs ≈ 6
    rng = np.random.default_rng(7)
    cfg = CalibrationConfig(sigma_bearing=0.01, sigma_gain=0.03, sigma_scale=0.03, sigma_offset=0.05,
                            sigma_yaw=0.01, gain_walk=0.0, scale_walk=0.0)  # fmt: skip
    start = np.array([0.0, -1.0, 0.0])
    mean0, cov0 = initial_state(start, np.eye(3) * 1e-8, cfg)
    nees = []
    for _ in range(60):
        tr = mean0 + np.linalg.cholesky(cov0 + 1e-14 * np.eye(9)) @ rng.standard_normal(9)
        tr[:3] = start
        t, z, ids, inc, covs, poses = _simulate(rng, 30, tr, 0.01)
        first = poses[0]  # the pose after the first command: the filter starts there, exactly
        out = track_calibrated(first, np.eye(3) * 1e-8, t, z, ids, inc, covs, LANDMARKS, cfg)
        full_cov_inv = np.linalg.inv(np.diag(out.sigmas[-1, 3:] ** 2))
        e = out.states[-1, 3:] - tr[3:]
        nees.append(float(e @ full_cov_inv @ e))
    # marginal per-state NEES (diagonal of P): mean over 60 runs of a χ²-like sum of 6 terms
    assert 0.5 * 6 < float(np.mean(nees)) < 1.6 * 6


def test_rejects_bad_input() -> None:
    with pytest.raises(InputError):
        CalibrationConfig(sigma_bearing=0.0)
    with pytest.raises(InputError):
        track_calibrated(
            np.zeros(3), np.eye(3), [0.0], [0.1], [99], np.zeros((1, 3)), np.zeros((1, 3, 3)), LANDMARKS
        )
