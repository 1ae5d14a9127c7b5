"""Line fits in normal form with 2×2 covariances (Teslić, Škrjanc, Klančar 2010, §2.2–2.3).

A segment's points ``(x, y)`` (sensor frame, the sensor at the origin) are reduced to the normal
form ``x cos ψ + y sin ψ = r`` (r ≥ 0, ψ wrapped to [-π, π)) and the covariance of ``(r, ψ)``.

Methods
-------
``"clsq"``  classic LSQ ``y = k x + c`` (eqs. 10–12) with the −π/2 rotation of the points when the
            end points' slope exceeds 1 (eq. 10) and +π/2 on ψ afterwards.
``"olsq"``  orthogonal LSQ (eqs. 13–14), the minimising branch of eq. (13) (``arctan2`` form).

Covariances
-----------
Without sigmas (``sigma_d=None``):
  * cLSQ: eqs. (16)–(20) with the residual variance var(y) of eq. (17);
  * oLSQ: eqs. (21)–(23) with σd estimated from the points by eq. (31) and σθ = 0 (the range
    residuals ``d_s(j) − |P1(j)|`` along each beam, summed over all n points and divided by n − 1;
    the paper's upper limit n − 1 of the sum is read as a typo).
With the sensor model (``sigma_d`` [m], ``sigma_theta`` [rad], range and bearing noise of each
point, eq. 26):
  * ``covariance="propagated"`` (default): exact first-order propagation of the polar noise of every
    point through the estimator, ``C = Σ_j J_j B_j C_mj B_jᵀ J_jᵀ`` with ``J_j`` the Jacobian of
    ``(r, ψ)`` with respect to point j. For oLSQ this *is* the paper's eq. (21)–(23). For cLSQ it
    is the calibrated variant (mean NEES ≈ 2, see tests/features/test_linefit_nees.py).
  * ``covariance="paper"``: for cLSQ, var(y) from σd, σθ by eqs. (28)–(30), then eqs. (16)–(20)
    (kept for the reproduction of Tables 4–5; it is not calibrated when the points' vertical errors
    differ: Table 4 line 1 σ_r 7.4 mm predicted vs 7.8 mm true, Table 5 line 2 29.5 vs 26.9 mm).
    For oLSQ identical to ``"propagated"``.

Failures
--------
Every item carries ``ok`` and a ``reason`` code (`REASONS`); r, ψ and cov of failed items are 0.
Never NaN. A line through the sensor origin (r = 0) is a defined result: ψ is the normal
direction chosen in [-π/2, π/2) (oLSQ without sigmas fails there with ``grazing``: eq. 31 needs
beams that cross the line). With sigmas, a point exactly at the sensor has no range direction:
``degenerate``.

All fits run in one numba kernel over contiguous index ranges (`fit_ranges`); `fit_line` is the
batched ``(..., n)`` front end of the same kernel.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Literal

import numpy as np
from numba import get_num_threads

from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.features._linefit_kernel import (
    DEGENERATE,
    GRAZING,
    MODE_LINE_ONLY,
    MODE_PAPER,
    MODE_PROPAGATED,
    MODE_RESIDUAL,
    NON_FINITE,
    OK,
    TOO_FEW_POINTS,
    FitStatus,
    fit_ranges_kernel,
    fit_ranges_kernel_parallel,
    ranges_valid,
)

__all__ = [
    "DEGENERATE",
    "GRAZING",
    "MODE_LINE_ONLY",
    "NON_FINITE",
    "OK",
    "REASONS",
    "TOO_FEW_POINTS",
    "CovarianceMode",
    "FitMethod",
    "FitStatus",
    "LineFit",
    "fit_jacobian",
    "fit_line",
    "fit_ranges",
]



class FitMethod(StrEnum):
    """Line fit: classic LSQ (Teslić eqs. 10–12) or orthogonal LSQ (eqs. 13–14)."""

    CLSQ = "clsq"
    OLSQ = "olsq"


class CovarianceMode(StrEnum):
    """Line covariance with the sensor model: exact first-order propagation or the paper's formulas."""

    PROPAGATED = "propagated"
    PAPER = "paper"


#: A fit method by value or name (``"clsq"`` / ``"olsq"``).
Method = FitMethod | Literal["clsq", "olsq"]

