"""Compiled search of the motion-aware initialisation: bearings taken from known offset poses.

Every bearing i of a sweep is taken at its own instant; dead reckoning gives the sensor's pose at
that instant relative to the reference instant, ``d_i`` (position, reference frame) and the heading
change, already added to the bearing: β_i = α_i + Δψ_i is the bearing's direction in the reference
frame. With the reference posture z = (p, ψ), u = cos ψ, v = sin ψ and t = −R(−ψ) p, landmark L
seen by bearing i satisfies (the landmark in the reference robot frame, w = R(−ψ) L + t, lies on
the ray from d_i along e_i = (cos β_i, sin β_i))

    (w − d_i) × e_i = 0   ⇔   g_i(L) · (u, v) + (e_iy, −e_ix) · t = d_i × e_i,              (offset ray)
    g_i(L) = (L_x e_iy − L_y e_ix,  L_y e_iy + L_x e_ix),

linear in (u, v, t). Three pairings leave a line of solutions; u² + v² = 1 picks (at most) two
points of it, and the one with every landmark in front of its ray is the posture (`solve3`): the
three-bearing closed form with offsets, exact for any d_i (d_i = 0 gives the single-viewpoint
form). The search (`search_anchor`) is the Hough vote of the indexed initialisation with this solve:
anchor bearings a, b paired with a landmark j and a neighbour l; each voter bearing paired with a
neighbour m of j gives a posture; voters agreeing on the heading make a candidate, which is fitted
by Gauss-Newton on the offset rays (`fit`), checked against its bounds, and then every bearing is
associated through the landmark cell grid (`associate`) and the fit repeated. The bounds are the
goniometer's δα, the landmark's bound and each offset's own dead-reckoning error (position and
heading), so the gates follow the odometry's error over the sweep, not the motion.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit, wrap
from loc2d._typing import FloatArray, IntArray
from loc2d.estimation._landmark_index_kernel import BIN_CAP, pseudo_angle
from loc2d.estimation._moving_fit_kernel import (
    K_ABORTED,
    K_CANDIDATES,
    K_NODES,
    Q_MARGIN,
    Q_MAX_NODES,
    Q_MIN_PAIRINGS,
    Q_MIN_VOTES,
    Q_PRIOR_R,
    Q_PRIOR_X,
    Q_PRIOR_Y,
    Q_RANGE,
    Q_TOL,
    associate,
    fit_within,
    record,
)


@jit
def anchor_family(
    exa: float, eya: float, ca: float, exb: float, eyb: float, cb: float, jx: float, jy: float, lx: float,
    ly: float,
) -> tuple[float, float, float, float, float, float, bool]:  # pragma: no cover - jitted
    """The postures in which anchor ray a (direction e_a, ``ca`` = d_a × e_a) sees landmark j and ray
    b sees l: t = t0 + T (u, v) (offset-ray equations of a and b solved for t). Returns
    (t0x, t0y, T00, T01, T10, T11, ok); not ok when the two rays are parallel."""
    det = -eya * exb + exa * eyb
    if abs(det) < 1e-9:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False
    i00 = -exb / det
    i01 = exa / det
    i10 = -eyb / det
    i11 = eya / det
    gax = jx * eya - jy * exa
    gay = jy * eya + jx * exa
    gbx = lx * eyb - ly * exb
    gby = ly * eyb + lx * exb
    return (i00 * ca + i01 * cb, i10 * ca + i11 * cb, -(i00 * gax + i01 * gbx), -(i00 * gay + i01 * gby),
            -(i10 * gax + i11 * gbx), -(i10 * gay + i11 * gby), True)  # fmt: skip


@jit
def solve3(
    t0x: float, t0y: float, t00: float, t01: float, t10: float, t11: float, gx: float, gy: float,
    fx: float, fy: float, c: float, sign: float,
) -> tuple[float, float, float, float, bool]:  # pragma: no cover - jitted
    """(u, v, t) of the anchor pair's affine family t = t0 + T (u, v) met by one more offset ray
    (g · (u, v) + f · t = c), on the root of u² + v² = 1 given by ``sign``."""
    qx = gx + t00 * fx + t10 * fy
    qy = gy + t01 * fx + t11 * fy
    h = c - (fx * t0x + fy * t0y)
    qq = qx * qx + qy * qy
    if qq < 1e-18 or h * h > qq:
        return 0.0, 0.0, 0.0, 0.0, False
    s = sign * math.sqrt(qq - h * h)
    u = (h * qx - s * qy) / qq
    v = (h * qy + s * qx) / qq
    return u, v, t0x + t00 * u + t01 * v, t0y + t10 * u + t11 * v, True


@jit
def search_anchor(
    lm: FloatArray, radii: FloatArray, nb_ptr: IntArray, nb_idx: IntArray, nb_dist: FloatArray,
    cell_ptr: IntArray, cell_idx: IntArray, grid: FloatArray, al: FloatArray, off: FloatArray,
    off_err: FloatArray, head_err: FloatArray, sweep: IntArray, a: int, b: int, voters: IntArray,
    params: FloatArray, out_pose: FloatArray, out_k: IntArray, out_assoc: IntArray, counters: IntArray,
) -> None:  # pragma: no cover - jitted
    """Every posture in which bearing ``a`` sees a landmark j, ``b`` a neighbour l of j, and at
    least v voters neighbours of j, found by the offset-ray vote, fitted, associated and recorded.

    One compiled loop over j, l and the voters' neighbours m of j (`solve3` per triple, a heading
    histogram per pair (j, l)), then per voted candidate `fit_within`, `associate`, `fit_within`,
    `associate`, `fit_within` and `record`. Longer than ~80 lines because the nested loops share
    their scratch arrays and counters and run without any Python call per node.
    """
    m_lm = lm.shape[0]
    n = al.shape[0]
    h = voters.shape[0]
    big_r = params[Q_RANGE]
    mg = params[Q_MARGIN]
    reach = big_r + mg
    tol = params[Q_TOL]
    v_min = int(params[Q_MIN_VOTES])
    k_min = int(params[Q_MIN_PAIRINGS])
    max_nodes = params[Q_MAX_NODES]
    ex = np.cos(al)
    ey = np.sin(al)
    cc = off[:, 0] * ey - off[:, 1] * ex  # d_i × e_i
    de = off[:, 0] * ex + off[:, 1] * ey  # d_i · e_i
    gam_ab = wrap(al[b] - al[a])
    d_ab = max(big_r, 2.0 * big_r * abs(math.sin(0.5 * gam_ab))) + 2.0 * mg
    dmax_v = np.empty(h)
    for v in range(h):
        g = wrap(al[voters[v]] - al[a])
        dmax_v[v] = max(big_r, 2.0 * big_r * abs(math.sin(0.5 * g))) + 2.0 * mg
    max_deg = 1
    for j in range(m_lm):
        max_deg = max(max_deg, nb_ptr[j + 1] - nb_ptr[j])
    n_bins = math.ceil(4.0 / tol)
    stamp = np.full(n_bins, -1, dtype=np.int64)
    bcount = np.zeros(n_bins, dtype=np.int64)
    bitem = np.empty((n_bins, BIN_CAP), dtype=np.int64)
    cap = h * max_deg + 1
    it_v = np.empty(cap, dtype=np.int64)
    it_m = np.empty(cap, dtype=np.int64)
    it_key = np.empty(cap)
    it_pose = np.empty((cap, 3))
    touched = np.empty(cap, dtype=np.int64)
    best_d = np.empty(h)
    best_m = np.empty(h, dtype=np.int64)
    assoc = np.empty(n, dtype=np.int64)
    ratio = np.empty(n)
    pose = np.empty(3)
    cov = np.empty((3, 3))
    e = np.empty(n)
    pr = params[Q_PRIOR_R] + mg
    nodes = counters[K_NODES]
    pair_id = 0
    for j in range(m_lm):
        jx = lm[j, 0]
        jy = lm[j, 1]
        if math.hypot(jx - params[Q_PRIOR_X], jy - params[Q_PRIOR_Y]) > pr + reach:
            continue
        p0 = nb_ptr[j]
        deg = nb_ptr[j + 1] - p0
        for ql in range(deg):
            if nb_dist[p0 + ql] > d_ab:
                break
            if nodes >= max_nodes:
                counters[K_NODES] = nodes
                counters[K_ABORTED] = 1
                return
            l_ = nb_idx[p0 + ql]
            t0x, t0y, t00, t01, t10, t11, ok = anchor_family(ex[a], ey[a], cc[a], ex[b], ey[b], cc[b], jx, jy,
                                                             lm[l_, 0], lm[l_, 1])  # fmt: skip
            if not ok:
                return
            pair_id += 1
            n_items = 0
            n_touch = 0
            for v in range(h):
                iv = voters[v]
                for q in range(deg):
                    if nb_dist[p0 + q] > dmax_v[v]:
                        break
                    if q == ql:
                        continue
                    nodes += 1
                    m = nb_idx[p0 + q]
                    mx = lm[m, 0]
                    my = lm[m, 1]
                    gx = mx * ey[iv] - my * ex[iv]
                    gy = my * ey[iv] + mx * ex[iv]
                    for sign in (1.0, -1.0):
                        u, vv, t1, t2, ok = solve3(t0x, t0y, t00, t01, t10, t11, gx, gy, ey[iv], -ex[iv],
                                                   cc[iv], sign)  # fmt: skip
                        if not ok:
                            continue
                        # each landmark ahead on its ray, within range
                        wx = u * jx + vv * jy + t1
                        wy = -vv * jx + u * jy + t2
                        rho = wx * ex[a] + wy * ey[a] - de[a]
                        if rho <= 0.0 or rho > reach:
                            continue
                        wx = u * lm[l_, 0] + vv * lm[l_, 1] + t1
                        wy = -vv * lm[l_, 0] + u * lm[l_, 1] + t2
                        rho = wx * ex[b] + wy * ey[b] - de[b]
                        if rho <= 0.0 or rho > reach:
                            continue
                        wx = u * mx + vv * my + t1
                        wy = -vv * mx + u * my + t2
                        rho = wx * ex[iv] + wy * ey[iv] - de[iv]
                        if rho <= 0.0 or rho > reach:
                            continue
                        px = -(u * t1 - vv * t2)
                        py = -(vv * t1 + u * t2)
                        if math.hypot(px - params[Q_PRIOR_X], py - params[Q_PRIOR_Y]) > pr:
                            continue
                        key = pseudo_angle(u, vv)
                        bn = min(int(key / tol), n_bins - 1)
                        if stamp[bn] != pair_id:
                            stamp[bn] = pair_id
                            bcount[bn] = 0
                            touched[n_touch] = bn
                            n_touch += 1
                        if bcount[bn] < BIN_CAP and n_items < cap:
                            bitem[bn, bcount[bn]] = n_items
                            bcount[bn] += 1
                            it_v[n_items] = v
                            it_m[n_items] = m
                            it_key[n_items] = key
                            it_pose[n_items, 0] = px
                            it_pose[n_items, 1] = py
                            it_pose[n_items, 2] = math.atan2(vv, u)
                            n_items += 1
                        break
            for tt in range(n_touch):
                b0 = touched[tt]
                b1 = b0 + 1 if b0 + 1 < n_bins else 0
                mask = 0
                nvote = 0
                first = -1
                for bb in (b0, b1):
                    if stamp[bb] != pair_id:
                        continue
                    for q in range(bcount[bb]):
                        itx = bitem[bb, q]
                        if first < 0:
                            first = itx
                        bit = 1 << it_v[itx]
                        if not mask & bit:
                            mask |= bit
                            nvote += 1
                if nvote < v_min:
                    continue
                # per voter the item nearest to the window's first item (bins are narrow)
                for v in range(h):
                    best_d[v] = np.inf
                    best_m[v] = -1
                for bb in (b0, b1):
                    if stamp[bb] != pair_id:
                        continue
                    for q in range(bcount[bb]):
                        itx = bitem[bb, q]
                        dv = abs(it_key[itx] - it_key[first])
                        if dv < best_d[it_v[itx]]:
                            best_d[it_v[itx]] = dv
                            best_m[it_v[itx]] = it_m[itx]
                counters[K_CANDIDATES] += 1
                for i in range(n):
                    assoc[i] = -1
                assoc[a] = j
                assoc[b] = l_
                for v in range(h):
                    if best_m[v] >= 0:
                        assoc[voters[v]] = best_m[v]
                pose[0] = it_pose[first, 0]
                pose[1] = it_pose[first, 1]
                pose[2] = it_pose[first, 2]
                k = fit_within(lm, radii, al, off, off_err, head_err, assoc, params, pose, cov, e, 2 + v_min)
                for _ in range(2):
                    if k == 0:
                        break
                    associate(lm, radii, cell_ptr, cell_idx, grid, al, off, off_err, head_err, sweep, params,
                              pose, cov, k, assoc, ratio)  # fmt: skip
                    k = fit_within(lm, radii, al, off, off_err, head_err, assoc, params, pose, cov, e, k_min)
                if k >= k_min:
                    record(pose, k, assoc, params, out_pose, out_k, out_assoc, counters)
    counters[K_NODES] = nodes
