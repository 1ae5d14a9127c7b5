"""Pure extended-Kalman-filter steps.

The caller evaluates its models (mean prediction, Jacobians, innovation); these functions only do the
linear algebra, so the same steps serve the line-map localizer and the bearing baseline.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle


@dataclass(frozen=True, eq=False)
class Gaussian:
    """A Gaussian belief: mean (n,) and covariance (n, n)."""

    mean: FloatArray
    cov: FloatArray


@dataclass(frozen=True, eq=False)
class Update:
    """Result of an EKF update.

    Attributes
    ----------
    belief : Gaussian
        The corrected belief.
    innovation : ndarray, shape (m,)
    cov_innovation : ndarray, shape (m, m)
        S = H P Hᵀ + R.
    gain : ndarray, shape (n, m)
    mahalanobis2 : float
        νᵀ S⁻¹ ν (the normalised innovation squared, NIS).
    """

    belief: Gaussian
    innovation: FloatArray
    cov_innovation: FloatArray
    gain: FloatArray
    mahalanobis2: float


def predict(mean_pred: ArrayLike, cov: ArrayLike, jac_state: ArrayLike, cov_process: ArrayLike) -> Gaussian:
    """Teslić eq. (2): ``P⁻ = A P Aᵀ + Q`` with the caller's predicted mean ``f(x, u)``.

    Shapes: mean_pred (n,), cov (n, n), jac_state A (n, n), cov_process Q (n, n).
    """
    a = np.asarray(jac_state, dtype=np.float64)
    p = a @ np.asarray(cov, dtype=np.float64) @ a.T + np.asarray(cov_process, dtype=np.float64)
    return Gaussian(np.asarray(mean_pred, dtype=np.float64), 0.5 * (p + p.T))


def update(
    mean: ArrayLike,
    cov: ArrayLike,
    innovation: ArrayLike,
    jac_meas: ArrayLike,
    cov_meas: ArrayLike,
) -> Update:
    """Teslić eqs. (6)–(7) in Joseph form: ``P⁺ = (I − K H) P (I − K H)ᵀ + K R Kᵀ``.

    ``innovation`` is ``z − h(x⁻)`` with angle components already wrapped by the caller's residual
    function. Shapes: mean (n,), cov (n, n), innovation (m,), jac_meas H (m, n), cov_meas R (m, m).
    """
    x = np.asarray(mean, dtype=np.float64)
    p = np.asarray(cov, dtype=np.float64)
    nu = np.asarray(innovation, dtype=np.float64)
    h = np.asarray(jac_meas, dtype=np.float64)
    r = np.asarray(cov_meas, dtype=np.float64)
    n, m = x.shape[0], nu.shape[0]
    if p.shape != (n, n) or h.shape != (m, n) or r.shape != (m, m):
        raise InputError(
            f"update: shapes mean {x.shape}, cov {p.shape}, innovation {nu.shape}, "
            f"jac_meas {h.shape}, cov_meas {r.shape} do not agree"
        )
    ph_t = p @ h.T
    s = h @ ph_t + r
    s = 0.5 * (s + s.T)
    try:
        k = np.asarray(np.linalg.solve(s, ph_t.T).T, dtype=np.float64)
        d2 = float(nu @ np.linalg.solve(s, nu))
    except np.linalg.LinAlgError:
        raise InputError("update: the innovation covariance S is singular") from None
    ikh = np.eye(n) - k @ h
    p_new = ikh @ p @ ikh.T + k @ r @ k.T
    return Update(Gaussian(x + k @ nu, 0.5 * (p_new + p_new.T)), nu, s, k, d2)


def predict_belief(
    belief: Gaussian, mean_pred: ArrayLike, jac_state: ArrayLike, cov_process: ArrayLike
) -> Gaussian:
    """`predict` applied to a `Gaussian`; the state's heading (index 2 of a pose) is not touched here."""
    return predict(mean_pred, belief.cov, jac_state, cov_process)


def residual(z: ArrayLike, z_pred: ArrayLike, angle_indices: Sequence[int] | slice = ()) -> FloatArray:
    """The innovation ``z − h(x)`` with the components at ``angle_indices`` wrapped to [-π, π).

    For stacked lines ``[r1, ψ1, r2, ψ2, …]`` pass ``angle_indices=slice(1, None, 2)`` (see
    `line_residual`).
    """
    d = np.asarray(z, dtype=np.float64) - np.asarray(z_pred, dtype=np.float64)
    if isinstance(angle_indices, slice) or len(angle_indices):
        d[..., angle_indices] = wrap_angle(d[..., angle_indices])
    return d


