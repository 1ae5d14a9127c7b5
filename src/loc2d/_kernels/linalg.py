"""Small dense linear algebra for compiled kernels (no BLAS call for 2×2…6×6 matrices).

Used by the ellipsoid operations (`loc2d.sets`), the set-membership tracker and the bearing EKF.
Matrices are C-contiguous float64 arrays.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit
from loc2d._typing import FloatArray


@jit
def solve_small(a: FloatArray, b: FloatArray) -> tuple[FloatArray, bool]:  # pragma: no cover - jitted
    """X with A X = B for a small square A (n, n) and B (n, m): Gaussian elimination, partial pivoting.

    Returns (X, ok); ok is False when A is numerically singular.
    """
    n = a.shape[0]
    m = b.shape[1]
    w = a.copy()
    x = b.copy()
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale = max(scale, abs(w[i, j]))
    if not scale > 0.0:
        return x, False
    for col in range(n):
        piv = col
        for r in range(col + 1, n):
            if abs(w[r, col]) > abs(w[piv, col]):
                piv = r
        if abs(w[piv, col]) <= 1e-14 * scale:
            return x, False
        if piv != col:
            for j in range(n):
                t = w[col, j]
                w[col, j] = w[piv, j]
                w[piv, j] = t
            for j in range(m):
                t = x[col, j]
                x[col, j] = x[piv, j]
                x[piv, j] = t
        for r in range(col + 1, n):
            f = w[r, col] / w[col, col]
            if f != 0.0:
                for j in range(col, n):
                    w[r, j] -= f * w[col, j]
                for j in range(m):
                    x[r, j] -= f * x[col, j]
    for col in range(n - 1, -1, -1):
        for j in range(m):
            t = x[col, j]
            for k in range(col + 1, n):
                t -= w[col, k] * x[k, j]
            x[col, j] = t / w[col, col]
    return x, True


@jit
def dot(a: FloatArray, b: FloatArray) -> float:  # pragma: no cover - jitted
    """aᵀb for 1-D arrays."""
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@jit
def matvec(p: FloatArray, a: FloatArray) -> FloatArray:  # pragma: no cover - jitted
    """P a for a small square P."""
    n = a.shape[0]
    out = np.zeros(n)
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += p[i, j] * a[j]
        out[i] = s
    return out


@jit
def congruence(j: FloatArray, p: FloatArray) -> FloatArray:  # pragma: no cover - jitted
    """J P Jᵀ (symmetrised) for small square matrices."""
    n = p.shape[0]
    jp = np.zeros((n, n))
    for i in range(n):
        for k in range(n):
            s = 0.0
            for m in range(n):
                s += j[i, m] * p[m, k]
            jp[i, k] = s
    out = np.empty((n, n))
    for i in range(n):
        for k in range(i, n):
            s = 0.0
            for m in range(n):
                s += jp[i, m] * j[k, m]
            out[i, k] = s
            out[k, i] = s
    return out


@jit
def cholesky_into(a: FloatArray, low: FloatArray) -> bool:  # pragma: no cover - jitted
    """Lower Cholesky factor of the symmetric (n, n) ``a`` written into ``low`` (zeros above the
    diagonal expected), ``a = L Lᵀ``; False (``low`` partial) when ``a`` is not positive definite."""
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= low[j, k] * low[j, k]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        low[j, j] = d
        for i in range(j + 1, n):
            t = a[i, j]
            for k in range(j):
                t -= low[i, k] * low[j, k]
            low[i, j] = t / d
    return True


@jit
def is_positive_definite(p: FloatArray) -> bool:  # pragma: no cover - jitted
    """Whether the symmetric matrix P (n, n) is positive definite (its Cholesky factor exists)."""
    return cholesky_into(p, np.zeros(p.shape))


SHAPE_OK = 0
SHAPE_NOT_FINITE = 1
SHAPE_NOT_SYMMETRIC = 2


@jit
def shape_check(p: FloatArray) -> tuple[int, float]:  # pragma: no cover - jitted
    """(`SHAPE_OK` | `SHAPE_NOT_FINITE` | `SHAPE_NOT_SYMMETRIC`, max |P − Pᵀ|) of a square matrix.

    Symmetric means ``max |P − Pᵀ| ≤ 1e-9 max |P|`` (rounding).
    """
    n = p.shape[0]
    big = 0.0
    asym = 0.0
    for i in range(n):
        for j in range(n):
            v = p[i, j]
            if not math.isfinite(v):
                return SHAPE_NOT_FINITE, 0.0
            big = max(big, abs(v))
            asym = max(asym, abs(v - p[j, i]))
    if asym > 1e-9 * max(big, 1e-300):
        return SHAPE_NOT_SYMMETRIC, asym
    return SHAPE_OK, asym
