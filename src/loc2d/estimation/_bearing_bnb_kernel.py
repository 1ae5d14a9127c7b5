"""Compiled branch-and-bound over the position for the bearing initialisation.

The score of a posture (x, y, ψ) is the number of measured bearings α_i explained by a landmark:
|wrap(atan2(p_j − (x, y)) − ψ − α_i)| ≤ σ · e_j, e_j = δα + the landmark bound's angle + extras
(`._association_kernel.bound_one`, σ = ``score_slack``), one landmark per bearing. For a square
position box Q every landmark's world direction seen from Q lies in the interval I_j spanned by
Q's corners (seen from the landmark; exact for a point outside Q), widened by σ · e_j at the least
distance from Q. Bearing i can be explained by landmark j at heading ψ only if ψ + α_i ∈ I_j, so
for every (x, y) ∈ Q

    score(x, y, ψ) ≤ min( #{i : ψ + α_i ∈ ∪_j I_j},  #{j : ∃ i, ψ + α_i ∈ I_j} )

(bearing count: each bearing once; landmark count: each landmark once — a landmark next to Q has a
wide interval but explains one bearing). Tighter where bearings and landmarks are many: the
score pairs them one-to-one, so it is at most the largest matching of bearings into intervals
within the heading bin (`._bearing_bnb_match_kernel`), used to bound the boxes that are split
when the scan has at least ``P_MATCH_MIN`` bearings (below, the sweeps cost more than they save).
Walls are ignored (visibility only removes
explanations), landmarks out of range of all of Q are left out. The heading axis is binned (B bins
over [0, 2π)); each interval shifted by a bearing (bearing count) or each run of bearings closer
than a landmark's interval (landmark count) adds to a difference array, with gaps narrower than a
bin closed so that nothing counts twice in one bin: O(N·M + B) per box. The bound of Q is the
largest bin over the prior's headings.

Best-first search (a binary max-heap of boxes keyed by bound, deeper first at ties): a box of side
≤ the leaf size is *evaluated*: for each run of heading bins reaching the threshold, bearings are
associated with the nearest predicted landmark bearing (tolerance: the box's and the run's extent),
the posture solved (closed form + weighted Gauss-Newton, `._bearings_kernel.weighted_solve`),
re-associated at the solved posture among the landmarks in range and in sight with the leaf's
extent halved, solved again (four times, the last association without the extent and completed,
`._bearing_bnb_leaf_kernel.complete_pairs`), and checked
like a tree leaf (`._association_kernel.hypothesis`: bounds, prior, joint visibility). The search
stops when the best remaining bound is below the threshold max(k_req, k_best − margin), so every
posture within the margin of the best has had its box evaluated (up to the leaf evaluation finding
it), or reports the budget spent. Front end: `loc2d.estimation.bearing_bnb`.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from loc2d._kernels.core import TWO_PI, jit, wrap
from loc2d._typing import BoolArray, FloatArray, IntArray
from loc2d.estimation._association_kernel import bound_one
from loc2d.estimation._bearing_bnb_leaf_kernel import (
    C_BOXES,
    C_LEAVES,
    C_POPPED,
    C_STATUS,
    P_BOUND_ALPHA,
    P_EXTRA_HEADING,
    P_EXTRA_POSITION,
    P_K_REQ,
    P_LEAF,
    P_MARGIN,
    P_MATCH_MIN,
    P_MAX_BOXES,
    P_MAX_RANGE,
    P_MAX_RUNS,
    P_SCORE_SLACK,
    P_SIDE,
    P_X0,
    P_Y0,
    evaluate,
    store,
    unseen_count,
)
from loc2d.estimation._bearing_bnb_match_kernel import match_bound


class BnbStatus(IntEnum):
    """Outcome of `bnb_search`."""

    DONE = 0  # every box reaching the threshold was evaluated
    BUDGET = 1  # the box budget was spent (or the heap filled)


@jit
def _add_range(diff: IntArray, st: float, width: float, nb: int) -> None:  # pragma: no cover - jitted
    """Add 1 to the bins [st, st + width] (bin units, cyclic over ``nb`` bins) of a difference array."""
    while st < 0.0:
        st += nb
    while st >= nb:
        st -= nb
    bs = min(int(st), nb - 1)
    be = int(st + width)
    if be < nb:
        diff[bs] += 1
        diff[be + 1] -= 1
    else:
        diff[bs] += 1
        diff[nb] -= 1
        diff[0] += 1
        diff[min(be - nb, nb - 1) + 1] -= 1


@jit
def mod_two_pi(x: float) -> float:  # pragma: no cover - jitted
    """``x % TWO_PI`` (Python's float modulo, bit for bit) for x in (−2π, 4π), without the
    library call: x − 2π is exact there (Sterbenz), as fmod, and a negative x gets 2π added."""
    if x >= TWO_PI:
        return x - TWO_PI
    if x < 0.0:
        return x + TWO_PI
    if x == 0.0:
        return 0.0  # −0.0 % 2π is +0.0
    return x


@jit
def _interval(
    j: int, x0: float, y0: float, s: float, lm: FloatArray, radii: FloatArray, params: FloatArray
) -> tuple[bool, float, float]:  # pragma: no cover - jitted
    """Landmark j's world-direction interval [lo, hi] (lo in [0, 2π)) seen from the box, widened by
    the score's tolerance at the box's least distance; False when out of range of the whole box."""
    slack = params[P_SCORE_SLACK]
    extra_p = params[P_EXTRA_POSITION]
    px = lm[j, 0]
    py = lm[j, 1]
    # least distance from the landmark to the box
    ddx = max(x0 - px, 0.0, px - (x0 + s))
    ddy = max(y0 - py, 0.0, py - (y0 + s))
    dmin = math.sqrt(ddx * ddx + ddy * ddy)
    if dmin > params[P_MAX_RANGE] + radii[j] + extra_p:
        return False, 0.0, 0.0
    tol = slack * bound_one(dmin, 0.0, radii[j], params[P_BOUND_ALPHA], extra_p, params[P_EXTRA_HEADING])
    if dmin <= radii[j] + extra_p or tol >= math.pi:
        return True, 0.0, TWO_PI
    vx = x0 + 0.5 * s - px
    vy = y0 + 0.5 * s - py
    c0 = math.atan2(vy, vx)
    # corners' angles about the centre direction: atan(cross / dot) while every dot is positive
    tlo = 0.0
    thi = 0.0
    behind = False
    for corner in range(4):
        qx = x0 + s * (corner & 1) - px
        qy = y0 + s * (corner >> 1) - py
        dt = vx * qx + vy * qy
        if dt <= 0.0:
            behind = True
            break
        tn = (vx * qy - vy * qx) / dt
        tlo = min(tlo, tn)
        thi = max(thi, tn)
    if behind:
        rlo = 0.0
        rhi = 0.0
        for corner in range(4):
            r = wrap(math.atan2(y0 + s * (corner >> 1) - py, x0 + s * (corner & 1) - px) - c0)
            rlo = min(rlo, r)
            rhi = max(rhi, r)
    else:
        rlo = math.atan(tlo)
        rhi = math.atan(thi)
    # direction from the robot to the landmark = direction from the landmark to the robot + π
    start = mod_two_pi(c0 + math.pi + rlo - tol)
    return True, start, start + (rhi - rlo) + 2.0 * tol


@jit
def box_bound(
    x0: float, y0: float, s: float, lm: FloatArray, radii: FloatArray, al: FloatArray, abin: FloatArray,
    gaps: FloatArray,
    allowed: BoolArray, params: FloatArray, thresh: int, lo: FloatArray, hi: FloatArray, diff: IntArray,
    lcount: IntArray, counts: IntArray, ms: tuple[FloatArray, FloatArray, FloatArray, FloatArray, IntArray],
    tight: bool,
) -> int:  # pragma: no cover - jitted
    """Upper bound of the score over the box [x0, x0+s] × [y0, y0+s] × the allowed headings.

    ``al`` (N,) sorted ascending in [−π, π); ``abin``, ``gaps`` (2N,) the bearings in bin units over
    two turns and the gap after each. Per heading bin the bound is min(landmark count, bearing
    count) (module docstring); the bearing count is skipped (and the landmark count returned) when
    the landmark count stays below ``thresh``. (Stopping the landmark count early when the count so
    far plus one per landmark left stays below ``thresh`` costs a pass over the bins per check and
    seldom stops: it made the search slower.) Fills ``counts`` (B,) with the per-bin bound;
    ``lo``, ``hi`` (M,), ``diff`` (B+1,) and ``lcount`` (B,) are scratch. ``tight``: when the count
    bound reaches ``thresh``, return the matching bound instead (`match_bound`, never above the
    count bound; ``ms`` its scratch); ``counts`` stays the count bound. Compiled whole (one pass
    over the landmarks, two difference arrays), hence longer than a plain function.
    """
    n = al.shape[0]
    nb = counts.shape[0]
    b = TWO_PI / nb
    inv_b = 1.0 / b
    m = lm.shape[0]
    # landmark count: landmark j explains at most one bearing; at heading ψ it can explain one when
    # some bearing lies in I_j − ψ (runs of bearings closer than the interval merged, per landmark)
    for q in range(nb + 1):
        diff[q] = 0
    gap_min = np.inf
    for i in range(n):
        gap_min = min(gap_min, gaps[i])
    k = 0
    for j in range(m):
        ok, lo_j, hi_j = _interval(j, x0, y0, s, lm, radii, params)
        if not ok:
            continue
        lo[k] = lo_j
        hi[k] = hi_j
        t = k
        k += 1
        w = (hi[t] - lo[t]) * inv_b
        l0 = lo[t] * inv_b
        if w + 1.0 <= gap_min:  # narrower than every gap: one run per bearing
            for i in range(n):
                _add_range(diff, l0 - abin[i], w, nb)
            continue
        i0 = -1
        for i in range(n):
            if gaps[i + n - 1] >= w + 1.0:  # the gap before bearing i
                i0 = i
                break
        if i0 < 0:
            diff[0] += 1
            diff[nb] -= 1
            continue
        i = i0
        while i < i0 + n:
            e = i
            while e < i0 + n - 1 and gaps[e] < w + 1.0:
                e += 1
            _add_range(diff, l0 - abin[e], (abin[e] - abin[i]) + w, nb)
            i = e + 1
    if k == 0:
        for q in range(nb):
            counts[q] = 0
        return 0
    run = 0
    best_l = 0
    for q in range(nb):
        run += diff[q]
        lcount[q] = run
        if allowed[q] and run > best_l:
            best_l = run
    if best_l < thresh:
        for q in range(nb):
            counts[q] = lcount[q]
        return best_l
    # bearing count over the union U of the intervals
    order = np.argsort(lo[:k])
    m_lo = np.empty(k)
    m_hi = np.empty(k)
    u = 0
    for t in range(k):
        j = order[t]
        if u > 0 and lo[j] <= m_hi[u - 1] + b:
            m_hi[u - 1] = max(m_hi[u - 1], hi[j])
        else:
            m_lo[u] = lo[j]
            m_hi[u] = hi[j]
            u += 1
    # the last interval may wrap over the first ones
    first = 0
    while first < u - 1 and m_hi[u - 1] + b >= m_lo[first] + TWO_PI:
        m_hi[u - 1] = max(m_hi[u - 1], m_hi[first] + TWO_PI)
        first += 1
    for q in range(nb + 1):
        diff[q] = 0
    if m_hi[u - 1] - m_lo[u - 1] >= TWO_PI - b:
        diff[0] += n
        diff[nb] -= n
    else:
        for i in range(n):
            a_i = al[i] * inv_b
            for t in range(first, u):
                _add_range(diff, m_lo[t] * inv_b - a_i, (m_hi[t] - m_lo[t]) * inv_b, nb)
    run = 0
    best = 0
    for q in range(nb):
        run += diff[q]
        counts[q] = min(run, lcount[q])
        if allowed[q] and counts[q] > best:
            best = counts[q]
    if tight and best >= thresh and thresh > 0:
        best = match_bound(lo, hi, k, al, allowed, counts, thresh, ms[0], ms[1], ms[2], ms[3], ms[4])
    return best


@jit
def _heap_push(key: FloatArray, box: FloatArray, size: int, kv: float, x0: float, y0: float, s: float) -> int:
    """Push onto the binary max-heap (``key`` (C,), ``box`` (C, 3)); returns the new size."""
    i = size
    key[i] = kv
    box[i, 0] = x0
    box[i, 1] = y0
    box[i, 2] = s
    while i > 0:
        p = (i - 1) // 2
        if key[p] >= key[i]:
            break
        key[p], key[i] = key[i], key[p]
        for c in range(3):
            box[p, c], box[i, c] = box[i, c], box[p, c]
        i = p
    return size + 1


@jit
def _heap_pop(key: FloatArray, box: FloatArray, size: int) -> int:
    """Move the top to the end slot ``size − 1`` and restore the heap; returns the new size."""
    last = size - 1
    key[0], key[last] = key[last], key[0]
    for c in range(3):
        box[0, c], box[last, c] = box[last, c], box[0, c]
    i = 0
    while True:
        a = 2 * i + 1
        if a >= last:
            break
        if a + 1 < last and key[a + 1] > key[a]:
            a += 1
        if key[i] >= key[a]:
            break
        key[a], key[i] = key[i], key[a]
        for c in range(3):
            box[a, c], box[i, c] = box[i, c], box[a, c]
        i = a
    return last


@jit
def bnb_search(
    lm: FloatArray, radii: FloatArray, walls: FloatArray, al: FloatArray, allowed: BoolArray,
    prior_c: FloatArray, prior_p: FloatArray, params: FloatArray, hparams: FloatArray, n_bins: int,
    out_pose: FloatArray, out_k: IntArray, out_unseen: IntArray, out_assoc: IntArray, counters: IntArray,
) -> None:  # pragma: no cover - jitted
    """Best-first branch-and-bound (module docstring). One loop over boxes; compiled whole, so it
    is longer than a plain function: the heap, the bound and the leaf evaluations share scratch.

    ``al`` (N,) sorted ascending in [−π, π). Writes up to H hypotheses (``out_pose`` (H, 3),
    ``out_k``, ``out_unseen`` (H,), ``out_assoc``
    (H, N)) and the counters (`C_*`, status a `BnbStatus`).
    """
    n = al.shape[0]
    m = lm.shape[0]
    nb = n_bins
    b = TWO_PI / nb
    max_boxes = int(params[P_MAX_BOXES])
    k_req = int(params[P_K_REQ])
    margin = int(params[P_MARGIN])
    leaf = params[P_LEAF]
    max_runs = int(params[P_MAX_RUNS])
    cap = 4 * max_boxes + 8
    key = np.empty(cap)
    box = np.empty((cap, 3))
    lo = np.empty(m)
    hi = np.empty(m)
    diff = np.zeros(nb + 1, dtype=np.int64)
    counts = np.zeros(nb, dtype=np.int64)
    lcount = np.zeros(nb, dtype=np.int64)
    # bearings in bin units and the gap after each, over two turns (no modulo in the bound)
    abin = np.empty(2 * n)
    gaps = np.empty(2 * n)
    for i in range(2 * n):
        abin[i] = al[i % n] / b + (nb if i >= n else 0)
    for i in range(2 * n - 1):
        gaps[i] = abin[i + 1] - abin[i]
    gaps[2 * n - 1] = abin[0] + nb - abin[n - 1]
    assoc = np.empty(n, dtype=np.int64)
    owner = np.empty(m, dtype=np.int64)
    ores = np.empty(m)
    pose = np.empty(3)
    root = params[P_SIDE]
    size = 0
    # scratch of the matching bound (`._bearing_bnb_match_kernel.match_bound`)
    ms = (np.empty(2 * m), np.empty(2 * m), np.empty(n), np.empty(2 * m),
          np.empty((4 * nb, 4), dtype=np.int64))  # fmt: skip
    tight = n >= params[P_MATCH_MIN]
    bd = box_bound(params[P_X0], params[P_Y0], root, lm, radii, al, abin, gaps, allowed, params, k_req, lo,
                   hi, diff, lcount, counts, ms, tight)  # fmt: skip
    counters[C_BOXES] += 1
    if bd >= k_req:
        size = _heap_push(key, box, size, bd, params[P_X0], params[P_Y0], root)
    k_best = 0
    counters[C_STATUS] = BnbStatus.DONE
    while size > 0:
        thresh = max(k_req, k_best - margin)
        if key[0] < thresh:
            break
        if counters[C_BOXES] + counters[C_LEAVES] >= max_boxes or size + 4 > cap:
            counters[C_STATUS] = BnbStatus.BUDGET
            break
        size = _heap_pop(key, box, size)
        counters[C_POPPED] += 1
        x0 = box[size, 0]
        y0 = box[size, 1]
        s = box[size, 2]
        if s > leaf:
            h = 0.5 * s
            depth = math.log2(root / h)
            for c in range(4):
                cx0 = x0 + h * (c & 1)
                cy0 = y0 + h * (c >> 1)
                bd = box_bound(cx0, cy0, h, lm, radii, al, abin, gaps, allowed, params, thresh, lo, hi, diff,
                               lcount, counts, ms, tight)  # fmt: skip
                counters[C_BOXES] += 1
                if bd >= thresh:
                    size = _heap_push(key, box, size, bd + 1e-3 * depth, cx0, cy0, h)
            continue
        # leaf: evaluate each run of heading bins at or above the threshold
        box_bound(x0, y0, s, lm, radii, al, abin, gaps, allowed, params, thresh, lo, hi, diff, lcount,
                  counts, ms, False)  # fmt: skip
        start = 0
        while start < nb and counts[start] >= thresh and allowed[start]:
            start += 1  # begin after a bin below (runs may wrap)
        if start == nb:
            start = 0
        runs = 0
        q = 0
        while q < nb and runs < max_runs:
            i0 = (start + q) % nb
            if not (allowed[i0] and counts[i0] >= thresh):
                q += 1
                continue
            r = 0
            while r < nb - q and allowed[(i0 + r) % nb] and counts[(i0 + r) % nb] >= thresh:
                r += 1
            q += r
            runs += 1
            th = wrap((i0 + 0.5 * r) * b)
            counters[C_LEAVES] += 1
            k = evaluate(x0 + 0.5 * s, y0 + 0.5 * s, th, 0.7072 * s, (0.5 * r + 1.0) * b, lm, radii, walls,
                         al, prior_c, prior_p, params, hparams, assoc, pose, owner, ores)  # fmt: skip
            if k >= k_req and k >= k_best - margin:
                unseen = unseen_count(pose, assoc, lm, walls, params[P_MAX_RANGE])
                store(pose, assoc, k, unseen, params, out_pose, out_k, out_unseen, out_assoc, counters)
                k_best = max(k_best, k)
