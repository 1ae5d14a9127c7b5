"""Compiled kernels of the line-extraction pipeline after the segmentation (`loc2d.features.extract`).

Private module; `extract_kernel` runs, on the segmentation's point ranges: the corner guard (or a
fixed end trim), the cLSQ/oLSQ fit of Teslić §2.3–2.4 (`loc2d.features._linefit_kernel`), the
polar maximum-likelihood refinement on the range model of eq. (26), the second-order debias
(Box 1971) and the end points projected on the fitted lines. The steps are explained in
`loc2d.features.extract`.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.angles import wrap_any
from loc2d._kernels.core import jit
from loc2d._typing import FloatArray, IntArray
from loc2d.features._linefit_kernel import MODE_LINE_ONLY, fit_items

#: Layout of the packed parameters of `extract_kernel` (one float array, built once per config).
P_METHOD, P_MODE, P_SIGMA_D, P_SIGMA_T, P_TRIM, P_MIN_POINTS, P_GUARD, P_REFINE, P_DEBIAS = range(9)
N_PARAMS = 9


@jit
def trim_ranges(
    starts: IntArray, stops: IntArray, trim: int, min_points: int
) -> tuple[IntArray, IntArray]:  # pragma: no cover - compiled
    """``trim`` points off each end of every range; ranges left with fewer than ``min_points`` go."""
    k = 0
    a = np.empty(starts.shape[0], dtype=np.int64)
    b = np.empty(starts.shape[0], dtype=np.int64)
    for i in range(starts.shape[0]):
        s0 = starts[i] + trim
        s1 = stops[i] - trim
        if s1 - s0 >= min_points:
            a[k] = s0
            b[k] = s1
            k += 1
    return a[:k], b[:k]


@jit
def range_on_line(th: float, r: float, psi: float) -> float:  # pragma: no cover - compiled
    """Range along the beam at angle ``th`` to the line (r, ψ); inf when the beam misses it."""
    c = math.cos(th - psi)
    if r <= 0.0 or c <= 1e-9:
        return math.inf
    return r / c


@jit
def corner_clear(
    th: float, ra: float, pa: float, rb: float, pb: float, side: float, g: float, var_d: float, var_t: float
) -> bool:  # pragma: no cover - compiled
    """Whether the beam at ``th`` lies on line A's side of the A/B corner, outside the guard band."""
    da = range_on_line(th, ra, pa)
    db = range_on_line(th, rb, pb)
    if not math.isfinite(db):
        return True
    if not math.isfinite(da):
        return False
    s = da - db
    if s * side <= 0.0:
        return False
    ta = math.tan(th - pa)
    tb = math.tan(th - pb)
    dd = max(abs(da * ta), abs(db * tb))
    return abs(s) >= g * math.sqrt(var_d + dd * dd * var_t)