#: ``REASONS[code]`` is the human-readable name of a reason code (`FitStatus`).
REASONS: tuple[str, ...] = tuple(s.name.lower() for s in FitStatus)

_METHODS = {"clsq": 0, "olsq": 1}


@dataclass(frozen=True)
class LineFit:
    """Normal-form line fits ``x cos ψ + y sin ψ = r`` with covariances; one item or a batch.

    Attributes
    ----------
    r : ndarray, shape (...)
        Distance of the line from the sensor origin [m], ≥ 0 (0 for failed items).
    psi : ndarray, shape (...)
        Normal direction [rad] in [-π, π) (0 for failed items).
    cov : ndarray, shape (..., 2, 2)
        Covariance of ``(r, ψ)`` (Teslić eq. 15); zeros for failed items.
    n : ndarray of int, shape (...)
        Number of points of each fit.
    ok : ndarray of bool, shape (...)
        True where the fit succeeded.
    reason : ndarray of int, shape (...)
        Reason code, an index into `REASONS` (0 = ok).
    method : str
        ``"clsq"`` or ``"olsq"``.
    covariance : str
        How ``cov`` was obtained: ``"residual"`` (eq. 17 / eq. 31), ``"paper"`` or ``"propagated"``.
    """

    r: FloatArray
    psi: FloatArray
    cov: FloatArray
    n: IntArray
    ok: BoolArray
    reason: IntArray
    method: str
    covariance: str

    @property
    def shape(self) -> tuple[int, ...]:
        """The batch shape ``...``."""
        return tuple(self.r.shape)

    def __len__(self) -> int:
        if self.r.ndim == 0:
            raise TypeError("len() of a single LineFit")
        return int(self.r.shape[0])

    def __bool__(self) -> bool:
        """True when every item succeeded (a failed single fit is falsy)."""
        return bool(np.all(self.ok))

    def __getitem__(self, index: Any) -> LineFit:
        """A sub-batch (numpy indexing on the batch axes)."""
        return LineFit(
            r=np.asarray(self.r[index]),
            psi=np.asarray(self.psi[index]),
            cov=np.asarray(self.cov[index]),
            n=np.asarray(self.n[index]),
            ok=np.asarray(self.ok[index]),
            reason=np.asarray(self.reason[index]),
            method=self.method,
            covariance=self.covariance,
        )

    @property
    def sigma_r(self) -> FloatArray:
        """Standard deviation of r [m], shape (...)."""
        return np.sqrt(np.maximum(self.cov[..., 0, 0], 0.0))

    @property
    def sigma_psi(self) -> FloatArray:
        """Standard deviation of ψ [rad], shape (...)."""
        return np.sqrt(np.maximum(self.cov[..., 1, 1], 0.0))

    @property
    def reason_names(self) -> list[str]:
        """`REASONS` names of the items, flattened in C order."""
        return [REASONS[int(c)] for c in np.ravel(self.reason)]

    @property
    def why(self) -> str:
        """A one-line summary of the failures ('' when all succeeded)."""
        if bool(self):
            return ""
        codes, counts = np.unique(self.reason[~self.ok], return_counts=True)
        return ", ".join(f"{REASONS[int(c)]}: {int(k)}" for c, k in zip(codes, counts, strict=True))


#: Batches with at least this many points are fitted on all of numba's threads (set the thread
#: count with ``numba.set_num_threads``; 1 keeps every fit on the calling thread).
PARALLEL_MIN_POINTS = 400_000
_PARALLEL_LOCK = threading.Lock()


def run_kernel(
    x: FloatArray,
    y: FloatArray,
    starts: IntArray,
    stops: IntArray,
    method: int,
    mode: int,
    sigma_d: FloatArray,
    sigma_t: FloatArray,
    out_r: FloatArray,
    out_psi: FloatArray,
    out_cov: FloatArray,
    out_status: IntArray,
    n_points: int,
) -> None:
    threads = int(get_num_threads())
    k = starts.shape[0]
    if threads > 1 and n_points >= PARALLEL_MIN_POINTS and k >= 4 * threads:
        with _PARALLEL_LOCK:  # numba's default workqueue layer must not be entered concurrently
            fit_ranges_kernel_parallel(
                x, y, starts, stops, method, mode, sigma_d, sigma_t, out_r, out_psi, out_cov, out_status,
                4 * threads,
            )
    else:
        fit_ranges_kernel(
            x, y, starts, stops, method, mode, sigma_d, sigma_t, out_r, out_psi, out_cov, out_status
        )


