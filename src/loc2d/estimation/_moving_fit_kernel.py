"""Compiled fit, association and storage of the motion-aware initialisation's hypotheses.

`fit` (weighted Gauss-Newton on the offset rays of `loc2d.estimation._moving_init_kernel`),
`fit_within` (drop the pairing farthest outside its bound until all fit), `associate` (every bearing
through the landmark cell grid, gated from its own sensor pose) and `record` (keep distinct
hypotheses). The settings and counters layouts live here.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit, wrap
from loc2d._typing import FloatArray, IntArray

# layout of the settings array
Q_BOUND_ALPHA = 0
Q_SLACK = 1  # residuals within slack × bound
Q_RANGE = 2  # detection range, m
Q_MARGIN = 3  # range margin (landmark bound, offsets), m
Q_TOL = 4  # heading bin width of the vote, rad
Q_MIN_VOTES = 5
Q_MIN_PAIRINGS = 6  # pairings a recorded hypothesis needs
Q_PRIOR_X = 7
Q_PRIOR_Y = 8
Q_PRIOR_R = 9
Q_MAX_NODES = 10
Q_SAME_POSITION = 11  # two hypotheses closer than this (m) and Q_SAME_HEADING (rad) are one
Q_SAME_HEADING = 12
N_QPARAMS = 13

# layout of the counters array
K_HYPOTHESES = 0
K_NODES = 1
K_CANDIDATES = 2
K_ABORTED = 3
K_OVERFLOW = 4
N_KCOUNTERS = 5


@jit
def bound_at(
    lx: float, ly: float, sx: float, sy: float, radius: float, off_err: float, head_err: float,
    bound_alpha: float,
) -> float:  # pragma: no cover - jitted
    """Bearing bound at sensor position s for landmark L: δα + landmark and offset errors seen
    from s + the offset's heading error, rad."""
    d = math.hypot(lx - sx, ly - sy)
    ratio = (radius + off_err) / max(d, 1e-12)
    return bound_alpha + head_err + (math.asin(ratio) if ratio < 1.0 else math.pi)


@jit
def offset_bearing(
    px: float, py: float, psi: float, lx: float, ly: float, ox: float, oy: float
) -> tuple[float, float, float, float]:  # pragma: no cover - jitted
    """Predicted β (direction in the reference frame) of landmark L from the sensor at offset
    (ox, oy) of the reference posture (px, py, ψ), and its gradient in (px, py, ψ)."""
    co = math.cos(psi)
    si = math.sin(psi)
    dx = lx - (px + co * ox - si * oy)
    dy = ly - (py + si * ox + co * oy)
    r2 = max(dx * dx + dy * dy, 1e-300)
    g0 = dy / r2
    g1 = -dx / r2
    return math.atan2(dy, dx) - psi, g0, g1, g0 * (-si * ox - co * oy) + g1 * (co * ox - si * oy) - 1.0


