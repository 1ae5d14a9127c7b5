"""The shared compiled small-matrix helpers (`loc2d._kernels.linalg`) against numpy."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d._kernels.linalg import (
    SHAPE_NOT_FINITE,
    SHAPE_NOT_SYMMETRIC,
    SHAPE_OK,
    congruence,
    dot,
    is_positive_definite,
    matvec,
    shape_check,
    solve_small,
)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6))
def test_products_match_numpy(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    j = rng.normal(size=(n, n))
    a = rng.normal(size=(n, n))
    p = a @ a.T
    v = rng.normal(size=n)
    np.testing.assert_allclose(congruence(j, p), j @ p @ j.T, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(congruence(j, p), congruence(j, p).T)
    np.testing.assert_allclose(matvec(p, v), p @ v, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(dot(v, v), v @ v, rtol=1e-12)
    x, ok = solve_small(p + n * np.eye(n), np.ascontiguousarray(v.reshape(n, 1)))
    assert ok
    np.testing.assert_allclose(x[:, 0], np.linalg.solve(p + n * np.eye(n), v), rtol=1e-9, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 5))
def test_positive_definiteness_agrees_with_eigenvalues(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n))
    w = rng.uniform(-1.0, 1.0, n)
    q, _ = np.linalg.qr(a)
    p = np.ascontiguousarray((q * w) @ q.T)
    p = 0.5 * (p + p.T)
    expected = bool(np.all(np.linalg.eigvalsh(p) > 1e-12))
    if abs(float(np.min(np.abs(w)))) > 1e-6:  # away from the boundary both tests agree
        assert is_positive_definite(p) == expected


def test_shape_check_codes() -> None:
    assert shape_check(np.eye(3))[0] == SHAPE_OK
    assert shape_check(np.array([[1.0, np.nan], [np.nan, 1.0]]))[0] == SHAPE_NOT_FINITE
    assert shape_check(np.array([[1.0, 0.5], [0.4, 1.0]]))[0] == SHAPE_NOT_SYMMETRIC
    assert shape_check(np.array([[1.0, 0.5], [0.5 + 1e-16, 1.0]]))[0] == SHAPE_OK
    assert not is_positive_definite(np.zeros((2, 2)))
    assert not is_positive_definite(-np.eye(2))
