"""Compiled kernels of the scan segmentation (Teslić 2010 §2.2: clustering, split-and-merge).

Private module: the typed front end and the description of every step is
`loc2d.features.segmentation`. `segment_kernel` runs the whole pipeline on one scan; its
parameters are packed into one float array (see its docstring).
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit
from loc2d._typing import FloatArray, IntArray


@jit
def prefix_sums(x: FloatArray, y: FloatArray) -> FloatArray:  # pragma: no cover - jitted
    """Prefix sums (5, N + 1) of x, y, x², y², xy over points (N,): the residual of any range of
    points in O(1) (`rss`)."""
    n = x.shape[0]
    ps = np.zeros((5, n + 1))
    for i in range(n):
        ps[0, i + 1] = ps[0, i] + x[i]
        ps[1, i + 1] = ps[1, i] + y[i]
        ps[2, i + 1] = ps[2, i] + x[i] * x[i]
        ps[3, i + 1] = ps[3, i] + y[i] * y[i]
        ps[4, i + 1] = ps[4, i] + x[i] * y[i]
    return ps


@jit
def rss(ps: FloatArray, i: int, j: int) -> float:  # pragma: no cover - jitted
    """Total least-squares residual sum of squares of points [i, j) from prefix sums (6, N+1)."""
    n = j - i
    if n < 3:
        return 0.0
    sx = ps[0, j] - ps[0, i]
    sy = ps[1, j] - ps[1, i]
    sxx = ps[2, j] - ps[2, i] - sx * sx / n
    syy = ps[3, j] - ps[3, i] - sy * sy / n
    sxy = ps[4, j] - ps[4, i] - sx * sy / n
    half = 0.5 * (sxx - syy)
    lam = 0.5 * (sxx + syy) - math.sqrt(half * half + sxy * sxy)
    return lam if lam > 0.0 else 0.0


@jit
def sin_incidence(x: FloatArray, y: FloatArray, ps: FloatArray, i: int, j: int) -> float:  # pragma: no cover
    """Sine of the steepest angle between a beam and the total least-squares line of points
    [i, j): the line's distance from the sensor over the nearest point's range."""
    n = j - i
    mx = (ps[0, j] - ps[0, i]) / n
    my = (ps[1, j] - ps[1, i]) / n
    cxx = (ps[2, j] - ps[2, i]) / n - mx * mx
    cyy = (ps[3, j] - ps[3, i]) / n - my * my
    cxy = (ps[4, j] - ps[4, i]) / n - mx * my
    phi = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)  # direction of the line
    r_line = abs(-mx * math.sin(phi) + my * math.cos(phi))
    d_min = math.inf
    for k in range(i, j):
        d = math.sqrt(x[k] * x[k] + y[k] * y[k])
        if d < d_min:
            d_min = d
    return r_line / d_min if d_min > 0.0 else 0.0


@jit
def residual(
    x: FloatArray, y: FloatArray, ps: FloatArray, i: int, j: int, k: int
) -> float:  # pragma: no cover - jitted
    """Distance of point k from the total least-squares line of points [i, j)."""
    n = j - i
    mx = (ps[0, j] - ps[0, i]) / n
    my = (ps[1, j] - ps[1, i]) / n
    cxx = (ps[2, j] - ps[2, i]) / n - mx * mx
    cyy = (ps[3, j] - ps[3, i]) / n - my * my
    cxy = (ps[4, j] - ps[4, i]) / n - mx * my
    phi = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)  # direction of the line
    d: float = abs(-(x[k] - mx) * math.sin(phi) + (y[k] - my) * math.cos(phi))
    return d


@jit
def split_merge(
    x: FloatArray,
    y: FloatArray,
    ps: FloatArray,
    a: int,
    b: int,
    split_distance: float,
    merge_chi2: float,
    var_floor: float,
    out_s: IntArray,
    out_e: IntArray,
    n_out: int,
    stack: IntArray,
    part_s: IntArray,
    part_e: IntArray,
) -> int:  # pragma: no cover - jitted
    """Split-and-merge of cluster [a, b); appends parts to out_s/out_e from n_out on.

    One function on purpose (~100 lines): split, merge and end trim share the part buffers, and a
    helper taking the arrays would cost reference counting per call."""
    # --- split (iterative end-point fit), parts emitted in order
    n_parts = 0
    top = 0
    stack[0] = a
    stack[1] = b
    top = 1
    while top > 0:
        top -= 1
        i = stack[2 * top]
        j = stack[2 * top + 1]
        k_best = -1
        if j - i >= 3:
            x0 = x[i]
            y0 = y[i]
            dx = x[j - 1] - x0
            dy = y[j - 1] - y0
            length = math.sqrt(dx * dx + dy * dy)
            d_best = split_distance
            for k in range(i + 1, j - 1):
                if length > 1e-12:
                    d = abs(dx * (y[k] - y0) - dy * (x[k] - x0)) / length
                else:  # closed ring opened at one point: distance to that point
                    ex = x[k] - x0
                    ey = y[k] - y0
                    d = math.sqrt(ex * ex + ey * ey)
                if d > d_best:
                    d_best = d
                    k_best = k
        if k_best < 0:
            part_s[n_parts] = i
            part_e[n_parts] = j
            n_parts += 1
        else:
            # right part below, left part on top: the left is processed (and emitted) first
            stack[2 * top] = k_best + 1
            stack[2 * top + 1] = j
            stack[2 * top + 2] = i
            stack[2 * top + 3] = k_best + 1
            top += 2
    # --- merge adjacent parts while one line explains both
    changed = True
    while changed and n_parts > 1:
        changed = False
        m = 0
        cs = part_s[0]
        ce = part_e[0]
        for q in range(1, n_parts):
            ns = part_s[q]
            ne = part_e[q]
            rss_a = rss(ps, cs, ce)
            rss_b = rss(ps, ns, ne)
            dof = (ce - cs) + (ne - ns) - 4
            var = (rss_a + rss_b) / dof if dof > 0 else 0.0
            if var < var_floor:
                var = var_floor
            if rss(ps, cs, ne) - rss_a - rss_b <= merge_chi2 * var:
                ce = ne
                changed = True
            else:
                part_s[m] = cs
                part_e[m] = ce
                m += 1
                cs = ns
                ce = ne
        part_s[m] = cs
        part_e[m] = ce
        n_parts = m + 1
    # --- trim end points that lie off the line of the rest (a corner point at a part's end
    #     tilts the chord, so the split cannot see it); noise alone trims an end point with the
    #     probability of a > split_distance deviation (≈ 0.1 % at σ = split_distance / 3.3)
    trim_distance = split_distance
    for q in range(n_parts):
        i = part_s[q]
        j = part_e[q]
        for _ in range(2):
            if j - i >= 4 and residual(x, y, ps, i, j - 1, j - 1) > trim_distance:
                j -= 1
        for _ in range(2):
            if j - i >= 4 and residual(x, y, ps, i + 1, j, i) > trim_distance:
                i += 1
        out_s[n_out] = i
        out_e[n_out] = j
        n_out += 1
    return n_out


@jit
def far(
    x0: float,
    y0: float,
    r0: float,
    t0: float,
    b0: int,
    x1: float,
    y1: float,
    t1: float,
    b1: int,
    n_beams: int,
    hops: int,
    cd: float,
    lam: float,
) -> bool:  # pragma: no cover - jitted
    """Whether points 0 and 1 (x, y, range r, angle t, beam index b) are farther apart than the
    clustering threshold.

    The threshold is ``cd``, plus (when ``lam`` > 0) the adaptive breakpoint term
    ``r0 sin Δφ / sin(λ − Δφ)`` (Borges & Aldon 2004): the spacing of consecutive points on a
    wall seen at incidence λ from the wall's direction. The term applies only when the two points
    are at most ``hops`` beams apart (a beam between them that returned nothing is a gap).
    Scalars only: array arguments would cost reference counting on every call.
    """
    ex = x1 - x0
    ey = y1 - y0
    d2 = ex * ex + ey * ey
    if d2 <= cd * cd:  # the common case: no need for the adaptive term
        return False
    thr = cd
    if lam > 0.0:
        db = b1 - b0
        if db < 0:
            db += n_beams
        if db <= hops:
            dphi = abs(t1 - t0)
            if dphi > math.pi:
                dphi = 2.0 * math.pi - dphi
            if dphi < 0.5 * lam:
                thr += r0 * math.sin(dphi) / math.sin(lam - dphi)
    return d2 > thr * thr


@jit
def segment_kernel(
    ranges: FloatArray, angles: FloatArray, params: FloatArray
) -> tuple[FloatArray, IntArray]:  # pragma: no cover - jitted
    """``params`` = (max_range, min_range, cluster_distance, n_min, split_distance, merge_chi2,
    merge_sigma_floor, wrap (1, 0, or -1 to detect), grazing_angle or 0, min_incidence or 0)
    packed as floats (one array keeps the call overhead low).

    Returns ``pts`` (3, N): rows x, y and the beam index (as float) of the valid points in
    processing order, and ``ss`` (2, K): segment starts and stops into that order. (Two arrays:
    each returned array costs about a microsecond of boxing.)

    One function on purpose (~170 lines, steps 1–6 of `loc2d.features.segmentation`): the steps
    share the point buffers, and helpers taking the arrays cost reference counting per call."""
    max_range = params[0]
    min_range = params[1]
    cluster_distance = params[2]
    n_min = int(params[3])
    split_distance = params[4]
    merge_chi2 = params[5]
    merge_sigma_floor = params[6]
    wrap_mode = params[7]  # 1: wraps, 0: does not, -1: detect from the angles
    lam = params[8]
    sin_min_inc = math.sin(params[9])
    n_beams = ranges.shape[0]
    wrap = wrap_mode > 0.0
    if wrap_mode < 0.0 and n_beams >= 3:  # detect: the beams cover a full turn
        step_w = abs((angles[n_beams - 1] - angles[0]) / (n_beams - 1))
        wrap = step_w > 0.0 and abs(step_w * n_beams - 2.0 * math.pi) <= 0.5 * step_w
    # an evenly spaced beam grid lets cos/sin follow by rotation (much cheaper than n cos + sin)
    grid = n_beams >= 2
    step = 0.0
    if grid:
        step = (angles[n_beams - 1] - angles[0]) / (n_beams - 1)
        for i in range(n_beams):
            if not abs(angles[i] - (angles[0] + i * step)) <= 1e-12:
                grid = False
                break
    cs = math.cos(step)
    sn = math.sin(step)
    c = math.cos(angles[0]) if n_beams > 0 else 1.0
    s = math.sin(angles[0]) if n_beams > 0 else 0.0
    # 1. valid points in beam order
    xs = np.empty(n_beams)
    ys = np.empty(n_beams)
    bi = np.empty(n_beams, dtype=np.intp)
    rs = np.empty(n_beams)
    ts = np.empty(n_beams)
    n = 0
    for i in range(n_beams):
        r = ranges[i]
        t = angles[i]
        if grid and i > 0:
            c, s = c * cs - s * sn, s * cs + c * sn
            if i % 64 == 0:  # re-anchor against drift
                c = math.cos(t)
                s = math.sin(t)
        if math.isfinite(r) and math.isfinite(t) and r > min_range and r <= max_range:
            if grid:
                xs[n] = r * c
                ys[n] = r * s
            else:
                xs[n] = r * math.cos(t)
                ys[n] = r * math.sin(t)
            bi[n] = i
            rs[n] = r
            ts[n] = t
            n += 1
    if n == 0:
        return np.empty((3, 0)), np.empty((2, 0), dtype=np.intp)
    # 2. cluster breaks: brk[i] is True where point i starts a new cluster (i ≥ 1). A long link
    #    (i-1, i) is bridged when one point may be skipped, (i-2, i) or (i-1, i+1) short: a single
    #    noisy point does not cut a wall, while a real gap spans both hops.
    brk = np.zeros(n, dtype=np.bool_)
    n_breaks = 0
    first_break = -1
    wrap_joined = False
    n_links = n if (wrap and n >= 2) else n - 1
    for link in range(1, n_links + 1):
        i = link - 1
        j = link % n  # link n - 1 -> 0 only for a wrapped scan
        # (written out here: a helper taking the arrays costs reference counting per call)
        cut = far(xs[i], ys[i], rs[i], ts[i], bi[i], xs[j], ys[j], ts[j], bi[j], n_beams, 1,
                   cluster_distance, lam)
        if cut and n >= 3:
            ip = i - 1
            jn = j + 1
            if wrap:
                ip %= n
                jn %= n
            short_before = (
                ip >= 0
                and ip != j
                and not far(xs[ip], ys[ip], rs[ip], ts[ip], bi[ip], xs[j], ys[j], ts[j], bi[j],
                             n_beams, 2, cluster_distance, lam)
            )
            short_after = (
                jn < n
                and jn != i
                and not far(xs[i], ys[i], rs[i], ts[i], bi[i], xs[jn], ys[jn], ts[jn], bi[jn],
                             n_beams, 2, cluster_distance, lam)
            )
            if short_before or short_after:
                cut = False
        if j == 0:
            wrap_joined = not cut
        elif cut:
            brk[j] = True
            n_breaks += 1
            if first_break < 0:
                first_break = j
    # order of processing: rotate for a wrapped scan so the wrap-around cluster is contiguous
    shift = 0
    ring = False
    if wrap_joined:
        if n_breaks == 0:
            ring = True  # open the ring at its farthest point
            best = -1.0
            for i in range(n):
                d = xs[i] * xs[i] + ys[i] * ys[i]
                if d > best:
                    best = d
                    shift = i
        else:
            shift = first_break
    pts = np.empty((3, n))
    x = pts[0]
    y = pts[1]
    beam = pts[2]
    is_start = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        src = (i + shift) % n
        x[i] = xs[src]
        y[i] = ys[src]
        beam[i] = bi[src]
        is_start[i] = brk[src]
    is_start[0] = True
    if ring:
        for i in range(1, n):
            is_start[i] = False
    ps = prefix_sums(x, y)
    # 3.-5. clusters with ≥ n_min points, split-and-merge each
    out_s = np.empty(n, dtype=np.intp)
    out_e = np.empty(n, dtype=np.intp)
    stack = np.empty(2 * n + 4, dtype=np.intp)
    part_s = np.empty(n, dtype=np.intp)
    part_e = np.empty(n, dtype=np.intp)
    n_out = 0
    var_floor = merge_sigma_floor * merge_sigma_floor
    a = 0
    for i in range(1, n + 1):
        if i == n or is_start[i]:
            if i - a >= n_min:
                n_out = split_merge(
                    x, y, ps, a, i, split_distance, merge_chi2, var_floor,
                    out_s, out_e, n_out, stack, part_s, part_e,
                )
            a = i
    # 6. drop short segments, and (min_incidence > 0) walls seen edge-on
    k = 0
    for q in range(n_out):
        if out_e[q] - out_s[q] >= n_min and (
            sin_min_inc <= 0.0 or sin_incidence(x, y, ps, out_s[q], out_e[q]) >= sin_min_inc
        ):
            out_s[k] = out_s[q]
            out_e[k] = out_e[q]
            k += 1
    ss = np.empty((2, k), dtype=np.intp)
    for q in range(k):  # a loop compiles much faster than the slice assignment
        ss[0, q] = out_s[q]
        ss[1, q] = out_e[q]
    return pts, ss