# ----------------------------------------------------------------------------------------------
# Python front ends
# ----------------------------------------------------------------------------------------------


def method_code(method: str) -> int:
    """The kernel's code of a fit method (`FitMethod` or its value); `InputError` otherwise."""
    try:
        return _METHODS[method]
    except KeyError:
        raise InputError(f"method must be 'clsq' or 'olsq', got {method!r}") from None


def mode_code(sigma_d: object, sigma_theta: object, covariance: str) -> int:
    """The kernel's covariance mode for the given sigmas (None: from the residuals) and `CovarianceMode`."""
    if covariance not in ("propagated", "paper"):
        raise InputError(f"covariance must be 'propagated' or 'paper', got {covariance!r}")
    if sigma_d is None:
        if sigma_theta is not None:
            raise InputError("sigma_theta needs sigma_d (eq. 31 estimates σd only with σθ = 0)")
        return MODE_RESIDUAL
    return MODE_PAPER if covariance == "paper" else MODE_PROPAGATED


def _sigma_array(value: ArrayLike | None, shape: tuple[int, ...], name: str) -> FloatArray:
    size = math.prod(shape)
    if value is None:
        return np.zeros(size)
    if isinstance(value, float | int) and not isinstance(value, bool):
        v0 = float(value)
        if not (math.isfinite(v0) and v0 >= 0):
            raise InputError(f"{name} must be finite and >= 0, got {v0}")
        return np.full(size, v0)
    v = np.asarray(value, dtype=np.float64)
    try:
        v = np.broadcast_to(v, shape)
    except ValueError:
        raise InputError(f"{name} must be a scalar or broadcast to the batch shape {shape}") from None
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise InputError(f"{name} must be finite and >= 0")
    return np.array(v, dtype=np.float64, order="C").reshape(-1)  # a writable copy


def covariance_label(mode: int) -> str:
    """How a kernel mode obtains the covariance: ``"residual"``, ``"paper"``, ``"propagated"``, ``"none"``."""
    return ("residual", "paper", "propagated", "none")[mode]


def fit_ranges(
    x: ArrayLike,
    y: ArrayLike,
    starts: ArrayLike,
    stops: ArrayLike,
    method: Method | str = FitMethod.CLSQ,
    sigma_d: ArrayLike | None = None,
    sigma_theta: ArrayLike | None = None,
    *,
    covariance: CovarianceMode | str = CovarianceMode.PROPAGATED,
) -> tuple[FloatArray, FloatArray, FloatArray, IntArray]:
    """Fit lines to contiguous index ranges ``[starts[k], stops[k])`` of 1-D point arrays, in one call.

    Parameters
    ----------
    x, y : array_like, shape (N,)
        Point coordinates in the sensor frame [m].
    starts, stops : array_like of int, shape (K,)
        Ranges of point indices, ``0 <= starts[k] <= stops[k] <= N``; they may overlap.
    method : {"clsq", "olsq"}
    sigma_d, sigma_theta : float or array_like shape (K,), optional
        Range [m] and bearing [rad] noise standard deviations (Teslić eq. 26); see the module
        docstring for what they select.
    covariance : {"propagated", "paper"}

    Returns
    -------
    r : ndarray (K,)
    psi : ndarray (K,)
    cov : ndarray (K, 2, 2)
    status : ndarray of int (K,)
        Reason codes (`REASONS`, 0 = ok). Failed items have r = ψ = 0 and cov = 0.

    Equal to `fit_line` on each range.
    """
    code = method_code(method)
    mode = mode_code(sigma_d, sigma_theta, covariance)
    xa = np.ascontiguousarray(x, dtype=np.float64)
    ya = np.ascontiguousarray(y, dtype=np.float64)
    if xa.ndim != 1 or xa.shape != ya.shape:
        raise InputError(f"x and y must be 1-D of equal length, got {xa.shape} and {ya.shape}")
    s0 = np.asarray(starts)
    s1 = np.asarray(stops)
    if s0.ndim != 1 or s0.shape != s1.shape:
        raise InputError(f"starts and stops must be 1-D of equal length, got {s0.shape} and {s1.shape}")
    if s0.size and not (s0.dtype.kind in "iu" and s1.dtype.kind in "iu"):
        raise InputError("starts and stops must be integer arrays")
    sa = np.ascontiguousarray(s0, dtype=np.int64)
    sb = np.ascontiguousarray(s1, dtype=np.int64)
    if sa.size and not ranges_valid(sa, sb, xa.size):
        raise InputError(f"ranges must satisfy 0 <= starts <= stops <= {xa.size}")
    k = sa.size
    sd = _sigma_array(sigma_d, (k,), "sigma_d")
    st = _sigma_array(sigma_theta, (k,), "sigma_theta")
    r = np.empty(k)
    psi = np.empty(k)
    cov = np.empty((k, 2, 2))
    status = np.empty(k, dtype=np.int64)
    if k:
        n_points = int((sb - sa).sum()) if k > 64 else 0
        run_kernel(xa, ya, sa, sb, code, mode, sd, st, r, psi, cov, status, n_points)
    return r, psi, cov, status.astype(np.intp, copy=False)


