"""Numba kernels of the ellipsoid bounding operations (Hanebeck & Schmidt §4).

Plain functions over small arrays, shared by the public wrappers in `loc2d.sets` and by the
set-membership tracker's jitted step. Matrices are C-contiguous float64; dimensions are general.

Size codes for the Minkowski sum: 0 = trace, 1 = the paper's measure M (eq. (15)), 2 = volume.
Criterion codes for the strip intersection: 0 = minimum volume (eq. (26)), 1 = minimum volume of the
projection onto a subspace (eqs. (27)–(28)). Fusion cases (Fig. 1.1): 0 = no uncertainty reduction,
1 = consistency, 2 = partial consistency, 3 = inconsistency.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit
from loc2d._kernels.linalg import dot, matvec, solve_small
from loc2d._typing import FloatArray, IntArray

SIZE_TRACE = 0
SIZE_M = 1
SIZE_VOLUME = 2

CRIT_VOLUME = 0
CRIT_PROJECTION = 1

CASE_NO_REDUCTION = 0
CASE_CONSISTENT = 1
CASE_PARTIAL = 2
CASE_INCONSISTENT = 3

WEIGHT_NONE = 0
WEIGHT_LOGISTIC = 1


@jit
def kappa_trace(xi: FloatArray, gamma: FloatArray) -> float:
    """κ minimising tr(Ξ/(1−κ) + Γ/κ): the root in (0, 1) of (tΓ−tΞ)κ² − 2tΓκ + tΓ, in closed form."""
    a = math.sqrt(max(np.trace(xi), 0.0))
    b = math.sqrt(max(np.trace(gamma), 0.0))
    if a + b == 0.0:
        return 0.5
    return b / (a + b)


@jit
def _m_measure(a: FloatArray, b: FloatArray, trace_axes: IntArray, width_axis: int) -> float:
    """Eq. (15): M_AB = tr(proj_xy(A)) · proj_ψ(B)."""
    t = 0.0
    for i in trace_axes:
        t += a[i, i]
    return float(t * b[width_axis, width_axis])


@jit
def kappa_m(xi: FloatArray, gamma: FloatArray, trace_axes: IntArray, width_axis: int) -> float:
    """κ minimising M(Ξ/(1−κ) + Γ/κ): the unique root in [0, 1] of the cubic (16) with coefficients (17)."""
    m_xx = _m_measure(xi, xi, trace_axes, width_axis)
    m_gg = _m_measure(gamma, gamma, trace_axes, width_axis)
    m_xg = _m_measure(xi, gamma, trace_axes, width_axis)
    m_gx = _m_measure(gamma, xi, trace_axes, width_axis)
    if m_gg <= 0.0 and m_xx <= 0.0:
        return kappa_trace(xi, gamma)
    if m_gg <= 0.0:
        return 1e-12
    if m_xx <= 0.0:
        return 1.0 - 1e-12
    k3 = 2.0 * (m_xx + m_gg - m_xg - m_gx)
    k2 = 3.0 * (m_xg + m_gx - 2.0 * m_gg)
    k1 = 6.0 * m_gg - m_xg - m_gx
    k0 = -2.0 * m_gg
    # f(0) = −2 M_ΓΓ < 0 and f(1) = 2 M_ΞΞ > 0
    return _cubic_root(k3, k2, k1, k0, 0.0, 1.0)


@jit
def _cubic_root(c3: float, c2: float, c1: float, c0: float, lo: float, hi: float) -> float:
    """Root in [lo, hi] of c3 x³ + c2 x² + c1 x + c0, negative at lo and positive at hi.

    Safeguarded Newton: a Newton step is taken when it stays inside the bracket, else bisection.
    """
    x = 0.5 * (lo + hi)
    for _ in range(100):
        f = ((c3 * x + c2) * x + c1) * x + c0
        if f < 0.0:
            lo = x
        else:
            hi = x
        df = (3.0 * c3 * x + 2.0 * c2) * x + c1
        x_new = x - f / df if df != 0.0 else 0.5 * (lo + hi)
        if not (lo < x_new < hi):
            x_new = 0.5 * (lo + hi)
        if abs(x_new - x) <= 1e-15 * max(1.0, abs(x)) or hi - lo <= 1e-15 * max(1.0, abs(hi)):
            return x_new
        x = x_new
    return x


@jit
def _dlogdet(xi: FloatArray, gamma: FloatArray, k: float) -> tuple[float, bool]:
    """d/dκ log det(Ξ/(1−κ) + Γ/κ) = tr(C⁻¹ (Ξ/(1−κ)² − Γ/κ²))."""
    n = xi.shape[0]
    c = xi / (1.0 - k) + gamma / k
    dc = xi / (1.0 - k) ** 2 - gamma / (k * k)
    sol, ok = solve_small(c, dc)
    t = 0.0
    for i in range(n):
        t += sol[i, i]
    return t, ok


@jit
def kappa_volume(xi: FloatArray, gamma: FloatArray) -> float:
    """κ minimising det(Ξ/(1−κ) + Γ/κ), found numerically.

    d log det/dκ = tr(C⁻¹ dC/dκ) rises from −n at κ → 0 to +n at κ → 1 (in terms of the eigenvalues
    μᵢ of Ξ⁻¹Γ it has the sign of Σ (κ² − μᵢ(1−κ)²)/(κ + μᵢ(1−κ))); its root is found by bisection.
    Falls back to the trace κ when C is singular.
    """
    lo, hi = 0.0, 1.0
    for _ in range(60):
        k = 0.5 * (lo + hi)
        g, ok = _dlogdet(xi, gamma, k)
        if not ok:
            return kappa_trace(xi, gamma)
        if g < 0.0:
            lo = k
        else:
            hi = k
        if hi - lo < 1e-15:
            break
    return 0.5 * (lo + hi)


@jit
def minkowski_shape(
    xi: FloatArray,
    gamma: FloatArray,
    size: int,
    trace_axes: IntArray,
    width_axis: int,
) -> tuple[FloatArray, float]:
    """Eq. (14): shape ``Ξ/(1−κ) + Γ/κ`` of a bound on the Minkowski sum, with κ minimising ``size``.

    Returns (shape (n, n), κ). A zero summand gives the other summand exactly (κ at 0 or 1).
    """
    t_xi = np.trace(xi)
    t_ga = np.trace(gamma)
    if t_ga <= 0.0:
        return xi.copy(), 0.0
    if t_xi <= 0.0:
        return gamma.copy(), 1.0
    if size == SIZE_TRACE:
        k = kappa_trace(xi, gamma)
    elif size == SIZE_M:
        k = kappa_m(xi, gamma, trace_axes, width_axis)
    else:
        k = kappa_volume(xi, gamma)
    k = min(max(k, 1e-12), 1.0 - 1e-12)
    n = xi.shape[0]
    out = np.empty((n, n))
    a = 1.0 / (1.0 - k)
    b = 1.0 / k
    for i in range(n):
        for j in range(i, n):
            v = 0.5 * a * (xi[i, j] + xi[j, i]) + 0.5 * b * (gamma[i, j] + gamma[j, i])
            out[i, j] = v
            out[j, i] = v
    return out, k


@jit
def lambda_volume(g: float, eps: float, n: int) -> float:
    """Eq. (26): the most positive root of (n−1)G²λ² + (2n−1+ε²−G)Gλ + n(1−ε²) − G, or 0 if none."""
    a = (n - 1) * g * g
    b = (2 * n - 1 + eps * eps - g) * g
    c = n * (1.0 - eps * eps) - g
    if c >= 0.0:
        return 0.0
    if a == 0.0:
        if b <= 0.0:
            return 0.0
        return -c / b
    disc = b * b - 4.0 * a * c
    return (-b + math.sqrt(max(disc, 0.0))) / (2.0 * a)


@jit
def lambda_projection(g: float, h: float, eps: float, l_dim: int, n_full: int) -> float:
    """Eq. (27): λ ≥ 0 minimising the volume of the projection, from the appendix's eq. (34).

    d/dλ log[K^L (1 + λ(G−H))/(1 + λG)] has the sign of the cubic
    λ³(G−H)G²L + λ²{L(3G−2H) − H}G + λ{[3G − H + ε²(H−G)]L − GH − H + ε²H} + L(1−ε²) − H;
    its first positive root is returned (0 when the cubic is ≥ 0 at λ = 0: no reduction).
    """
    el = float(l_dim)
    h = min(h, g)
    c3 = (g - h) * g * g * el
    c2 = (el * (3.0 * g - 2.0 * h) - h) * g
    c1 = (3.0 * g - h + eps * eps * (h - g)) * el - g * h - h + eps * eps * h
    c0 = el * (1.0 - eps * eps) - h
    if c0 >= 0.0:
        return 0.0
    # bracket the root; when the projection keeps shrinking as λ → ∞ (no finite optimum, e.g. the
    # subspace is the strip's own direction) fall back to the minimum-volume λ of eq. (26)
    lam_cap = 1e6 / max(g, 1e-300)
    hi = 1.0 / max(g, 1e-300)
    while ((c3 * hi + c2) * hi + c1) * hi + c0 <= 0.0:
        if hi >= lam_cap:
            return lambda_volume(g, eps, n_full)
        hi *= 2.0
    return _cubic_root(c3, c2, c1, c0, 0.0, hi)


@jit
def logistic_weight(cm: float, steepness: float, midpoint: float) -> float:
    """Eq. (30): 1 / (1 + exp(−S (CM − M)))."""
    return 1.0 / (1.0 + math.exp(-steepness * (cm - midpoint)))


@jit
def projected_gain(shape: FloatArray, pa: FloatArray, scale: float, axes: IntArray, g: float) -> float:
    """H of eq. (27): ``vᵀ (P_SS)⁻¹ v`` with ``v = scale · (P A)_S`` on the subspace S = ``axes``.

    Closed form for a plane (the x, y projection), a small solve otherwise (G when it is singular).
    """
    m = axes.shape[0]
    if m == 2:
        i0 = axes[0]
        i1 = axes[1]
        s00 = shape[i0, i0]
        s01 = shape[i0, i1]
        s11 = shape[i1, i1]
        v0 = scale * pa[i0]
        v1 = scale * pa[i1]
        det = s00 * s11 - s01 * s01
        return float((s11 * v0 * v0 - 2.0 * s01 * v0 * v1 + s00 * v1 * v1) / det)
    sub = np.empty((m, m))
    v = np.empty(m)
    for i in range(m):
        v[i] = scale * pa[axes[i]]
        for j in range(m):
            sub[i, j] = shape[axes[i], axes[j]]
    sol, ok = solve_small(sub, v.reshape((m, 1)))
    if not ok:
        return g
    h = 0.0
    for i in range(m):
        h += v[i] * sol[i, 0]
    return h


@jit
def strip_fusion(
    center: FloatArray,
    shape: FloatArray,
    normal: FloatArray,
    offset: float,
    criterion: int,
    axes: IntArray,
    weighting: int,
    steepness: float,
    midpoint: float,
    clip: bool,
    lam_fixed: float,
) -> tuple[FloatArray, FloatArray, float, float, int, float]:
    """Ellipsoid ∩ strip ``|Aᵀz − b| ≤ 1`` bounded by eq. (24) with λ from (26) or (27)–(28).

    Returns (center, shape, λ, λ_OPT, case, CM). ``lam_fixed ≥ 0`` overrides λ. For the
    inconsistent case (d) and the no-reduction case (a) the input set is returned unchanged.
    ``clip`` first narrows the strip to its overlap with the ellipsoid's extent along A (still a
    valid bound of the intersection, never looser).
    """
    n = center.shape[0]
    pa = matvec(shape, normal)
    g = dot(normal, pa)
    s = math.sqrt(max(g, 0.0))
    eta = dot(normal, center)
    lo = max(offset - 1.0, eta - s)
    hi = min(offset + 1.0, eta + s)
    # Eq. (29): W_E / √(W_P W_M), widths measured along A
    w_e = max(hi - lo, 0.0)
    cm = w_e / math.sqrt(max(2.0 * s * 2.0, 1e-300))
    cm = min(cm, 1.0)
    if hi < lo:
        return center.copy(), shape.copy(), 0.0, 0.0, CASE_INCONSISTENT, 0.0
    below = offset - 1.0 > eta - s
    above = offset + 1.0 < eta + s
    if not below and not above:
        return center.copy(), shape.copy(), 0.0, 0.0, CASE_NO_REDUCTION, cm
    case = CASE_CONSISTENT if (below and above) else CASE_PARTIAL
    scale = 1.0
    b = offset
    if clip:
        half = 0.5 * (hi - lo)
        if half < 1e-12 * max(1.0, s):
            half = 1e-12 * max(1.0, s)
        scale = 1.0 / half
        b = 0.5 * (hi + lo) / half
        g = g / (half * half)
    # with A' = scale·A: P A' = scale·pa
    eps = b - scale * eta
    if criterion == CRIT_VOLUME:
        lam_opt = lambda_volume(g, eps, n)
    else:
        lam_opt = lambda_projection(g, projected_gain(shape, pa, scale, axes, g), eps, axes.shape[0], n)
    if lam_fixed >= 0.0:
        lam = lam_fixed
    elif weighting == WEIGHT_LOGISTIC:
        lam = lam_opt * logistic_weight(cm, steepness, midpoint)
    else:
        lam = lam_opt
    den = 1.0 + lam * g
    k = 1.0 + lam - lam * eps * eps / den
    f = (lam / den) * scale * scale
    new_center = np.empty(n)
    step = (lam * eps / den) * scale
    for i in range(n):
        new_center[i] = center[i] + step * pa[i]
    new_shape = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            v_ij = k * (0.5 * (shape[i, j] + shape[j, i]) - f * pa[i] * pa[j])
            new_shape[i, j] = v_ij
            new_shape[j, i] = v_ij
    return new_center, new_shape, lam, lam_opt, case, cm
