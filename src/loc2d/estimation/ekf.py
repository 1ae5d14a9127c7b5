"""Pure extended-Kalman-filter steps.

The caller evaluates its models (mean prediction, Jacobians, innovation); these functions only do the
linear algebra, so the same steps serve the line-map localizer and the bearing baseline.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.estimation._ekf_kernel import (
    COV_ASYMMETRIC,
    COV_NON_FINITE,
    COV_NOT_PSD,
    COV_OK,
    all_finite,
    covariance_status,
    joseph_into,
)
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


class FilterInputError(InputError):
    """A belief, model or measurement given to `predict` / `update` is malformed: wrong shape, not
    finite, a covariance that is not symmetric positive (semi-)definite."""


def _vector(value: ArrayLike, name: str) -> FloatArray:
    v = np.asarray(value, dtype=np.float64)
    if v.ndim != 1:
        raise FilterInputError(f"{name} must have shape (n,), got {v.shape}")
    if not all_finite(v):
        raise FilterInputError(f"{name} must be finite, got {v.tolist()}")
    return v


def _matrix(value: ArrayLike, name: str, shape: tuple[int, int]) -> FloatArray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape:
        raise FilterInputError(f"{name} must have shape {shape}, got {a.shape}")
    if not all_finite(a):
        raise FilterInputError(f"{name} must be finite")
    return a


_COV_PROBLEM = {
    COV_NON_FINITE: "must be finite",
    COV_ASYMMETRIC: "must be symmetric",
    COV_NOT_PSD: "must be positive semi-definite",
}


def _covariance(value: ArrayLike, name: str, n: int) -> FloatArray:
    """A finite symmetric positive semi-definite (n, n) matrix (round-off tolerated)."""
    c = np.asarray(value, dtype=np.float64)
    if c.shape != (n, n):
        raise FilterInputError(f"{name} must have shape {(n, n)}, got {c.shape}")
    status = covariance_status(c)
    if status != COV_OK:
        extra = ""
        if status == COV_NOT_PSD:
            extra = f" (smallest eigenvalue {float(np.linalg.eigvalsh(0.5 * (c + c.T))[0]):.3g})"
        raise FilterInputError(f"{name} {_COV_PROBLEM[status]}{extra}")
    return c


def predict(mean_pred: ArrayLike, cov: ArrayLike, jac_state: ArrayLike, cov_process: ArrayLike) -> Gaussian:
    """Teslić eq. (2): ``P⁻ = A P Aᵀ + Q`` with the caller's predicted mean ``f(x, u)``.

    Shapes: mean_pred (n,), cov (n, n), jac_state A (n, n), cov_process Q (n, n). Raises
    `FilterInputError` for wrong shapes, non-finite values, or covariances that are not symmetric
    positive semi-definite.
    """
    x = _vector(mean_pred, "predict: mean_pred")
    n = x.shape[0]
    p0 = _covariance(cov, "predict: cov", n)
    a = _matrix(jac_state, "predict: jac_state", (n, n))
    q = _covariance(cov_process, "predict: cov_process", n)
    p = a @ p0 @ a.T + q
    return Gaussian(x, 0.5 * (p + p.T))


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
    Raises `FilterInputError` for wrong shapes, non-finite values, covariances that are not
    symmetric positive semi-definite, or an innovation covariance S that is not positive definite.
    """
    x = _vector(mean, "update: mean")
    n = x.shape[0]
    p = _covariance(cov, "update: cov", n)
    nu = _vector(innovation, "update: innovation")
    m = nu.shape[0]
    h = _matrix(jac_meas, "update: jac_meas", (m, n))
    r = _covariance(cov_meas, "update: cov_meas", m)
    ph_t = p @ h.T
    s = h @ ph_t + r
    s = 0.5 * (s + s.T)
    try:
        k = np.asarray(np.linalg.solve(s, ph_t.T).T, dtype=np.float64)
        d2 = float(nu @ np.linalg.solve(s, nu))
    except np.linalg.LinAlgError:
        d2 = -1.0
    if not d2 >= 0.0:  # singular, or not positive definite (a negative νᵀ S⁻¹ ν)
        raise FilterInputError(
            "update: the innovation covariance S = H P Hᵀ + R is singular or not positive definite"
        )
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
    d2, ok = joseph_into(mean, cov, innovation, jac_meas, cov_meas, x, p, s, k)
    if not ok:
        raise FilterInputError("update_fused: the innovation covariance S is not positive definite")
    return Update(Gaussian(x, p), innovation, s, k, float(d2))