def fit_line(
    x: ArrayLike,
    y: ArrayLike,
    method: Method | str = FitMethod.CLSQ,
    *,
    sigma_d: ArrayLike | None = None,
    sigma_theta: ArrayLike | None = None,
    covariance: CovarianceMode | str = CovarianceMode.PROPAGATED,
) -> LineFit:
    """Fit ``x cos ψ + y sin ψ = r`` to points, with the covariance of ``(r, ψ)`` (Teslić §2.2–2.3).

    Parameters
    ----------
    x, y : array_like, shape (..., n)
        Points in the sensor frame [m] (sensor at the origin), in scan order (the cLSQ rotation test,
        eq. 10, uses the first and last point). Leading axes are a batch of independent segments.
    method : {"clsq", "olsq"}
        Classic LSQ (eqs. 10–12) or orthogonal LSQ (eqs. 13–14).
    sigma_d : float or array_like shape (...), optional
        Range noise standard deviation [m]. None: covariance from the points' residuals (cLSQ
        eq. 17; oLSQ σd by eq. 31 with σθ = 0).
    sigma_theta : float or array_like shape (...), optional
        Bearing noise standard deviation [rad] (default 0 when ``sigma_d`` is given).
    covariance : {"propagated", "paper"}
        With sigmas: exact first-order propagation (default, calibrated) or the paper's formulas
        (cLSQ eqs. 28–30 + 16–20). oLSQ is the same for both (eqs. 21–23).

    Returns
    -------
    LineFit
        ``.r``, ``.psi`` shape (...), ``.cov`` (..., 2, 2), ``.n``, ``.ok``, ``.reason``. Falsy
        when any item failed; ``.why`` says why.
    """
    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    if xa.shape != ya.shape:
        raise InputError(f"x and y must have the same shape, got {xa.shape} and {ya.shape}")
    if xa.ndim == 0:
        raise InputError("x and y must have shape (..., n)")
    batch = xa.shape[:-1]
    n = xa.shape[-1]
    code = method_code(method)
    mode = mode_code(sigma_d, sigma_theta, covariance)
    k = math.prod(batch)
    sd = _sigma_array(sigma_d, batch, "sigma_d")
    st = _sigma_array(sigma_theta, batch, "sigma_theta")
    starts = np.arange(k, dtype=np.int64) * n
    stops = starts + n
    r = np.empty(k)
    psi = np.empty(k)
    cov = np.empty((k, 2, 2))
    status = np.empty(k, dtype=np.int64)
    if k:
        run_kernel(
            np.ascontiguousarray(xa).reshape(-1),
            np.ascontiguousarray(ya).reshape(-1),
            starts,
            stops,
            code,
            mode,
            sd,
            st,
            r,
            psi,
            cov,
            status,
            k * n,
        )
    reason = status.astype(np.intp, copy=False).reshape(batch)
    return LineFit(
        r=r.reshape(batch),
        psi=psi.reshape(batch),
        cov=cov.reshape(*batch, 2, 2),
        n=np.full(batch, n, dtype=np.intp),
        ok=reason == OK,
        reason=reason,
        method=str(method),
        covariance=covariance_label(mode),
    )


