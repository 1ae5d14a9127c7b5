"""Compiled kernels of the line fits (Teslić, Škrjanc, Klančar 2010, §2.2–2.3): cLSQ eqs. (10)–(12)
with the covariance eqs. (16)–(20) / (28)–(30), oLSQ eqs. (13)–(14) with eqs. (21)–(23) and (31).

Private module: the typed front ends are `loc2d.features.linefit` (`fit_line`, `fit_ranges`) and
`loc2d.features.extract` (`extract_lines`). All fits run over contiguous index ranges
``[starts[k], stops[k])`` of 1-D point arrays; ``mode`` selects the covariance
(`MODE_RESIDUAL`, `MODE_PAPER`, `MODE_PROPAGATED`, or `MODE_LINE_ONLY`: r and ψ only).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from numba import prange

from loc2d._kernels.core import jit, wrap_near
from loc2d._typing import FloatArray, IntArray


class FitStatus(IntEnum):
    """Reason codes of a fit (`loc2d.features.linefit.REASONS` names them)."""

    OK = 0
    TOO_FEW_POINTS = 1  # n < 3
    NON_FINITE = 2  # a NaN or inf coordinate
    DEGENERATE = 3  # identical points / no defined direction (cLSQ: no spread along x) / a point at 0
    GRAZING = 4  # a beam (nearly) parallel to the fitted line: eqs. (28)-(31) undefined


# plain ints inside the kernels (compile-time constants)
OK = int(FitStatus.OK)
TOO_FEW_POINTS = int(FitStatus.TOO_FEW_POINTS)
NON_FINITE = int(FitStatus.NON_FINITE)
DEGENERATE = int(FitStatus.DEGENERATE)
GRAZING = int(FitStatus.GRAZING)

METHOD_CLSQ = 0
METHOD_OLSQ = 1
MODE_RESIDUAL = 0  # eq. (17) / eq. (31)
MODE_PAPER = 1  # eqs. (28)-(30) (cLSQ) / eq. (21) (oLSQ)
MODE_PROPAGATED = 2  # exact first-order propagation
MODE_LINE_ONLY = 3  # r and ψ only, covariance zero (a cheap first pass, e.g. to place corners)
HALF_PI = 0.5 * np.pi
ZERO_TOL = 8.0 * np.finfo(np.float64).eps
GRAZING_COS = 1e-3  # |cos| of the beam–normal angle below this is "grazing" (eqs. 28-31)


FASTMATH = {"reassoc", "contract", "nsz", "arcp"}  # no nnan/ninf: NaN checks must survive


@jit(fastmath=FASTMATH, error_model="numpy")
def moments(
    ua: FloatArray, va: FloatArray, sv: float, a: int, b: int
) -> tuple[float, float, float, float, float]:  # pragma: no cover - jitted
    """Means and centred second moments of the points ``(ua[j], sv·va[j])``, ``j = a..b-1``.

    One pass, shifted by the first point for accuracy. Non-finite input gives non-finite means.
    """
    n = b - a
    u0 = ua[a]
    v0 = sv * va[a]
    s_u = 0.0
    s_v = 0.0
    s_uu = 0.0
    s_uv = 0.0
    s_vv = 0.0
    for j in range(a, b):
        du = ua[j] - u0
        dv = sv * va[j] - v0
        s_u += du
        s_v += dv
        s_uu += du * du
        s_uv += du * dv
        s_vv += dv * dv
    m_u = s_u / n
    m_v = s_v / n
    suu = max(s_uu - s_u * m_u, 0.0)
    svv = max(s_vv - s_v * m_v, 0.0)
    suv = s_uv - s_u * m_v
    return u0 + m_u, v0 + m_v, suu, suv, svv


@jit(fastmath=FASTMATH, error_model="numpy")
def clsq_point_sums(
    ua: FloatArray, va: FloatArray, sv: float, a: int, b: int, mu: float, mv: float, k: float, suu: float
) -> tuple[float, float, float, float, float, float]:  # pragma: no cover - jitted
    """Σ_j G_j Σ_j G_jᵀ split into its σd² part (R) and σθ² part (T); G_j = ∂(k, c)/∂(u_j, v_j).

    ``Σ_j = (σd²/d²) p pᵀ + σθ² p⊥ p⊥ᵀ`` (eq. 22 with zero σdθ), p⊥ = (−v, u). With
    ∂k/∂u_j = (e_vj − 2k e_uj)/S_uu, ∂k/∂v_j = e_uj/S_uu, ∂c/∂(·) = (−k, 1)/n − ū ∂k/∂(·), the
    rows applied to p and p⊥ are ``ja = ∂k·p``, ``jb = (v − k u)/n − ū ja``, ``ka = ∂k·p⊥``,
    ``kb = (u + k v)/n − ū ka``. Branch-free so that it vectorises. Returns ``R00, R01, R11, T00,
    T01, T11``.
    """
    n = b - a
    inv_n = 1.0 / n
    inv_s = 1.0 / suu
    r00 = 0.0
    r01 = 0.0
    r11 = 0.0
    t00 = 0.0
    t01 = 0.0
    t11 = 0.0
    for j in range(a, b):
        pu = ua[j]
        pv = sv * va[j]
        eu = pu - mu
        ev = pv - mv
        gu = (ev - 2.0 * k * eu) * inv_s
        gv = eu * inv_s
        ja = gu * pu + gv * pv
        jb = (pv - k * pu) * inv_n - mu * ja
        ka = gv * pu - gu * pv
        kb = (pu + k * pv) * inv_n - mu * ka
        w = 1.0 / (pu * pu + pv * pv)
        r00 += w * ja * ja
        r01 += w * ja * jb
        r11 += w * jb * jb
        t00 += ka * ka
        t01 += ka * kb
        t11 += kb * kb
    return r00, r01, r11, t00, t01, t11


@jit(error_model="numpy")
def fit_clsq(
    x: FloatArray,
    y: FloatArray,
    a: int,
    b: int,
    mode: int,
    sigma_d: float,
    sigma_t: float,
    out: FloatArray,
) -> int:  # pragma: no cover - jitted
    """cLSQ fit of points ``a:b``; writes ``r, ψ, c_rr, c_rψ, c_ψψ`` into ``out``; returns status.

    One function (~100 lines) on purpose: eqs. (10)–(12), (16)–(20) and (28)–(30) share the
    working-frame moments; split, they would be passed through several returns per fit."""
    n = b - a
    rot = abs(y[b - 1] - y[a]) > abs(x[b - 1] - x[a])  # Teslić eq. (10)
    # working frame (u, v): rotated by -π/2 when eq. (10) holds, (x, y) -> (y, -x)
    if rot:
        ua = y
        va = x
        sv = -1.0
    else:
        ua = x
        va = y
        sv = 1.0
    mu, mv, suu, suv, svv = moments(ua, va, sv, a, b)
    if not (np.isfinite(mu) and np.isfinite(mv) and np.isfinite(suv)):
        return NON_FINITE
    if not (suu > 1e-14 * (suu + svv)):
        return DEGENERATE
    k = suv / suu  # eq. (11): slope
    c = mv - k * mu  # intercept
    if abs(c) <= ZERO_TOL * (abs(mv) + abs(k * mu)):  # rounding residue of a line through 0
        c = 0.0
    hk2 = k * k + 1.0
    hk = np.sqrt(hk2)
    rs = c / hk  # signed distance along the normal (-k, 1)/hk
    s = 1.0 if rs >= 0.0 else -1.0
    psi_w = np.arctan2(s / hk, -k * s / hk)  # eq. (12) in the working frame
    psi = wrap_near(psi_w + HALF_PI) if rot else psi_w
    if rs == 0.0 and (psi >= HALF_PI or psi < -HALF_PI):  # r = 0: ψ in [-π/2, π/2)
        s = -1.0
        psi_w = wrap_near(psi_w + np.pi)
        psi = wrap_near(psi + np.pi)
    r = abs(rs)
    if mode == MODE_LINE_ONLY:
        out[0] = r
        out[1] = psi
        out[2] = out[3] = out[4] = 0.0
        return OK
    # eq. (19)
    k_rk = -s * c * k / (hk * hk2)
    k_rc = s / hk
    k_pk = 1.0 / hk2
    # covariance of (k, c)
    if mode == MODE_PROPAGATED:
        var_d = sigma_d * sigma_d
        var_t = sigma_t * sigma_t
        r00, r01, r11, t00, t01, t11 = clsq_point_sums(ua, va, sv, a, b, mu, mv, k, suu)
        v_kk = var_d * r00 + var_t * t00
        v_kc = var_d * r01 + var_t * t01
        v_cc = var_d * r11 + var_t * t11
    else:
        if mode == MODE_RESIDUAL:
            ssr = max(svv - k * suv, 0.0)  # Σ (v - v̂)², eq. (17)
            var_y = ssr / (n - 1)
        else:
            cp = np.cos(psi_w)
            sp = np.sin(psi_w)
            if abs(sp) < 1e-12:
                return DEGENERATE
            cst = np.cos(sigma_t)
            snt = np.sin(sigma_t)
            t1 = 0.0
            t2 = 0.0
            for j in range(a, b):
                pu = ua[j]
                pv = sv * va[j]
                dj = np.sqrt(pu * pu + pv * pv)
                if dj == 0.0:
                    return GRAZING
                ci = (pu * cp + pv * sp) / dj  # cos(θ_s - ψ)
                si = (pv * cp - pu * sp) / dj  # sin(θ_s - ψ)
                c2 = ci * cst - si * snt  # cos(θ_s + σθ - ψ)
                if ci < GRAZING_COS or c2 < GRAZING_COS:
                    return GRAZING
                # eqs. (28)-(29): y_p - y_σd = σd cosθ cosψ / sinψ  ⇒  term = σd cos(θ-ψ)/sinψ
                e1 = sigma_d * ci / sp
                t1 += e1 * e1
                # eq. (30): Δd_σθ = |P1| - |P2| along the beam, then the same vertical transform
                dd = r / ci - r / c2
                e2 = dd * ci / sp
                t2 += e2 * e2
            var_y = t1 / n + t2 / n  # eq. (28)
        v_kk = var_y / suu  # eq. (16), (UᵀU)⁻¹ by cofactors in centred moments
        v_kc = -var_y * mu / suu
        v_cc = var_y * (1.0 / n + mu * mu / suu)
    # eq. (20)
    out[0] = r
    out[1] = psi
    out[2] = k_rk * k_rk * v_kk + k_rc * k_rc * v_cc + 2.0 * k_rk * k_rc * v_kc
    out[3] = k_rk * k_pk * v_kk + k_rc * k_pk * v_kc
    out[4] = k_pk * k_pk * v_kk
    return OK


@jit(fastmath=FASTMATH, error_model="numpy")
def olsq_point_sums(
    x: FloatArray,
    y: FloatArray,
    a: int,
    b: int,
    mx: float,
    my: float,
    num: float,
    den: float,
    c0: float,
    s0: float,
    s: float,
) -> tuple[float, float, float, float, float, float]:  # pragma: no cover - jitted
    """Σ_j A_j Σ_j A_jᵀ (eq. 21) split into its σd² (R) and σθ² (T) parts.

    ``A_j`` = ∂(r, ψ)/∂(x_j, y_j) (eq. 23), derived from eq. (13): with N = −2 S_xy,
    D = S_y² − S_x², ψ = ½ atan2(N, D): ∂ψ/∂x_j = (N e_xj − D e_yj)/(N² + D²),
    ∂ψ/∂y_j = −(D e_xj + N e_yj)/(N² + D²), ∂r/∂x_j = s (cos ψ/n + (−x̄ sin ψ + ȳ cos ψ) ∂ψ/∂x_j),
    and likewise for y_j (s = ±1 makes r ≥ 0). Applied to p and p⊥ = (−y, x):
    ``jb = ∂ψ·p``, ``ja = s (p·(cos ψ, sin ψ)/n + tang jb)``, the same with p⊥. Branch-free.
    Returns ``R00, R01, R11, T00, T01, T11``.
    """
    n = b - a
    inv_n = 1.0 / n
    inv_q = 1.0 / (num * num + den * den)
    tang = -mx * s0 + my * c0
    r00 = 0.0
    r01 = 0.0
    r11 = 0.0
    t00 = 0.0
    t01 = 0.0
    t11 = 0.0
    for j in range(a, b):
        px = x[j]
        py = y[j]
        ex = px - mx
        ey = py - my
        gx = (num * ex - den * ey) * inv_q
        gy = -(den * ex + num * ey) * inv_q
        jb = gx * px + gy * py
        ja = s * ((c0 * px + s0 * py) * inv_n + tang * jb)
        kb = gy * px - gx * py
        ka = s * ((s0 * px - c0 * py) * inv_n + tang * kb)
        w = 1.0 / (px * px + py * py)
        r00 += w * ja * ja
        r01 += w * ja * jb
        r11 += w * jb * jb
        t00 += ka * ka
        t01 += ka * kb
        t11 += kb * kb
    return r00, r01, r11, t00, t01, t11


@jit(fastmath=FASTMATH, error_model="numpy")
def eq31_sums(
    x: FloatArray, y: FloatArray, a: int, b: int, r: float, cp: float, sp: float
) -> tuple[float, float]:  # pragma: no cover - jitted
    """Eq. (31) sum of squared range residuals ``d_s − |P1|`` along the beams, and the smallest
    cosine between a beam and the line's normal (grazing test)."""
    res2 = 0.0
    cmin = 1.0
    for j in range(a, b):
        px = x[j]
        py = y[j]
        dj = np.sqrt(px * px + py * py)
        pn = px * cp + py * sp  # = d cos(θ - ψ)
        cmin = min(cmin, pn / dj)
        res = dj - r * dj / pn
        res2 += res * res
    return res2, cmin