@jit
def fit(
    lm: FloatArray, radii: FloatArray, al: FloatArray, off: FloatArray, off_err: FloatArray,
    head_err: FloatArray, assoc: IntArray, bound_alpha: float, pose: FloatArray, cov: FloatArray,
    e: FloatArray, iters: int,
) -> bool:  # pragma: no cover - jitted
    """Weighted Gauss-Newton on the offset rays of the pairings in ``assoc`` (bounds recomputed at
    each iterate, weights 1/e²). Writes ``pose`` (3,), ``cov`` = (Jᵀ W J)⁻¹ (3, 3) and ``e`` (n,);
    False when the normal matrix is singular."""
    n = al.shape[0]
    for _ in range(iters):
        co = math.cos(pose[2])
        si = math.sin(pose[2])
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        b0 = b1 = b2 = 0.0
        for i in range(n):
            j = assoc[i]
            if j < 0:
                continue
            sx = pose[0] + co * off[i, 0] - si * off[i, 1]
            sy = pose[1] + si * off[i, 0] + co * off[i, 1]
            dx = lm[j, 0] - sx
            dy = lm[j, 1] - sy
            r2 = dx * dx + dy * dy
            if r2 < 1e-18:
                return False
            ei = bound_at(lm[j, 0], lm[j, 1], sx, sy, radii[j], off_err[i], head_err[i], bound_alpha)
            e[i] = ei
            w = 1.0 / (ei * ei)
            pred, j0, j1, j2 = offset_bearing(pose[0], pose[1], pose[2], lm[j, 0], lm[j, 1], off[i, 0],
                                              off[i, 1])  # fmt: skip
            r = wrap(al[i] - pred)
            a00 += w * j0 * j0
            a01 += w * j0 * j1
            a02 += w * j0 * j2
            a11 += w * j1 * j1
            a12 += w * j1 * j2
            a22 += w * j2 * j2
            b0 += w * j0 * r
            b1 += w * j1 * r
            b2 += w * j2 * r
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        det = a00 * c00 + a01 * c01 + a02 * c02
        if not det > 1e-300 or not math.isfinite(det):
            return False
        c11 = a00 * a22 - a02 * a02
        c12 = a01 * a02 - a00 * a12
        c22 = a00 * a11 - a01 * a01
        cov[0, 0] = c00 / det
        cov[0, 1] = cov[1, 0] = c01 / det
        cov[0, 2] = cov[2, 0] = c02 / det
        cov[1, 1] = c11 / det
        cov[1, 2] = cov[2, 1] = c12 / det
        cov[2, 2] = c22 / det
        pose[0] += cov[0, 0] * b0 + cov[0, 1] * b1 + cov[0, 2] * b2
        pose[1] += cov[1, 0] * b0 + cov[1, 1] * b1 + cov[1, 2] * b2
        pose[2] = wrap(pose[2] + cov[2, 0] * b0 + cov[2, 1] * b1 + cov[2, 2] * b2)
    return True


@jit
def worst_outside(
    lm: FloatArray, al: FloatArray, off: FloatArray, assoc: IntArray, pose: FloatArray, e: FloatArray,
    slack: float,
) -> int:  # pragma: no cover - jitted
    """The pairing whose residual exceeds ``slack`` × its bound the most (−1: all fit)."""
    co = math.cos(pose[2])
    si = math.sin(pose[2])
    worst = -1
    worst_r = 1.0
    for i in range(al.shape[0]):
        j = assoc[i]
        if j < 0:
            continue
        sx = pose[0] + co * off[i, 0] - si * off[i, 1]
        sy = pose[1] + si * off[i, 0] + co * off[i, 1]
        r = abs(wrap(al[i] - (math.atan2(lm[j, 1] - sy, lm[j, 0] - sx) - pose[2]))) / (slack * e[i])
        if r > worst_r:
            worst_r = r
            worst = i
    return worst


@jit
def fit_within(
    lm: FloatArray, radii: FloatArray, al: FloatArray, off: FloatArray, off_err: FloatArray,
    head_err: FloatArray, assoc: IntArray, params: FloatArray, pose: FloatArray, cov: FloatArray,
    e: FloatArray, min_k: int,
) -> int:  # pragma: no cover - jitted
    """`fit`, dropping the worst pairing outside its bound until all fit; the pairings kept (0 when
    fewer than ``min_k`` (≥ 3) remain or the geometry is degenerate)."""
    n = al.shape[0]
    for _ in range(n):
        k = 0
        for i in range(n):
            if assoc[i] >= 0:
                k += 1
        if k < max(3, min_k):
            return 0
        if not fit(lm, radii, al, off, off_err, head_err, assoc, params[Q_BOUND_ALPHA], pose, cov, e, 4):
            return 0
        w = worst_outside(lm, al, off, assoc, pose, e, params[Q_SLACK])
        if w < 0:
            return k
        assoc[w] = -1
    return 0


