"""Tests of loc2d.features.linefit: fits, covariance formulas (against literal paper equations),
Jacobians (finite differences), failure values and the ragged batch fitter."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.features.linefit import (
    DEGENERATE,
    GRAZING,
    NON_FINITE,
    OK,
    REASONS,
    TOO_FEW_POINTS,
    LineFit,
    fit_jacobian,
    fit_line,
    fit_ranges,
)
from loc2d.geometry.angles import angle_diff
from loc2d.testing import assert_jacobian

METHODS = ("clsq", "olsq")


def beam_points(r: float, psi: float, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free points where beams ``theta`` hit the line (r, ψ)."""
    d = r / np.cos(theta - psi)
    return d * np.cos(theta), d * np.sin(theta)


def noisy_points(
    r: float, psi: float, theta: np.ndarray, sigma_d: float, sigma_t: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    d = r / np.cos(theta - psi) + rng.normal(0, sigma_d, theta.shape)
    t = theta + rng.normal(0, sigma_t, theta.shape)
    return d * np.cos(t), d * np.sin(t)


# -- exact recovery --------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    r=st.floats(0.2, 60.0),
    psi=st.floats(-np.pi, np.pi - 1e-9),
    half_span=st.floats(0.05, 1.0),
    n=st.integers(3, 80),
    method=st.sampled_from(METHODS),
)
def test_noise_free_points_recover_the_line(r, psi, half_span, n, method):
    theta = psi + np.linspace(-half_span, half_span, n)
    x, y = beam_points(r, psi, theta)
    fit = fit_line(x, y, method)
    assert fit.ok
    assert fit.reason == OK
    assert fit.r >= 0
    assert -np.pi <= fit.psi < np.pi
    np.testing.assert_allclose(fit.r, r, rtol=1e-8)
    assert abs(angle_diff(fit.psi, psi)) < 1e-8
    # residual covariance of exact points is ~0 (eq. 17), never NaN
    assert np.all(np.isfinite(fit.cov))
    assert np.max(np.abs(fit.cov)) < 1e-12 * max(1.0, r * r)


