"""Compiled kernel of the line-map EKF correction (Teslić et al. 2010 eqs. (4)–(8)).

Private module; the typed front end is `loc2d.estimation.line_ekf` (`correct`), the readable
numpy specification `loc2d.estimation.line_matching.correct_reference`.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from loc2d._kernels.angles import wrap_any
from loc2d._kernels.core import jit
from loc2d._typing import BoolArray, FloatArray
from loc2d.estimation._ekf_kernel import joseph_into


class CorrectStatus(IntEnum):
    """What `correct_kernel` returns besides the update."""

    OK = 0
    NON_FINITE = 1  # the belief is not finite
    NOT_PD = 2  # the stacked innovation covariance S is not positive definite


STATUS_OK = int(CorrectStatus.OK)
STATUS_NON_FINITE = int(CorrectStatus.NON_FINITE)
STATUS_NOT_PD = int(CorrectStatus.NOT_PD)

#: Layout of the packed parameters of `correct_kernel`.
P_OVERLAP_MIN, P_GATE_D2, P_COV_SCALE, P_AT_PREDICTION, P_VAR_MAP_R, P_VAR_MAP_PSI = range(6)
N_PARAMS = 6

#: Columns of the map table (precomputed once per model, world frame): start point, unit
#: direction, length, cos ψ, sin ψ, r, ψ.
AX, AY, UX, UY, LEN, COS, SIN, R, PSI = range(9)


@jit
def line_model(
    mapd: FloatArray, j: int, xs: float, ys: float, ths: float, dxs_dth: float, dys_dth: float
) -> tuple[float, float, float, float, float]:  # pragma: no cover - compiled
    """Map line j in the sensor frame (eq. 4) and row 0 of H (eq. 6); row 1 is (0, 0, −1)."""
    cp = mapd[j, COS]
    sp = mapd[j, SIN]
    cc = mapd[j, R] - xs * cp - ys * sp
    sgn = -1.0 if cc < 0.0 else 1.0
    ph = mapd[j, PSI] - ths + (math.pi if cc < 0.0 else 0.0)
    ph = wrap_any(ph)
    return abs(cc), ph, -sgn * cp, -sgn * sp, -sgn * (cp * dxs_dth + sp * dys_dth)


@jit
def foot_shift(z_end: FloatArray, k: int, psi_meas: float, psi_pred: float) -> float:  # pragma: no cover
    """``s_pred − s_meas``: along-line coordinate of line k's mid point (between its end points)
    from the foot of the predicted line minus that from the foot of the measured one (ψ in the
    predicted line's orientation). See `move_cov_to_prediction`."""
    mx = 0.5 * float(z_end[k, 0, 0] + z_end[k, 1, 0])
    my = 0.5 * float(z_end[k, 0, 1] + z_end[k, 1, 1])
    s_meas = -mx * math.sin(psi_meas) + my * math.cos(psi_meas)
    s_pred = -mx * math.sin(psi_pred) + my * math.cos(psi_pred)
    return s_pred - s_meas


@jit
def correct_kernel(
    x: FloatArray,
    p: FloatArray,
    mount: FloatArray,
    mapd: FloatArray,
    z_r: FloatArray,
    z_psi: FloatArray,
    z_cov: FloatArray,
    z_ok: BoolArray,
    z_end: FloatArray,
    params: FloatArray,
    out: FloatArray,
) -> tuple[float, int, int]:  # pragma: no cover - compiled
    """Transform, match, gate and update (Teslić eqs. (4)–(8); see `loc2d.estimation.line_ekf`).

    ``params`` packed as `P_OVERLAP_MIN` … `P_VAR_MAP_PSI`. ``out`` (12 + 5K): x⁺ (3), P⁺ (9),
    matches (K), ν (2K), d² (K), overlap (K). Returns ``(nis, n_matched, status)`` with status a
    `CorrectStatus`. One function on purpose (~190 lines): the matching loop and the stacked
    update share the per-line covariance terms, and a split would pass them through arrays.
    """
    overlap_min = params[P_OVERLAP_MIN]
    gate_d2 = params[P_GATE_D2]
    cov_scale = params[P_COV_SCALE]
    at_prediction = params[P_AT_PREDICTION] > 0.0
    var_map_r = params[P_VAR_MAP_R]
    var_map_psi = params[P_VAR_MAP_PSI]
    for i in range(3):
        if not math.isfinite(x[i]):
            return 0.0, 0, STATUS_NON_FINITE
        for j in range(3):
            if not math.isfinite(p[i, j]):
                return 0.0, 0, STATUS_NON_FINITE
    m_map = mapd.shape[0]
    k_lines = z_r.shape[0]
    o_m = 12
    o_nu = o_m + k_lines
    o_d2 = o_nu + 2 * k_lines
    o_ov = o_d2 + k_lines
    c0 = math.cos(x[2])
    s0 = math.sin(x[2])
    xs = x[0] + c0 * mount[0] - s0 * mount[1]
    ys = x[1] + s0 * mount[0] + c0 * mount[1]
    ths = x[2] + mount[2]
    dxs_dth = -s0 * mount[0] - c0 * mount[1]
    dys_dth = c0 * mount[0] - s0 * mount[1]
    cs = math.cos(ths)
    ss = math.sin(ths)
    flip = np.zeros(k_lines, dtype=np.bool_)
    match = np.full(k_lines, -1, dtype=np.int64)
    n_match = 0
    for k in range(k_lines):
        out[o_nu + 2 * k] = 0.0
        out[o_nu + 2 * k + 1] = 0.0
        out[o_d2 + k] = np.inf
        out[o_ov + k] = 0.0
        if not z_ok[k]:
            continue
        # the extracted end points in the world at the predicted pose (overlap is rigid-invariant)
        w0x = xs + cs * z_end[k, 0, 0] - ss * z_end[k, 0, 1]
        w0y = ys + ss * z_end[k, 0, 0] + cs * z_end[k, 0, 1]
        w1x = xs + cs * z_end[k, 1, 0] - ss * z_end[k, 1, 1]
        w1y = ys + ss * z_end[k, 1, 0] + cs * z_end[k, 1, 1]
        le = math.hypot(w1x - w0x, w1y - w0y)
        if not le > 0.0:
            continue
        rr = cov_scale * (z_cov[k, 0, 0] + var_map_r)
        rp = cov_scale * 0.5 * (z_cov[k, 0, 1] + z_cov[k, 1, 0])
        pp = cov_scale * (z_cov[k, 1, 1] + var_map_psi)
        best = np.inf
        best_ov = 0.0
        for j in range(m_map):
            ux = mapd[j, UX]
            uy = mapd[j, UY]
            t0 = (w0x - mapd[j, AX]) * ux + (w0y - mapd[j, AY]) * uy
            t1 = (w1x - mapd[j, AX]) * ux + (w1y - mapd[j, AY]) * uy
            lo = max(min(t0, t1), 0.0)
            hi = min(max(t0, t1), mapd[j, LEN])
            ov = max(hi - lo, 0.0) / le
            if ov > best_ov:
                best_ov = ov
            if ov < overlap_min:
                continue
            r_hat, psi_hat, h0, h1, h2 = line_model(mapd, j, xs, ys, ths, dxs_dth, dys_dth)
            nr = z_r[k] - r_hat
            npsi = wrap_any(z_psi[k] - psi_hat)
            fl = False
            if abs(npsi) > 0.5 * math.pi:  # the same line with the opposite normal: (−r, ψ + π)
                fl = True
                nr = -z_r[k] - r_hat
                npsi = wrap_any(npsi + math.pi)
            rps = -rp if fl else rp
            rrs = rr
            if at_prediction:
                dl = foot_shift(z_end, k, z_psi[k] + (math.pi if fl else 0.0), psi_hat)
                rrs = rr + 2.0 * dl * rps + dl * dl * pp
                rps = rps + dl * pp
            # S = H P Hᵀ + R, H = [h0 h1 h2; 0 0 −1]
            hp0 = h0 * p[0, 0] + h1 * p[1, 0] + h2 * p[2, 0]
            hp1 = h0 * p[0, 1] + h1 * p[1, 1] + h2 * p[2, 1]
            hp2 = h0 * p[0, 2] + h1 * p[1, 2] + h2 * p[2, 2]
            s00 = hp0 * h0 + hp1 * h1 + hp2 * h2 + rrs
            s01 = -hp2 + rps
            s11 = p[2, 2] + pp
            det = s00 * s11 - s01 * s01
            if not det > 0.0:
                continue
            d2 = (s11 * nr * nr - 2.0 * s01 * nr * npsi + s00 * npsi * npsi) / det
            if d2 < best:
                best = d2
                if d2 <= gate_d2:
                    match[k] = j
                    out[o_nu + 2 * k] = nr
                    out[o_nu + 2 * k + 1] = npsi
                    flip[k] = fl
        out[o_d2 + k] = best
        out[o_ov + k] = best_ov
        if match[k] >= 0:
            n_match += 1
    for k in range(k_lines):
        out[o_m + k] = match[k]
        if match[k] < 0:
            out[o_nu + 2 * k] = 0.0
            out[o_nu + 2 * k + 1] = 0.0
    for i in range(3):
        out[i] = x[i]
        for j in range(3):
            out[3 + 3 * i + j] = p[i, j]
    if n_match == 0:
        return 0.0, 0, STATUS_OK
    m = 2 * n_match
    nu = np.empty(m)
    hh = np.zeros((m, 3))
    rm = np.zeros((m, m))
    i = 0
    for k in range(k_lines):
        j = match[k]
        if j < 0:
            continue
        _r, psi_hat, h0, h1, h2 = line_model(mapd, j, xs, ys, ths, dxs_dth, dys_dth)
        nu[2 * i] = out[o_nu + 2 * k]
        nu[2 * i + 1] = out[o_nu + 2 * k + 1]
        hh[2 * i, 0] = h0
        hh[2 * i, 1] = h1
        hh[2 * i, 2] = h2
        hh[2 * i + 1, 2] = -1.0
        rp = cov_scale * 0.5 * (z_cov[k, 0, 1] + z_cov[k, 1, 0])
        if flip[k]:
            rp = -rp
        rr = cov_scale * (z_cov[k, 0, 0] + var_map_r)
        pp = cov_scale * (z_cov[k, 1, 1] + var_map_psi)
        if at_prediction:
            dl = foot_shift(z_end, k, z_psi[k] + (math.pi if flip[k] else 0.0), psi_hat)
            rr = rr + 2.0 * dl * rp + dl * dl * pp
            rp = rp + dl * pp
        rm[2 * i, 2 * i] = rr
        rm[2 * i, 2 * i + 1] = rp
        rm[2 * i + 1, 2 * i] = rp
        rm[2 * i + 1, 2 * i + 1] = pp
        i += 1
    x_new = np.empty(3)
    p_new = np.empty((3, 3))
    s_work = np.empty((m, m))
    g_work = np.empty((3, m))
    d2, ok = joseph_into(x, p, nu, hh, rm, x_new, p_new, s_work, g_work)
    if not ok:
        return 0.0, n_match, STATUS_NOT_PD
    x_new[2] = wrap_any(x_new[2])
    for i in range(3):
        out[i] = x_new[i]
        for j in range(3):
            out[3 + 3 * i + j] = p_new[i, j]
    return d2, n_match, STATUS_OK
