"""Pure extended-Kalman-filter steps.

The caller evaluates its models (mean prediction, Jacobians, innovation); these functions only do the
linear algebra, so the same steps serve the line-map localizer and the bearing baseline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loc2d._typing import ArrayLike, FloatArray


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


def predict(
    mean_pred: ArrayLike, cov: ArrayLike, jac_state: ArrayLike, cov_process: ArrayLike
) -> Gaussian:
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
    ph_t = p @ h.T
    s = h @ ph_t + r
    s = 0.5 * (s + s.T)
    k = np.asarray(np.linalg.solve(s, ph_t.T).T, dtype=np.float64)
    ikh = np.eye(x.shape[0]) - k @ h
    p_new = ikh @ p @ ikh.T + k @ r @ k.T
    d2 = float(nu @ np.linalg.solve(s, nu))
    return Update(Gaussian(x + k @ nu, 0.5 * (p_new + p_new.T)), nu, s, k, d2)