@pytest.mark.parametrize("method", METHODS)
def test_vertical_and_horizontal_lines(method):
    t = np.linspace(-1, 1, 9)
    vert = fit_line(np.full(9, 3.0), t, method)  # x = 3
    horiz = fit_line(t, np.full(9, -2.0), method)  # y = -2
    assert vert
    assert horiz
    np.testing.assert_allclose([vert.r, vert.psi], [3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose([horiz.r, horiz.psi], [2.0, -np.pi / 2], atol=1e-12)


def test_clsq_rotation_branch_is_taken_for_steep_segments():
    # a steep segment: eq. (10) holds; cLSQ must still agree with oLSQ on exact points
    theta = np.deg2rad(np.arange(97, 133))
    x, y = beam_points(10.0, np.deg2rad(170), theta)
    assert abs(y[-1] - y[0]) > abs(x[-1] - x[0])
    c = fit_line(x, y, "clsq")
    o = fit_line(x, y, "olsq")
    np.testing.assert_allclose(c.r, 10.0, rtol=1e-10)
    assert abs(angle_diff(c.psi, np.deg2rad(170))) < 1e-10
    assert abs(angle_diff(c.psi, o.psi)) < 1e-10


@pytest.mark.parametrize("method", ["clsq", "olsq"])
def test_line_through_origin_is_defined(method):
    # exactly through the origin: r = 0, ψ in [-π/2, π/2) (the DESIGN convention), no NaN
    t = np.linspace(0.5, 3.0, 12)
    for alpha in (0.0, 0.3, np.pi / 2, 2.5, -1.0):
        x, y = t * np.cos(alpha), t * np.sin(alpha)
        fit = fit_line(x, y, method, sigma_d=0.01, sigma_theta=0.001)
        assert fit.ok, fit.why
        assert fit.r < 1e-12
        assert -np.pi / 2 - 1e-12 <= fit.psi < np.pi / 2
        # the normal is perpendicular to the direction
        assert abs(np.cos(fit.psi) * np.cos(alpha) + np.sin(fit.psi) * np.sin(alpha)) < 1e-9
        assert np.all(np.isfinite(fit.cov))


def test_clsq_residual_fit_through_origin():
    fit = fit_line([1.0, 2.0, 3.0], [0.0, 0.0, 0.0], "clsq")
    assert fit.ok
    assert fit.r == 0.0
    assert fit.psi == pytest.approx(-np.pi / 2)


def test_olsq_eq31_fails_for_grazing_beams():
    # σd cannot be estimated along beams that run along the line (r = 0): a failure value
    fit = fit_line([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], "olsq")
    assert not fit
    assert fit.reason == GRAZING
    assert REASONS[int(fit.reason)] == "grazing"
    assert fit.r == 0
    assert fit.psi == 0
    assert np.all(fit.cov == 0)


# -- failure values ----------------------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
def test_failures_carry_reasons_and_no_nan(method):
    x = np.array(
        [
            [0.0, 1.0, 2.0, 3.0],  # fine (y = 1)
            [1.0, 1.0, 1.0, 1.0],  # identical points
            [0.0, np.nan, 2.0, 3.0],  # NaN
        ]
    )
    y = np.array([[1.0, 1.0, 1.0, 1.0], [2.0, 2.0, 2.0, 2.0], [1.0, 1.0, 1.0, 1.0]])
    fit = fit_line(x, y, method)
    assert fit.shape == (3,)
    assert list(fit.ok) == [True, False, False]
    assert list(fit.reason) == [OK, DEGENERATE, NON_FINITE]
    assert not fit
    assert "degenerate: 1" in fit.why
    assert "non_finite: 1" in fit.why
    assert np.all(np.isfinite(fit.r))
    assert np.all(np.isfinite(fit.cov))
    assert fit[0]
    assert not fit[1]
    assert fit.reason_names == ["ok", "degenerate", "non_finite"]
    two = fit_line([0.0, 1.0], [0.0, 1.0], method)
    assert not two
    assert two.reason == TOO_FEW_POINTS
    empty = fit_line(np.zeros((2, 0)), np.zeros((2, 0)), method)
    assert list(empty.reason) == [TOO_FEW_POINTS] * 2


def test_invalid_arguments_raise_input_error():
    with pytest.raises(InputError):
        fit_line([0, 1, 2], [0, 1], "clsq")
    with pytest.raises(InputError):
        fit_line([0, 1, 2], [0, 1, 2], "tls")  # type: ignore[arg-type]
    with pytest.raises(InputError):
        fit_line([0, 1, 2], [1, 1, 1], sigma_theta=0.01)
    with pytest.raises(InputError):
        fit_line([0, 1, 2], [1, 1, 1], sigma_d=-1.0)
    with pytest.raises(InputError):
        fit_line([0, 1, 2], [1, 1, 1], sigma_d=0.1, covariance="exact")  # type: ignore[arg-type]
    with pytest.raises(InputError):
        fit_ranges(np.zeros(5), np.zeros(5), [0], [6])
    with pytest.raises(InputError):
        fit_ranges(np.zeros(5), np.zeros(5), [3], [2])


# -- covariance formulas against literal transcriptions of the paper ---------------------------


def _paper_clsq_reference(x, y, var_y_fn=None):
    """Literal eqs. (10)–(12), (16)–(20), with eq. (17) or a given var(y) function."""
    rot = abs(y[-1] - y[0]) > abs(x[-1] - x[0])
    if rot:
        x, y = y, -x
    n = x.size
    U = np.stack([x, np.ones(n)], axis=1)
    k, c = np.linalg.solve(U.T @ U, U.T @ y)
    r = c / np.sqrt(k**2 + 1) * np.sign(c)
    psi = np.arctan2(np.sign(c) / np.sqrt(k**2 + 1), -k / np.sqrt(k**2 + 1) * np.sign(c))
    var_y = np.sum((y - (k * x + c)) ** 2) / (n - 1) if var_y_fn is None else var_y_fn(x, y, r, psi)
    Ce = var_y * np.linalg.inv(U.T @ U)
    K_rk = -c * k / (np.sqrt(k**2 + 1) * (k**2 + 1)) * np.sign(c)
    K_rc = np.sign(c) / np.sqrt(k**2 + 1)
    K_pk = 1 / (k**2 + 1)
    var_psi = K_pk**2 * Ce[0, 0]
    var_r = K_rk**2 * Ce[0, 0] + K_rc**2 * Ce[1, 1] + 2 * K_rk * K_rc * Ce[0, 1]
    cov_rp = K_rk * K_pk * Ce[0, 0] + K_rc * K_pk * Ce[0, 1]
    if rot:
        psi = psi + np.pi / 2
    return r, psi, np.array([[var_r, cov_rp], [cov_rp, var_psi]])


def _eq28_var_y(sigma_d, sigma_t):
    """Literal eqs. (28)–(30) in the (possibly rotated) frame of the fit."""

    def fn(x, y, r, psi):
        th = np.arctan2(y, x)
        den = np.cos(psi) * np.cos(th) + np.sin(psi) * np.sin(th)
        xp = r * np.cos(th) / den
        yp = r * np.sin(th) / den
        y_sd = (r - (xp + sigma_d * np.cos(th)) * np.cos(psi)) / np.sin(psi)
        th2 = th + sigma_t
        den2 = np.cos(psi) * np.cos(th2) + np.sin(psi) * np.sin(th2)
        xp2 = r * np.cos(th2) / den2
        yp2 = r * np.sin(th2) / den2
        dd = np.sqrt(xp**2 + yp**2) - np.sqrt(xp2**2 + yp2**2)
        y_st = (r - (xp + dd * np.cos(th)) * np.cos(psi)) / np.sin(psi)
        return np.mean((sigma_d * np.sin(th) + (yp - y_sd)) ** 2) + np.mean(
            (dd * np.sin(th) + (yp - y_st)) ** 2
        )

    return fn


LINES = [
    (2.0, np.pi / 2, 60.0),
    (50.0, np.deg2rad(130), 80.0),
    (10.0, np.deg2rad(170), 97.0),
    (4.0, -2.0, -150.0),
]


@pytest.mark.parametrize(("r", "psi", "first_deg"), LINES)
def test_clsq_residual_covariance_matches_eqs_16_to_20(r, psi, first_deg):
    rng = np.random.default_rng(1)
    x, y = noisy_points(r, psi, np.deg2rad(first_deg + np.arange(36)), 0.03, 0.0017, rng)
    ref_r, ref_psi, ref_cov = _paper_clsq_reference(x, y)
    fit = fit_line(x, y, "clsq")
    assert fit.covariance == "residual"
    np.testing.assert_allclose(fit.r, ref_r, rtol=1e-12)
    assert abs(angle_diff(fit.psi, ref_psi)) < 1e-12
    np.testing.assert_allclose(fit.cov, ref_cov, rtol=1e-9)


@pytest.mark.parametrize(("r", "psi", "first_deg"), LINES)
def test_clsq_paper_apriori_covariance_matches_eqs_28_to_30(r, psi, first_deg):
    rng = np.random.default_rng(2)
    x, y = noisy_points(r, psi, np.deg2rad(first_deg + np.arange(36)), 0.03, 0.0017, rng)
    _, _, ref_cov = _paper_clsq_reference(x, y, _eq28_var_y(0.03, 0.0017))
    fit = fit_line(x, y, "clsq", sigma_d=0.03, sigma_theta=0.0017, covariance="paper")
    assert fit.covariance == "paper"
    np.testing.assert_allclose(fit.cov, ref_cov, rtol=1e-8)


@pytest.mark.parametrize(("r", "psi", "first_deg"), LINES)
def test_olsq_eq31_sigma_d_estimate(r, psi, first_deg):
    rng = np.random.default_rng(3)
    x, y = noisy_points(r, psi, np.deg2rad(first_deg + np.arange(36)), 0.03, 0.0, rng)
    fit = fit_line(x, y, "olsq")
    th = np.arctan2(y, x)
    d = np.hypot(x, y)
    d_line = fit.r / np.cos(th - fit.psi)  # |P1|, beam ∩ fitted line
    var_d = np.sum((d - d_line) ** 2) / (x.size - 1)  # eq. (31) (summed over all n points)
    ref = fit_line(x, y, "olsq", sigma_d=np.sqrt(var_d), sigma_theta=0.0)
    np.testing.assert_allclose(fit.cov, ref.cov, rtol=1e-9)
    assert 0.02 < np.sqrt(var_d) < 0.04


def _point_cov(x, y, sigma_d, sigma_t):
    """B_j C_mj B_jᵀ of eq. (22) from the polar coordinates of the points."""
    th = np.arctan2(y, x)
    d = np.hypot(x, y)
    B = np.empty((x.size, 2, 2))
    B[:, 0, 0], B[:, 0, 1] = np.cos(th), -d * np.sin(th)
    B[:, 1, 0], B[:, 1, 1] = np.sin(th), d * np.cos(th)
    Cm = np.diag([sigma_d**2, sigma_t**2])
    return np.einsum("nij,jk,nlk->nil", B, Cm, B)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(("r", "psi", "first_deg"), LINES)
def test_jacobians_by_finite_differences_and_propagated_covariance(method, r, psi, first_deg):
    rng = np.random.default_rng(4)
    x, y = noisy_points(r, psi, np.deg2rad(first_deg + np.arange(20)), 0.03, 0.0017, rng)
    jac = fit_jacobian(x, y, method)
    assert jac.shape == (2, 20, 2)

    def f(z):
        fit = fit_line(z[0::2], z[1::2], method)
        return np.array([fit.r, fit.psi])

    z = np.stack([x, y], axis=-1).ravel()
    assert_jacobian(f, jac.reshape(2, -1), z, eps=1e-6, rtol=1e-4, atol=1e-8, angle_outputs=(1,))
    # eq. (21): C* = Σ (A_j B_j) C_mj (A_j B_j)ᵀ, and the same first-order propagation for cLSQ
    sig = _point_cov(x, y, 0.03, 0.0017)
    ref = np.einsum("anj,njk,bnk->ab", jac, sig, jac)
    fit = fit_line(x, y, method, sigma_d=0.03, sigma_theta=0.0017)
    assert fit.covariance == "propagated"
    np.testing.assert_allclose(fit.cov, ref, rtol=1e-9, atol=1e-18)
    if method == "olsq":  # the paper's oLSQ a-priori formula is this propagation
        paper = fit_line(x, y, method, sigma_d=0.03, sigma_theta=0.0017, covariance="paper")
        np.testing.assert_allclose(paper.cov, fit.cov, rtol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    method=st.sampled_from(METHODS),
    mode=st.sampled_from(["residual", "paper", "propagated"]),
)
def test_covariances_are_symmetric_positive_semidefinite(seed, method, mode):
    rng = np.random.default_rng(seed)
    r, psi = rng.uniform(0.5, 20), rng.uniform(-np.pi, np.pi)
    n = int(rng.integers(5, 60))
    theta = psi + rng.uniform(-0.8, 0.2) + np.deg2rad(np.arange(n) * 0.5)
    x, y = noisy_points(r, psi, theta, 0.02, 0.001, rng)
    kw = {} if mode == "residual" else {"sigma_d": 0.02, "sigma_theta": 0.001, "covariance": mode}
    fit = fit_line(x, y, method, **kw)  # type: ignore[arg-type]
    if not fit:
        assert fit.reason in (DEGENERATE, GRAZING)
        return
    assert fit.cov[0, 1] == fit.cov[1, 0]
    assert np.all(np.linalg.eigvalsh(fit.cov) >= -1e-15 * np.trace(fit.cov))


# -- batching and the ragged fitter --------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
def test_batched_leading_axes_equal_single_fits(method):
    rng = np.random.default_rng(5)
    theta = np.deg2rad(np.arange(30, 60))
    pts = [noisy_points(3.0, 0.7, theta, 0.02, 0.001, rng) for _ in range(6)]
    x = np.array([p[0] for p in pts]).reshape(2, 3, -1)
    y = np.array([p[1] for p in pts]).reshape(2, 3, -1)
    sd = np.array([[0.01, 0.02, 0.03], [0.04, 0.05, 0.06]])
    fit = fit_line(x, y, method, sigma_d=sd, sigma_theta=0.001)
    assert isinstance(fit, LineFit)
    assert fit.shape == (2, 3)
    assert fit.cov.shape == (2, 3, 2, 2)
    assert fit.n.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            one = fit_line(x[i, j], y[i, j], method, sigma_d=sd[i, j], sigma_theta=0.001)
            assert one.r.shape == ()
            np.testing.assert_allclose(fit.r[i, j], one.r, rtol=1e-15)
            np.testing.assert_allclose(fit.cov[i, j], one.cov, rtol=1e-15)


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    method=st.sampled_from(METHODS),
    with_sigma=st.booleans(),
)
def test_fit_ranges_equals_fit_line_per_range(seed, method, with_sigma):
    rng = np.random.default_rng(seed)
    theta = np.deg2rad(np.arange(0, 180, 0.5))
    d = rng.uniform(1, 8) / np.abs(np.cos(theta - rng.uniform(-np.pi, np.pi))).clip(0.2)
    x, y = d * np.cos(theta), d * np.sin(theta)
    k = int(rng.integers(1, 12))
    starts = rng.integers(0, 300, k)
    stops = starts + rng.integers(0, 60, k)
    sd = rng.uniform(0.01, 0.05, k) if with_sigma else None
    stt = 0.001 if with_sigma else None
    r, psi, cov, status = fit_ranges(x, y, starts, stops, method, sd, stt)
    assert r.shape == (k,)
    assert cov.shape == (k, 2, 2)
    assert status.shape == (k,)
    for i in range(k):
        one = fit_line(
            x[starts[i] : stops[i]],
            y[starts[i] : stops[i]],
            method,
            sigma_d=None if sd is None else sd[i],
            sigma_theta=stt,
        )
        assert status[i] == one.reason
        assert r[i] == one.r
        assert psi[i] == one.psi
        np.testing.assert_array_equal(cov[i], one.cov)


def test_fit_ranges_empty_and_short():
    none = np.array([], dtype=int)
    r, _psi, cov, status = fit_ranges(np.arange(5.0), np.ones(5), none, none)
    assert r.shape == (0,)
    assert cov.shape == (0, 2, 2)
    _, _, _, status = fit_ranges(np.arange(5.0), np.ones(5), [0, 0], [2, 5], "olsq", 0.01)
    assert list(status) == [TOO_FEW_POINTS, OK]


@pytest.mark.parametrize("method", METHODS)
def test_point_at_the_sensor_origin_with_sigmas_is_degenerate(method):
    # the range-noise direction of a point at the sensor is undefined: a failure value, no NaN
    fit = fit_line([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 1.1, 0.9], method, sigma_d=0.01)
    assert fit.reason == DEGENERATE
    assert np.all(fit.cov == 0)


@pytest.mark.parametrize("method", METHODS)
def test_large_batches_on_threads_equal_the_serial_kernel(method):
    # ≥ PARALLEL_MIN_POINTS points: fit_line runs the threaded kernel; results are bit-identical
    from loc2d.features import _linefit_kernel as kernel
    from loc2d.features import linefit as lf

    rng = np.random.default_rng(8)
    k, n = 12_000, 36
    assert k * n >= lf.PARALLEL_MIN_POINTS
    theta = np.deg2rad(40 + np.arange(n))
    d = 3.0 / np.cos(theta - 1.0) + rng.normal(0, 0.02, (k, n))
    x, y = d * np.cos(theta), d * np.sin(theta)
    fit = fit_line(x, y, method, sigma_d=0.02, sigma_theta=0.001)
    starts = np.arange(k) * n
    out = (np.empty(k), np.empty(k), np.empty((k, 2, 2)), np.empty(k, dtype=np.int64))
    sd, st = np.full(k, 0.02), np.full(k, 0.001)
    code = lf.method_code(method)
    kernel.fit_ranges_kernel(x.ravel(), y.ravel(), starts, starts + n, code, 2, sd, st, *out)
    np.testing.assert_array_equal(fit.r, out[0])
    np.testing.assert_array_equal(fit.psi, out[1])
    np.testing.assert_array_equal(fit.cov, out[2])
    assert np.all(fit.ok)
