"""Compiled pieces of the global line search: the two-line pose, the line terms, the WLS refinement.

Private module; used by `loc2d.estimation._global_lines_kernel` and the front end
`loc2d.estimation.global_lines`. The measurement model is the line EKF's (Teslić et al. 2010
eq. (4) with the scanner's mounting pose, its Jacobian eq. (6): `_line_ekf_kernel.line_model`),
with the line covariance treated as the EKF treats it (scale, map uncertainty, moved to the
predicted line's foot point: `_line_ekf_kernel.foot_shift`, here `foot_shift_sc`).

Map table columns: `loc2d.estimation._line_ekf_kernel.AX` … `PSI`. Line inputs in the sensor
frame: ``z_r``, ``z_psi`` (K,), ``z_cov`` (K, 2, 2), ``z_end`` (K, 2, 2), ``z_sc`` (K, 4) =
`psi_sin_cos` of ``z_psi``.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.angles import wrap_any
from loc2d._kernels.core import jit
from loc2d._typing import FloatArray
from loc2d.estimation._line_ekf_kernel import (
    AX,
    AY,
    LEN,
    P_AT_PREDICTION,
    P_COV_SCALE,
    P_VAR_MAP_PSI,
    P_VAR_MAP_R,
    PSI,
    UX,
    UY,
    R,
    line_model,
)


@jit
def sensor_of(
    pose: FloatArray, mount: FloatArray
) -> tuple[float, float, float, float, float]:  # pragma: no cover - compiled
    """Sensor position, heading and ∂(xs, ys)/∂θ of robot ``pose`` (3,) ⊕ ``mount`` (3,)."""
    c0 = math.cos(pose[2])
    s0 = math.sin(pose[2])
    xs = pose[0] + c0 * mount[0] - s0 * mount[1]
    ys = pose[1] + s0 * mount[0] + c0 * mount[1]
    return xs, ys, pose[2] + mount[2], -s0 * mount[0] - c0 * mount[1], c0 * mount[0] - s0 * mount[1]


@jit
def robot_of_sensor(
    xs: float, ys: float, ths: float, mount: FloatArray, out: FloatArray
) -> None:  # pragma: no cover - compiled
    """Robot pose = sensor pose ⊕ mount⁻¹, written to ``out`` (3,)."""
    th = wrap_any(ths - mount[2])
    c0 = math.cos(th)
    s0 = math.sin(th)
    out[0] = xs - (c0 * mount[0] - s0 * mount[1])
    out[1] = ys - (s0 * mount[0] + c0 * mount[1])
    out[2] = th


@jit
def two_line_sensor_pose(
    r_a: float, psi_a: float, var_a: float, r_b: float, psi_b: float, var_b: float,
    r_i: float, phi_i: float, r_j: float, phi_j: float,
) -> tuple[float, float, float, bool]:  # pragma: no cover - compiled
    """Closed-form sensor pose from two non-parallel correspondences.

    Observed lines (r, ψ) a, b in the sensor frame; map lines i, j (world r, oriented normal
    angle φ = ψ_map + σπ, σ = 1 when the sensor lies on the negative side of the map line).
    Heading: each pair gives θ = φ − ψ (eq. (4): ψ = ψ_map − θ + σπ); the two are averaged with
    weights 1/var. Position: with ``s = 1 − 2σ``, eq. (4) reads ``xs cos ψ_map + ys sin ψ_map =
    r_map − s r``, i.e. ``(cos φ, sin φ)·(xs, ys) = s r_map − r``: two linear equations (exact for
    noise-free lines; symmetric in a and b). ``r_i``, ``r_j`` are the signed ``s r_map``.
    Returns ``(xs, ys, θs, ok)``; ok is False for (nearly) parallel map lines.
    """
    return two_line_sensor_pose_cs(r_a, psi_a, var_a, r_b, psi_b, var_b, r_i, phi_i, r_j, phi_j,
                                   math.cos(phi_i), math.sin(phi_i), math.cos(phi_j), math.sin(phi_j))


@jit
def two_line_sensor_pose_cs(
    r_a: float, psi_a: float, var_a: float, r_b: float, psi_b: float, var_b: float,
    r_i: float, phi_i: float, r_j: float, phi_j: float, ci: float, si: float, cj: float, sj: float,
) -> tuple[float, float, float, bool]:  # pragma: no cover - compiled
    """`two_line_sensor_pose` with ``ci, si, cj, sj`` = cos, sin of ``phi_i``, ``phi_j`` given (a
    search over a map computes them once per oriented map line; the same operations, bit for bit)."""
    th_a = phi_i - psi_a
    d = wrap_any(phi_j - psi_b - th_a)
    th = wrap_any(th_a + d * var_a / (var_a + var_b))
    bi = r_i - r_a
    bj = r_j - r_b
    det = ci * sj - si * cj
    if abs(det) < 1e-9:
        return 0.0, 0.0, th, False
    xs = (bi * sj - si * bj) / det
    ys = (ci * bj - bi * cj) / det
    return xs, ys, th, True


@jit
def cos_sin_into(phi: FloatArray, out_cos: FloatArray, out_sin: FloatArray) -> None:  # pragma: no cover
    """``out_cos[i] = cos(phi[i])``, ``out_sin[i] = sin(phi[i])`` with the scalar ``math`` functions the
    search kernels call (so a table of them is bit-equal to computing them in place)."""
    for i in range(phi.shape[0]):
        out_cos[i] = math.cos(phi[i])
        out_sin[i] = math.sin(phi[i])


@jit
def line_terms(
    mapd: FloatArray, j: int, k: int, xs: float, ys: float, ths: float, dxs: float, dys: float,
    z_r: FloatArray, z_psi: FloatArray, z_cov: FloatArray, z_end: FloatArray, z_sc: FloatArray,
    ekf_params: FloatArray,
) -> tuple[float, float, float, float, float, float, float, float]:  # pragma: no cover - compiled
    """Innovation, Jacobian row 0 and covariance of line k against map line j at a sensor pose.

    Returns ``(ν_r, ν_ψ, h0, h1, h2, R_rr, R_rψ, R_ψψ)``: ν = z − h(pose) with the line EKF's
    sign flip (the same line with the opposite normal), H = [[h0, h1, h2], [0, 0, −1]], R the
    fit's covariance scaled, plus the map's uncertainty, moved to the predicted foot point when
    the EKF does (`P_AT_PREDICTION`).
    """
    r_hat, psi_hat, h0, h1, h2 = line_model(mapd, j, xs, ys, ths, dxs, dys)
    nr = z_r[k] - r_hat
    npsi = wrap_any(z_psi[k] - psi_hat)
    fl = False
    if abs(npsi) > 0.5 * math.pi:
        fl = True
        nr = -z_r[k] - r_hat
        npsi = wrap_any(npsi + math.pi)
    scale = ekf_params[P_COV_SCALE]
    rr = scale * (z_cov[k, 0, 0] + ekf_params[P_VAR_MAP_R])
    rp = scale * 0.5 * (z_cov[k, 0, 1] + z_cov[k, 1, 0])
    pp = scale * (z_cov[k, 1, 1] + ekf_params[P_VAR_MAP_PSI])
    if fl:
        rp = -rp
    if ekf_params[P_AT_PREDICTION] > 0.0:
        q = 2 if fl else 0  # sin, cos of the measured ψ in the predicted line's orientation
        dl = foot_shift_sc(z_end, k, z_sc[k, q], z_sc[k, q + 1], psi_hat)
        rr = rr + 2.0 * dl * rp + dl * dl * pp
        rp = rp + dl * pp
    return nr, npsi, h0, h1, h2, rr, rp, pp


@jit
def psi_sin_cos(z_psi: FloatArray) -> FloatArray:  # pragma: no cover - compiled
    """(K, 4): sin, cos of ``z_psi[k] + 0.0`` and of ``z_psi[k] + π``, the measured angles `foot_shift`
    takes (a line seen with its normal flipped: + π), computed once per scan instead of per term."""
    out = np.empty((z_psi.shape[0], 4))
    for k in range(z_psi.shape[0]):
        a = z_psi[k] + 0.0
        b = z_psi[k] + math.pi
        out[k, 0] = math.sin(a)
        out[k, 1] = math.cos(a)
        out[k, 2] = math.sin(b)
        out[k, 3] = math.cos(b)
    return out


@jit
def foot_shift_sc(
    z_end: FloatArray, k: int, sin_meas: float, cos_meas: float, psi_pred: float
) -> float:  # pragma: no cover - compiled
    """`foot_shift` with sin, cos of the measured angle given (`psi_sin_cos`; the same operations)."""
    mx = 0.5 * float(z_end[k, 0, 0] + z_end[k, 1, 0])
    my = 0.5 * float(z_end[k, 0, 1] + z_end[k, 1, 1])
    s_meas = -mx * sin_meas + my * cos_meas
    s_pred = -mx * math.sin(psi_pred) + my * math.cos(psi_pred)
    return s_pred - s_meas


@jit
def mahalanobis_line(
    nr: float, npsi: float, h0: float, h1: float, h2: float, rr: float, rp: float, pp: float, p: FloatArray
) -> tuple[float, float]:  # pragma: no cover - compiled
    """``νᵀ S⁻¹ ν`` and det S with S = H P Hᵀ + R (H = [[h0, h1, h2], [0, 0, −1]]); inf if S is not PD."""
    hp0 = h0 * p[0, 0] + h1 * p[1, 0] + h2 * p[2, 0]
    hp1 = h0 * p[0, 1] + h1 * p[1, 1] + h2 * p[2, 1]
    hp2 = h0 * p[0, 2] + h1 * p[1, 2] + h2 * p[2, 2]
    s00 = hp0 * h0 + hp1 * h1 + hp2 * h2 + rr
    s01 = -hp2 + rp
    s11 = p[2, 2] + pp
    det = s00 * s11 - s01 * s01
    if not (det > 0.0 and s00 > 0.0):
        return math.inf, 0.0
    return (s11 * nr * nr - 2.0 * s01 * nr * npsi + s00 * npsi * npsi) / det, det


@jit
def overlap_world(
    mapd: FloatArray, j: int, k: int, xs: float, ys: float, ths: float, z_end: FloatArray, tol: float
) -> float:  # pragma: no cover - compiled
    """Fraction of line k's segment (sensor frame, placed at the sensor pose) whose projection on
    map segment j, lengthened by ``tol`` at both ends, falls inside it (the EKF's overlapping rate)."""
    return overlap_rotated(mapd, j, k, xs, ys, math.cos(ths), math.sin(ths), z_end, tol)


@jit
def overlap_rotated(
    mapd: FloatArray, j: int, k: int, xs: float, ys: float, cs: float, ss: float, z_end: FloatArray,
    tol: float,
) -> float:  # pragma: no cover - compiled
    """`overlap_world` with the sensor heading given by ``cs = cos θs``, ``ss = sin θs`` (a search
    that tests many segments at one pose computes them once; the same operations, bit for bit)."""
    w0x = xs + cs * z_end[k, 0, 0] - ss * z_end[k, 0, 1]
    w0y = ys + ss * z_end[k, 0, 0] + cs * z_end[k, 0, 1]
    w1x = xs + cs * z_end[k, 1, 0] - ss * z_end[k, 1, 1]
    w1y = ys + ss * z_end[k, 1, 0] + cs * z_end[k, 1, 1]
    le = math.hypot(w1x - w0x, w1y - w0y)
    if not le > 0.0:
        return 0.0
    ux = mapd[j, UX]
    uy = mapd[j, UY]
    t0 = (w0x - mapd[j, AX]) * ux + (w0y - mapd[j, AY]) * uy
    t1 = (w1x - mapd[j, AX]) * ux + (w1y - mapd[j, AY]) * uy
    lo = max(min(t0, t1), -tol)
    hi = min(max(t0, t1), mapd[j, LEN] + tol)
    return float(max(hi - lo, 0.0) / le)


@jit
def overlap_below(
    mapd: FloatArray, j: int, k: int, xs: float, ys: float, cs: float, ss: float, z_end: FloatArray,
    tol: float, ov_min: float, len_k: float,
) -> bool:  # pragma: no cover - compiled
    """``overlap_rotated(...) < ov_min``, the same answer without the segment's length (a ``hypot``)
    when the answer is clear: ``len_k`` is line k's length in its own frame, which the rotated
    length matches to ~1e-9 m for the poses and end points of a map (|xs|, |ys| < 1e6 m, end points
    within 1e4 m); the length is computed as `overlap_rotated` does whenever the covered span lies
    within a relative 1e-4 of ``ov_min · len_k``, or those bounds do not hold."""
    w0x = xs + cs * z_end[k, 0, 0] - ss * z_end[k, 0, 1]
    w0y = ys + ss * z_end[k, 0, 0] + cs * z_end[k, 0, 1]
    w1x = xs + cs * z_end[k, 1, 0] - ss * z_end[k, 1, 1]
    w1y = ys + ss * z_end[k, 1, 0] + cs * z_end[k, 1, 1]
    ux = mapd[j, UX]
    uy = mapd[j, UY]
    t0 = (w0x - mapd[j, AX]) * ux + (w0y - mapd[j, AY]) * uy
    t1 = (w1x - mapd[j, AX]) * ux + (w1y - mapd[j, AY]) * uy
    lo = max(min(t0, t1), -tol)
    hi = min(max(t0, t1), mapd[j, LEN] + tol)
    span = hi - lo
    if span <= 0.0:  # overlap_rotated returns 0.0, whatever the length
        return ov_min > 0.0
    sane = len_k >= 1e-2 and abs(xs) < 1e6 and abs(ys) < 1e6
    if sane:
        for u in range(2):
            for v in range(2):
                if not abs(z_end[k, u, v]) < 1e4:
                    sane = False
    if sane:
        if span < ov_min * len_k * (1.0 - 1e-4):
            return True
        if span > ov_min * len_k * (1.0 + 1e-4):
            return False
    le = math.hypot(w1x - w0x, w1y - w0y)
    if not le > 0.0:
        return ov_min > 0.0
    return float(max(span, 0.0) / le) < ov_min


@jit
def overlap_surely_below(
    mapd: FloatArray, j: int, k: int, xs: float, ys: float, ca: float, sa: float, turn: float,
    z_end: FloatArray, tol: float, ov_min: float, len_k: float, emax: float,
) -> bool:  # pragma: no cover - compiled
    """True only where ``overlap_below`` at the sensor pose (xs, ys, θs) surely answers True, tested
    without cos θs, sin θs: ``ca``, ``sa`` are cos, sin of an angle within ``turn`` [rad] of θs
    (rounding aside). A rotation by θs and one by that angle differ by at most ``turn`` in norm, so
    each end point lies within ``turn · |end point|`` (plus a rounding allowance) of where the
    approximate rotation puts it, and the covered span is at most the span with the ends moved out
    by that much. ``emax``: the larger distance of line k's end points from the sensor
    (`end_reach`). False means: test exactly."""
    if not (emax < 1e4 and abs(xs) < 1e6 and abs(ys) < 1e6 and len_k >= 1e-2):
        return False
    slack = abs(mapd[j, AX]) + abs(mapd[j, AY]) + abs(xs) + abs(ys) + emax + 1.0
    err = (abs(turn) + 1e-12) * emax + 1e-9 * slack
    w0x = xs + ca * z_end[k, 0, 0] - sa * z_end[k, 0, 1]
    w0y = ys + sa * z_end[k, 0, 0] + ca * z_end[k, 0, 1]
    w1x = xs + ca * z_end[k, 1, 0] - sa * z_end[k, 1, 1]
    w1y = ys + sa * z_end[k, 1, 0] + ca * z_end[k, 1, 1]
    ux = mapd[j, UX]
    uy = mapd[j, UY]
    t0 = (w0x - mapd[j, AX]) * ux + (w0y - mapd[j, AY]) * uy
    t1 = (w1x - mapd[j, AX]) * ux + (w1y - mapd[j, AY]) * uy
    lo = max(min(t0, t1) - err, -tol)
    hi = min(max(t0, t1) + err, mapd[j, LEN] + tol)
    span = hi - lo
    if span <= 0.0:
        return ov_min > 0.0
    return bool(span < ov_min * len_k * (1.0 - 1e-4))


@jit
def end_reach(z_end: FloatArray, k: int) -> float:  # pragma: no cover - compiled
    """The larger distance of line k's two end points (sensor frame) from the sensor."""
    return max(math.hypot(z_end[k, 0, 0], z_end[k, 0, 1]), math.hypot(z_end[k, 1, 0], z_end[k, 1, 1]))


@jit
def normal_equations(
    mapd: FloatArray, mount: FloatArray, pose: FloatArray, match: np.ndarray,
    z_r: FloatArray, z_psi: FloatArray, z_cov: FloatArray, z_end: FloatArray, z_sc: FloatArray,
    ekf_params: FloatArray,
    a: FloatArray, g: FloatArray,
) -> float:  # pragma: no cover - compiled
    """Fill ``a = Σ HᵀR⁻¹H`` (3, 3) and ``g = Σ HᵀR⁻¹ν`` (3,) over the matched lines (``match[k] ≥ 0``)
    at robot ``pose``; return the cost ``Σ νᵀR⁻¹ν`` (inf if some R is not PD)."""
    xs, ys, ths, dxs, dys = sensor_of(pose, mount)
    for u in range(3):
        g[u] = 0.0
        for v in range(3):
            a[u, v] = 0.0
    cost = 0.0
    hrow = np.zeros(3)
    for k in range(match.shape[0]):
        j = match[k]
        if j < 0:
            continue
        nr, npsi, h0, h1, h2, rr, rp, pp = line_terms(mapd, j, k, xs, ys, ths, dxs, dys,
                                                      z_r, z_psi, z_cov, z_end, z_sc, ekf_params)  # fmt: skip
        det = rr * pp - rp * rp
        if not det > 0.0:
            return math.inf
        i00 = pp / det
        i01 = -rp / det
        i11 = rr / det
        cost += i00 * nr * nr + 2.0 * i01 * nr * npsi + i11 * npsi * npsi
        # rows of R⁻¹ν and of R⁻¹H: H = [hrow; (0, 0, −1)]
        wn0 = i00 * nr + i01 * npsi
        wn1 = i01 * nr + i11 * npsi
        hrow[0] = h0
        hrow[1] = h1
        hrow[2] = h2
        for u in range(3):
            g[u] += hrow[u] * wn0
        g[2] -= wn1
        for u in range(3):
            for v in range(3):
                a[u, v] += hrow[u] * i00 * hrow[v]
            a[u, 2] -= hrow[u] * i01
            a[2, u] -= i01 * hrow[u]
        a[2, 2] += i11
    return cost


@jit
def invert3(a: FloatArray, out: FloatArray) -> bool:  # pragma: no cover - compiled
    """Inverse of a symmetric 3×3 matrix by cofactors; False when not positive definite."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    if not (det > 0.0 and a[0, 0] > 0.0 and a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0] > 0.0):
        return False
    out[0, 0] = c00 / det
    out[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) / det
    out[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) / det
    out[1, 0] = c01 / det
    out[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) / det
    out[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) / det
    out[2, 0] = c02 / det
    out[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) / det
    out[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) / det
    for u in range(3):
        for v in range(u + 1, 3):
            m = 0.5 * (out[u, v] + out[v, u])
            out[u, v] = m
            out[v, u] = m
    return True


@jit
def refine_pose(
    mapd: FloatArray, mount: FloatArray, pose: FloatArray, match: np.ndarray,
    z_r: FloatArray, z_psi: FloatArray, z_cov: FloatArray, z_end: FloatArray, z_sc: FloatArray,
    ekf_params: FloatArray,
    iterations: int, cov_out: FloatArray,
) -> tuple[float, bool]:  # pragma: no cover - compiled
    """Gauss–Newton on the weighted least squares ``Σ νᵀR⁻¹ν`` over the matched lines, in place on
    ``pose`` (3,); ``cov_out`` (3, 3) gets ``(Σ HᵀR⁻¹H)⁻¹`` at the result. Returns ``(cost, ok)``
    (ok False when the lines do not determine the pose)."""
    a = np.empty((3, 3))
    g = np.empty(3)
    cost = math.inf
    for _ in range(iterations):
        cost = normal_equations(mapd, mount, pose, match, z_r, z_psi, z_cov, z_end, z_sc, ekf_params, a, g)
        if not (math.isfinite(cost) and invert3(a, cov_out)):
            return cost, False
        step0 = cov_out[0, 0] * g[0] + cov_out[0, 1] * g[1] + cov_out[0, 2] * g[2]
        step1 = cov_out[1, 0] * g[0] + cov_out[1, 1] * g[1] + cov_out[1, 2] * g[2]
        step2 = cov_out[2, 0] * g[0] + cov_out[2, 1] * g[1] + cov_out[2, 2] * g[2]
        pose[0] += step0
        pose[1] += step1
        pose[2] = wrap_any(pose[2] + step2)
        if abs(step0) + abs(step1) < 1e-7 and abs(step2) < 1e-8:
            break
    cost = normal_equations(mapd, mount, pose, match, z_r, z_psi, z_cov, z_end, z_sc, ekf_params, a, g)
    if not (math.isfinite(cost) and invert3(a, cov_out)):
        return cost, False
    return cost, True


@jit
def oriented_r(mapd: FloatArray, j: int, side: int) -> float:  # pragma: no cover - compiled
    """The map line's r along its oriented normal φ = ψ + σπ: ``r`` for σ = 0, ``−r`` for σ = 1."""
    return float(mapd[j, R]) if side == 0 else -float(mapd[j, R])


@jit
def oriented_phi(mapd: FloatArray, j: int, side: int) -> float:  # pragma: no cover - compiled
    """The oriented normal angle φ = ψ + σπ of map line j, wrapped."""
    return wrap_any(mapd[j, PSI] + (math.pi if side else 0.0))
