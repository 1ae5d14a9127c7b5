"""Compiled kernels of the bearing solves (Hanebeck & Schmidt §3, eqs. (3)–(6)) and their numpy reference.

`closed_form_numpy` is the vectorised reference; `cf_batch` / `cf3_batch` compute the same maths for
``rows="pivot"`` without temporaries (N = 3 with polynomial sin/cos and atan2, no libm call);
`weighted_solve` is the closed form plus weighted Gauss-Newton for one small problem, as the
interpretation tree needs it. Front end: `loc2d.estimation.bearings`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from loc2d._kernels.core import wrap
from loc2d._typing import FloatArray
from loc2d.errors import InputError


def closed_form_numpy(lm: FloatArray, al: FloatArray, rows: str) -> tuple[FloatArray, FloatArray]:
    """Pose (..., 3) and the closed form's row conditioning (...,) in [0, 1].

    Works in coordinates centred on the landmarks' centroid (translation invariance of the
    conditioning, better rounding); rows are scaled by the size of the terms they cancel plus
    ``|s_i s_k| R`` (R the landmarks' spread), so rows of coinciding circles are ~0.
    """
    centroid = lm.mean(axis=-2)
    lm = lm - centroid[..., None, :]
    spread = np.max(np.linalg.norm(lm, axis=-1), axis=-1)[..., None]
    x, y = lm[..., 0], lm[..., 1]
    x1, y1 = np.roll(x, -1, axis=-1), np.roll(y, -1, axis=-1)
    ca, sa = np.cos(al), np.sin(al)
    ca1, sa1 = np.roll(ca, -1, axis=-1), np.roll(sa, -1, axis=-1)
    s = sa1 * ca - ca1 * sa  # sin γ_i
    c = ca1 * ca + sa1 * sa  # cos γ_i
    ux = c * (y - y1) + s * (x1 + x)
    uy = c * (x1 - x) + s * (y1 + y)
    w = s * (y1 * y + x1 * x) + c * (x1 * y - y1 * x)
    nu = np.hypot(ux, uy)
    if rows == "pivot":
        k = np.argmax(np.abs(s), axis=-1)[..., None]
        sk = np.take_along_axis(s, k, axis=-1)
        uxk = np.take_along_axis(ux, k, axis=-1)
        uyk = np.take_along_axis(uy, k, axis=-1)
        wk = np.take_along_axis(w, k, axis=-1)
        nuk = np.take_along_axis(nu, k, axis=-1)
        hx = sk * ux - s * uxk
        hy = sk * uy - s * uyk
        z = sk * w - s * wk
        scale = np.abs(sk) * nu + np.abs(s) * nuk + np.abs(s * sk) * spread
        inv = np.divide(1.0, scale, out=np.zeros_like(scale), where=scale > 0)
        hx, hy, z = hx * inv, hy * inv, z * inv
    elif rows == "follower":
        with np.errstate(divide="ignore", invalid="ignore"):
            cot = c / s
        # eq. (5) in cot form: fz_i = (fx_i, fy_i)ᵀ p − |p|²; eq. (6): row i = eq. i − eq. i+1
        fx = cot * (y - y1) + x1 + x
        fy = cot * (x1 - x) + y1 + y
        fz = y1 * y + x1 * x + cot * (x1 * y - y1 * x)
        hx = (fx - np.roll(fx, -1, axis=-1))[..., :-1]
        hy = (fy - np.roll(fy, -1, axis=-1))[..., :-1]
        z = (fz - np.roll(fz, -1, axis=-1))[..., :-1]
    else:
        raise InputError(f"rows must be 'pivot' or 'follower', got {rows!r}")
    a11 = np.einsum("...i,...i->...", hx, hx)
    a12 = np.einsum("...i,...i->...", hx, hy)
    a22 = np.einsum("...i,...i->...", hy, hy)
    b1 = np.einsum("...i,...i->...", hx, z)
    b2 = np.einsum("...i,...i->...", hy, z)
    det = a11 * a22 - a12 * a12
    tr = a11 + a22
    with np.errstate(divide="ignore", invalid="ignore"):
        px = (a22 * b1 - a12 * b2) / det
        py = (a11 * b2 - a12 * b1) / det
        # σ_min / σ_max of the row matrix (rows scaled relative to the terms they cancel)
        disc = np.sqrt(np.maximum(tr * tr - 4.0 * det, 0.0))
        cond = np.sqrt(np.maximum(tr - disc, 0.0) / np.maximum(tr + disc, 1e-300))
    if rows == "pivot":
        # relative rows are ≤ 1 in norm; a system of rows that all cancel is singular too
        cond = np.minimum(cond, np.sqrt(np.maximum(tr - disc, 0.0) / 2.0))
    cond = np.where(np.isfinite(cond), cond, 0.0)
    # heading: arg Σ (L_i − p) e^{−iα_i}
    dx = x - px[..., None]
    dy = y - py[..., None]
    hc = np.sum(dx * ca + dy * sa, axis=-1)
    hs = np.sum(dy * ca - dx * sa, axis=-1)
    psi = np.arctan2(hs, hc)
    return np.stack([px + centroid[..., 0], py + centroid[..., 1], psi], axis=-1), cond


# ---------------------------------------------------------------------------------------------------
# numba kernels (the same maths as `closed_form_numpy` with rows="pivot", without temporaries)


@njit(cache=True)
def coeffs(lm: FloatArray, ca: FloatArray, sa: FloatArray, i: int) -> tuple[float, float, float, float]:
    n = ca.shape[0]
    i1 = i + 1 if i + 1 < n else 0
    x, y = lm[i, 0], lm[i, 1]
    x1, y1 = lm[i1, 0], lm[i1, 1]
    s = sa[i1] * ca[i] - ca[i1] * sa[i]
    c = ca[i1] * ca[i] + sa[i1] * sa[i]
    ux = c * (y - y1) + s * (x1 + x)
    uy = c * (x1 - x) + s * (y1 + y)
    w = s * (y1 * y + x1 * x) + c * (x1 * y - y1 * x)
    return s, ux, uy, w


@njit(cache=True)
def cf_one(lm: FloatArray, al: FloatArray, out: FloatArray) -> float:
    """Closed-form pose of one problem into ``out`` (3,); returns the row conditioning."""
    n = al.shape[0]
    return cf_one_scratch(lm, al, out, np.empty(n), np.empty(n), np.empty((n, 2)))


@njit(cache=True)
def cf_one_scratch(
    lm: FloatArray, al: FloatArray, out: FloatArray, ca: FloatArray, sa: FloatArray, lmc: FloatArray
) -> float:
    n = al.shape[0]
    cx = 0.0
    cy = 0.0
    for i in range(n):
        cx += lm[i, 0]
        cy += lm[i, 1]
    cx /= n
    cy /= n
    spread = 0.0
    for i in range(n):
        lmc[i, 0] = lm[i, 0] - cx
        lmc[i, 1] = lm[i, 1] - cy
        spread = max(spread, math.sqrt(lmc[i, 0] ** 2 + lmc[i, 1] ** 2))
        ca[i] = math.cos(al[i])
        sa[i] = math.sin(al[i])
    lm = lmc
    kbest = 0
    smax = -1.0
    for i in range(n):
        i1 = i + 1 if i + 1 < n else 0
        s = abs(sa[i1] * ca[i] - ca[i1] * sa[i])
        if s > smax:
            smax = s
            kbest = i
    sk, uxk, uyk, wk = coeffs(lm, ca, sa, kbest)
    nuk = math.sqrt(uxk * uxk + uyk * uyk)
    a11 = 0.0
    a12 = 0.0
    a22 = 0.0
    b1 = 0.0
    b2 = 0.0
    for i in range(n):
        if i == kbest:
            continue
        s, ux, uy, w = coeffs(lm, ca, sa, i)
        hx = sk * ux - s * uxk
        hy = sk * uy - s * uyk
        z = sk * w - s * wk
        sc = abs(sk) * math.sqrt(ux * ux + uy * uy) + abs(s) * nuk + abs(s * sk) * spread
        if sc > 0.0:
            hx /= sc
            hy /= sc
            z /= sc
        a11 += hx * hx
        a12 += hx * hy
        a22 += hy * hy
        b1 += hx * z
        b2 += hy * z
    det = a11 * a22 - a12 * a12
    tr = a11 + a22
    disc = math.sqrt(max(tr * tr - 4.0 * det, 0.0))
    lam_min = max(tr - disc, 0.0) / 2.0
    lam_max = max(tr + disc, 1e-300) / 2.0
    cond = min(math.sqrt(lam_min / lam_max), math.sqrt(lam_min))
    if det == 0.0 or not math.isfinite(cond):
        out[0] = math.nan
        out[1] = math.nan
        out[2] = math.nan
        return 0.0
    px = (a22 * b1 - a12 * b2) / det
    py = (a11 * b2 - a12 * b1) / det
    hc = 0.0
    hs = 0.0
    for i in range(n):
        dx = lm[i, 0] - px
        dy = lm[i, 1] - py
        hc += dx * ca[i] + dy * sa[i]
        hs += dy * ca[i] - dx * sa[i]
    out[0] = px + cx
    out[1] = py + cy
    out[2] = math.atan2(hs, hc)
    return cond


@njit(cache=True)
def cf_batch(lm: FloatArray, al: FloatArray, out: FloatArray, cond: FloatArray) -> None:
    """Closed form over a batch: lm (B, N, 2), al (B, N) → out (B, 3), cond (B,)."""
    n = al.shape[1]
    ca = np.empty(n)
    sa = np.empty(n)
    lmc = np.empty((n, 2))
    for b in range(al.shape[0]):
        finite = True
        for i in range(al.shape[1]):
            if not (math.isfinite(al[b, i]) and math.isfinite(lm[b, i, 0]) and math.isfinite(lm[b, i, 1])):
                finite = False
        if not finite:
            out[b, 0] = math.nan
            out[b, 1] = math.nan
            out[b, 2] = math.nan
            cond[b] = -1.0
            continue
        cond[b] = cf_one_scratch(lm[b], al[b], out[b], ca, sa, lmc)
        out[b, 2] = wrap(out[b, 2])


_TWO_PI = 2.0 * math.pi
_THIRD = 1.0 / 3.0
_PIO2_HI = 1.5707963267948966  # π/2 = _PIO2_HI + _PIO2_LO (Cody–Waite)
_PIO2_LO = 6.123233995736766e-17
_TWO_OVER_PI = 2.0 / math.pi
_PIO4 = math.pi / 4.0
_TAN_PIO8 = math.tan(math.pi / 8.0)

#: Batches at least this large run on numba's thread pool (thread start-up costs a few µs).
PARALLEL_MIN_BATCH = 16384


@njit(cache=True, inline="always", error_model="numpy")
def sincos(x: float) -> tuple[float, float]:
    """(sin x, cos x) without a libm call, |error| ≤ 2 ulp for |x| ≲ 1e5.

    Reduction by the nearest multiple k of π/2 (two-part π/2), then the Taylor series of sin and cos
    on |r| ≤ π/4 to r¹⁷ and r¹⁸ (truncation < 1e-17), then the quadrant k mod 4 by selection.
    """
    k = math.floor(x * _TWO_OVER_PI + 0.5)
    r = (x - k * _PIO2_HI) - k * _PIO2_LO
    r2 = r * r
    s = r + r * r2 * (-1.0 / 6.0 + r2 * (1.0 / 120.0 + r2 * (-1.0 / 5040.0 + r2 * (1.0 / 362880.0 + r2 * (
        -1.0 / 39916800.0 + r2 * (1.0 / 6227020800.0 + r2 * (-1.0 / 1307674368000.0
                                                            + r2 * (1.0 / 355687428096000.0))))))))
    c = 1.0 + r2 * (-0.5 + r2 * (1.0 / 24.0 + r2 * (-1.0 / 720.0 + r2 * (1.0 / 40320.0 + r2 * (
        -1.0 / 3628800.0 + r2 * (1.0 / 479001600.0 + r2 * (-1.0 / 87178291200.0
                                                          + r2 * (1.0 / 20922789888000.0))))))))
    q = int(k) & 3
    odd = (q & 1) == 1
    sn = c if odd else s
    cs = s if odd else c
    sg_s = 1.0 - 2.0 * ((q >> 1) & 1)
    sg_c = 1.0 - 2.0 * (((q + 1) >> 1) & 1)
    return sn * sg_s, cs * sg_c


@njit(cache=True, inline="always", error_model="numpy")
def atan2(y: float, x: float) -> float:
    """atan2(y, x) without a libm call, |error| ≤ ~4 ulp of π.

    t = min/max(|x|, |y|) ∈ [0, 1]; above tan(π/8) t → (t − 1)/(t + 1) (+π/4); one half-angle step
    atan u = 2 atan(u / (1 + √(1 + u²))) leaves |v| ≤ tan(π/16) ≈ 0.2, where the series to v²³ is
    below 1e-17; the octant by selection. atan2(0, 0) = 0.
    """
    ax = abs(x)
    ay = abs(y)
    mx = max(ax, ay)
    mn = min(ax, ay)
    t = mn / mx if mx > 0.0 else 0.0
    big = t > _TAN_PIO8
    u = (t - 1.0) / (t + 1.0) if big else t
    v = u / (1.0 + math.sqrt(1.0 + u * u))
    v2 = v * v
    p = -1.0 / 23.0  # Horner: Σ (−1)^n v^(2n+1) / (2n+1), n = 0…11
    p = 1.0 / 21.0 + v2 * p
    p = -1.0 / 19.0 + v2 * p
    p = 1.0 / 17.0 + v2 * p
    p = -1.0 / 15.0 + v2 * p
    p = 1.0 / 13.0 + v2 * p
    p = -1.0 / 11.0 + v2 * p
    p = 1.0 / 9.0 + v2 * p
    p = -1.0 / 7.0 + v2 * p
    p = 1.0 / 5.0 + v2 * p
    p = -1.0 / 3.0 + v2 * p
    p = v + v * v2 * p
    a = 2.0 * p + (_PIO4 if big else 0.0)
    a = (_PIO2_HI - a) + _PIO2_LO if ay > ax else a
    a = (math.pi - a) if x < 0.0 else a
    return -a if y < 0.0 else a


@njit(cache=True, inline="always", error_model="numpy")
def cf3_core(
    lm: FloatArray, al: FloatArray, out: FloatArray, cond: FloatArray, b: int,
    sA: float, cA: float, sB: float, cB: float,
) -> tuple[float, float]:
    """Position and conditioning of N = 3 batch item ``b`` (`cf_one_scratch`'s maths, pivot rows).

    Given sin/cos of γ_0 = α_1 − α_0 and γ_1 = α_2 − α_1; γ_2 = −(γ_0 + γ_1) and the heading
    rotation e^{−i(α_i − α_0)} by angle addition. Writes x, y (NaN on failure) and cond (0 for a
    singular system, −1 for non-finite input) without an early exit; returns the heading's
    (sin, cos) sums for `atan2`.
    """
    a0 = al[b, 0]
    a1 = al[b, 1]
    a2 = al[b, 2]
    lx0, ly0 = lm[b, 0, 0], lm[b, 0, 1]
    lx1, ly1 = lm[b, 1, 0], lm[b, 1, 1]
    lx2, ly2 = lm[b, 2, 0], lm[b, 2, 1]
    finite = math.isfinite(a0 + a1 + a2 + lx0 + ly0 + lx1 + ly1 + lx2 + ly2)
    s01 = sA * cB + cA * sB
    c01 = cA * cB - sA * sB
    sC = -s01
    cC = c01
    cx = (lx0 + lx1 + lx2) * _THIRD
    cy = (ly0 + ly1 + ly2) * _THIRD
    x0, y0 = lx0 - cx, ly0 - cy
    x1, y1 = lx1 - cx, ly1 - cy
    x2, y2 = lx2 - cx, ly2 - cy
    spread = math.sqrt(max(x0 * x0 + y0 * y0, x1 * x1 + y1 * y1, x2 * x2 + y2 * y2))
    # the three circle equations (pairs 01, 12, 20), eq. (5) · sin γ
    uxA = cA * (y0 - y1) + sA * (x1 + x0)
    uyA = cA * (x1 - x0) + sA * (y1 + y0)
    wA = sA * (y1 * y0 + x1 * x0) + cA * (x1 * y0 - y1 * x0)
    uxB = cB * (y1 - y2) + sB * (x2 + x1)
    uyB = cB * (x2 - x1) + sB * (y2 + y1)
    wB = sB * (y2 * y1 + x2 * x1) + cB * (x2 * y1 - y2 * x1)
    uxC = cC * (y2 - y0) + sC * (x0 + x2)
    uyC = cC * (x0 - x2) + sC * (y0 + y2)
    wC = sC * (y0 * y2 + x0 * x2) + cC * (x0 * y2 - y0 * x2)
    aA, aB, aC = abs(sA), abs(sB), abs(sC)
    # pivot k: the equation with the largest |sin γ|; rows: the other two (p, q) minus it
    pa = aA >= aB and aA >= aC
    pb = (not pa) and aB >= aC
    sk = sA if pa else (sB if pb else sC)
    uxk = uxA if pa else (uxB if pb else uxC)
    uyk = uyA if pa else (uyB if pb else uyC)
    wk = wA if pa else (wB if pb else wC)
    sp = sB if pa else sA
    uxp = uxB if pa else uxA
    uyp = uyB if pa else uyA
    wp = wB if pa else wA
    sq = sB if (not pa and not pb) else sC
    uxq = uxB if (not pa and not pb) else uxC
    uyq = uyB if (not pa and not pb) else uyC
    wq = wB if (not pa and not pb) else wC
    h1x = sk * uxp - sp * uxk
    h1y = sk * uyp - sp * uyk
    z1 = sk * wp - sp * wk
    h2x = sk * uxq - sq * uxk
    h2y = sk * uyq - sq * uyk
    z2 = sk * wq - sq * wk
    det = h1x * h2y - h1y * h2x
    ak = abs(sk)
    nk = math.sqrt(uxk * uxk + uyk * uyk) + ak * spread
    sc1 = ak * math.sqrt(uxp * uxp + uyp * uyp) + abs(sp) * nk
    sc2 = ak * math.sqrt(uxq * uxq + uyq * uyq) + abs(sq) * nk
    cnd = math.sqrt(abs(det) / max(sc1 * sc2, 1e-300))
    idet = 1.0 / det
    px = (z1 * h2y - z2 * h1y) * idet
    py = (h1x * z2 - h2x * z1) * idet
    dx0, dy0 = x0 - px, y0 - py
    dx1, dy1 = x1 - px, y1 - py
    dx2, dy2 = x2 - px, y2 - py
    hc = dx0 + dx1 * cA + dy1 * sA + dx2 * c01 + dy2 * s01
    hs = dy0 + dy1 * cA - dx1 * sA + dy2 * c01 - dx2 * s01
    ok = finite and det != 0.0
    out[b, 0] = px + cx if ok else math.nan
    out[b, 1] = py + cy if ok else math.nan
    cond[b] = cnd if ok else (0.0 if finite else -1.0)
    return hs, hc


#: Items per chunk of the N = 3 kernel (its scratch is 6 × this many floats).
_CHUNK = 512


@njit(cache=True, inline="always", error_model="numpy")
def cf3_chunk(
    lm: FloatArray, al: FloatArray, out: FloatArray, cond: FloatArray, lo: int, hi: int, buf: FloatArray
) -> None:
    """N = 3 closed form of items ``lo…hi−1``, in three simple loops over the chunk.

    (1) sin/cos of γ_0, γ_1 by `sincos`; (2) the linear solve (`cf3_core`); (3) the heading by
    `atan2`, wrapped to [−π, π) by floor. No libm call, no fmod; the short transcendental loops
    compile to tight straight-line code (≈ 15 % less CPU time than one fused loop). Inlined at
    numba-IR level into the serial and the threaded driver (``inline="always"``).
    """
    n = hi - lo
    for i in range(n):
        b = lo + i
        s, c = sincos(al[b, 1] - al[b, 0])
        buf[0, i] = s
        buf[1, i] = c
        s, c = sincos(al[b, 2] - al[b, 1])
        buf[2, i] = s
        buf[3, i] = c
    for i in range(n):
        hs, hc = cf3_core(lm, al, out, cond, lo + i, buf[0, i], buf[1, i], buf[2, i], buf[3, i])
        buf[4, i] = hs
        buf[5, i] = hc
    for i in range(n):
        b = lo + i
        psi = atan2(buf[4, i], buf[5, i]) - al[b, 0]
        psi -= _TWO_PI * math.floor((psi + math.pi) * (1.0 / _TWO_PI))
        psi = psi - _TWO_PI if psi >= math.pi else psi
        out[b, 2] = psi if out[b, 0] == out[b, 0] else math.nan  # NaN position: failed item


@njit(cache=True, error_model="numpy")
def cf3_batch(lm: FloatArray, al: FloatArray, out: FloatArray, cond: FloatArray) -> None:
    """N = 3 specialisation of `cf_batch` (serial): lm (B, 3, 2), al (B, 3) → out (B, 3), cond (B,)."""
    nb = al.shape[0]
    buf = np.empty((6, _CHUNK))
    for lo in range(0, nb, _CHUNK):
        cf3_chunk(lm, al, out, cond, lo, min(lo + _CHUNK, nb), buf)


@njit(cache=True, parallel=True, error_model="numpy")
def cf3_batch_parallel(lm: FloatArray, al: FloatArray, out: FloatArray, cond: FloatArray) -> None:
    """`cf3_batch` with the chunks on numba's thread pool (`numba.get_num_threads()` threads)."""
    nb = al.shape[0]
    for j in prange((nb + _CHUNK - 1) // _CHUNK):
        buf = np.empty((6, _CHUNK))
        lo = j * _CHUNK
        cf3_chunk(lm, al, out, cond, lo, min(lo + _CHUNK, nb), buf)


@njit(cache=True)
def weighted_solve(
    lm: FloatArray, al: FloatArray, e: FloatArray, iters: int, pose: FloatArray, gain: FloatArray
) -> bool:
    """Closed form + weighted Gauss-Newton for one problem (weights 1/e²).

    Writes the pose (3,) and the gain G = (AᵀWA)⁻¹AᵀW (3, k); False when degenerate.
    """
    k = al.shape[0]
    cond = cf_one(lm, al, pose)
    if not (cond > 1e-10) or not math.isfinite(pose[0]):
        return False
    a = np.empty((k, 3))
    r = np.empty(k)
    m = np.empty((3, 3))
    for it in range(iters + 1):
        for i in range(k):
            dx = lm[i, 0] - pose[0]
            dy = lm[i, 1] - pose[1]
            d2 = dx * dx + dy * dy
            if d2 <= 0.0:
                return False
            a[i, 0] = dy / d2
            a[i, 1] = -dx / d2
            a[i, 2] = -1.0
            rr = al[i] - (math.atan2(dy, dx) - pose[2])
            r[i] = wrap(rr)
        for p in range(3):
            for q in range(3):
                acc = 0.0
                for i in range(k):
                    acc += a[i, p] * a[i, q] / (e[i] * e[i])
                m[p, q] = acc
        det = (
            m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
            - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
            + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])
        )
        if not (abs(det) > 0.0) or not math.isfinite(det):
            return False
        inv = np.empty((3, 3))
        inv[0, 0] = (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]) / det
        inv[0, 1] = (m[0, 2] * m[2, 1] - m[0, 1] * m[2, 2]) / det
        inv[0, 2] = (m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1]) / det
        inv[1, 0] = (m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]) / det
        inv[1, 1] = (m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]) / det
        inv[1, 2] = (m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]) / det
        inv[2, 0] = (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]) / det
        inv[2, 1] = (m[0, 1] * m[2, 0] - m[0, 0] * m[2, 1]) / det
        inv[2, 2] = (m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]) / det
        for p in range(3):
            for i in range(k):
                acc = 0.0
                for q in range(3):
                    acc += inv[p, q] * a[i, q]
                gain[p, i] = acc / (e[i] * e[i])
        if it == iters or k == 3:
            break
        for p in range(3):
            step = 0.0
            for i in range(k):
                step += gain[p, i] * r[i]
            pose[p] += step
    pose[2] = wrap(pose[2])
    return True