@jit
def guard_ranges(
    x: FloatArray,
    y: FloatArray,
    starts: IntArray,
    stops: IntArray,
    r: FloatArray,
    psi: FloatArray,
    status: IntArray,
    guard: float,
    sigma_d: float,
    sigma_theta: float,
    trim: int,
    min_points: int,
) -> tuple[IntArray, IntArray]:  # pragma: no cover - compiled
    """Point ranges after the corner guard (see `LineEkfConfig.corner_guard`) and the end trim.

    ``starts``/``stops`` (K,) are the segmentation's ranges, ``r``, ``psi``, ``status`` (K,) the
    preliminary fits of their trimmed ranges. Two consecutive segments of one chain of points
    (at most two points between them, end points within 0.5 m) whose lines cross at more than
    10° meet at a corner: from each side of it the points are dropped up to the first beam whose
    ranges to the two fitted lines differ by at least ``guard`` standard deviations of a range,
    and whose range on its own line is on that line's side of the corner. This selects the points
    by their beam angle and the two fitted lines, not by their own noise. Ends that are not at a
    corner lose ``trim`` points. (One function, ~80 lines: the corner pass and the trim share the
    per-segment bounds.)
    """
    k_seg = starts.shape[0]
    a = starts.copy()
    b = stops.copy()
    guarded_lo = np.zeros(k_seg, dtype=np.bool_)
    guarded_hi = np.zeros(k_seg, dtype=np.bool_)
    var_d = sigma_d * sigma_d
    var_t = sigma_theta * sigma_theta
    sin_min = math.sin(math.radians(10.0))
    if guard > 0.0:
        for k in range(k_seg - 1):
            if status[k] != 0 or status[k + 1] != 0:
                continue
            e0 = stops[k] - 1
            s1 = starts[k + 1]
            if s1 - stops[k] > 2 or e0 < starts[k] or s1 >= stops[k + 1]:
                continue
            if math.hypot(x[e0] - x[s1], y[e0] - y[s1]) > 0.5:
                continue
            if abs(math.sin(psi[k] - psi[k + 1])) < sin_min:
                continue
            # the side of line A (segment k) at its middle point, and of line B at its middle
            ma = (starts[k] + stops[k]) // 2
            mb = (starts[k + 1] + stops[k + 1]) // 2
            tha = math.atan2(y[ma], x[ma])
            thb = math.atan2(y[mb], x[mb])
            sa = range_on_line(tha, r[k], psi[k]) - range_on_line(tha, r[k + 1], psi[k + 1])
            sb = range_on_line(thb, r[k + 1], psi[k + 1]) - range_on_line(thb, r[k], psi[k])
            if sa != sa or sb != sb or sa == 0.0 or sb == 0.0:  # NaN: both beams miss a line
                continue
            side_a = 1.0 if sa > 0.0 else -1.0
            side_b = 1.0 if sb > 0.0 else -1.0
            i = stops[k] - 1
            while i >= starts[k]:
                th = math.atan2(y[i], x[i])
                if corner_clear(th, r[k], psi[k], r[k + 1], psi[k + 1], side_a, guard, var_d, var_t):
                    break
                i -= 1
            b[k] = i + 1
            guarded_hi[k] = True
            i = starts[k + 1]
            while i < stops[k + 1]:
                th = math.atan2(y[i], x[i])
                if corner_clear(th, r[k + 1], psi[k + 1], r[k], psi[k], side_b, guard, var_d, var_t):
                    break
                i += 1
            a[k + 1] = i
            guarded_lo[k + 1] = True
    n = 0
    oa = np.empty(k_seg, dtype=np.int64)
    ob = np.empty(k_seg, dtype=np.int64)
    for k in range(k_seg):
        lo = a[k] if guarded_lo[k] else a[k] + trim
        hi = b[k] if guarded_hi[k] else b[k] - trim
        if hi - lo >= min_points:
            oa[n] = lo
            ob[n] = hi
            n += 1
    return oa[:n], ob[:n]


