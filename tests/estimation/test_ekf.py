"""Pure EKF steps: Joseph-form update against the textbook form, fused kernel equality, Monte Carlo NEES."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError, Loc2dError
from loc2d.estimation.ekf import (
    FilterInputError,
    Gaussian,
    line_residual,
    predict,
    predict_belief,
    residual,
    update,
    update_fused,
)
from loc2d.testing import nees


def _spd(rng: np.random.Generator, n: int, scale: float = 1.0) -> np.ndarray:
    a = rng.normal(size=(n, n)) * scale
    return a @ a.T + 0.1 * scale**2 * np.eye(n)


def test_predict_reference() -> None:
    a = np.array([[1.0, 0.1], [0.0, 1.0]])
    p = np.diag([1.0, 2.0])
    q = np.diag([0.01, 0.02])
    g = predict([1.0, 2.0], p, a, q)
    np.testing.assert_allclose(g.cov, a @ p @ a.T + q)
    np.testing.assert_allclose(g.mean, [1.0, 2.0])
    g2 = predict_belief(Gaussian(np.zeros(2), p), [1.0, 2.0], a, q)
    np.testing.assert_allclose(g2.cov, g.cov)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 5), st.integers(1, 12), st.integers(0, 10_000))
def test_update_equals_textbook_and_fused(n: int, m: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=n)
    p = _spd(rng, n)
    h = rng.normal(size=(m, n))
    r = _spd(rng, m, 0.3)
    nu = rng.normal(size=m)
    u = update(x, p, nu, h, r)
    s = h @ p @ h.T + r
    k = p @ h.T @ np.linalg.inv(s)
    np.testing.assert_allclose(u.belief.mean, x + k @ nu, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(u.belief.cov, p - k @ h @ p, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(u.cov_innovation, s, rtol=1e-10, atol=1e-12)
    assert u.mahalanobis2 == pytest.approx(float(nu @ np.linalg.solve(s, nu)), rel=1e-8)
    f = update_fused(x, p, nu, h, r)
    np.testing.assert_allclose(f.belief.mean, u.belief.mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f.belief.cov, u.belief.cov, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(f.gain, u.gain, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(f.cov_innovation, u.cov_innovation, rtol=1e-12, atol=1e-14)
    assert f.mahalanobis2 == pytest.approx(u.mahalanobis2, rel=1e-9)


def test_joseph_form_stays_symmetric_positive_definite() -> None:
    rng = np.random.default_rng(2)
    p = np.diag([1e4, 1e4, 1.0])
    h = rng.normal(size=(6, 3))
    r = np.eye(6) * 1e-8
    u = update(np.zeros(3), p, np.zeros(6), h, r)
    np.testing.assert_array_equal(u.belief.cov, u.belief.cov.T)
    assert np.all(np.linalg.eigvalsh(u.belief.cov) > 0)


def test_linear_gaussian_monte_carlo_nees_and_nis() -> None:
    """A linear-Gaussian prior + measurement: posterior NEES ≈ n and NIS ≈ m on average."""
    rng = np.random.default_rng(11)
    n, m, trials = 3, 4, 4000
    p = _spd(rng, n)
    h = rng.normal(size=(m, n))
    r = _spd(rng, m, 0.5)
    lp, lr = np.linalg.cholesky(p), np.linalg.cholesky(r)
    e_nees, e_nis = [], []
    for _ in range(trials):
        x_true = rng.normal(size=n)
        x_prior = x_true + lp @ rng.normal(size=n)
        z = h @ x_true + lr @ rng.normal(size=m)
        u = update_fused(x_prior, p, z - h @ x_prior, h, r)
        e_nees.append(float(nees(u.belief.mean - x_true, u.belief.cov)))
        e_nis.append(u.mahalanobis2)
    # mean of 4000 χ²(3) has std sqrt(6/4000) = 0.039; χ²(4): 0.045 → 5σ bands
    assert np.mean(e_nees) == pytest.approx(n, abs=0.2)
    assert np.mean(e_nis) == pytest.approx(m, abs=0.23)


def test_residual_wraps_angles() -> None:
    z = np.array([1.0, np.pi - 0.01, 2.0, -np.pi + 0.02])
    zp = np.array([0.5, -np.pi + 0.01, 2.0, np.pi - 0.02])
    np.testing.assert_allclose(line_residual(z, zp), [0.5, -0.02, 0.0, 0.04], atol=1e-12)
    np.testing.assert_allclose(residual([0.0, 7.0], [0.0, 0.0], [1]), [0.0, 7.0 - 2 * np.pi])
    np.testing.assert_allclose(residual([0.0, 7.0], [0.0, 0.0]), [0.0, 7.0])


def test_update_rejects_bad_shapes_and_singular_s() -> None:
    with pytest.raises(InputError, match=r"jac_meas must have shape \(2, 3\)"):
        update(np.zeros(3), np.eye(3), np.zeros(2), np.zeros((2, 2)), np.eye(2))
    with pytest.raises(InputError, match="singular"):
        update(np.zeros(2), np.zeros((2, 2)), np.zeros(1), np.zeros((1, 2)), np.zeros((1, 1)))
    with pytest.raises(InputError, match="positive definite"):
        update_fused(np.zeros(2), np.zeros((2, 2)), np.zeros(1), np.zeros((1, 2)), np.zeros((1, 1)))


P3 = np.diag([0.04, 0.04, 0.01])


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((np.zeros(2), P3, np.eye(3), np.eye(3)), r"mean_pred must have shape \(3,\)|cov must have shape"),
        ((np.zeros(3), np.eye(2), np.eye(3), np.eye(3)), r"cov must have shape \(3, 3\)"),
        ((np.zeros(3), P3, np.eye(2), np.eye(3)), r"jac_state must have shape \(3, 3\)"),
        ((np.zeros(3), P3, np.eye(3), np.eye(4)), r"cov_process must have shape \(3, 3\)"),
        ((np.zeros((3, 1)), P3, np.eye(3), np.eye(3)), r"mean_pred must have shape"),
        ((np.array([0.0, np.nan, 0.0]), P3, np.eye(3), np.eye(3)), "mean_pred must be finite"),
        ((np.zeros(3), np.diag([1.0, -1.0, 1.0]), np.eye(3), np.eye(3)), "positive semi-definite"),
        ((np.zeros(3), np.triu(np.ones((3, 3))), np.eye(3), np.eye(3)), "symmetric"),
        ((np.zeros(3), P3, np.full((3, 3), np.inf), np.eye(3)), "jac_state must be finite"),
        ((np.zeros(3), P3, np.eye(3), -np.eye(3)), "cov_process must be positive semi-definite"),
    ],
)
def test_predict_rejects_bad_input(args: tuple[np.ndarray, ...], match: str) -> None:
    with pytest.raises(FilterInputError, match=match) as info:
        predict(*args)
    assert isinstance(info.value, Loc2dError)


def test_predict_accepts_a_zero_covariance() -> None:
    g = predict(np.zeros(3), np.zeros((3, 3)), np.eye(3), np.zeros((3, 3)))
    assert np.all(g.cov == 0)


@pytest.mark.parametrize(
    ("case", "match"),
    [
        ("non_pd_cov", "cov must be positive semi-definite"),
        ("nan_innovation", "innovation must be finite"),
        ("nan_cov", "cov must be finite"),
        ("bad_h", r"jac_meas must have shape \(2, 3\)"),
        ("bad_r", r"cov_meas must have shape \(2, 2\)"),
        ("non_pd_r", "cov_meas must be positive semi-definite"),
        ("asym_r", "cov_meas must be symmetric"),
        ("column_innovation", "innovation must have shape"),
    ],
)
def test_update_rejects_bad_input(case: str, match: str) -> None:
    x, p, nu, h, r = np.zeros(3), P3.copy(), np.array([0.1, 0.01]), np.eye(2, 3), np.eye(2) * 1e-2
    if case == "non_pd_cov":
        p = np.diag([0.04, -0.04, 0.01])  # a negative variance in: negative variances out, before
    elif case == "nan_innovation":
        nu = np.array([np.nan, 0.0])  # a NaN mean, before
    elif case == "nan_cov":
        p[0, 0] = np.nan
    elif case == "bad_h":
        h = np.eye(2)
    elif case == "bad_r":
        r = np.eye(3)
    elif case == "non_pd_r":
        r = np.diag([1e-2, -1e-2])
    elif case == "asym_r":
        r = np.array([[1e-2, 1e-3], [0.0, 1e-2]])
    elif case == "column_innovation":
        nu = nu.reshape(2, 1)
    with pytest.raises(FilterInputError, match=match):
        update(x, p, nu, h, r)


def test_update_valid_input_unchanged_by_the_checks() -> None:
    x, p, nu, h, r = np.zeros(3), P3, np.array([0.1, 0.01]), np.eye(2, 3), np.eye(2) * 1e-2
    u = update(x, p, nu, h, r)
    k = p @ h.T @ np.linalg.inv(h @ p @ h.T + r)
    np.testing.assert_allclose(u.belief.mean, k @ nu, rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(u.belief.cov) > 0)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 4), st.floats(1e-12, 1e3))
def test_covariance_check_psd_and_negative_eigenvalues(seed: int, rank: int, scale: float) -> None:
    from loc2d.estimation._ekf_kernel import COV_NOT_PSD, COV_OK, covariance_status

    rng = np.random.default_rng(seed)
    j = rng.normal(size=(4, rank)) * np.sqrt(scale)
    psd = j @ j.T  # rank-deficient for rank < 4, with round-off
    assert covariance_status(psd) == COV_OK
    vals, vecs = np.linalg.eigh(psd + scale * np.eye(4))
    vals[0] = -1e-6 * vals[-1]
    bad = (vecs * vals) @ vecs.T
    bad = 0.5 * (bad + bad.T)
    assert covariance_status(bad) == COV_NOT_PSD
