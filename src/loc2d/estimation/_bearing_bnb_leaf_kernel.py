"""Leaf evaluation of the bearing branch-and-bound (`._bearing_bnb_kernel`): one posture per leaf
heading run, its pairings and the store of distinct hypotheses; the settings and counter layouts.

`evaluate` pairs each bearing with the landmark predicted nearest from the leaf's centre and
heading (tolerance: the leaf's extent), solves the posture (closed form + weighted Gauss-Newton,
`._bearings_kernel.weighted_solve`), re-pairs at the solved posture among the landmarks in range
and in sight with the extent halved per solve, completes the last pairing (a landmark that lost
its nearest bearing to another takes its nearest bearing left unpaired, `complete_pairs`) and
checks the result like a leaf of the interpretation tree (`._association_kernel.hypothesis`).
`store` keeps distinct postures.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit, wrap
from loc2d._kernels.visibility import blocked
from loc2d._typing import FloatArray, IntArray
from loc2d.estimation._association_kernel import HYP_OK, bound_one, hypothesis
from loc2d.estimation._bearings_kernel import weighted_solve

# layout of the settings array
P_BOUND_ALPHA = 0
P_EXTRA_POSITION = 1
P_EXTRA_HEADING = 2
P_SLACK = 3
P_MAX_RANGE = 4
P_LEAF = 5  # leaf side, m
P_MAX_BOXES = 6
P_K_REQ = 7
P_MARGIN = 8
P_DISTINCT_POS = 9
P_DISTINCT_HEAD = 10
P_X0 = 11  # root box corner and side
P_Y0 = 12
P_SIDE = 13
P_MAX_RUNS = 14  # heading runs evaluated per leaf
P_SCORE_SLACK = 15  # the score's tolerance in units of the bearing bound e_j
P_MATCH_MIN = 16  # bearings from which the matching bound is used
N_PARAMS = 17

# layout of the counters
C_BOXES = 0  # boxes whose bound was computed
C_LEAVES = 1  # leaf evaluations (heading runs)
C_HYPS = 2  # hypotheses stored
C_STATUS = 3
C_POPPED = 4
N_COUNTERS = 5


@jit
def associate(
    px: float, py: float, th: float, ext: float, hw: float, sight: bool, lm: FloatArray, radii: FloatArray,
    walls: FloatArray, al: FloatArray, params: FloatArray, assoc: IntArray, owner: IntArray, ores: FloatArray,
) -> int:  # pragma: no cover - jitted
    """Pair each bearing with the landmark predicted nearest to it from (px, py, th), one-to-one.

    Tolerance: slack · e_j + the angle of ``ext`` (position uncertainty, m) at the landmark's
    distance + ``hw`` (heading uncertainty, rad). ``sight``: only landmarks in range and not behind
    a wall. Returns the number of pairings (``assoc`` (N,), −1 unpaired).
    """
    n = al.shape[0]
    m = lm.shape[0]
    slack = params[P_SCORE_SLACK]
    for j in range(m):
        owner[j] = -1
    for i in range(n):
        assoc[i] = -1
    for j in range(m):
        dx = lm[j, 0] - px
        dy = lm[j, 1] - py
        d = math.sqrt(dx * dx + dy * dy)
        if sight and (d > params[P_MAX_RANGE] or blocked(px, py, lm[j, 0], lm[j, 1], walls, radii[j])):
            ores[j] = -1.0  # out of play
            continue
        tol = slack * bound_one(dx, dy, radii[j], params[P_BOUND_ALPHA], params[P_EXTRA_POSITION],
                                params[P_EXTRA_HEADING])  # fmt: skip
        tol += (math.asin(ext / d) if ext < d else math.pi) + hw
        pred = math.atan2(dy, dx) - th
        best_i = -1
        best_r = tol
        for i in range(n):
            r = abs(wrap(al[i] - pred))
            if r <= best_r:
                best_r = r
                best_i = i
        ores[j] = best_r
        owner[j] = best_i
    # one landmark per bearing: the landmark nearest in angle
    k = 0
    for i in range(n):
        best_j = -1
        best_r = math.inf
        for j in range(m):
            if owner[j] == i and ores[j] < best_r:
                best_r = ores[j]
                best_j = j
        assoc[i] = best_j
        k += best_j >= 0
    return k


@jit
def complete_pairs(
    pose: FloatArray, lm: FloatArray, radii: FloatArray, al: FloatArray, params: FloatArray, assoc: IntArray,
    owner: IntArray, ores: FloatArray,
) -> int:  # pragma: no cover - jitted
    """After `associate` (no extent): a landmark whose nearest bearing went to another landmark
    takes its nearest bearing still unpaired within its tolerance (augmenting paths of length
    one). Returns the pairings added."""
    n = al.shape[0]
    m = lm.shape[0]
    slack = params[P_SCORE_SLACK]
    paired = np.zeros(m, dtype=np.bool_)
    free = 0
    for i in range(n):
        if assoc[i] >= 0:
            paired[assoc[i]] = True
        else:
            free += 1
    added = 0
    for j in range(m):
        if free == 0:
            break
        if paired[j] or owner[j] < 0 or ores[j] < 0.0:
            continue  # paired, or no bearing within its tolerance, or out of play
        dx = lm[j, 0] - pose[0]
        dy = lm[j, 1] - pose[1]
        tol = slack * bound_one(dx, dy, radii[j], params[P_BOUND_ALPHA], params[P_EXTRA_POSITION],
                                params[P_EXTRA_HEADING])  # fmt: skip
        pred = math.atan2(dy, dx) - pose[2]
        best_i = -1
        best_r = tol
        for i in range(n):
            if assoc[i] < 0:
                r = abs(wrap(al[i] - pred))
                if r <= best_r:
                    best_r = r
                    best_i = i
        if best_i >= 0:
            assoc[best_i] = j
            paired[j] = True
            free -= 1
            added += 1
    return added


@jit
def evaluate(
    cx: float, cy: float, th: float, ext: float, hw: float, lm: FloatArray, radii: FloatArray,
    walls: FloatArray, al: FloatArray, prior_c: FloatArray, prior_p: FloatArray, params: FloatArray,
    hparams: FloatArray, assoc: IntArray, pose: FloatArray, owner: IntArray, ores: FloatArray,
) -> int:  # pragma: no cover - jitted
    """Posture and pairings of one leaf heading run (module docstring); the pairings, or 0."""
    k = associate(cx, cy, th, ext, hw, False, lm, radii, walls, al, params, assoc, owner, ores)
    pose[0] = cx
    pose[1] = cy
    pose[2] = th
    for it in range(4):
        if k < 3:
            return 0
        sel = np.flatnonzero(assoc >= 0)
        lm_sel = np.ascontiguousarray(lm[assoc[sel]])
        al_sel = np.ascontiguousarray(al[sel])
        e = np.empty(k)
        for q in range(k):
            e[q] = bound_one(lm_sel[q, 0] - pose[0], lm_sel[q, 1] - pose[1], radii[assoc[sel[q]]],
                             params[P_BOUND_ALPHA], params[P_EXTRA_POSITION],
                             params[P_EXTRA_HEADING])  # fmt: skip
        if not weighted_solve(lm_sel, al_sel, e, 3, pose, np.empty((3, k))):
            return 0
        shrink = 0.5 ** (it + 1) if it < 3 else 0.0  # the leaf's extent, halved per solve, then none
        k = associate(pose[0], pose[1], pose[2], ext * shrink, hw * shrink, True, lm, radii, walls, al,
                      params, assoc, owner, ores)  # fmt: skip
        if it == 3:
            k += complete_pairs(pose, lm, radii, al, params, assoc, owner, ores)
    if k < 3:
        return 0
    sel = np.flatnonzero(assoc >= 0)
    js = assoc[sel]
    res = (np.empty(3), np.empty((3, k)), np.empty(k), np.empty(0), np.empty(0))
    status = hypothesis(np.ascontiguousarray(lm[js]), np.ascontiguousarray(al[sel]), radii[js], lm, radii,
                        walls, prior_c, prior_p, hparams, res)  # fmt: skip
    if status != HYP_OK:
        return 0
    pose[:] = res[0]
    return k


@jit
def unseen_count(
    pose: FloatArray, assoc: IntArray, lm: FloatArray, walls: FloatArray, max_range: float
) -> int:  # pragma: no cover - jitted
    """Landmarks in range and in sight of the posture that no bearing is paired with."""
    used = np.zeros(lm.shape[0], dtype=np.bool_)
    for i in range(assoc.shape[0]):
        if assoc[i] >= 0:
            used[assoc[i]] = True
    c = 0
    for j in range(lm.shape[0]):
        if used[j]:
            continue
        dx = lm[j, 0] - pose[0]
        dy = lm[j, 1] - pose[1]
        if math.sqrt(dx * dx + dy * dy) <= max_range and not blocked(
            pose[0], pose[1], lm[j, 0], lm[j, 1], walls, 0.0
        ):
            c += 1
    return c


@jit
def store(
    pose: FloatArray, assoc: IntArray, k: int, unseen: int, params: FloatArray, out_pose: FloatArray,
    out_k: IntArray, out_unseen: IntArray, out_assoc: IntArray, counters: IntArray,
) -> None:  # pragma: no cover - jitted
    """Keep a hypothesis: merged with a stored one at the same posture (the better kept), else
    added (replacing the worst when the store is full and it is better)."""
    h = counters[C_HYPS]
    for q in range(h):
        dp = math.hypot(out_pose[q, 0] - pose[0], out_pose[q, 1] - pose[1])
        if dp <= params[P_DISTINCT_POS] and abs(wrap(out_pose[q, 2] - pose[2])) <= params[P_DISTINCT_HEAD]:
            if k > out_k[q] or (k == out_k[q] and unseen < out_unseen[q]):
                out_pose[q] = pose
                out_k[q] = k
                out_unseen[q] = unseen
                out_assoc[q] = assoc
            return
    if h < out_k.shape[0]:
        slot = h
        counters[C_HYPS] = h + 1
    else:
        slot = 0
        for q in range(1, h):
            if out_k[q] < out_k[slot] or (out_k[q] == out_k[slot] and out_unseen[q] > out_unseen[slot]):
                slot = q
        if not (k > out_k[slot] or (k == out_k[slot] and unseen < out_unseen[slot])):
            return
    out_pose[slot] = pose
    out_k[slot] = k
    out_unseen[slot] = unseen
    out_assoc[slot] = assoc
