"""Compiled checks of the indexed initialisation: fit, associate and store one hypothesis.

`quick_fit` (Gauss-Newton on a voted candidate's pairings, no allocation), `verify` (associate every
bearing through the landmark cell grid, `associate`, and re-solve within the bounds, `refine`) and
`record` (keep distinct hypotheses). Called from the search loop of
`loc2d.estimation._landmark_index_kernel`; the settings and counters layouts live here.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit, wrap
from loc2d._typing import FloatArray, IntArray
from loc2d.estimation._association_kernel import bound_one
from loc2d.estimation._bearings_kernel import weighted_solve

# layout of the settings array
P_BOUND_ALPHA = 0
P_EXTRA_POSITION = 1
P_EXTRA_HEADING = 2
P_SLACK = 3
P_RANGE = 4  # detection range, m (inf: unlimited)
P_MARGIN = 5  # range margin, m
P_TOL = 6  # heading bin width, rad
P_MIN_VOTES = 7
P_MIN_PAIRINGS = 8
P_PRIOR_X = 9
P_PRIOR_Y = 10
P_PRIOR_R = 11  # radius of a disc around (P_PRIOR_X, P_PRIOR_Y) containing the prior's positions
P_MAX_NODES = 12
P_LOOSE = 13  # prefilter gate: residuals at a candidate's first posture within this × slack × bound
P_STOP_K = 14  # stop the search at a verified hypothesis with at least this many pairings (0: never)
P_STOP_UNSEEN = 15  # ... and at most this many landmarks in range left unpaired
N_PARAMS = 16

# layout of the counters array
C_HYPOTHESES = 0
C_NODES = 1
C_CANDIDATES = 2  # voted candidates solved (stage 2)
C_VERIFIED = 3  # candidates that passed the bounds and were associated (stage 3)
C_OVERFLOW = 4  # hypotheses dropped because the output buffer was full
C_ABORTED = 5
C_ITEMS = 6  # three-bearing postures that passed the range, sign and prior checks (votes cast)
C_STOPPED = 7  # the search stopped early at a hypothesis with ≥ P_STOP_K pairings
C_PREFILTERED = 8  # voted candidates that passed `prefilter` (solved by `quick_fit`)
C_ANCHORS_DONE = 9  # anchor landmarks j of the current call fully searched (all of them unless stopped)
N_COUNTERS = 10



@jit
def near_cells(
    px: float, py: float, reach: float, grid: FloatArray
) -> tuple[int, int, int, int]:  # pragma: no cover - jitted
    """Cell index ranges (ix0, ix1, iy0, iy1), inclusive, of the cells within ``reach`` of (px, py).

    ``grid`` = (origin_x, origin_y, cell_size, nx, ny).
    """
    cs = grid[2]
    nx = int(grid[3])
    ny = int(grid[4])
    if not math.isfinite(reach):
        return 0, nx - 1, 0, ny - 1
    ix0 = max(0, math.floor((px - reach - grid[0]) / cs))
    ix1 = min(nx - 1, math.floor((px + reach - grid[0]) / cs))
    iy0 = max(0, math.floor((py - reach - grid[1]) / cs))
    iy1 = min(ny - 1, math.floor((py + reach - grid[1]) / cs))
    return ix0, ix1, iy0, iy1


@jit
def refine(
    lm: FloatArray, radii: FloatArray, al: FloatArray, assoc: IntArray, params: FloatArray,
    pose: FloatArray, gain: FloatArray, e: FloatArray, min_k: int, scratch: FloatArray,
    idx_all: IntArray,
) -> int:  # pragma: no cover - jitted
    """Weighted solve of the pairings in ``assoc`` (bounds at the solution); drop the worst pairing
    outside its bound until all fit. Returns the number of pairings kept (0 when degenerate or
    fewer than ``min_k`` remain). ``scratch`` (3, n) and ``idx_all`` (n,) are work space."""
    n = al.shape[0]
    slack = params[P_SLACK]
    for _ in range(n):
        k = 0
        for i in range(n):
            if assoc[i] >= 0:
                k += 1
        if k < max(3, min_k):
            return 0
        sel = scratch[:2, :k].T
        sal = scratch[2, :k]
        idx = idx_all[:k]
        q = 0
        for i in range(n):
            if assoc[i] >= 0:
                sel[q, 0] = lm[assoc[i], 0]
                sel[q, 1] = lm[assoc[i], 1]
                sal[q] = al[i]
                idx[q] = i
                q += 1
        ek = e[:k]
        gk = gain[:, :k]
        for q in range(k):
            ek[q] = 1.0
        if not weighted_solve(sel, sal, ek, 2, pose, gk):
            return 0
        for _ in range(2):
            for q in range(k):
                ek[q] = bound_one(
                    sel[q, 0] - pose[0], sel[q, 1] - pose[1], radii[assoc[idx[q]]],
                    params[P_BOUND_ALPHA], params[P_EXTRA_POSITION], params[P_EXTRA_HEADING],
                )
            if not weighted_solve(sel, sal, ek, 3, pose, gk):
                return 0
        worst = -1
        worst_r = 1.0
        for q in range(k):
            r = abs(wrap(sal[q] - (math.atan2(sel[q, 1] - pose[1], sel[q, 0] - pose[0]) - pose[2])))
            if r > slack * ek[q] and r / (slack * ek[q]) > worst_r:
                worst_r = r / (slack * ek[q])
                worst = q
        if worst < 0:
            return k
        assoc[idx[worst]] = -1
    return 0


@jit
def associate(
    lm: FloatArray, radii: FloatArray, cell_ptr: IntArray, cell_idx: IntArray, grid: FloatArray,
    al: FloatArray, params: FloatArray, pose: FloatArray, gain: FloatArray, e: FloatArray, k: int,
    assoc: IntArray, owner: IntArray, owner_dev: FloatArray, best_dev: FloatArray, touched: IntArray,
    hits: FloatArray, alt: FloatArray, gate: FloatArray,
) -> tuple[int, int]:  # pragma: no cover - jitted
    """Pair every bearing with the landmark whose predicted bearing from ``pose`` lies within its
    gate (slack × (bound + the linearised spread of the ``k`` fused pairings)); a bearing with two
    landmarks within the unslacked gate stays unpaired (it cannot tell them apart) unless the
    other one is paired with another bearing; a landmark claimed by two bearings goes to the
    nearer, or to neither when both lie inside its unslacked gate (a false bearing beside the true
    one). Writes ``assoc`` (n,) and the gates ``gate`` (n,); returns the number of pairings
    and the number of landmarks within range of ``pose``."""
    n = al.shape[0]
    slack = params[P_SLACK]
    reach = params[P_RANGE] + params[P_MARGIN]
    for i in range(n):
        assoc[i] = -1
        best_dev[i] = np.inf
        hits[i] = 0.0
        alt[i] = -1.0
    ix0, ix1, iy0, iy1 = near_cells(pose[0], pose[1], reach, grid)
    nx = int(grid[3])
    nt = 0
    for iy in range(iy0, iy1 + 1):
        for ix in range(ix0, ix1 + 1):
            c = iy * nx + ix
            for q in range(cell_ptr[c], cell_ptr[c + 1]):
                j = cell_idx[q]
                dx = lm[j, 0] - pose[0]
                dy = lm[j, 1] - pose[1]
                d2 = dx * dx + dy * dy
                if not d2 <= reach * reach or d2 <= 0.0:
                    continue
                a0 = dy / d2
                a1 = -dx / d2
                sp = 0.0
                for m in range(k):
                    sp += abs(a0 * gain[0, m] + a1 * gain[1, m] - gain[2, m]) * e[m]
                width = slack * (
                    bound_one(dx, dy, radii[j], params[P_BOUND_ALPHA], params[P_EXTRA_POSITION],
                              params[P_EXTRA_HEADING]) + sp
                )
                pred = math.atan2(dy, dx) - pose[2]
                for i in range(n):
                    dev = abs(wrap(al[i] - pred))
                    if dev <= width:
                        inner = dev * slack <= width  # inside the bound itself (no slack)
                        if inner:
                            hits[i] += 1.0
                        if dev / width < best_dev[i]:
                            if inner and assoc[i] >= 0:
                                alt[i] = assoc[i]
                            best_dev[i] = dev / width
                            gate[i] = width
                            assoc[i] = j
                        elif inner:
                            alt[i] = j
                touched[nt] = j
                nt += 1
    for t in range(nt):
        owner[touched[t]] = -1
    contested = False
    for i in range(n):
        j = assoc[i]
        if j < 0:
            continue
        o = owner[j]
        if o < 0:
            owner[j] = i
            owner_dev[j] = best_dev[i]
            continue
        lone = alt[i] < 0.0 and alt[o] < 0.0  # neither bearing has another landmark in its gate
        if lone and owner_dev[j] >= 0.0 and best_dev[i] * slack <= 1.0 and owner_dev[j] * slack <= 1.0:
            contested = True  # two bearings inside the landmark's bound: which one it caused is unknown
            owner_dev[j] = -1.0
        if owner_dev[j] < 0.0:
            assoc[i] = -1
        elif best_dev[i] < owner_dev[j]:
            assoc[o] = -1
            owner[j] = i
            owner_dev[j] = best_dev[i]
        else:
            assoc[i] = -1
    if contested:
        for i in range(n):
            if assoc[i] >= 0 and owner_dev[assoc[i]] < 0.0:
                assoc[i] = -1
    cnt = 0
    for i in range(n):
        if assoc[i] >= 0 and hits[i] > 1.0:
            other = int(alt[i])
            if other < 0 or owner[other] < 0 or owner[other] == i:
                assoc[i] = -1  # the alternative is free: this bearing cannot tell the two apart
        if assoc[i] >= 0:
            cnt += 1
    return cnt, nt


@jit
def gain_at(
    lm: FloatArray, radii: FloatArray, assoc: IntArray, params: FloatArray, pose: FloatArray,
    gain: FloatArray, e: FloatArray,
) -> int:  # pragma: no cover - jitted
    """Bounds e (k,) and gain G = (AᵀWA)⁻¹AᵀW (3, k) of the pairings in ``assoc`` at ``pose``,
    without allocation. Returns k (0 when degenerate)."""
    n = assoc.shape[0]
    k = 0
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0
    for i in range(n):
        j = assoc[i]
        if j < 0:
            continue
        dx = lm[j, 0] - pose[0]
        dy = lm[j, 1] - pose[1]
        d2 = max(dx * dx + dy * dy, 1e-18)
        ek = bound_one(
            dx, dy, radii[j], params[P_BOUND_ALPHA], params[P_EXTRA_POSITION], params[P_EXTRA_HEADING]
        )
        w = 1.0 / (ek * ek)
        a0 = dy / d2
        a1 = -dx / d2
        e[k] = ek
        gain[0, k] = a0
        gain[1, k] = a1
        k += 1
        m00 += w * a0 * a0
        m01 += w * a0 * a1
        m02 -= w * a0
        m11 += w * a1 * a1
        m12 -= w * a1
        m22 += w
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    det = m00 * c00 + m01 * c01 + m02 * c02
    if k < 3 or not abs(det) > 0.0:
        return 0
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    for q in range(k):
        a0 = gain[0, q]
        a1 = gain[1, q]
        w = 1.0 / (e[q] * e[q])
        gain[0, q] = w * (c00 * a0 + c01 * a1 - c02) / det
        gain[1, q] = w * (c01 * a0 + c11 * a1 - c12) / det
        gain[2, q] = w * (c02 * a0 + c12 * a1 - c22) / det
    return k


@jit
def verify(
    lm: FloatArray, radii: FloatArray, cell_ptr: IntArray, cell_idx: IntArray, grid: FloatArray,
    al: FloatArray, params: FloatArray, assoc: IntArray, pose: FloatArray,
    owner: IntArray, owner_dev: FloatArray, work: FloatArray, iwork: IntArray,
) -> tuple[int, int]:  # pragma: no cover - jitted
    """Stage 3 for one candidate that passed `quick_fit` (pairings in ``assoc``, posture in
    ``pose``): associate all bearings, re-solve within the bounds (`refine`), associate and solve
    again (up to five rounds while the pairings grow). Returns the number of pairings (0: fewer
    than ``min_pairings``) and the number of landmarks within range of the posture (walls ignored).

    ``work`` (11, n) and ``iwork`` (n + M,) are work space."""
    n = al.shape[0]
    gain = work[0:3]
    e = work[3]
    best_dev = work[4]
    scratch = work[5:8]
    hits = work[8]
    alt = work[9]
    idx_all = iwork[:n]
    touched = iwork[n:]
    k_req = int(params[P_MIN_PAIRINGS])
    k = gain_at(lm, radii, assoc, params, pose, gain, e)
    in_range = 0
    if k == 0:
        return 0, in_range
    k_prev = 0
    for it in range(5):  # at least twice; on while the pairings grow
        if it >= 2 and k <= k_prev:
            break
        k_prev = k
        k, in_range = associate(
            lm, radii, cell_ptr, cell_idx, grid, al, params, pose, gain, e, k, assoc, owner, owner_dev,
            best_dev, touched, hits, alt, work[10],
        )
        if k < k_req:
            return 0, in_range
        k = refine(lm, radii, al, assoc, params, pose, gain, e, k_req, scratch, idx_all)
        if k < k_req:
            return 0, in_range
    return k, in_range


@jit
def prefilter(
    lm: FloatArray, radii: FloatArray, al: FloatArray, sel_b: IntArray, sel_j: IntArray, k: int,
    params: FloatArray, pose: FloatArray,
) -> int:  # pragma: no cover - jitted
    """Pairings whose residual at ``pose`` (a three-bearing posture) lies within the loose gate
    ``P_LOOSE`` × slack × bound: a cheap test before `quick_fit` (one atan2 per pairing)."""
    gate = params[P_LOOSE] * params[P_SLACK]
    cnt = 0
    for q in range(k):
        j = sel_j[q]
        dx = lm[j, 0] - pose[0]
        dy = lm[j, 1] - pose[1]
        d2 = dx * dx + dy * dy
        if d2 <= 1e-18:
            continue
        e = bound_one(
            dx, dy, radii[j], params[P_BOUND_ALPHA], params[P_EXTRA_POSITION], params[P_EXTRA_HEADING]
        )
        r = wrap(al[sel_b[q]] - (math.atan2(dy, dx) - pose[2]))
        if abs(r) <= gate * e:
            cnt += 1
    return cnt


@jit
def quick_fit(
    lm: FloatArray, radii: FloatArray, al: FloatArray, sel_b: IntArray, sel_j: IntArray, k: int,
    params: FloatArray, pose: FloatArray,
) -> int:  # pragma: no cover - jitted
    """Gauss-Newton on ``k`` pairings (bearing ``sel_b[q]`` ↔ landmark ``sel_j[q]``) from ``pose``,
    weights 1/e² at the current pose, no allocation. Returns −1 when every residual is within
    slack × its bound, else the position q of the worst pairing (−2: degenerate)."""
    slack = params[P_SLACK]
    worst = -2
    for it in range(4):
        m00 = m01 = m02 = m11 = m12 = m22 = 0.0
        g0 = g1 = g2 = 0.0
        worst = -1
        worst_r = 1.0
        for q in range(k):
            j = sel_j[q]
            dx = lm[j, 0] - pose[0]
            dy = lm[j, 1] - pose[1]
            d2 = dx * dx + dy * dy
            if d2 <= 1e-18:
                return -2
            e = bound_one(
                dx, dy, radii[j], params[P_BOUND_ALPHA], params[P_EXTRA_POSITION], params[P_EXTRA_HEADING]
            )
            w = 1.0 / (e * e)
            a0 = dy / d2
            a1 = -dx / d2
            r = wrap(al[sel_b[q]] - (math.atan2(dy, dx) - pose[2]))
            if abs(r) > slack * e and abs(r) / (slack * e) > worst_r:
                worst_r = abs(r) / (slack * e)
                worst = q
            m00 += w * a0 * a0
            m01 += w * a0 * a1
            m02 -= w * a0
            m11 += w * a1 * a1
            m12 -= w * a1
            m22 += w
            g0 += w * a0 * r
            g1 += w * a1 * r
            g2 -= w * r
        if it == 3:
            break
        c00 = m11 * m22 - m12 * m12
        c01 = m02 * m12 - m01 * m22
        c02 = m01 * m12 - m02 * m11
        det = m00 * c00 + m01 * c01 + m02 * c02
        if not abs(det) > 0.0:
            return -2
        c11 = m00 * m22 - m02 * m02
        c12 = m01 * m02 - m00 * m12
        c22 = m00 * m11 - m01 * m01
        pose[0] += (c00 * g0 + c01 * g1 + c02 * g2) / det
        pose[1] += (c01 * g0 + c11 * g1 + c12 * g2) / det
        pose[2] = wrap(pose[2] + (c02 * g0 + c12 * g1 + c22 * g2) / det)
    return worst


@jit
def record(
    pose: FloatArray, k: int, assoc: IntArray, out_pose: FloatArray, out_k: IntArray,
    out_assoc: IntArray, counters: IntArray,
) -> None:  # pragma: no cover - jitted
    """Store a hypothesis unless already stored (same pairings); when full, replace a weaker one."""
    nh = counters[C_HYPOTHESES]
    n = assoc.shape[0]
    for h in range(nh):
        same = True
        for i in range(n):
            if out_assoc[h, i] != assoc[i]:
                same = False
                break
        if same:
            return
    slot = nh
    if nh >= out_k.shape[0]:
        counters[C_OVERFLOW] += 1
        slot = -1
        for h in range(nh):
            if out_k[h] < k and (slot < 0 or out_k[h] < out_k[slot]):
                slot = h
        if slot < 0:
            return
    else:
        counters[C_HYPOTHESES] = nh + 1
    out_pose[slot, 0] = pose[0]
    out_pose[slot, 1] = pose[1]
    out_pose[slot, 2] = pose[2]
    out_k[slot] = k
    for i in range(n):
        out_assoc[slot, i] = assoc[i]
