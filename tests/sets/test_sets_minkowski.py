"""Minkowski-sum bounds (Hanebeck & Schmidt eqs. (14)–(17)): containment and minimality of κ."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from loc2d.errors import InputError
from loc2d.sets import Ellipsoid, minkowski_shape, minkowski_sum_bound, size_measure


def _random_spd(rng: np.random.Generator, n: int, scales: np.ndarray | None = None) -> np.ndarray:
    a = rng.normal(size=(n, n))
    p = a @ a.T + 0.05 * np.eye(n)
    if scales is not None:
        p = p * np.outer(scales, scales)
    return p


def _ball_samples(rng: np.random.Generator, e: Ellipsoid, k: int, *, boundary: bool) -> np.ndarray:
    u = rng.normal(size=(k, e.dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    if not boundary:
        u *= rng.uniform(size=(k, 1)) ** (1.0 / e.dim)
    return e.center + u @ np.linalg.cholesky(e.shape).T


SIZES = ("trace", "M", "volume")


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.sampled_from([2, 3]), size=st.sampled_from(SIZES))
def test_bound_contains_sampled_sums(seed: int, n: int, size: str) -> None:
    rng = np.random.default_rng(seed)
    a = Ellipsoid(rng.normal(size=n), _random_spd(rng, n))
    b = Ellipsoid(rng.normal(size=n), _random_spd(rng, n, scales=rng.uniform(0.01, 3.0, size=n)))
    bound = minkowski_sum_bound(a, b, size)  # type: ignore[arg-type]
    pts = _ball_samples(rng, a, 400, boundary=True) + _ball_samples(rng, b, 400, boundary=True)
    assert np.all(bound.contains(pts, tol=1e-9))
    np.testing.assert_allclose(bound.center, a.center + b.center)


def _measure_at(xi: np.ndarray, ga: np.ndarray, k: float, size: str) -> float:
    return size_measure(xi / (1 - k) + ga / k, size)  # type: ignore[arg-type]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), size=st.sampled_from(SIZES))
def test_kappa_is_minimal_against_numeric_search(seed: int, size: str) -> None:
    rng = np.random.default_rng(seed)
    # very different scales in x, y and ψ, as in the localization problem
    scales = np.array([0.05, 0.05, 0.002])
    xi = _random_spd(rng, 3, scales * rng.uniform(0.2, 5.0, size=3))
    ga = _random_spd(rng, 3, scales * rng.uniform(0.2, 5.0, size=3))
    shape, kappa = minkowski_shape(xi, ga, size)  # type: ignore[arg-type]
    assert 0.0 < kappa < 1.0
    res = minimize_scalar(
        lambda k: np.log(_measure_at(xi, ga, k, size)),
        bounds=(1e-9, 1 - 1e-9),
        method="bounded",
        options={"xatol": 1e-12},
    )
    best = float(np.exp(res.fun))
    chosen = size_measure(shape, size)  # type: ignore[arg-type]
    assert chosen <= best * (1 + 1e-7)
    grid = np.linspace(1e-4, 1 - 1e-4, 2001)
    assert chosen <= min(_measure_at(xi, ga, k, size) for k in grid) * (1 + 1e-9)


def test_trace_kappa_closed_form() -> None:
    xi, ga = np.diag([4.0, 0.0, 0.0]), np.diag([1.0, 0.0, 0.0])
    _, kappa = minkowski_shape(xi, ga, "trace")
    assert kappa == pytest.approx(1.0 / 3.0)  # √1 / (√4 + √1)
    # 1-D: the bound of two intervals [−2, 2] ⊕ [−1, 1] is exact, [−3, 3]
    shape, _ = minkowski_shape(np.array([[4.0]]), np.array([[1.0]]), "trace")
    assert shape[0, 0] == pytest.approx(9.0)


def test_m_kappa_is_root_of_cubic_17() -> None:
    rng = np.random.default_rng(3)
    xi, ga = _random_spd(rng, 3), _random_spd(rng, 3)

    def m(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.trace(a[:2, :2]) * b[2, 2])

    k3 = 2 * (m(xi, xi) + m(ga, ga) - m(xi, ga) - m(ga, xi))
    k2 = 3 * (m(xi, ga) + m(ga, xi) - 2 * m(ga, ga))
    k1 = 6 * m(ga, ga) - m(xi, ga) - m(ga, xi)
    k0 = -2 * m(ga, ga)
    _, kappa = minkowski_shape(xi, ga, "M")
    assert abs(np.polyval([k3, k2, k1, k0], kappa)) < 1e-9 * max(abs(k0), 1.0)
    # and the M measure's derivative vanishes there
    f = lambda k: _measure_at(xi, ga, k, "M")  # noqa: E731
    h = 1e-6
    assert abs(f(kappa + h) - f(kappa - h)) / (2 * h) < 1e-5 * f(kappa)


def test_zero_summand_gives_the_other() -> None:
    a = Ellipsoid([1.0, 2.0, 0.1], np.diag([0.1, 0.2, 0.01]))
    b = Ellipsoid.point([0.5, 0.0, 0.0])
    out = minkowski_sum_bound(a, b, "M")
    np.testing.assert_allclose(out.shape, a.shape)
    np.testing.assert_allclose(out.center, [1.5, 2.0, 0.1])


def test_bad_input() -> None:
    a = Ellipsoid(np.zeros(3), np.eye(3))
    b = Ellipsoid(np.zeros(2), np.eye(2))
    with pytest.raises(InputError):
        minkowski_sum_bound(a, b)
    with pytest.raises(InputError):
        minkowski_sum_bound(a, a, "area")  # type: ignore[arg-type]
    with pytest.raises(InputError):
        minkowski_shape(np.eye(3), np.full((3, 3), np.nan))
    with pytest.raises(InputError):
        minkowski_shape(np.eye(3), np.eye(3), "M", width_axis=5)