@jit
def refine_polar(
    x: FloatArray,
    y: FloatArray,
    starts: IntArray,
    stops: IntArray,
    r: FloatArray,
    psi: FloatArray,
    cov: FloatArray,
    status: IntArray,
    sigma_d: float,
    sigma_theta: float,
) -> None:  # pragma: no cover - compiled
    """Gauss-Newton on ``d_i = r / cos(θ_i − ψ)`` from each fit, in place (r, ψ, cov).

    Each beam's range residual has variance ``σd² + (∂d/∂θ)² σθ²``. A fit is left as it was when a
    point is (nearly) parallel to the line, when the normal equations are singular, or when the
    iteration does not settle within 4 steps. ``cos(θ − ψ) = (x cos ψ + y sin ψ)/d``: no
    trigonometry per point.
    """
    var_d = sigma_d * sigma_d
    var_t = sigma_theta * sigma_theta
    for k in range(starts.shape[0]):
        if status[k] != 0 or stops[k] - starts[k] < 3:
            continue
        rk = r[k]
        pk = psi[k]
        good = False
        ok = True
        a00 = a01 = a11 = 0.0
        for _it in range(4):
            cp = math.cos(pk)
            sp = math.sin(pk)
            a00 = a01 = a11 = b0 = b1 = 0.0
            for i in range(starts[k], stops[k]):
                d = math.sqrt(x[i] * x[i] + y[i] * y[i])
                if not d > 0.0:
                    ok = False
                    break
                c = (x[i] * cp + y[i] * sp) / d
                if c < 0.02:
                    ok = False
                    break
                sn = (y[i] * cp - x[i] * sp) / d
                j0 = 1.0 / c
                j1 = -rk * sn / (c * c)
                w = 1.0 / (var_d + j1 * j1 * var_t)
                res = d - rk / c
                a00 += w * j0 * j0
                a01 += w * j0 * j1
                a11 += w * j1 * j1
                b0 += w * j0 * res
                b1 += w * j1 * res
            if not ok:
                break
            det = a00 * a11 - a01 * a01
            if not det > 0.0:
                ok = False
                break
            dr = (a11 * b0 - a01 * b1) / det
            dp = (a00 * b1 - a01 * b0) / det
            rk += dr
            pk += dp
            if abs(dr) <= 1e-6 + 1e-6 * abs(rk) and abs(dp) <= 1e-6:
                good = True
                break
        if not (ok and good) or rk <= 0.0:
            continue
        det = a00 * a11 - a01 * a01
        r[k] = rk
        psi[k] = wrap_any(pk)
        cov[k, 0, 0] = a11 / det
        cov[k, 0, 1] = -a01 / det
        cov[k, 1, 0] = -a01 / det
        cov[k, 1, 1] = a00 / det


@jit
def debias_polar(
    x: FloatArray,
    y: FloatArray,
    starts: IntArray,
    stops: IntArray,
    r: FloatArray,
    psi: FloatArray,
    cov: FloatArray,
    status: IntArray,
    sigma_d: float,
    sigma_theta: float,
) -> None:  # pragma: no cover - compiled
    """Subtract the second-order bias of the polar ML fit, in place (Box 1971).

    For the nonlinear least-squares model ``d_i = f_i(β) = r / cos(θ_i − ψ)``, β = (r, ψ), weights
    ``w_i`` and ``Σ = (Jᵀ W J)⁻¹`` (the fit's covariance), the estimate's bias to second order is
    ``b = −½ Σ Jᵀ W a`` with ``a_i = tr(∇²f_i Σ)``. With φ = θ − ψ: ``∂²f/∂r² = 0``,
    ``∂²f/∂r∂ψ = −sec φ tan φ``, ``∂²f/∂ψ² = r (sec φ tan² φ + sec³ φ)``. This is the ``−r σψ²/2``
    pull of a line seen at normal incidence (about −0.15 σr for 35 points at 2 m).
    """
    var_d = sigma_d * sigma_d
    var_t = sigma_theta * sigma_theta
    for k in range(starts.shape[0]):
        if status[k] != 0:
            continue
        rk = r[k]
        pk = psi[k]
        s_rr = cov[k, 0, 0]
        s_rp = cov[k, 0, 1]
        s_pp = cov[k, 1, 1]
        b0 = 0.0
        b1 = 0.0
        cp = math.cos(pk)
        sp = math.sin(pk)
        for i in range(starts[k], stops[k]):
            d = math.sqrt(x[i] * x[i] + y[i] * y[i])
            if not d > 0.0:
                continue
            c = (x[i] * cp + y[i] * sp) / d
            if c < 0.02:
                continue
            sec = 1.0 / c
            tn = (y[i] * cp - x[i] * sp) / d * sec
            j0 = sec
            j1 = -rk * sec * tn
            w = 1.0 / (var_d + j1 * j1 * var_t)
            a = 2.0 * s_rp * (-sec * tn) + s_pp * rk * (sec * tn * tn + sec * sec * sec)
            b0 += w * j0 * a
            b1 += w * j1 * a
        r[k] = rk + 0.5 * (s_rr * b0 + s_rp * b1)
        psi[k] = wrap_any(pk + 0.5 * (s_rp * b0 + s_pp * b1))


