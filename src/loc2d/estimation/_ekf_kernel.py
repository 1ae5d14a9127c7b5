"""Compiled Kalman-filter linear algebra (Teslić eqs. (6)–(7), Joseph form) for small filters.

Private module; the typed front ends are `loc2d.estimation.ekf` (`update_fused`) and the line-EKF
kernel `loc2d.estimation._line_ekf_kernel`.
"""

from __future__ import annotations

import numpy as np

from loc2d._kernels.core import jit
from loc2d._kernels.linalg import cholesky_into
from loc2d._typing import FloatArray


@jit
def joseph_into(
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
    Plain loops: no BLAS calls, no allocations beyond small work arrays. One function on
    purpose: the Cholesky factor and the gain are reused by every later product.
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
    if not cholesky_into(s, lo):
        return 0.0, False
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


#: `covariance_status` results.
COV_OK, COV_NON_FINITE, COV_ASYMMETRIC, COV_NOT_PSD = range(4)


@jit
def all_finite(a: FloatArray) -> bool:  # pragma: no cover - compiled
    """Whether every entry of ``a`` (any shape) is finite."""
    for v in a.flat:  # noqa: SIM110 - a generator in all() does not compile
        if not np.isfinite(v):
            return False
    return True


@jit
def covariance_status(c: FloatArray) -> int:  # pragma: no cover - compiled
    """`COV_OK` for a finite, symmetric, positive semi-definite (n, n) matrix, else the first failed
    test's code. Round-off is tolerated: asymmetry and negative eigenvalues down to 1e-9 of the
    largest entry (the PSD test is a Cholesky factorisation of ``c / max|c| + 1e-9·I``: scaled, so
    that a tiny covariance, e.g. the process noise of a 1e-313 s step, is judged like a large one; a
    subnormal matrix's entries carry only absolute precision 5e-324, so the tolerance also grows by
    n² such steps relative to the scale)."""
    n = c.shape[0]
    scale = 0.0
    for i in range(n):
        for j in range(n):
            v = c[i, j]
            if not np.isfinite(v):
                return COV_NON_FINITE
            scale = max(scale, abs(v))
    if scale == 0.0:
        return COV_OK
    tol = 1e-9 + n * n * 5e-324 / scale
    for i in range(n):
        for j in range(i):
            if abs(c[i, j] / scale - c[j, i] / scale) > tol:
                return COV_ASYMMETRIC
    low = np.zeros((n, n))
    for j in range(n):
        acc = c[j, j] / scale + tol
        for k in range(j):
            acc -= low[j, k] * low[j, k]
        if not acc > 0.0:
            return COV_NOT_PSD
        dj = np.sqrt(acc)
        low[j, j] = dj
        for i in range(j + 1, n):
            acc_i = 0.5 * (c[i, j] / scale + c[j, i] / scale)
            for k in range(j):
                acc_i -= low[i, k] * low[j, k]
            low[i, j] = acc_i / dj
    return COV_OK
