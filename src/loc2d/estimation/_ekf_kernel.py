"""Compiled Kalman-filter linear algebra (Teslić eqs. (6)–(7), Joseph form) for small filters.

Private module; the typed front ends are `loc2d.estimation.ekf` (`update_fused`) and the line-EKF
kernel `loc2d.estimation._line_ekf_kernel`.
"""

from __future__ import annotations

import numpy as np

from loc2d._kernels.core import jit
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