def line_residual(z: ArrayLike, z_pred: ArrayLike) -> FloatArray:
    """`residual` for stacked line parameters ``[r1, ψ1, …, rN, ψN]``: every ψ difference wrapped."""
    return residual(z, z_pred, slice(1, None, 2))


@njit(cache=True)
def _joseph_into(
    x: FloatArray,
    p: FloatArray,
    nu: FloatArray,
    h: FloatArray,
    r: FloatArray,
    x_out: FloatArray,
    p_out: FloatArray,
    s: FloatArray,
    gain: FloatArray,
) -> tuple[float, bool]:  # pragma: no cover - compiled
    """Joseph-form update written into ``x_out`` (n,), ``p_out`` (n, n), ``s`` (m, m), ``gain`` (n, m).

    Returns ``(νᵀ S⁻¹ ν, ok)``; ok is False (outputs undefined) when S is not positive definite.
    Plain loops: no BLAS calls, no allocations beyond small work arrays.
    """
    n = x.shape[0]
    m = nu.shape[0]
    ph_t = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for k in range(n):
                acc += p[i, k] * h[j, k]
            ph_t[i, j] = acc
    for i in range(m):
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                acc += h[i, k] * ph_t[k, j]
            v = acc + 0.5 * (r[i, j] + r[j, i])
            s[i, j] = v
            s[j, i] = v
    lo = np.zeros((m, m))  # Cholesky factor S = L Lᵀ
    for j in range(m):
        acc = s[j, j]
        for k in range(j):
            acc -= lo[j, k] * lo[j, k]
        if not acc > 0.0:
            return 0.0, False
        d = np.sqrt(acc)
        lo[j, j] = d
        for i in range(j + 1, m):
            acc = s[i, j]
            for k in range(j):
                acc -= lo[i, k] * lo[j, k]
            lo[i, j] = acc / d
    tmp = np.empty(m)
    for i in range(n):  # row i of K solves S kᵢ = (P Hᵀ)ᵢ
        for j in range(m):
            acc = ph_t[i, j]
            for k in range(j):
                acc -= lo[j, k] * tmp[k]
            tmp[j] = acc / lo[j, j]
        for j in range(m - 1, -1, -1):
            acc = tmp[j]
            for k in range(j + 1, m):
                acc -= lo[k, j] * gain[i, k]
            gain[i, j] = acc / lo[j, j]
    d2 = 0.0  # NIS = |L⁻¹ ν|²
    for j in range(m):
        acc = nu[j]
        for k in range(j):
            acc -= lo[j, k] * tmp[k]
        tmp[j] = acc / lo[j, j]
        d2 += tmp[j] * tmp[j]
    for i in range(n):
        acc = x[i]
        for j in range(m):
            acc += gain[i, j] * nu[j]
        x_out[i] = acc
    ikh = np.empty((n, n))  # (I − K H)
    for i in range(n):
        for j in range(n):
            acc = 1.0 if i == j else 0.0
            for k in range(m):
                acc -= gain[i, k] * h[k, j]
            ikh[i, j] = acc
    a = np.empty((n, n))  # (I − K H) P
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += ikh[i, k] * p[k, j]
            a[i, j] = acc
    kr = np.empty((n, m))  # K R
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for k in range(m):
                acc += gain[i, k] * r[k, j]
            kr[i, j] = acc
    for i in range(n):
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                acc += a[i, k] * ikh[j, k]
            for k in range(m):
                acc += 0.5 * (kr[i, k] * gain[j, k] + kr[j, k] * gain[i, k])
            p_out[i, j] = acc
            p_out[j, i] = acc
    return d2, True


def update_fused(
    mean: FloatArray, cov: FloatArray, innovation: FloatArray, jac_meas: FloatArray, cov_meas: FloatArray
) -> Update:
    """The same Joseph-form update as `update`, compiled (numba) for small filters; equal to `update`.

    Inputs must be C-contiguous float64 arrays of the shapes of `update`. A non-positive-definite S
    raises `InputError`.
    """
    n, m = mean.shape[0], innovation.shape[0]
    x = np.empty(n)
    p = np.empty((n, n))
    s = np.empty((m, m))
    k = np.empty((n, m))
    d2, ok = _joseph_into(mean, cov, innovation, jac_meas, cov_meas, x, p, s, k)
    if not ok:
        raise InputError("update_fused: the innovation covariance S is not positive definite")
    return Update(Gaussian(x, p), innovation, s, k, float(d2))
