"""Matching bound of the bearing branch-and-bound (`._bearing_bnb_kernel`).

Within one heading bin [ψ_q, ψ_q + b) of a position box Q, bearing i can be explained by landmark j
only if the world direction ψ + α_i, for some ψ in the bin, falls in landmark j's interval I_j
(`._bearing_bnb_kernel._interval`), i.e. only if the point ψ_q + α_i lies in J_j = [lo_j − b, hi_j].
The score pairs bearings and landmarks one-to-one, so it is at most the largest matching of the
bipartite graph {(i, j) : ψ_q + α_i ∈ J_j} — points against intervals on the circle. That is never
above min(bearing count, landmark count) of the bin (the count bound), and lower where excesses
of bearings and of landmarks sit in different parts of the circle.

Points against intervals on a line: sweep the points in increasing order, each taking, among the
intervals begun and not yet ended, the one that ends first (earliest deadline) — a largest
matching (exchange argument: any matching can be rearranged to make the same choice). On the
circle the sweep starts at a point g that no J_j covers (then no interval crosses the cut and the
line result is exact); when the J_j cover the whole circle, every interval crossing the cut is
split in two (a relaxation: each piece may take a point, so the result stays an upper bound).
Cost O((N + M) log M) per bin; the bins are tried in order of their count bound and skipped
when that cannot beat the best matching found so far.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import TWO_PI, jit
from loc2d._typing import BoolArray, FloatArray, IntArray

# a run of heading bins no wider than this share of the narrowest landmark interval is not split
# further: widening every interval by it loosens the bound little (a coarser key, fewer sweeps)
RUN_STOP_FRACTION = 0.5


@jit
def _heap_push_min(h: FloatArray, size: int, v: float) -> int:  # pragma: no cover - jitted
    i = size
    h[i] = v
    while i > 0:
        p = (i - 1) // 2
        if h[p] <= h[i]:
            break
        h[p], h[i] = h[i], h[p]
        i = p
    return size + 1


@jit
def _heap_pop_min(h: FloatArray, size: int) -> int:  # pragma: no cover - jitted
    last = size - 1
    h[0] = h[last]
    i = 0
    while True:
        a = 2 * i + 1
        if a >= last:
            break
        if a + 1 < last and h[a + 1] < h[a]:
            a += 1
        if h[i] <= h[a]:
            break
        h[a], h[i] = h[i], h[a]
        i = a
    return last


@jit
def prepare_intervals(
    ls: FloatArray, hs: FloatArray, k: int, w: float, s_out: FloatArray, e_out: FloatArray
) -> tuple[int, float]:  # pragma: no cover - jitted
    """The intervals J_t = [ls_t − w, hs_t] (t < k; ``ls`` sorted ascending in [0, 2π),
    hs ≤ ls + 2π) cut at a point g of the circle none of them covers (else at 0, splitting those
    that cross it), shifted by −g and sorted by start into ``s_out``, ``e_out`` (k + the split
    pieces, ≤ 2k). Returns the count and g. O(k): widening every start alike keeps their order,
    so the normalised and the cut lists are rotations of ``ls``."""
    eps = 1e-9  # rounding: a point on an edge stays inside
    # normalised starts in [0, 2π): the first p0 (smallest) starts wrap to the end
    p0 = 0
    while p0 < k and ls[p0] - w - eps < 0.0:
        p0 += 1
    reach = -math.inf
    for t in range(k):
        add = TWO_PI if t < p0 else 0.0
        reach = max(reach, hs[t] + eps + add - TWO_PI)  # parts past 2π cover [0, e − 2π]
    g = -1.0
    cut = 0  # position (in the normalised order) of the first start after g
    for u in range(k):
        t = (p0 + u) % k
        add = TWO_PI if t < p0 else 0.0
        st = ls[t] - w - eps + add
        if st > reach:
            g = 0.5 * (max(reach, 0.0) + st)
            cut = u
            break
        reach = max(reach, hs[t] + eps + add)
    if g < 0.0 and reach < TWO_PI:
        g = 0.5 * (reach + TWO_PI)
        cut = k
    if g < 0.0:  # the circle is covered: cut at 0, split the crossing intervals (pieces first)
        c = 0
        for t in range(k):
            add = TWO_PI if t < p0 else 0.0
            if hs[t] + eps + add > TWO_PI:
                s_out[c] = 0.0
                e_out[c] = hs[t] + eps + add - TWO_PI
                c += 1
        for u in range(k):
            t = (p0 + u) % k
            add = TWO_PI if t < p0 else 0.0
            s_out[c] = ls[t] - w - eps + add
            e_out[c] = min(hs[t] + eps + add, TWO_PI)
            c += 1
        return c, 0.0
    # rotate by −g: the starts after g come first, then those before, 2π on
    for v in range(k):
        u = (cut + v) % k
        t = (p0 + u) % k
        add = TWO_PI if t < p0 else 0.0
        if v >= k - cut:
            add += TWO_PI
        s_out[v] = ls[t] - w - eps + add - g
        e_out[v] = hs[t] + eps + add - g
    return k, g


@jit
def match_count(
    s_iv: FloatArray, e_iv: FloatArray, c: int, al: FloatArray, shift: float, target: int,
    pts: FloatArray, heap: FloatArray,
) -> int:  # pragma: no cover - jitted
    """Largest matching of the points (α_i + shift) mod 2π (``al`` (N,) sorted ascending,
    shift ∈ [−4π, 4π]) into the sorted intervals [s_t, e_t] ⊂ [0, 2π] (t < c), by the
    earliest-deadline sweep; stops early once ``target`` cannot be reached, returning an upper
    bound of the matching below ``target``."""
    n = al.shape[0]
    # the shifted points mod 2π are a rotation of a sorted list: start at the drop
    first = 0
    prev = -1.0
    for i in range(n):
        x = al[i] + shift
        x -= TWO_PI * math.floor(x / TWO_PI)
        pts[i] = x
        if x < prev:
            first = i
        prev = x
    u = 0
    size = 0
    matched = 0
    for q in range(n):
        if matched + (n - q) < target:
            return int(matched + (n - q))  # still an upper bound of the matching, below target
        p = pts[(first + q) % n]
        while u < c and s_iv[u] <= p:
            size = _heap_push_min(heap, size, e_iv[u])
            u += 1
        while size > 0 and heap[0] < p:
            size = _heap_pop_min(heap, size)
        if size > 0:
            size = _heap_pop_min(heap, size)
            matched += 1
    return matched


@jit
def match_bound(
    lo: FloatArray, hi: FloatArray, k: int, al: FloatArray, allowed: BoolArray, counts: IntArray,
    thresh: int, s_iv: FloatArray, e_iv: FloatArray, pts: FloatArray, heap: FloatArray, nodes: IntArray,
) -> int:  # pragma: no cover - jitted
    """Largest matching over the allowed bins whose count bound ``counts`` (B,) reaches ``thresh``
    (module docstring); a value below ``thresh`` when none reaches it.

    Best-first over runs of bins: a run [q0, q0 + r) is bounded by the smaller of its largest count
    and the matching with the intervals widened by r bins (every heading of the run), evaluated
    lazily; the first evaluated run popped that is a single bin, or no wider than
    ``RUN_STOP_FRACTION`` of the narrowest interval, bounds every other. ``nodes`` (4B, 4) is
    scratch (q0, r, bound, evaluated); ``s_iv``, ``e_iv``, ``heap`` (2M,), ``pts`` (N,).
    """
    nb = counts.shape[0]
    b = TWO_PI / nb
    order = np.argsort(lo[:k])
    ls = lo[:k][order]
    hs = hi[:k][order]
    wmin = math.inf
    for t in range(k):
        wmin = min(wmin, hs[t] - ls[t])
    r_stop = max(1, int(RUN_STOP_FRACTION * wmin / b))
    size = 0
    q = 0
    while q < nb:
        if not (allowed[q] and counts[q] >= thresh):
            q += 1
            continue
        r = 0
        top = 0
        while q + r < nb and allowed[q + r] and counts[q + r] >= thresh:
            top = max(top, counts[q + r])
            r += 1
        size = _node_push(nodes, size, q, r, top, 0)
        q += r
    cap = nodes.shape[0]
    while size > 0:
        q0 = nodes[0, 0]
        r = nodes[0, 1]
        bd = int(nodes[0, 2])
        done = nodes[0, 3]
        if bd < thresh:
            return bd
        size = _node_pop(nodes, size)
        if done == 0:
            c, g = prepare_intervals(ls, hs, k, r * b, s_iv, e_iv)
            mc = match_count(s_iv, e_iv, c, al, q0 * b - g, thresh, pts, heap)
            if mc >= thresh:
                size = _node_push(nodes, size, q0, r, min(bd, mc), 1)
            continue
        if r <= r_stop:
            return bd
        if size + 2 > cap:
            return bd  # out of scratch: the run's bound stands
        h = r // 2
        top = 0
        for t in range(q0, q0 + h):
            top = max(top, counts[t])
        size = _node_push(nodes, size, q0, h, min(bd, top), 0)
        top = 0
        for t in range(q0 + h, q0 + r):
            top = max(top, counts[t])
        size = _node_push(nodes, size, q0 + h, r - h, min(bd, top), 0)
    return thresh - 1


@jit
def _node_push(nodes: IntArray, size: int, q0: int, r: int, bd: int, done: int) -> int:  # pragma: no cover
    """Max-heap of heading runs by bound, unevaluated first at ties."""
    i = size
    nodes[i, 0] = q0
    nodes[i, 1] = r
    nodes[i, 2] = bd
    nodes[i, 3] = done
    while i > 0:
        p = (i - 1) // 2
        if nodes[p, 2] > nodes[i, 2] or (nodes[p, 2] == nodes[i, 2] and nodes[p, 3] <= nodes[i, 3]):
            break
        for c in range(4):
            nodes[p, c], nodes[i, c] = nodes[i, c], nodes[p, c]
        i = p
    return size + 1


@jit
def _node_pop(nodes: IntArray, size: int) -> int:  # pragma: no cover - jitted
    last = size - 1
    for c in range(4):
        nodes[0, c] = nodes[last, c]
    i = 0
    while True:
        a = 2 * i + 1
        if a >= last:
            break
        if a + 1 < last and (
            nodes[a + 1, 2] > nodes[a, 2]
            or (nodes[a + 1, 2] == nodes[a, 2] and nodes[a + 1, 3] < nodes[a, 3])
        ):
            a += 1
        if nodes[i, 2] > nodes[a, 2] or (nodes[i, 2] == nodes[a, 2] and nodes[i, 3] <= nodes[a, 3]):
            break
        for c in range(4):
            nodes[a, c], nodes[i, c] = nodes[i, c], nodes[a, c]
        i = a
    return last