@jit(error_model="numpy")
def fit_olsq(
    x: FloatArray,
    y: FloatArray,
    a: int,
    b: int,
    mode: int,
    sigma_d: float,
    sigma_t: float,
    out: FloatArray,
) -> int:  # pragma: no cover - jitted
    """oLSQ fit of points ``a:b`` (eqs. 13–14) with covariance eqs. (21)–(23)."""
    n = b - a
    mx, my, sxx, sxy, syy = moments(x, y, 1.0, a, b)
    if not (np.isfinite(mx) and np.isfinite(my) and np.isfinite(sxy)):
        return NON_FINITE
    num = -2.0 * sxy
    den = syy - sxx
    tot = sxx + syy
    if tot == 0.0 or not (np.sqrt(num * num + den * den) > 1e-12 * tot):
        return DEGENERATE
    psi0 = 0.5 * np.arctan2(num, den)  # eq. (13), minimising branch
    c0 = np.cos(psi0)
    s0 = np.sin(psi0)
    rs = mx * c0 + my * s0
    if abs(rs) <= ZERO_TOL * (abs(mx) + abs(my)):  # rounding residue of a line through 0
        rs = 0.0
    s = 1.0 if rs >= 0.0 else -1.0
    if rs == 0.0 and psi0 >= HALF_PI:  # r = 0: ψ in [-π/2, π/2)
        s = -1.0
    psi = wrap_near(psi0 + np.pi) if s < 0.0 else wrap_near(psi0)
    r = abs(rs)
    if mode == MODE_LINE_ONLY:
        out[0] = r
        out[1] = psi
        out[2] = out[3] = out[4] = 0.0
        return OK
    r00, r01, r11, t00, t01, t11 = olsq_point_sums(x, y, a, b, mx, my, num, den, c0, s0, s)
    if mode == MODE_RESIDUAL:
        res2, cmin = eq31_sums(x, y, a, b, r, s * c0, s * s0)
        if not (cmin >= GRAZING_COS):
            return GRAZING
        var_d = res2 / (n - 1)  # eq. (31), σθ = 0
        var_t = 0.0
    else:
        var_d = sigma_d * sigma_d
        var_t = sigma_t * sigma_t
    out[0] = r
    out[1] = psi
    out[2] = var_d * r00 + var_t * t00
    out[3] = var_d * r01 + var_t * t01
    out[4] = var_d * r11 + var_t * t11
    return OK