@jit
def associate(
    lm: FloatArray, radii: FloatArray, cell_ptr: IntArray, cell_idx: IntArray, grid: FloatArray,
    al: FloatArray, off: FloatArray, off_err: FloatArray, head_err: FloatArray, sweep: IntArray,
    params: FloatArray, pose: FloatArray, cov: FloatArray, k_fit: int, assoc: IntArray, ratio: FloatArray,
) -> int:  # pragma: no cover - jitted
    """Pair every bearing with the one landmark whose predicted bearing from the bearing's sensor
    pose lies within its gate, slack × bound + √(k gᵀ C g) (the spread of the fitted posture over its
    ``k_fit`` pairings, C = ``cov``); a bearing with two landmarks in its gate stays unpaired, and a
    landmark claimed by two bearings of one sweep goes to the one nearer to its prediction. Returns
    the number of pairings. ``ratio`` (n,) is work space."""
    n = al.shape[0]
    slack = params[Q_SLACK]
    reach = params[Q_RANGE] + params[Q_MARGIN]
    cs = grid[2]
    nx = int(grid[3])
    ny = int(grid[4])
    co = math.cos(pose[2])
    si = math.sin(pose[2])
    for i in range(n):
        assoc[i] = -1
        ratio[i] = np.inf
        sx = pose[0] + co * off[i, 0] - si * off[i, 1]
        sy = pose[1] + si * off[i, 0] + co * off[i, 1]
        dsx = -si * off[i, 0] - co * off[i, 1]
        dsy = co * off[i, 0] - si * off[i, 1]
        ix0 = max(0, math.floor((sx - reach - grid[0]) / cs))
        ix1 = min(nx - 1, math.floor((sx + reach - grid[0]) / cs))
        iy0 = max(0, math.floor((sy - reach - grid[1]) / cs))
        iy1 = min(ny - 1, math.floor((sy + reach - grid[1]) / cs))
        n_in = 0
        for iy in range(iy0, iy1 + 1):
            for ix in range(ix0, ix1 + 1):
                c = iy * nx + ix
                for q in range(cell_ptr[c], cell_ptr[c + 1]):
                    j = cell_idx[q]
                    dx = lm[j, 0] - sx
                    dy = lm[j, 1] - sy
                    r2 = dx * dx + dy * dy
                    if not r2 <= reach * reach or r2 <= 1e-18:
                        continue
                    dev = abs(wrap(al[i] - (math.atan2(dy, dx) - pose[2])))
                    if dev > 0.2:
                        continue
                    g0 = dy / r2
                    g1 = -dx / r2
                    g2 = g0 * dsx + g1 * dsy - 1.0
                    sp = (g0 * (cov[0, 0] * g0 + cov[0, 1] * g1 + cov[0, 2] * g2)
                          + g1 * (cov[1, 0] * g0 + cov[1, 1] * g1 + cov[1, 2] * g2)
                          + g2 * (cov[2, 0] * g0 + cov[2, 1] * g1 + cov[2, 2] * g2))  # fmt: skip
                    width = slack * bound_at(lm[j, 0], lm[j, 1], sx, sy, radii[j], off_err[i], head_err[i],
                                             params[Q_BOUND_ALPHA]) + math.sqrt(max(k_fit * sp, 0.0))
                    if dev <= width:
                        n_in += 1
                        if dev / width < ratio[i]:
                            ratio[i] = dev / width
                            assoc[i] = j
        if n_in > 1:
            assoc[i] = -1
    # one landmark per sweep: the nearer bearing keeps it
    cnt = 0
    for i in range(n):
        j = assoc[i]
        if j < 0:
            continue
        for i2 in range(i + 1, n):
            if assoc[i2] == j and sweep[i2] == sweep[i]:
                if ratio[i2] < ratio[i]:
                    assoc[i] = -1
                    break
                assoc[i2] = -1
        if assoc[i] >= 0:
            cnt += 1
    return cnt


@jit
def record(
    pose: FloatArray, k: int, assoc: IntArray, params: FloatArray, out_pose: FloatArray, out_k: IntArray,
    out_assoc: IntArray, counters: IntArray,
) -> None:  # pragma: no cover - jitted
    """Keep a hypothesis: merged with a stored one at the same posture (the larger k wins), else
    appended, else in place of the stored one with the fewest pairings (overflow counted)."""
    nh = counters[K_HYPOTHESES]
    cap = out_k.shape[0]
    worst = -1
    for q in range(nh):
        if (abs(out_pose[q, 0] - pose[0]) < params[Q_SAME_POSITION]
                and abs(out_pose[q, 1] - pose[1]) < params[Q_SAME_POSITION]
                and abs(wrap(out_pose[q, 2] - pose[2])) < params[Q_SAME_HEADING]):  # fmt: skip
            if k > out_k[q]:
                out_pose[q] = pose
                out_k[q] = k
                out_assoc[q] = assoc
            return
        if worst < 0 or out_k[q] < out_k[worst]:
            worst = q
    q = nh
    if nh >= cap:
        counters[K_OVERFLOW] += 1
        if out_k[worst] >= k:
            return
        q = worst
    else:
        counters[K_HYPOTHESES] = nh + 1
    out_pose[q] = pose
    out_k[q] = k
    out_assoc[q] = assoc


