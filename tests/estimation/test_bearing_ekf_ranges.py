"""The EKF's range–bearing update (`loc2d.estimation.bearing_ekf.range_bearing_update`): its
innovation and Jacobian against finite differences, and NEES by Monte Carlo with a landmark
covariance."""

from __future__ import annotations

import math

import numpy as np

from loc2d.estimation.bearing_ekf import bearing_model, range_bearing_update
from loc2d.estimation.ekf import Gaussian
from loc2d.geometry import angle_diff
from loc2d.testing import assert_jacobian, nees, numerical_jacobian


def test_update_is_the_linearised_joint_model() -> None:
    """The gain equals P Hᵀ S⁻¹ with H the finite-difference Jacobian of (bearing, range)."""
    b = Gaussian(np.array([0.5, -0.2, 0.3]), np.diag([0.04, 0.03, 0.01]))
    lm = np.array([3.0, 1.5])

    def h(z: np.ndarray) -> np.ndarray:
        return np.array([bearing_model(z, lm)[0], math.hypot(*(lm - z[:2]))])

    out = range_bearing_update(b, 0.1, 2.9, lm, np.eye(2) * 1e-4, 0.01, 0.05)
    jac = numerical_jacobian(h, b.mean, angle_outputs=(0,))
    s = jac @ b.cov @ jac.T + np.diag([0.01**2, 0.05**2])
    jl = numerical_jacobian(lambda x: np.array([bearing_model(b.mean, x)[0], math.hypot(*(x - b.mean[:2]))]),
                            lm, angle_outputs=(0,))  # fmt: skip
    s += jl @ (np.eye(2) * 1e-4) @ jl.T
    np.testing.assert_allclose(out.cov_innovation, s, rtol=1e-6)
    np.testing.assert_allclose(out.gain, b.cov @ jac.T @ np.linalg.inv(s), rtol=1e-6)
    assert_jacobian(h, jac, b.mean, angle_outputs=(0,))


def test_nees_with_ranges_is_consistent() -> None:
    """Static robot, Gaussian bearings and ranges, Gaussian landmark errors: mean NEES over 300 runs
    of 8 updates ≈ 3 (±0.3: about three standard errors of the mean of χ²₃)."""
    rng = np.random.default_rng(4)
    lms = np.array([[4.0, 0.0], [0.0, 4.0], [-3.0, -1.0], [2.0, -3.0]])
    truth = np.array([0.3, -0.2, 0.1])
    sb, sr = math.radians(1.0), 0.05
    c_lm = np.diag([0.02**2, 0.01**2])
    p0 = np.diag([0.2**2, 0.2**2, math.radians(5.0) ** 2])
    vals = []
    for _ in range(300):
        b = Gaussian(truth + rng.multivariate_normal(np.zeros(3), p0), p0)
        for j in range(4):  # each landmark once (its error is then independent between updates)
            lm_true = lms[j] + rng.multivariate_normal(np.zeros(2), c_lm)
            beta = bearing_model(truth, lm_true)[0] + rng.normal(0.0, sb)
            rho = math.hypot(*(lm_true - truth[:2])) + rng.normal(0.0, sr)
            b = range_bearing_update(b, float(beta), rho, lms[j], c_lm, sb, sr).belief
        e = b.mean - truth
        e[2] = float(angle_diff(b.mean[2], truth[2]))
        vals.append(float(nees(e, b.cov)))
    assert 2.7 < np.mean(vals) < 3.3
