"""Compiled per-scan arithmetic of the line-EKF integrity monitor.

Private module; the typed front end is `loc2d.estimation.line_integrity` (`integrity_step`), which
holds the derivation of every figure. One kernel does the window sums, the beam test, the position
information of the matched lines, the protection radius and the dead-reckoning drift, so that the
monitor adds little to the filter's own cost per scan (measured in `loc2d.bench.integrity`).
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from loc2d._kernels.core import jit
from loc2d._typing import FloatArray, IntArray


class StepStatus(IntEnum):
    """What `integrity_kernel` returns."""

    OK = 0
    NON_FINITE = 1  # the correction's beliefs are not finite
    UNEVEN_BEAMS = 2  # the beam angles are not evenly spaced and increasing


STATUS_OK = int(StepStatus.OK)
STATUS_NON_FINITE = int(StepStatus.NON_FINITE)
STATUS_UNEVEN_BEAMS = int(StepStatus.UNEVEN_BEAMS)

#: Layout of the packed parameters of `integrity_kernel`.
(
    P_GATE_SIGMA,  # k of the per-beam gate
    P_VAR_D,  # σd² of the scanner's range noise [m²]
    P_VAR_THETA,  # σθ² of its beam-angle noise [rad²]
    P_K_PROTECT,  # k of the protection radius (χ²₂ quantile of the integrity risk)
    P_VAR_MAP,  # σ_map² added to the position covariance [m²]
    P_DRIFT_PER_M,  # dead-reckoning drift bound along an unobserved direction [m/m]
    P_INFO_MIN,  # smallest eigenvalue of the window's position information for "observed" [1/m²]
    P_VAR_MAP_PSI,  # σψ² of a map segment's orientation, turning it about its midpoint [rad²]
    P_MIN_COS,  # floor of |cos| of the incidence angle in the per-beam gate
) = range(9)
N_PARAMS = 9

#: Columns of the window's ring: NIS, dof, position information xx, xy, yy.
R_NIS, R_DOF, R_XX, R_XY, R_YY = range(5)
N_RING = 5

#: Layout of the kernel's output vector.
(
    O_NIS_SUM,
    O_DOF_SUM,
    O_EXPLAINED,
    O_COUNTED,
    O_NO_RETURN,
    O_INFO_MIN,
    O_INFO_MAX,
    O_DIR_X,
    O_DIR_Y,
    O_SIGMA_XY,
    O_SIGMA_HEADING,
    O_INFLATION,
    O_SIGMA_PROTECT,
    O_DRIFT,
    O_UNOBSERVED_M,
    O_PROTECTION,
    O_STEP_M,
    O_SHRINK,
) = range(18)
N_OUT = 18


class StepFigures(NamedTuple):
    """The kernel's output vector by name (fields in the `O_NIS_SUM` … `O_STEP_M` order)."""

    nis_sum: float
    dof_sum: float
    explained: float
    counted: float
    no_return: float
    info_min: float
    info_max: float
    dir_x: float
    dir_y: float
    sigma_xy: float
    sigma_heading: float
    inflation: float
    sigma_protect: float
    drift: float
    unobserved_m: float
    protection: float
    step_m: float
    shrink: float


def figures(out: FloatArray) -> StepFigures:
    """`StepFigures` of an output vector (N_OUT,)."""
    return StepFigures(*out.tolist())


def pack_params(
    *, gate_sigma: float, var_d: float, var_theta: float, k_protect: float, var_map: float,
    drift_per_m: float, info_min: float, var_map_psi: float = 0.0, min_cos: float = 0.1,
) -> FloatArray:  # fmt: skip
    """The kernel's packed parameters (read-only) from their named values."""
    p = np.zeros(N_PARAMS)
    p[P_GATE_SIGMA], p[P_VAR_D], p[P_VAR_THETA] = gate_sigma, var_d, var_theta
    p[P_K_PROTECT], p[P_VAR_MAP], p[P_DRIFT_PER_M], p[P_INFO_MIN] = k_protect, var_map, drift_per_m, info_min
    p[P_VAR_MAP_PSI], p[P_MIN_COS] = var_map_psi, min_cos
    p.setflags(write=False)
    return p


