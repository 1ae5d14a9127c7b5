"""The EKF baseline on bearings (models, Jacobians, NEES, equality of the two backends)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.bearing_ekf import (
    bearing_model,
    bearing_update,
    cov_from_box_shape,
    cov_from_disc_shape,
    predict_increment,
    run_bearing_ekf,
    sigma_from_bound,
)
from loc2d.estimation.ekf import Gaussian
from loc2d.geometry import angle_diff, compose_poses, wrap_angle
from loc2d.maps.landmarks import LandmarkMap, builtin_landmark_map
from loc2d.sensors.goniometer import Goniometer, simulate_scan
from loc2d.sim.omni import DeadReckoning, office_course, simulate_dead_reckoning
from loc2d.testing import assert_jacobian, nees


def test_bearing_model_jacobians() -> None:
    z = np.array([1.0, 2.0, 0.4])
    lm = np.array([4.0, -1.0])
    h, jz, jl = bearing_model(z, lm)
    assert h == pytest.approx(float(wrap_angle(math.atan2(-3.0, 3.0) - 0.4)))
    assert_jacobian(lambda x: bearing_model(x, lm)[0], jz, z, angle_outputs=(0,))
    assert_jacobian(lambda x: bearing_model(z, x)[0], jl, lm, angle_outputs=(0,))
    with pytest.raises(InputError):
        bearing_model(z, z[:2])


def test_sigma_conversions_match_monte_carlo() -> None:
    rng = np.random.default_rng(0)
    u = rng.uniform(-2.0, 2.0, 200_000)
    assert float(sigma_from_bound(2.0)) == pytest.approx(u.std(), rel=0.01)
    # uniform in a disc of radius r: per-axis variance r²/4
    r = 0.01
    rad = r * np.sqrt(rng.uniform(size=200_000))
    ang = rng.uniform(-np.pi, np.pi, 200_000)
    xy = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=-1)
    np.testing.assert_allclose(np.cov(xy.T), cov_from_disc_shape(np.eye(2) * r**2), atol=0.02 * r**2 / 4)
    # uniform in the box inscribed in 3 diag(a²): variance a²/3
    a = np.array([0.1, 0.2, 0.3])
    box = rng.uniform(-a, a, size=(200_000, 3))
    expected = np.diag(cov_from_box_shape(3 * np.diag(a**2)))
    np.testing.assert_allclose(np.diag(np.cov(box.T)), expected, rtol=0.02)


def test_predict_increment_mean_and_cov() -> None:
    b = Gaussian(np.array([1.0, 1.0, 0.5]), np.diag([0.01, 0.02, 0.001]))
    dz = np.array([0.5, 0.1, 0.2])
    out = predict_increment(b, dz, np.diag([1e-4, 1e-4, 1e-5]))
    np.testing.assert_allclose(out.mean, compose_poses(b.mean, dz))
    assert np.all(np.linalg.eigvalsh(out.cov) > 0)
    assert np.trace(out.cov) > np.trace(b.cov)


def test_ekf_nees_is_consistent_on_white_noise() -> None:
    """Static robot, white Gaussian bearings: the mean NEES over Monte Carlo runs is ≈ 3."""
    rng = np.random.default_rng(1)
    lms = np.array([[4.0, 0.0], [0.0, 4.0], [-3.0, -1.0], [2.0, -3.0]])
    truth = np.array([0.3, -0.2, 0.1])
    sigma = math.radians(0.5)
    p0 = np.diag([0.1**2, 0.1**2, math.radians(3.0) ** 2])
    vals = []
    for _ in range(300):
        b = Gaussian(truth + rng.multivariate_normal(np.zeros(3), p0), p0)
        for k in range(12):
            j = k % 4
            h = bearing_model(truth, lms[j])[0]
            b = bearing_update(b, float(h + rng.normal(0.0, sigma)), lms[j], np.zeros((2, 2)), sigma).belief
        e = b.mean - truth
        e[2] = float(angle_diff(b.mean[2], truth[2]))
        vals.append(float(nees(e, b.cov)))
    assert 2.5 < np.mean(vals) < 3.5  # χ²₃ mean 3; 300 runs: ±0.3 covers ±3 standard errors


def _run(seconds: float) -> tuple[LandmarkMap, np.ndarray, np.ndarray, DeadReckoning, np.ndarray]:
    rng = np.random.default_rng(2)
    nominal = builtin_landmark_map()
    true_map = nominal.perturbed(rng)
    course = office_course(2.0)
    gonio = Goniometer(false_rate=0.05)
    scans = [
        simulate_scan(gonio, true_map, course.pose_at, k * gonio.period, rng)
        for k in range(int(seconds / gonio.period))
    ]
    stamps = np.concatenate([s.stamps for s in scans])
    bearings = np.concatenate([s.bearings for s in scans])
    dr = simulate_dead_reckoning(course.pose_at, np.concatenate([[0.0], stamps]), rng=rng)
    return nominal, stamps, bearings, dr, course.pose_at(stamps)


def test_backends_agree_and_track() -> None:
    nominal, stamps, bearings, dr, truth = _run(2.0)
    p0 = office_course(2.0).pose_at(np.array([0.0]))[0]
    init = Gaussian(p0, np.diag([0.02**2, 0.02**2, 0.005**2]))
    sigma = float(sigma_from_bound(math.radians(0.02)))
    args = (init, bearings, dr.increments, cov_from_box_shape(dr.shape_bounds), nominal, sigma)
    fast = run_bearing_ekf(*args, stamps=stamps)
    ref = run_bearing_ekf(*args, stamps=stamps, backend="reference")
    np.testing.assert_allclose(fast.means, ref.means, atol=1e-10)
    np.testing.assert_allclose(fast.covs, ref.covs, atol=1e-14, rtol=1e-8)
    np.testing.assert_array_equal(fast.landmarks, ref.landmarks)
    assert (fast.n_fused, fast.n_gated) == (ref.n_fused, ref.n_gated)
    pos = np.hypot(*(fast.means[:, :2] - truth[:, :2]).T)
    assert pos[stamps > 0.5].max() < 0.05
    assert fast.n_fused > 0.8 * len(stamps)


def test_bad_input() -> None:
    nominal = builtin_landmark_map()
    init = Gaussian(np.array([1.0, 1.0, 0.0]), np.eye(3) * 1e-4)
    with pytest.raises(InputError):
        run_bearing_ekf(init, [0.1, 0.2], np.zeros((1, 3)), np.zeros((2, 3, 3)), nominal, 1e-3)
    with pytest.raises(InputError):
        run_bearing_ekf(init, [0.1], np.zeros((1, 3)), np.zeros((1, 3, 3)), nominal, 0.0)
    with pytest.raises(InputError):
        run_bearing_ekf(init, [0.1], np.zeros((1, 3)), np.zeros((1, 3, 3)), nominal, 1e-3, backend="gpu")  # type: ignore[arg-type]