@jit
def project_ends(
    x: FloatArray, y: FloatArray, starts: IntArray, stops: IntArray, r: FloatArray, psi: FloatArray
) -> FloatArray:  # pragma: no cover - compiled
    """The first and last point of each range projected on its fitted line → (K, 2, 2)."""
    k = starts.shape[0]
    ends = np.empty((k, 2, 2))
    for i in range(k):
        c = math.cos(psi[i])
        s = math.sin(psi[i])
        for e in range(2):
            j = starts[i] if e == 0 else stops[i] - 1
            d = x[j] * c + y[j] * s - r[i]
            ends[i, e, 0] = x[j] - d * c
            ends[i, e, 1] = y[j] - d * s
    return ends




@jit
def extract_kernel(
    pts: FloatArray, ss: IntArray, params: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, IntArray, IntArray, IntArray, FloatArray]:  # pragma: no cover
    """The pipeline on the segmentation's output: ``pts`` (3, N) = x, y, beam index; ``ss`` (2, K)
    = segment starts, stops; ``params`` packed as `P_METHOD` … `P_DEBIAS` (guard ≤ 0: none).

    Returns ``r, psi, cov, status, starts, stops, ends`` of the kept ranges (failed fits
    included, with their status)."""
    x = pts[0]
    y = pts[1]
    method = int(params[P_METHOD])
    mode = int(params[P_MODE])
    sigma_d = params[P_SIGMA_D]
    sigma_t = params[P_SIGMA_T]
    trim = int(params[P_TRIM])
    min_points = int(params[P_MIN_POINTS])
    guard = params[P_GUARD]
    k_seg = ss.shape[1]
    # (explicit loops, not array expressions: they compile much faster)
    s0 = np.empty(k_seg, dtype=np.int64)
    s1 = np.empty(k_seg, dtype=np.int64)
    for q in range(k_seg):
        s0[q] = ss[0, q]
        s1[q] = ss[1, q]
    sd = np.empty(k_seg)
    st = np.empty(k_seg)
    for q in range(k_seg):
        sd[q] = sigma_d
        st[q] = sigma_t
    r = np.empty(k_seg)
    psi = np.empty(k_seg)
    cov = np.empty((k_seg, 2, 2))
    status = np.empty(k_seg, dtype=np.int64)
    if guard > 0.0 and k_seg > 1:
        # a first pass places the corners: r and ψ of the trimmed ranges (no covariance)
        t0 = np.empty(k_seg, dtype=np.int64)
        t1 = np.empty(k_seg, dtype=np.int64)
        for q in range(k_seg):
            t0[q] = min(s0[q] + trim, s1[q])
            t1[q] = max(s1[q] - trim, t0[q])
        fit_items(x, y, t0, t1, method, MODE_LINE_ONLY, sd, st, r, psi, cov, status, 0, k_seg)
        starts, stops = guard_ranges(x, y, s0, s1, r, psi, status, guard, sigma_d, sigma_t, trim, min_points)
    else:
        starts, stops = trim_ranges(s0, s1, trim, min_points)
    k = starts.shape[0]
    fit_items(x, y, starts, stops, method, mode, sd, st, r, psi, cov, status, 0, k)
    r = r[:k]
    psi = psi[:k]
    cov = cov[:k]
    status = status[:k]
    if params[P_REFINE] > 0.0:
        refine_polar(x, y, starts, stops, r, psi, cov, status, sigma_d, sigma_t)
        if params[P_DEBIAS] > 0.0:
            debias_polar(x, y, starts, stops, r, psi, cov, status, sigma_d, sigma_t)
    ends = project_ends(x, y, starts, stops, r, psi)
    return r, psi, cov, status, starts, stops, ends