@jit
def _inv3(a: FloatArray) -> FloatArray:  # pragma: no cover - compiled
    """Inverse of a symmetric 3×3 matrix by cofactors (zeros when singular)."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    out = np.zeros((3, 3))
    if det == 0.0 or not math.isfinite(det):
        return out
    out[0, 0] = c00 / det
    out[1, 0] = c01 / det
    out[2, 0] = c02 / det
    out[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) / det
    out[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) / det
    out[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) / det
    out[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) / det
    out[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) / det
    out[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) / det
    return out


@jit
def eig2(a: float, b: float, c: float) -> tuple[float, float, float, float]:  # pragma: no cover
    """Eigenvalues (smallest, largest) of ``[[a, b], [b, c]]`` and the unit eigenvector of the smallest."""
    half = 0.5 * (a - c)
    root = math.sqrt(half * half + b * b)
    mid = 0.5 * (a + c)
    lo = mid - root
    hi = mid + root
    # eigenvector of lo: (b, lo - a) or (lo - c, b), whichever is better conditioned
    vx, vy = b, lo - a
    wx, wy = lo - c, b
    if wx * wx + wy * wy > vx * vx + vy * vy:
        vx, vy = wx, wy
    n = math.hypot(vx, vy)
    if n == 0.0:
        vx, vy, n = (1.0, 0.0, 1.0) if a <= c else (0.0, 1.0, 1.0)
    return lo, hi, vx / n, vy / n


@jit
def integrity_kernel(
    prior_cov: FloatArray,
    post_mean: FloatArray,
    post_cov: FloatArray,
    last_mean: FloatArray,
    nis: float,
    n_matched: int,
    ranges: FloatArray,
    angles: FloatArray,
    stride: int,
    beams: bool,
    segments: FloatArray,
    mount: FloatArray,
    max_range: float,
    ring: FloatArray,
    slot: int,
    unobserved_m: float,
    bias_m: float,
    params: FloatArray,
    out: FloatArray,
) -> int:  # pragma: no cover - compiled
    """One scan of the monitor; writes the scan into ring slot ``slot`` and the figures into ``out``
    and returns a `StepStatus` (nothing written unless OK).

    ``ring`` (W, 5): per scan of the window its NIS, dof and the position information (xx, xy, yy)
    of its matched lines (columns `R_NIS` … `R_YY`), ``P_post⁻¹ − P_prior⁻¹`` (the EKF update adds
    ``Σ Hᵢᵀ Rᵢ⁻¹ Hᵢ`` to the information) marginalised over heading (Schur complement).
    ``last_mean`` (3,) is the previous posterior mean (NaN before the first scan), ``unobserved_m``
    the distance moved so far with an unobserved direction, ``bias_m`` the previous scan's bound on
    the dead-reckoning bias. `O_DRIFT` is that bound grown by this scan's step, `O_SHRINK` the norm
    of ``(I − K H)`` that the update applies to it (the caller decides whether the update is trusted),
    `O_PROTECTION` the radius with the shrunk bias. ``ranges``, ``angles`` (n,) are the scan
    (inf: no return); with ``beams`` every ``stride``-th beam is tested against the map (``segments``
    (M, 2, 2), the sensor at ``mount`` (3,) on the robot, range ``max_range``), else the beam figures
    are −1. One function: numba cannot share the intermediate 3×3 matrices with helpers cheaply.
    """
    for i in range(3):
        if not math.isfinite(post_mean[i]):
            return STATUS_NON_FINITE
        for j in range(3):
            if not (math.isfinite(post_cov[i, j]) and math.isfinite(prior_cov[i, j])):
                return STATUS_NON_FINITE
    step_m = math.hypot(post_mean[0] - last_mean[0], post_mean[1] - last_mean[1])
    if not math.isfinite(step_m):
        step_m = 0.0
    out[O_STEP_M] = step_m
    # --- windowed NIS
    ring[slot, R_NIS] = nis
    ring[slot, R_DOF] = 2.0 * n_matched
    # --- position information of the matched lines (marginal over heading)
    jxx = jxy = jyy = 0.0
    a = _inv3(post_cov)
    b = _inv3(prior_cov)
    if n_matched > 0:
        jm = 0.5 * ((a - b) + (a - b).T)
        if jm[2, 2] > 0.0:
            jxx = jm[0, 0] - jm[0, 2] * jm[0, 2] / jm[2, 2]
            jxy = jm[0, 1] - jm[0, 2] * jm[1, 2] / jm[2, 2]
            jyy = jm[1, 1] - jm[1, 2] * jm[1, 2] / jm[2, 2]
        else:
            jxx, jxy, jyy = jm[0, 0], jm[0, 1], jm[1, 1]
    ring[slot, R_XX] = jxx
    ring[slot, R_XY] = jxy
    ring[slot, R_YY] = jyy
    s = ring.sum(axis=0)
    out[O_NIS_SUM] = s[R_NIS]
    out[O_DOF_SUM] = s[R_DOF]
    lo, hi, dx, dy = eig2(s[R_XX], s[R_XY], s[R_YY])
    out[O_INFO_MIN] = lo
    out[O_INFO_MAX] = hi
    out[O_DIR_X] = dx
    out[O_DIR_Y] = dy
    if lo < params[P_INFO_MIN]:
        unobserved_m += step_m
    else:
        unobserved_m = 0.0
    out[O_UNOBSERVED_M] = unobserved_m
    # --- the dead-reckoning bias: grows by drift·step, the update passes (I − K H) = P⁺ P⁻⁻¹ of it
    shrink = 1.0
    if n_matched > 0 and b[0, 0] != 0.0:
        m = post_cov @ b  # (3, 3); its position block maps a prior position bias to the posterior's
        mxx = m[0, 0] * m[0, 0] + m[1, 0] * m[1, 0]
        mxy = m[0, 0] * m[0, 1] + m[1, 0] * m[1, 1]
        myy = m[0, 1] * m[0, 1] + m[1, 1] * m[1, 1]
        _, shrink2, _, _ = eig2(mxx, mxy, myy)  # spectral norm² of the block
        shrink = min(math.sqrt(max(shrink2, 0.0)), 1.0)
    bias = max(bias_m, 0.0) + params[P_DRIFT_PER_M] * step_m  # before this scan's update
    out[O_SHRINK] = shrink
    # --- the posterior's spread, the NIS inflation and the protection radius
    _, pmax, _, _ = eig2(post_cov[0, 0], post_cov[0, 1], post_cov[1, 1])
    pmax = max(pmax, 0.0)
    out[O_SIGMA_XY] = math.sqrt(pmax)
    out[O_SIGMA_HEADING] = math.sqrt(max(post_cov[2, 2], 0.0))
    infl = out[O_NIS_SUM] / out[O_DOF_SUM] if out[O_DOF_SUM] > 0 else 1.0
    infl = max(infl, 1.0)
    out[O_INFLATION] = infl
    out[O_SIGMA_PROTECT] = math.sqrt(infl * pmax + params[P_VAR_MAP])
    out[O_DRIFT] = bias
    out[O_PROTECTION] = params[P_K_PROTECT] * out[O_SIGMA_PROTECT] + bias * shrink
    # --- beams the map explains (cast from the posterior)
    out[O_EXPLAINED] = out[O_COUNTED] = out[O_NO_RETURN] = -1.0
    if not beams:
        return STATUS_OK
    k2 = params[P_GATE_SIGMA] ** 2
    var_turn = max(post_cov[2, 2], 0.0) + params[P_VAR_THETA]
    min_cos = params[P_MIN_COS]
    inv_c2 = 1.0 / (min_cos * min_cos)
    measured = np.ascontiguousarray(ranges[::stride])
    a = np.ascontiguousarray(angles[::stride])
    cast = np.empty(measured.shape[0])
    hit = np.empty(measured.shape[0], dtype=np.int64)
    c0 = math.cos(post_mean[2])
    s0 = math.sin(post_mean[2])
    sx = post_mean[0] + c0 * mount[0] - s0 * mount[1]
    sy = post_mean[1] + s0 * mount[0] + c0 * mount[1]
    sth = post_mean[2] + mount[2]
    # the cull bound: the largest gate a beam on a segment can have (`beam_gate2` at |cos| = min_cos,
    # the hit at most half the segment's length from its middle)
    base_cull = params[P_VAR_D] + (params[P_VAR_MAP] + pmax) * inv_c2
    var_half = params[P_VAR_MAP_PSI] * inv_c2
    if not cast_sorted(sx, sy, sth, a, segments, max_range, measured, k2, base_cull,
                       var_turn * (inv_c2 - 1.0), cast, hit, var_half):  # fmt: skip
        return STATUS_UNEVEN_BEAMS
    explained = 0
    counted = 0
    no_return = 0
    for i in range(measured.shape[0]):
        m = measured[i]
        if not math.isfinite(m):
            no_return += 1
            continue
        counted += 1
        c = cast[i]
        j = hit[i]
        if math.isfinite(c) and j >= 0:
            ux = math.cos(sth + a[i])
            uy = math.sin(sth + a[i])
            ex = segments[j, 1, 0] - segments[j, 0, 0]
            ey = segments[j, 1, 1] - segments[j, 0, 1]
            ll = math.hypot(ex, ey)
            nx, ny = (-ey / ll, ex / ll) if ll > 0.0 else (-uy, ux)
            hx = sx + c * ux - 0.5 * (segments[j, 0, 0] + segments[j, 1, 0])
            hy = sy + c * uy - 0.5 * (segments[j, 0, 1] + segments[j, 1, 1])
            var_perp = (
                params[P_VAR_MAP]
                + (hx * hx + hy * hy) * params[P_VAR_MAP_PSI]
                + nx * nx * post_cov[0, 0]
                + 2.0 * nx * ny * post_cov[0, 1]
                + ny * ny * post_cov[1, 1]
            )
            d = m - c
            if d * d <= k2 * beam_gate2(params[P_VAR_D], var_perp, var_turn, c, nx * ux + ny * uy, min_cos):
                explained += 1
    out[O_EXPLAINED] = float(explained)
    out[O_COUNTED] = float(counted)
    out[O_NO_RETURN] = float(no_return)
    return STATUS_OK


@jit
def beam_gate2(
    var_d: float, var_perp: float, var_turn: float, cast: float, cos_incidence: float, min_cos: float
) -> float:  # pragma: no cover - compiled
    """Variance [m²] of a beam's range residual ``measured − cast`` at a correct pose, to first order.

    A beam (unit direction u) hits a wall of unit normal n at range t = (ρ − n·s)/(n·u) from the
    sensor at s. A shift δ of the wall relative to the sensor along n (map error, position error
    ``nᵀ P_xy n``: together ``var_perp``) moves the hit by ``δ / cos φ`` along the beam (φ the
    incidence angle, ``cos φ = |n·u|``); a turn dθ of the beam (heading error and beam-angle noise,
    ``var_turn``) moves it by ``t · tan φ · dθ``; the scanner adds ``var_d``. So
    ``σ² = var_d + var_perp / cos² φ + t² tan² φ · var_turn`` with ``|cos φ|`` floored at
    ``min_cos`` (a beam grazing the wall: the linearisation fails there). Position–heading
    correlation is left out.
    """
    c = max(abs(cos_incidence), min_cos)
    c2 = c * c
    return var_d + var_perp / c2 + cast * cast * (1.0 - c2) / c2 * var_turn


@jit
def cast_sorted(
    sx: float,
    sy: float,
    sth: float,
    angles: FloatArray,
    seg: FloatArray,
    max_range: float,
    measured: FloatArray,
    k2: float,
    base: float,
    var_turn: float,
    out: FloatArray,
    hit: IntArray,
    var_half: float,
) -> bool:  # pragma: no cover - compiled
    """Ranges along beams ``angles`` (n,) (sensor frame, evenly spaced, increasing) from the sensor at
    (sx, sy, heading sth) to the segments (M, 2, 2) into ``out`` (n,); ``inf`` without a hit within
    ``max_range``, and into ``hit`` (n,) the index of the segment hit (−1: none): the result of
    `loc2d.sensors.lrf.cast_ranges` (tested equal) for every beam that
    the beam test could call explained. Segments are taken nearest first, and a beam already hit
    closer than a segment's nearest point skips its intersection test; a segment whose nearest point
    d is beyond the farthest ``measured`` return m by more than the gate,
    ``(d − m)² > k2 · (base + h² · var_half + d² · var_turn)`` (h its half length), is left out (it
    could only explain a return farther than m; exact while ``k2 · var_turn < 1``, else nothing is
    left out). False when the beams are
    not evenly spaced and increasing. One loop: numba inlines nothing across closures.
    """
    n = angles.shape[0]
    m = seg.shape[0]
    for i in range(n):
        out[i] = math.inf
        hit[i] = -1
    two_pi = 2.0 * math.pi
    a0 = angles[0] if n else 0.0
    step = (angles[n - 1] - a0) / (n - 1) if n > 1 else 1.0
    for i in range(1, n):
        if not (step > 0.0 and abs(angles[i] - angles[i - 1] - step) <= 1e-6 * max(1.0, step)):
            return False
    if n == 0 or m == 0:
        return True
    cb = np.empty(n)
    sb = np.empty(n)
    for i in range(n):
        cb[i] = math.cos(sth + angles[i])
        sb[i] = math.sin(sth + angles[i])
    m_max = 0.0
    for i in range(measured.shape[0]):
        if math.isfinite(measured[i]) and measured[i] > m_max:
            m_max = measured[i]
    cull = k2 * var_turn < 1.0
    dmin = np.empty(m)
    keep = np.empty(m, dtype=np.int64)
    n_keep = 0
    for j in range(m):
        ax = seg[j, 0, 0] - sx
        ay = seg[j, 0, 1] - sy
        ex = seg[j, 1, 0] - seg[j, 0, 0]
        ey = seg[j, 1, 1] - seg[j, 0, 1]
        ll = ex * ex + ey * ey
        u = 0.0 if ll == 0.0 else min(max(-(ax * ex + ay * ey) / ll, 0.0), 1.0)
        d = math.hypot(ax + u * ex, ay + u * ey)
        dmin[j] = d
        gate = k2 * (base + 0.25 * ll * var_half + d * d * var_turn)
        if d > max_range or (cull and d > m_max and (d - m_max) ** 2 > gate):
            continue
        keep[n_keep] = j
        n_keep += 1
    keep = keep[:n_keep]
    order = keep[np.argsort(dmin[keep])]
    a_base = sth + a0
    for j in order:
        ax = seg[j, 0, 0] - sx
        ay = seg[j, 0, 1] - sy
        bx = seg[j, 1, 0] - sx
        by = seg[j, 1, 1] - sy
        ex = bx - ax
        ey = by - ay
        pa = math.atan2(ay, ax) - a_base
        pa -= two_pi * math.floor(pa / two_pi)
        span = math.atan2(ax * by - ay * bx, ax * bx + ay * by)
        if span < 0.0:
            pa += span
            span = -span
            if pa < 0.0:
                pa += two_pi
        if span > math.pi - 1e-9 or n == 1:
            lo0, hi0, lo1, hi1 = 0, n - 1, 0, -1
        else:
            lo0 = max(math.floor(pa / step) - 1, 0)
            hi0 = min(math.ceil((pa + span) / step) + 1, n - 1)
            lo1 = max(math.floor((pa - two_pi) / step) - 1, 0)
            hi1 = min(math.ceil((pa + span - two_pi) / step) + 1, n - 1)
        d0 = dmin[j]
        for q in range(2):
            lo, hi = (lo0, hi0) if q == 0 else (lo1, hi1)
            for i in range(lo, hi + 1):
                if out[i] <= d0:
                    continue
                dx = cb[i]
                dy = sb[i]
                den = dx * ey - dy * ex
                if den == 0.0:
                    continue
                t = (ax * ey - ay * ex) / den
                if t <= 0.0 or t >= out[i]:
                    continue
                u = (ax * dy - ay * dx) / den
                if 0.0 <= u <= 1.0:
                    out[i] = t
                    hit[i] = j
    for i in range(n):
        if out[i] > max_range:
            out[i] = math.inf
            hit[i] = -1
    return True