def fit_jacobian(x: ArrayLike, y: ArrayLike, method: Method | str = FitMethod.CLSQ) -> FloatArray:
    """Jacobian of the fitted ``(r, ψ)`` with respect to the points, shape ``(..., 2, n, 2)``.

    ``J[..., i, j, :]`` = ∂(r, ψ)[i] / ∂(x_j, y_j). For oLSQ these are the entries of Teslić's
    ``A_j`` (eq. 23, after Garulli et al. 2005); for cLSQ the chain ``K · ∂(k, c)/∂(x_j, y_j)``
    (eq. 19 with the derivatives of eq. 11), in the original frame (the −π/2 rotation undone).
    Pure numpy (an independent implementation from the kernel); valid items only — failed items
    give zeros.
    """
    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    if xa.shape != ya.shape or xa.ndim == 0:
        raise InputError(f"x and y must have the same shape (..., n), got {xa.shape} and {ya.shape}")
    code = method_code(method)
    fit = fit_line(xa, ya, method)
    n = xa.shape[-1]
    jac = np.zeros((*xa.shape[:-1], 2, n, 2))
    if code == 1:
        mx = xa.mean(axis=-1, keepdims=True)
        my = ya.mean(axis=-1, keepdims=True)
        ex = xa - mx
        ey = ya - my
        sxx = np.sum(ex * ex, axis=-1, keepdims=True)
        syy = np.sum(ey * ey, axis=-1, keepdims=True)
        sxy = np.sum(ex * ey, axis=-1, keepdims=True)
        num = -2.0 * sxy
        den = syy - sxx
        q = np.where(fit.ok[..., None], num * num + den * den, 1.0)
        psi0 = 0.5 * np.arctan2(num, den)
        s = np.where(np.cos(fit.psi - psi0[..., 0]) > 0.0, 1.0, -1.0)[..., None]
        dp_dx = (num * ex - den * ey) / q
        dp_dy = -(den * ex + num * ey) / q
        tang = -mx * np.sin(psi0) + my * np.cos(psi0)
        jac[..., 0, :, 0] = s * (np.cos(psi0) / n + tang * dp_dx)
        jac[..., 0, :, 1] = s * (np.sin(psi0) / n + tang * dp_dy)
        jac[..., 1, :, 0] = dp_dx
        jac[..., 1, :, 1] = dp_dy
    else:
        rot = (np.abs(ya[..., -1] - ya[..., 0]) > np.abs(xa[..., -1] - xa[..., 0]))[..., None]
        u = np.where(rot, ya, xa)
        v = np.where(rot, -xa, ya)
        mu = u.mean(axis=-1, keepdims=True)
        mv = v.mean(axis=-1, keepdims=True)
        eu = u - mu
        ev = v - mv
        suu = np.where(fit.ok[..., None], np.sum(eu * eu, axis=-1, keepdims=True), 1.0)
        suv = np.sum(eu * ev, axis=-1, keepdims=True)
        k = suv / suu
        c = mv - k * mu
        hk2 = k * k + 1.0
        hk = np.sqrt(hk2)
        psi_w = np.arctan2(1.0 / hk, -k / hk)  # normal for s = +1
        psi_s = np.where(rot, psi_w + np.pi / 2, psi_w)
        s = np.where(np.cos(fit.psi[..., None] - psi_s) > 0.0, 1.0, -1.0)
        dk_du = (ev - 2.0 * k * eu) / suu
        dk_dv = eu / suu
        dc_du = -k / n - mu * dk_du
        dc_dv = 1.0 / n - mu * dk_dv
        k_rk = -s * c * k / (hk * hk2)
        k_rc = s / hk
        k_pk = 1.0 / hk2
        dr_du = k_rk * dk_du + k_rc * dc_du
        dr_dv = k_rk * dk_dv + k_rc * dc_dv
        dp_du = k_pk * dk_du
        dp_dv = k_pk * dk_dv
        # (u, v) = (y, -x) when rotated: ∂/∂x = -∂/∂v, ∂/∂y = ∂/∂u
        jac[..., 0, :, 0] = np.where(rot, -dr_dv, dr_du)
        jac[..., 0, :, 1] = np.where(rot, dr_du, dr_dv)
        jac[..., 1, :, 0] = np.where(rot, -dp_dv, dp_du)
        jac[..., 1, :, 1] = np.where(rot, dp_du, dp_dv)
    jac[~fit.ok] = 0.0
    return jac
