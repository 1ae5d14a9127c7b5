"""Compiled per-event kernel of the set-membership tracker (Hanebeck & Schmidt §4, Fig. 3).

One implementation of a bearing event — propagation (eqs. (9)–(14)), association, measurement strip
(eqs. (18)–(23)) and fusion (eqs. (24)–(30)) — used by both the single-step and the whole-track front
ends of `loc2d.estimation.set_membership`; the geometric operations it chains are in
`loc2d.estimation._set_membership_ops`. Settings travel in one float64 array laid out by the
``P_*`` indices (built by `TrackerConfig.kernel_params`); event outcomes are the ``ST_*`` codes that
`EventStatus` names.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from loc2d._kernels.core import jit, wrap
from loc2d._typing import BoolArray, FloatArray, IntArray
from loc2d.estimation._set_membership_ops import (
    associate,
    bearing_change,
    is_unbounded,
    propagate,
    range_strip_arrays,
    strip_arrays,
)
from loc2d.sets._kernels import CASE_INCONSISTENT, CASE_NO_REDUCTION, strip_fusion

# event outcomes (`loc2d.estimation.set_membership.EventStatus` names them)
ST_FUSED = 0
ST_NO_REDUCTION = 1
ST_AMBIGUOUS = 2
ST_SKIPPED = 3
ST_INCONSISTENT = 4
ST_LOST = 5
ST_REINITIALIZED = 6
ST_UNCONFIRMED = 7
ST_UNBOUNDED = 8

# temporal-consistency modes
TEMPORAL_OFF = 0
TEMPORAL_CHECK = 1
TEMPORAL_CONFIRM = 2

# layout of the packed settings array
P_BOUND_ALPHA = 0
P_SIZE = 1
P_CRITERION = 2
P_WEIGHTING = 3
P_STEEPNESS = 4
P_MIDPOINT = 5
P_CLIP = 6
P_ITERATIONS = 7
P_MARGIN = 8
P_MAX_RANGE = 9
P_MAX_INCONSISTENT = 10
P_LOST_RATE = 11
P_LOST_BETA = 12
P_TEMPORAL = 13
P_TEMPORAL_MARGIN = 14
P_TEMPORAL_MAX_AGE = 15
P_BOUND_RANGE = 16  # δρ = P_BOUND_RANGE + P_BOUND_RANGE_REL · ρ (range–bearing tracks)
P_BOUND_RANGE_REL = 17
N_PARAMS = 18

_XY = np.array([0, 1], dtype=np.intp)


@jit
def fuse(
    pred_c: FloatArray,
    pred_p: FloatArray,
    alpha: float,
    lx: float,
    ly: float,
    shape_lm: FloatArray,
    params: FloatArray,
) -> tuple[FloatArray, FloatArray, int, float, float]:  # pragma: no cover - jitted
    """Fusion (24)–(30) with optional relinearisation; returns (ẑ^E, C^E, case, CM, λ)."""
    bound_alpha = params[P_BOUND_ALPHA]
    margin = params[P_MARGIN] > 0.0
    crit = int(params[P_CRITERION])
    weighting = int(params[P_WEIGHTING])
    steepness = params[P_STEEPNESS]
    midpoint = params[P_MIDPOINT]
    clip = params[P_CLIP] > 0.0
    n_iter = int(params[P_ITERATIONS])
    lin = pred_c
    out_c = pred_c
    out_p = pred_p
    case = CASE_NO_REDUCTION
    cm = 1.0
    lam = 0.0
    for _ in range(n_iter):
        a, b, _ = strip_arrays(lin, pred_c, pred_p, alpha, lx, ly, shape_lm, bound_alpha, margin)
        out_c, out_p, lam, _, case, cm = strip_fusion(
            pred_c, pred_p, a, b, crit, _XY, weighting, steepness, midpoint, clip, -1.0
        )
        if case in (CASE_INCONSISTENT, CASE_NO_REDUCTION):
            break
        lin = out_c
    return out_c, out_p, case, cm, lam


@jit
def new_references(n_landmarks: int) -> tuple[
    BoolArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray
]:  # pragma: no cover - jitted
    """Per-landmark reference bearings of the temporal test: (has, α, t, centre, shape, cum, bounds)."""
    return (
        np.zeros(n_landmarks, dtype=np.bool_),
        np.zeros(n_landmarks),
        np.zeros(n_landmarks),
        np.zeros((n_landmarks, 3)),
        np.zeros((n_landmarks, 3, 3)),
        np.zeros((n_landmarks, 3)),
        np.zeros((n_landmarks, 3)),  # cumulative heading bound, position bound, path length
    )


# `classify`, `conclude` and `event` are inlined into their callers at numba's level (≈ 5 % of the
# per-event time: the tuples of arrays they pass and return stay in registers).

#: `classify`: associated to one landmark, ready for the temporal test and the fusion
PENDING = -1


@njit(cache=True, inline="always")
def classify(
    pc: FloatArray,
    pp: FloatArray,
    alpha: float,
    usable: bool,
    next_alpha: float,
    lm_pos: FloatArray,
    lm_shape: FloatArray,
    walls: FloatArray,
    params: FloatArray,
    rho: float = math.nan,
) -> tuple[int, int, bool]:  # pragma: no cover - jitted
    """Association of a bearing with the predicted set: (status or `PENDING`, landmark, duplicate).

    ``usable`` is False for a bearing skipped beforehand (too close to a neighbour of its scan).
    ``next_alpha`` is the next bearing when it belongs to the same scan and lies within the duplicate
    window (NaN otherwise): if it associates to the same landmark, this one is ambiguous and the
    duplicate flag tells the caller to skip the next one too.
    """
    if not usable or not math.isfinite(alpha):
        return ST_SKIPPED, -1, False
    if is_unbounded(pp):
        return ST_UNBOUNDED, -1, False
    bound_alpha = params[P_BOUND_ALPHA]
    margin = params[P_MARGIN] > 0.0
    max_range = params[P_MAX_RANGE]
    b_rho = params[P_BOUND_RANGE] + params[P_BOUND_RANGE_REL] * rho if math.isfinite(rho) else 0.0
    jj, n_cand = associate(pc, pp, alpha, lm_pos, lm_shape, walls, bound_alpha, margin, max_range, rho, b_rho)
    if n_cand == 0:
        return ST_INCONSISTENT, -1, False
    if jj < 0:
        return ST_AMBIGUOUS, -1, False
    if math.isfinite(next_alpha):
        j2, _ = associate(pc, pp, next_alpha, lm_pos, lm_shape, walls, bound_alpha, margin, max_range)
        if j2 == jj:
            return ST_AMBIGUOUS, -1, True
    return PENDING, jj, False


@njit(cache=True, inline="always")
def conclude(
    pc: FloatArray,
    pp: FloatArray,
    alpha: float,
    jj: int,
    lm_pos: FloatArray,
    lm_shape: FloatArray,
    params: FloatArray,
    rho: float = math.nan,
) -> tuple[FloatArray, FloatArray, int, int, float]:  # pragma: no cover - jitted
    """Fuse the bearing associated to landmark ``jj``: (ẑ^E, C^E, status, landmark or −1, CM); a finite
    range ``rho`` is fused after it (its strip, the same fusion; skipped if it contradicts the set)."""
    nc, npp, case, cm, _ = fuse(pc, pp, alpha, lm_pos[jj, 0], lm_pos[jj, 1], lm_shape[jj], params)
    if case == CASE_INCONSISTENT:
        return pc, pp, ST_INCONSISTENT, -1, 0.0
    if math.isfinite(rho):
        b_rho = params[P_BOUND_RANGE] + params[P_BOUND_RANGE_REL] * rho
        a, b, e_max = range_strip_arrays(nc, nc, npp, rho, lm_pos[jj, 0], lm_pos[jj, 1], lm_shape[jj], b_rho,
                                         params[P_MARGIN] > 0.0)  # fmt: skip
        if math.isfinite(e_max):
            rc, rp, _, _, rcase, _ = strip_fusion(
                nc, npp, a, b, int(params[P_CRITERION]), _XY, int(params[P_WEIGHTING]), params[P_STEEPNESS],
                params[P_MIDPOINT], params[P_CLIP] > 0.0, -1.0,
            )
            if rcase != CASE_INCONSISTENT:
                nc, npp = rc, rp
    nc[2] = wrap(nc[2])  # keep ψ wrapped
    return nc, npp, ST_NO_REDUCTION if case == CASE_NO_REDUCTION else ST_FUSED, jj, cm


@jit
def step(
    center: FloatArray,
    shape: FloatArray,
    dz: FloatArray,
    shape_dz: FloatArray,
    alpha: float,
    lm_pos: FloatArray,
    lm_shape: FloatArray,
    walls: FloatArray,
    params: FloatArray,
) -> tuple[FloatArray, FloatArray, int, int, float]:  # pragma: no cover - jitted
    """A lone event: propagate, `classify`, `conclude` (no scan neighbours, no temporal test)."""
    pc, pp = propagate(center, shape, dz, shape_dz, int(params[P_SIZE]), params[P_MARGIN] > 0.0)
    status, jj, _ = classify(pc, pp, alpha, True, math.nan, lm_pos, lm_shape, walls, params)
    if status != PENDING:
        return pc, pp, status, -1, 0.0
    return conclude(pc, pp, alpha, jj, lm_pos, lm_shape, params)


@njit(cache=True, inline="always")
def event(
    center: FloatArray,
    shape: FloatArray,
    dz: FloatArray,
    shape_dz: FloatArray,
    alpha: float,
    usable: bool,
    next_alpha: float,
    stamp: float,
    lm_pos: FloatArray,
    lm_shape: FloatArray,
    walls: FloatArray,
    params: FloatArray,
    refs: tuple[BoolArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    cum: FloatArray,
    cw: FloatArray,
    rho: float = math.nan,
) -> tuple[FloatArray, FloatArray, int, int, float, bool]:  # pragma: no cover - jitted
    """One event of a track: `step` plus the temporal test. Returns (ẑ, C, status, landmark, CM, dup).

    With the temporal test on, ``refs`` (from `new_references`) and the dead-reckoning accumulators
    ``cum`` (pose since the track segment's start) and ``cw`` (its bounds) are updated in place.
    """
    temporal = int(params[P_TEMPORAL])
    pc, pp = propagate(center, shape, dz, shape_dz, int(params[P_SIZE]), params[P_MARGIN] > 0.0)
    if temporal != TEMPORAL_OFF:
        co = math.cos(cum[2])
        si = math.sin(cum[2])
        cum[0] += co * dz[0] - si * dz[1]
        cum[1] += si * dz[0] + co * dz[1]
        cum[2] += dz[2]
        cw[0] += math.sqrt(max(shape_dz[2, 2], 0.0))
        cw[1] += math.sqrt(max(shape_dz[0, 0] + shape_dz[1, 1], 0.0))
        cw[2] += math.hypot(dz[0], dz[1])
    status, jj, dup = classify(pc, pp, alpha, usable, next_alpha, lm_pos, lm_shape, walls, params, rho)
    if status != PENDING:
        return pc, pp, status, -1, 0.0, dup
    if temporal != TEMPORAL_OFF:
        has_ref, ref_alpha, ref_t, ref_c, ref_p, ref_cum, ref_w = refs
        confirmed = temporal == TEMPORAL_CHECK
        if has_ref[jj] and stamp - ref_t[jj] <= params[P_TEMPORAL_MAX_AGE]:
            r_lm = math.sqrt(max(lm_shape[jj, 0, 0] + lm_shape[jj, 1, 1], 0.0))
            pred, tol = bearing_change(
                ref_c[jj], ref_p[jj], ref_alpha[jj], ref_cum[jj], cum, cw[0] - ref_w[jj, 0],
                cw[1] - ref_w[jj, 1], cw[2] - ref_w[jj, 2], lm_pos[jj, 0], lm_pos[jj, 1], r_lm,
                params[P_BOUND_ALPHA], params[P_TEMPORAL_MARGIN],
            )
            confirmed = abs(wrap(alpha - pred)) <= tol
        has_ref[jj] = True
        ref_alpha[jj] = alpha
        ref_t[jj] = stamp
        ref_c[jj] = pc
        ref_p[jj] = pp
        ref_cum[jj] = cum
        ref_w[jj] = cw
        if not confirmed:
            return pc, pp, ST_UNCONFIRMED, -1, 0.0, False
    c, p, status, j, cm = conclude(pc, pp, alpha, jj, lm_pos, lm_shape, params, rho)
    return c, p, status, j, cm, False


@jit
def repeat_step(
    n: int,
    center: FloatArray,
    shape: FloatArray,
    dz: FloatArray,
    shape_dz: FloatArray,
    alpha: float,
    lm_pos: FloatArray,
    lm_shape: FloatArray,
    walls: FloatArray,
    params: FloatArray,
) -> float:  # pragma: no cover - jitted
    """Benchmark helper: ``n`` identical `step` calls from the same state inside compiled code."""
    acc = 0.0
    for _ in range(n):
        _c, p, status, j, cm = step(center, shape, dz, shape_dz, alpha, lm_pos, lm_shape, walls, params)
        acc += p[0, 0] + status + j + cm
    return acc


@jit
def track_segment(
    center: FloatArray,
    shape: FloatArray,
    start: int,
    alphas: FloatArray,
    usable: BoolArray,
    next_close: BoolArray,
    dz: FloatArray,
    shape_dz: FloatArray,
    stamps: FloatArray,
    lm_pos: FloatArray,
    lm_shape: FloatArray,
    walls: FloatArray,
    params: FloatArray,
    out: tuple[FloatArray, FloatArray, IntArray, IntArray, FloatArray],
    ranges: FloatArray,
) -> int:  # pragma: no cover - jitted
    """Run `event` from ``start`` into ``out`` = (centres, shapes, status, landmark, CM); ``ranges``
    (K,) the range of each bearing (NaN: none; a range–bearing track).

    Returns the index where the tracker got lost (status `ST_LOST`), or len(alphas): lost when a
    bearing meets a saturated (unbounded) set, after
    ``P_MAX_INCONSISTENT`` consecutive inconsistent events, or when the exponentially weighted
    rate (factor ``P_LOST_BETA``) of inconsistent among associated-or-inconsistent events exceeds
    ``P_LOST_RATE``. ``next_close[k]``: bearing k+1 is of the same scan and within the duplicate
    window. Reference bearings of the temporal test live in this call only (a re-initialisation
    starts afresh).
    """
    out_c, out_p, out_status, out_lm, out_cm = out
    max_inconsistent = int(params[P_MAX_INCONSISTENT])
    lost_rate = params[P_LOST_RATE]
    lost_beta = params[P_LOST_BETA]
    refs = new_references(lm_pos.shape[0])
    cum = np.zeros(3)
    cw = np.zeros(3)
    c = center.copy()
    p = shape.copy()
    n_bad = 0
    rate = 0.0
    n_seen = 0
    skip_next = False
    n_all = alphas.shape[0]
    for k in range(start, n_all):
        nxt = alphas[k + 1] if next_close[k] and k + 1 < n_all else math.nan
        c, p, status, j, cm, dup = event(
            c, p, dz[k], shape_dz[k], alphas[k], usable[k] and not skip_next, nxt, stamps[k], lm_pos,
            lm_shape, walls, params, refs, cum, cw, ranges[k],
        )
        if skip_next:
            status = ST_AMBIGUOUS
        skip_next = dup
        out_c[k] = c
        out_p[k] = p
        out_status[k] = status
        out_lm[k] = j
        out_cm[k] = cm
        if status == ST_INCONSISTENT:
            n_bad += 1
        elif status in (ST_FUSED, ST_NO_REDUCTION):
            n_bad = 0
        if status in (ST_FUSED, ST_NO_REDUCTION, ST_INCONSISTENT):
            n_seen += 1
            rate = (1.0 - lost_beta) * rate + lost_beta * (1.0 if status == ST_INCONSISTENT else 0.0)
        if (
            status == ST_UNBOUNDED
            or n_bad >= max_inconsistent
            or (n_seen >= 2.0 / lost_beta and rate > lost_rate)
        ):
            out_status[k] = ST_LOST
            return k
    return int(n_all)
