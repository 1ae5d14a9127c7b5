"""Helpers for tests of loc2d and of code built on it: finite-difference Jacobians and NEES."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.geometry.angles import wrap_angle


def numerical_jacobian(
    f: Callable[[FloatArray], ArrayLike],
    x: ArrayLike,
    *,
    eps: float = 1e-6,
    angle_outputs: tuple[int, ...] = (),
) -> FloatArray:
    """Central-difference Jacobian of ``f`` at ``x`` (1-D), shape ``(len(f(x)), len(x))``.

    ``angle_outputs`` lists output indices whose differences are wrapped to [-π, π).
    """
    x0 = np.asarray(x, dtype=np.float64).copy()
    y0 = np.atleast_1d(np.asarray(f(x0), dtype=np.float64)).ravel()
    jac = np.zeros((y0.size, x0.size))
    for i in range(x0.size):
        xp, xm = x0.copy(), x0.copy()
        xp[i] += eps
        xm[i] -= eps
        diff = (
            np.atleast_1d(np.asarray(f(xp), dtype=np.float64)).ravel()
            - np.atleast_1d(np.asarray(f(xm), dtype=np.float64)).ravel()
        )
        if angle_outputs:
            idx = list(angle_outputs)
            diff[idx] = wrap_angle(diff[idx])
        jac[:, i] = diff / (2 * eps)
    return jac


def assert_jacobian(
    f: Callable[[FloatArray], ArrayLike],
    jacobian: ArrayLike,
    x: ArrayLike,
    *,
    eps: float = 1e-6,
    rtol: float = 1e-5,
    atol: float = 1e-7,
    angle_outputs: tuple[int, ...] = (),
) -> None:
    """Assert that an analytic Jacobian matches central differences of ``f`` at ``x``."""
    num = numerical_jacobian(f, x, eps=eps, angle_outputs=angle_outputs)
    np.testing.assert_allclose(np.asarray(jacobian).reshape(num.shape), num, rtol=rtol, atol=atol)


def nees(error: ArrayLike, cov: ArrayLike) -> FloatArray:
    """Normalised estimation error squared ``eᵀ P⁻¹ e`` for errors ``[..., k]``, covs ``[..., k, k]``."""
    e = np.asarray(error, dtype=np.float64)
    p = np.asarray(cov, dtype=np.float64)
    sol = np.linalg.solve(p, e[..., None])[..., 0]
    return np.asarray(np.einsum("...i,...i->...", e, sol))
