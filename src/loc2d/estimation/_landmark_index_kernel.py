"""Compiled search of the indexed initialisation: hypotheses on inscribed-angle arcs, then verification.

Geometry (Hanebeck & Schmidt §3, eq. (5)): a robot that sees landmark j at bearing α_a and landmark l
at bearing α_b lies on the circle through j and l on which the chord jl subtends the directed angle
γ = α_b − α_a (inscribed angle theorem). Its centre is

    o(j, l, γ) = (j + l)/2 + ½ cot γ · R₉₀ (l − j),                                         (arc centre)

with R₉₀ the rotation by +90°. A third pairing (bearing i, landmark m) gives a second circle through
j; the robot is the second intersection of the two, the reflection of j across the line through the
two centres — the three-bearing closed form in ~15 flops. Along the arc of (j, l) the heading
ψ = atan2(j − p) − α_a is a 1-D parameter (binned through a monotone pseudo-angle of j − p, which
saves the atan2), so the pairings of h "voter" bearings with the landmarks
near j are votes in a histogram over ψ; a bin pair where ≥ v voters agree is a hypothesis
(a Hough transform on the arc). Each is solved by weighted Gauss-Newton on its pairings
(`loc2d.estimation._bearings_kernel.weighted_solve`), checked against the bearing bounds, and then
every bearing is associated with the landmark (found through a uniform cell grid) whose predicted
bearing lies within its gate; hypotheses that explain ≥ ``min_pairings`` bearings are returned.

Candidates come from the per-map neighbour lists (landmark pairs closer than 2 × range, sorted by
distance): two landmarks seen at most R away under angle γ are at most max(R, 2R sin(|γ|/2)) apart.
Memory is O(M · neighbours) ≤ O(M²); the work is bounded by a node budget (one node = one arc
intersection). Front end: `loc2d.estimation._association_index`.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit, wrap
from loc2d._typing import FloatArray, IntArray
from loc2d.estimation._landmark_index_checks import (
    C_ABORTED,
    C_ANCHORS_DONE,
    C_CANDIDATES,
    C_ITEMS,
    C_NODES,
    C_PREFILTERED,
    C_STOPPED,
    C_VERIFIED,
    P_MARGIN,
    P_MAX_NODES,
    P_MIN_VOTES,
    P_PRIOR_R,
    P_PRIOR_X,
    P_PRIOR_Y,
    P_RANGE,
    P_STOP_K,
    P_STOP_UNSEEN,
    P_TOL,
    prefilter,
    quick_fit,
    record,
    verify,
)

#: Items per heading bin kept for the vote (more are counted but not stored).
BIN_CAP = 8


@jit
def pseudo_angle(dx: float, dy: float) -> float:  # pragma: no cover - jitted
    """A monotone stand-in for atan2(dy, dx) in [0, 4) (the "diamond angle"; slope 0.5–1 per rad)."""
    if dy >= 0.0:
        return dy / (dx + dy) if dx >= 0.0 else 1.0 - dx / (dy - dx)
    return 2.0 - dy / (-dx - dy) if dx < 0.0 else 3.0 + dx / (dx - dy)


@jit
def pseudo_diff(p: float, q: float) -> float:  # pragma: no cover - jitted
    """``p − q`` of two pseudo-angles, wrapped to [−2, 2)."""
    d = p - q
    return d - 4.0 * math.floor((d + 2.0) / 4.0)


@jit
def arc_centre(
    ax: float, ay: float, bx: float, by: float, cot_g: float
) -> tuple[float, float]:  # pragma: no cover - jitted
    """Centre of the circle on which chord a→b subtends the directed angle γ (cot γ given)."""
    return 0.5 * (ax + bx) - 0.5 * cot_g * (by - ay), 0.5 * (ay + by) + 0.5 * cot_g * (bx - ax)


@jit
def reflect(
    jx: float, jy: float, o1x: float, o1y: float, o2x: float, o2y: float
) -> tuple[float, float, bool]:  # pragma: no cover - jitted
    """Second intersection of two circles through j (centres o1, o2): j mirrored across o1o2."""
    ux = o2x - o1x
    uy = o2y - o1y
    uu = ux * ux + uy * uy
    if uu < 1e-18:
        return 0.0, 0.0, False
    t = ((jx - o1x) * ux + (jy - o1y) * uy) / uu
    return 2.0 * (o1x + t * ux) - jx, 2.0 * (o1y + t * uy) - jy, True


@jit
def search_anchor(
    lm: FloatArray, radii: FloatArray, nb_ptr: IntArray, nb_idx: IntArray, nb_dist: FloatArray,
    cell_ptr: IntArray, cell_idx: IntArray, grid: FloatArray, al: FloatArray, a: int, b: int,
    voters: IntArray, params: FloatArray, out_pose: FloatArray, out_k: IntArray, out_assoc: IntArray,
    counters: IntArray,
) -> None:  # pragma: no cover - jitted
    """All hypotheses in which bearing ``a`` sees landmark j and ``b`` sees l, with ≥ v voters agreeing.

    One compiled loop over j (anchor landmark), l (its neighbours within d_max(γ_ab)) and, for each
    voter bearing, the neighbours m of j: the arc intersection, its sign and range checks, and the
    vote in the heading histogram; then the voted candidates' verification (`verify`) and storage
    (`record`). Longer than ~80 lines because the nested loops share their scratch arrays and
    counters and run without any Python call per node.
    """
    m_lm = lm.shape[0]
    n = al.shape[0]
    h = voters.shape[0]
    big_r = params[P_RANGE]
    mg = params[P_MARGIN]
    reach = big_r + mg
    tol = params[P_TOL]
    v_min = int(params[P_MIN_VOTES])
    max_nodes = params[P_MAX_NODES]
    stop_k = int(params[P_STOP_K])
    stop_unseen = int(params[P_STOP_UNSEEN])
    gam_ab = wrap(al[b] - al[a])
    s_ab = math.sin(gam_ab)
    cot_ab = math.cos(gam_ab) / s_ab
    d_ab = max(big_r, 2.0 * big_r * abs(math.sin(0.5 * gam_ab))) + 2.0 * mg
    gam_v = np.empty(h)
    cot_v = np.empty(h)
    dmax_v = np.empty(h)
    for v in range(h):
        g = wrap(al[voters[v]] - al[a])
        gam_v[v] = g
        cot_v[v] = math.cos(g) / math.sin(g)
        dmax_v[v] = max(big_r, 2.0 * big_r * abs(math.sin(0.5 * g))) + 2.0 * mg
    max_deg = 0
    for j in range(m_lm):
        max_deg = max(max_deg, nb_ptr[j + 1] - nb_ptr[j])
    cx = np.empty((h, max_deg))
    cy = np.empty((h, max_deg))
    mx = np.empty(max_deg)
    deg_v = np.empty(h, dtype=np.int64)
    my = np.empty(max_deg)
    n_bins = math.ceil(4.0 / tol)
    stamp = np.full(n_bins, -1, dtype=np.int64)
    bcount = np.zeros(n_bins, dtype=np.int64)
    bitem = np.empty((n_bins, BIN_CAP), dtype=np.int64)
    it_v = np.empty(h * max_deg + 1, dtype=np.int64)
    it_m = np.empty(h * max_deg + 1, dtype=np.int64)
    it_psi = np.empty(h * max_deg + 1)
    it_px = np.empty(h * max_deg + 1)
    it_py = np.empty(h * max_deg + 1)
    sel_b = np.empty(h + 2, dtype=np.int64)
    sel_j = np.empty(h + 2, dtype=np.int64)
    touched = np.empty(h * max_deg + 1, dtype=np.int64)
    assoc = np.empty(n, dtype=np.int64)
    owner = np.full(m_lm, -1, dtype=np.int64)
    owner_dev = np.zeros(m_lm)
    work = np.empty((11, n))
    iwork = np.empty(n + m_lm, dtype=np.int64)
    pose = np.empty(3)
    best_psi = np.empty(h)
    best_m = np.empty(h, dtype=np.int64)
    pair_id = 0
    nodes = counters[C_NODES]
    n_cast = counters[C_ITEMS]
    px0 = params[P_PRIOR_X]
    py0 = params[P_PRIOR_Y]
    pr2 = (params[P_PRIOR_R] + mg) ** 2
    for j in range(m_lm):
        counters[C_ANCHORS_DONE] = j
        jx = lm[j, 0]
        jy = lm[j, 1]
        if math.hypot(jx - params[P_PRIOR_X], jy - params[P_PRIOR_Y]) > params[P_PRIOR_R] + reach:
            continue
        p0 = nb_ptr[j]
        deg = nb_ptr[j + 1] - p0
        for q in range(deg):
            m = nb_idx[p0 + q]
            mx[q] = lm[m, 0]
            my[q] = lm[m, 1]
        for v in range(h):  # the voters' arc centres through j, independent of l
            nv = 0
            while nv < deg and nb_dist[p0 + nv] <= dmax_v[v]:
                nv += 1
            deg_v[v] = nv
            for q in range(nv):
                cx[v, q], cy[v, q] = arc_centre(jx, jy, mx[q], my[q], cot_v[v])
        for ql in range(deg):
            if nb_dist[p0 + ql] > d_ab:
                break
            if nodes >= max_nodes:
                counters[C_NODES] = nodes
                counters[C_ITEMS] = n_cast
                counters[C_ABORTED] = 1
                return
            l_ = nb_idx[p0 + ql]
            lx = lm[l_, 0]
            ly = lm[l_, 1]
            ox, oy = arc_centre(jx, jy, lx, ly, cot_ab)
            pair_id += 1
            n_items = 0
            n_touch = 0
            for v in range(h):
                gv = gam_v[v]
                for q in range(deg_v[v]):
                    if q == ql:
                        continue
                    nodes += 1
                    px, py, ok = reflect(jx, jy, ox, oy, cx[v, q], cy[v, q])
                    if not ok:
                        continue
                    djx = jx - px
                    djy = jy - py
                    if djx * djx + djy * djy > reach * reach or djx * djx + djy * djy < 1e-12:
                        continue
                    dlx = lx - px
                    dly = ly - py
                    if dlx * dlx + dly * dly > reach * reach or (djx * dly - djy * dlx) * s_ab <= 0.0:
                        continue
                    dmx = mx[q] - px
                    dmy = my[q] - py
                    if dmx * dmx + dmy * dmy > reach * reach or (djx * dmy - djy * dmx) * gv <= 0.0:
                        continue
                    if (px - px0) ** 2 + (py - py0) ** 2 > pr2:
                        continue
                    psi = pseudo_angle(djx, djy)
                    bn = min(int(psi / tol), n_bins - 1)
                    if stamp[bn] != pair_id:
                        stamp[bn] = pair_id
                        bcount[bn] = 0
                        touched[n_touch] = bn
                        n_touch += 1
                    n_cast += 1
                    if bcount[bn] < BIN_CAP:
                        bitem[bn, bcount[bn]] = n_items
                        bcount[bn] += 1
                        it_v[n_items] = v
                        it_m[n_items] = nb_idx[p0 + q]
                        it_psi[n_items] = psi
                        it_px[n_items] = px
                        it_py[n_items] = py
                        n_items += 1
            for tt in range(n_touch):
                b0 = touched[tt]
                b1 = b0 + 1 if b0 + 1 < n_bins else 0
                mask = 0
                nvote = 0
                for bb in (b0, b1):
                    if stamp[bb] != pair_id:
                        continue
                    for q in range(bcount[bb]):
                        bit = 1 << it_v[bitem[bb, q]]
                        if not mask & bit:
                            mask |= bit
                            nvote += 1
                if nvote < v_min:
                    continue
                # the window's centre; per voter the item nearest to it
                mean = 0.0
                cnt = 0
                for bb in (b0, b1):
                    if stamp[bb] != pair_id:
                        continue
                    for q in range(bcount[bb]):
                        mean += pseudo_diff(it_psi[bitem[bb, q]], it_psi[bitem[b0, 0]])
                        cnt += 1
                ref = it_psi[bitem[b0, 0]] + mean / cnt  # (may leave [0, 4): differences wrap)
                for v in range(h):
                    best_psi[v] = np.inf
                    best_m[v] = -1
                start = -1
                start_dv = np.inf
                for bb in (b0, b1):
                    if stamp[bb] != pair_id:
                        continue
                    for q in range(bcount[bb]):
                        itx = bitem[bb, q]
                        dv = abs(pseudo_diff(it_psi[itx], ref))
                        if dv < best_psi[it_v[itx]]:
                            best_psi[it_v[itx]] = dv
                            best_m[it_v[itx]] = it_m[itx]
                        if dv < start_dv:
                            start_dv = dv
                            start = itx
                # stage 2: Gauss-Newton on the voted pairings from the nearest item's posture
                counters[C_CANDIDATES] += 1
                kk = 2
                sel_b[0] = a
                sel_j[0] = j
                sel_b[1] = b
                sel_j[1] = l_
                for v in range(h):
                    if best_m[v] >= 0:
                        sel_b[kk] = voters[v]
                        sel_j[kk] = best_m[v]
                        kk += 1
                pose[0] = it_px[start]
                pose[1] = it_py[start]
                pose[2] = wrap(math.atan2(jy - it_py[start], jx - it_px[start]) - al[a])
                if prefilter(lm, radii, al, sel_b, sel_j, kk, params, pose) < v_min + 2:
                    continue
                counters[C_PREFILTERED] += 1
                fit = quick_fit(lm, radii, al, sel_b, sel_j, kk, params, pose)
                while fit >= 2 and kk - 3 >= v_min:  # drop a voter outside its bound, refit
                    sel_b[fit] = sel_b[kk - 1]
                    sel_j[fit] = sel_j[kk - 1]
                    kk -= 1
                    fit = quick_fit(lm, radii, al, sel_b, sel_j, kk, params, pose)
                if fit != -1:
                    continue
                for i in range(n):
                    assoc[i] = -1
                for q in range(kk):
                    assoc[sel_b[q]] = sel_j[q]
                k, in_range = verify(
                    lm, radii, cell_ptr, cell_idx, grid, al, params, assoc, pose, owner, owner_dev, work,
                    iwork,
                )
                if k > 0:
                    counters[C_VERIFIED] += 1
                    record(pose, k, assoc, out_pose, out_k, out_assoc, counters)
                    if stop_k > 0 and k >= stop_k and in_range - k <= stop_unseen:
                        counters[C_NODES] = nodes
                        counters[C_ITEMS] = n_cast
                        counters[C_STOPPED] = 1
                        return
    counters[C_NODES] = nodes
    counters[C_ITEMS] = n_cast
    counters[C_ANCHORS_DONE] = m_lm