@jit(error_model="numpy")
def fit_items(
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
    lo: int,
    hi: int,
) -> None:  # pragma: no cover - jitted
    """Fit items ``lo..hi-1`` of the ragged batch into the output arrays."""
    buf = np.zeros(5)
    for i in range(lo, hi):
        a = starts[i]
        b = stops[i]
        if b - a < 3:
            status = TOO_FEW_POINTS
        elif method == 0:
            status = fit_clsq(x, y, a, b, mode, sigma_d[i], sigma_t[i], buf)
        else:
            status = fit_olsq(x, y, a, b, mode, sigma_d[i], sigma_t[i], buf)
        if status == OK and not (
            np.isfinite(buf[0])
            and np.isfinite(buf[1])
            and np.isfinite(buf[2])
            and np.isfinite(buf[3])
            and np.isfinite(buf[4])
        ):
            status = DEGENERATE
        out_status[i] = status
        if status == OK:
            out_r[i] = buf[0]
            out_psi[i] = buf[1]
            out_cov[i, 0, 0] = buf[2]
            out_cov[i, 0, 1] = buf[3]
            out_cov[i, 1, 0] = buf[3]
            out_cov[i, 1, 1] = buf[4]
        else:
            out_r[i] = 0.0
            out_psi[i] = 0.0
            out_cov[i, 0, 0] = 0.0
            out_cov[i, 0, 1] = 0.0
            out_cov[i, 1, 0] = 0.0
            out_cov[i, 1, 1] = 0.0


@jit(error_model="numpy")
def fit_ranges_kernel(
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
) -> None:  # pragma: no cover - jitted
    fit_items(
        x, y, starts, stops, method, mode, sigma_d, sigma_t, out_r, out_psi, out_cov, out_status,
        0, starts.shape[0],
    )


@jit(parallel=True, error_model="numpy")
def fit_ranges_kernel_parallel(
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
    n_chunks: int,
) -> None:  # pragma: no cover - jitted
    """`fit_ranges_kernel` over ``n_chunks`` contiguous blocks of items on numba's threads."""
    n_items = starts.shape[0]
    for c in prange(n_chunks):
        lo = c * n_items // n_chunks
        hi = (c + 1) * n_items // n_chunks
        fit_items(
            x, y, starts, stops, method, mode, sigma_d, sigma_t, out_r, out_psi, out_cov, out_status,
            lo, hi,
        )


@jit
def ranges_valid(starts: IntArray, stops: IntArray, n: int) -> bool:  # pragma: no cover - jitted
    for i in range(starts.shape[0]):  # noqa: SIM110 - a generator in all() does not jit
        if starts[i] < 0 or stops[i] > n or starts[i] > stops[i]:
            return False
    return True
