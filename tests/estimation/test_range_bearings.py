"""Range–bearing posture solve (`loc2d.estimation.range_bearings`): exact closed form from two ranged
landmarks, mixed measurements, Jacobians by finite differences of the solve, covariance by Monte Carlo
(NEES), degenerate geometry and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from loc2d.errors import InputError
from loc2d.estimation.bearings import predict_bearings
from loc2d.estimation.range_bearings import (
    predict_ranges,
    predict_ranges_jacobians,
    solve_range_bearings,
)
from loc2d.geometry.angles import wrap_angle
from loc2d.testing import assert_jacobian, nees

LM = np.array([[4.0, 1.0], [1.0, 5.0], [-3.0, 2.0], [2.0, -3.0]])
POSE = np.array([0.5, 0.3, 0.6])


def test_two_ranged_landmarks_give_the_exact_pose() -> None:
    lm = LM[:2]
    sol = solve_range_bearings(lm, predict_bearings(POSE, lm), predict_ranges(POSE, lm), refine=0)
    assert sol
    np.testing.assert_allclose(sol.pose, POSE, atol=1e-12)
    # batched, and a mixed item (3 bearings, 1 range) solved from the bearing closed form
    lm3 = LM[:3]
    rho = predict_ranges(POSE, lm3)
    rho_mixed = np.array([rho[0], np.nan, np.nan])
    lm_b = np.stack([lm3, lm3])
    batch = solve_range_bearings(lm_b, predict_bearings(POSE, lm3), np.stack([rho, rho_mixed]))
    np.testing.assert_allclose(batch.pose, np.stack([POSE, POSE]), atol=1e-9)
    assert batch.jac_ranges.shape == (2, 3, 3)
    np.testing.assert_array_equal(batch.jac_ranges[1][:, 1:], 0.0)


def test_range_jacobians_match_finite_differences() -> None:
    ja, jl = predict_ranges_jacobians(POSE, LM)
    assert_jacobian(lambda z: predict_ranges(z, LM), ja, POSE)
    for i in range(LM.shape[0]):
        def f(p: np.ndarray, i: int = i) -> np.ndarray:
            lm = LM.copy()
            lm[i] = p
            return predict_ranges(POSE, lm)[i : i + 1]

        assert_jacobian(f, jl[i], LM[i])


def test_solution_jacobians_match_finite_differences_of_the_solve() -> None:
    """Overdetermined (4 landmarks): ∂pose/∂α, ∂pose/∂ρ, ∂pose/∂L of the converged solve at exact
    measurements (where the first-order derivative of the minimiser is exact: zero residuals)."""
    al = predict_bearings(POSE, LM)
    rho = predict_ranges(POSE, LM)
    kw = {"sigma_bearing": 0.01, "sigma_range": np.array([0.05, 0.05, 0.1, 0.1]), "refine": 12}
    sol = solve_range_bearings(LM, al, rho, **kw)  # type: ignore[arg-type]
    assert_jacobian(lambda a: solve_range_bearings(LM, a, rho, **kw).pose, sol.jac_bearings, al,  # type: ignore[arg-type]
                    rtol=1e-4, atol=1e-7, angle_outputs=(2,))  # fmt: skip
    assert_jacobian(lambda r: solve_range_bearings(LM, al, r, **kw).pose, sol.jac_ranges, rho,  # type: ignore[arg-type]
                    rtol=1e-4, atol=1e-7, angle_outputs=(2,))  # fmt: skip
    flat = LM.ravel()
    assert_jacobian(lambda x: solve_range_bearings(x.reshape(4, 2), al, rho, **kw).pose,  # type: ignore[arg-type]
                    sol.jac_landmarks.reshape(3, 8), flat, rtol=1e-4, atol=1e-7,
                    angle_outputs=(2,))  # fmt: skip


@pytest.mark.parametrize("n", [2, 4])
def test_covariance_by_monte_carlo_nees(n: int) -> None:
    """NEES over 2000 noisy solves (landmark covariance included) is χ²(3): its mean inside the 99 %
    band of the mean of 2000 χ²(3) draws, and 95 % of the values below χ²₀.₉₅(3) to within 1.5 %."""
    rng = np.random.default_rng(11)
    m = 2000
    lm = LM[:n]
    c_lm = np.diag([0.02**2, 0.01**2])
    sb, sr = 0.01, 0.04
    lm_true = lm + rng.multivariate_normal(np.zeros(2), c_lm, size=(m, n))
    al = predict_bearings(POSE, lm_true) + rng.normal(0, sb, (m, n))
    rho = predict_ranges(POSE, lm_true) + rng.normal(0, sr, (m, n))
    sol = solve_range_bearings(lm, al, rho, sigma_bearing=sb, sigma_range=sr, cov_landmarks=c_lm)
    assert sol
    e = sol.pose - POSE
    e[:, 2] = wrap_angle(e[:, 2])
    v = nees(e, sol.cov)
    lo, hi = chi2.ppf(0.005, 3 * m) / m, chi2.ppf(0.995, 3 * m) / m
    assert lo < float(np.mean(v)) < hi
    assert abs(float(np.mean(v < chi2.ppf(0.95, 3))) - 0.95) < 0.015


def test_degenerate_and_bad_input() -> None:
    same = np.array([[2.0, 1.0], [2.0, 1.0]])
    sol = solve_range_bearings(same, predict_bearings(POSE, same), predict_ranges(POSE, same))
    assert not sol
    assert "collinear" in sol.reason
    assert np.all(sol.pose == 0.0)
    with pytest.raises(InputError, match="2 ranges or 3 bearings"):
        solve_range_bearings(LM[:2], [0.1, 0.2], [1.0, math.nan])
    with pytest.raises(InputError, match="ranges"):
        solve_range_bearings(LM[:2], [0.1, 0.2], [1.0, -1.0])
    with pytest.raises(InputError, match="ranges must broadcast"):
        solve_range_bearings(LM[:2], [0.1, 0.2], [1.0, 2.0, 3.0])
