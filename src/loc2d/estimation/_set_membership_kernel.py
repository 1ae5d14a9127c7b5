"""Compiled per-event kernel of the set-membership tracker (Hanebeck & Schmidt §4, Fig. 3).

One implementation of a bearing event — propagation (eqs. (9)–(14)), association, measurement strip
(eqs. (18)–(23)) and fusion (eqs. (24)–(30)) — used by both the single-step and the whole-track front
ends of `loc2d.estimation.set_membership`. Settings travel in one float64 array laid out by the
``P_*`` indices (built by `TrackerConfig.kernel_params`); event outcomes are the ``ST_*`` codes that
`EventStatus` names.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit, wrap
from loc2d._kernels.linalg import congruence
from loc2d._kernels.visibility import blocked
from loc2d._typing import BoolArray, FloatArray, IntArray
from loc2d.sets._kernels import (
    CASE_INCONSISTENT,
    CASE_NO_REDUCTION,
    minkowski_shape,
    strip_fusion,
)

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
N_PARAMS = 16

_XY = np.array([0, 1], dtype=np.intp)

#: A set whose heading variance term C_ψψ reaches (2π)² bounds no heading at all; beyond it the
#: linearised propagation feeds on itself (the heading remainder inflates the position, which
#: inflates κ's scaling of the heading) and overflows. Such a set is saturated to `unbounded_shape`.
HEADING_SATURATION = (2.0 * math.pi) ** 2


@jit
def unbounded_shape() -> FloatArray:  # pragma: no cover - jitted
    """The shape of a saturated (unbounded) set: +inf on the diagonal, as `Ellipsoid.unbounded`."""
    out = np.zeros((3, 3))
    for i in range(3):
        out[i, i] = math.inf
    return out


@jit
def is_unbounded(shape: FloatArray) -> bool:  # pragma: no cover - jitted
    """Whether a posture set's shape is saturated (heading beyond `HEADING_SATURATION`, or not finite)."""
    return not (shape[2, 2] < HEADING_SATURATION and shape[0, 0] + shape[1, 1] < math.inf)


@jit
def propagate(
    center: FloatArray, shape: FloatArray, dz: FloatArray, shape_dz: FloatArray, size: int, margin: bool
) -> tuple[FloatArray, FloatArray]:  # pragma: no cover - jitted
    """Eqs. (9)–(14) with κ by ``size``; returns (ẑ^P, C^P).

    A saturated input stays saturated (only its centre moves); a result that saturates is returned
    as `unbounded_shape` instead of overflowing.
    """
    psi = center[2]
    c, s = math.cos(psi), math.sin(psi)
    b = np.zeros((3, 3))
    b[0, 0] = c
    b[0, 1] = -s
    b[1, 0] = s
    b[1, 1] = c
    b[2, 2] = 1.0
    dxw = c * dz[0] - s * dz[1]
    dyw = s * dz[0] + c * dz[1]
    new_c = np.empty(3)
    new_c[0] = center[0] + dxw
    new_c[1] = center[1] + dyw
    new_c[2] = center[2] + dz[2]
    if is_unbounded(shape):
        return new_c, unbounded_shape()
    # eq. (12): J^E with (x̂^P − x̂^E, ŷ^P − ŷ^E) = B̂ ẑ^Δ
    j = np.eye(3)
    j[0, 2] = -dyw
    j[1, 2] = dxw
    xi = congruence(j, shape)
    gamma = congruence(b, shape_dz)
    if margin:
        # remainder of linearising B(ψ) z^Δ over the set: ½ wψ² ‖ẑ^Δ_xy‖ + wψ ‖z^Δ − ẑ^Δ‖_xy
        w_psi = math.sqrt(max(shape[2, 2], 0.0))
        w_dz = math.sqrt(max(shape_dz[0, 0] + shape_dz[1, 1], 0.0))
        r_lin = 0.5 * w_psi * w_psi * math.hypot(dz[0], dz[1]) + w_psi * w_dz
        if r_lin > 0.0:
            # Γ ⊕ disc(r_lin) bounded with the trace-optimal κ (the disc lies in diag(2r², 2r², 0))
            t_g = math.sqrt(max(gamma[0, 0] + gamma[1, 1] + gamma[2, 2], 0.0))
            t_e = 2.0 * r_lin
            kap = min(max(t_e / (t_g + t_e), 1e-12), 1.0 - 1e-12)
            f = 1.0 / (1.0 - kap)
            for i in range(3):
                for m in range(3):
                    gamma[i, m] *= f
            gamma[0, 0] += 2.0 * r_lin * r_lin / kap
            gamma[1, 1] += 2.0 * r_lin * r_lin / kap
    new_p, _ = minkowski_shape(xi, gamma, size, _XY, 2)
    if is_unbounded(new_p):
        return new_c, unbounded_shape()
    return new_c, new_p


@jit
def bearing_strip(
    lin: FloatArray,
    center: FloatArray,
    shape: FloatArray,
    alpha: float,
    lx: float,
    ly: float,
    shape_lm: FloatArray,
    bound_alpha: float,
    margin: bool,
) -> tuple[float, float, float, float, float]:
    """Eqs. (18)–(20) linearised at ``lin``: (D_x, D_y, D_ψ, r, e_max) of ``|Dᵀz − r| ≤ e_max``.

    (center, shape) is the set over which the linearisation remainder is bounded.
    """
    th = alpha + lin[2]
    c1 = math.sin(th)
    c2 = math.cos(th)
    dx = lx - lin[0]
    dy = ly - lin[1]
    c3 = c2 * dx + c1 * dy
    r = c1 * lx - c2 * ly - c3 * lin[2]
    v0, v1 = -c1, c2
    q = v0 * v0 * shape_lm[0, 0] + 2.0 * v0 * v1 * shape_lm[0, 1] + v1 * v1 * shape_lm[1, 1]
    e_max = math.sqrt(max(q, 0.0))
    e_max += abs(c3) * bound_alpha
    if margin:
        # Exact remainder of eq. (18) about ``lin``: with n(θ) = (sin θ, −cos θ), u = L − p and
        # φ = δψ − Δα, n(θ+φ) = n cos φ + n′ sin φ, so beyond the linear terms (and the δα, δL terms
        # above) R = (cos φ − 1) f₀ + (sin φ − φ) c3 + ⟨n(θ+φ) − n, δL − δp⟩ with f₀ = ⟨n, u₀⟩ the
        # residual at ``lin`` and c3 = ⟨n′, u₀⟩ ≈ ρ. Hence, with |φ| ≤ Φ = wψ + δα over the set,
        # |R| ≤ min(½Φ², 2)|f₀| + (Φ − sin Φ)|c3| + min(Φ, 2)(|δL| + |δp|).
        # The ψ-only part is third order in Φ (ρΦ³/6), not ½Φ²ρ: the latter grows faster than the
        # set's width along the strip normal (≈ ρΦ) and stopped every cut once Φ ≳ 0.1 rad.
        # The cross term |φ||δp| is bounded jointly over the ellipsoid: with s = ψ − ψ̂, q = p − p̂,
        # max |s|‖q‖ ≤ ½(σψ √λmax(C_pp) + ‖C_pψ‖) (the two extremes are not reached together).
        s_psi = math.sqrt(max(shape[2, 2], 0.0))
        a_off = abs(lin[2] - center[2]) + bound_alpha
        dth = s_psi + a_off
        b_off = math.hypot(lin[0] - center[0], lin[1] - center[1])
        tr = shape_lm[0, 0] + shape_lm[1, 1]
        det = shape_lm[0, 0] * shape_lm[1, 1] - shape_lm[0, 1] ** 2
        r_lm = math.sqrt(max(0.5 * tr + math.sqrt(max(0.25 * tr * tr - det, 0.0)), 0.0))
        tp = shape[0, 0] + shape[1, 1]
        dp = shape[0, 0] * shape[1, 1] - shape[0, 1] ** 2
        q_max = math.sqrt(max(0.5 * tp + math.sqrt(max(0.25 * tp * tp - dp, 0.0)), 0.0))
        sq = 0.5 * (s_psi * q_max + math.hypot(shape[0, 2], shape[1, 2]))
        cross_p = sq + a_off * q_max + b_off * s_psi + a_off * b_off
        f0 = c1 * dx - c2 * dy
        e_max += (
            min(0.5 * dth * dth, 2.0) * abs(f0)
            + (dth - math.sin(dth)) * abs(c3)
            + min(dth, 2.0) * r_lm
            + cross_p
        )
    return c1, -c2, -c3, r, e_max


@jit
def strip_arrays(
    lin: FloatArray,
    center: FloatArray,
    shape: FloatArray,
    alpha: float,
    lx: float,
    ly: float,
    shape_lm: FloatArray,
    bound_alpha: float,
    margin: bool,
) -> tuple[FloatArray, float, float]:
    """`bearing_strip` as (A (3,), b, e_max) of the strip |Aᵀz − b| ≤ 1 (eq. (23))."""
    d0, d1, d2, r, e_max = bearing_strip(lin, center, shape, alpha, lx, ly, shape_lm, bound_alpha, margin)
    a = np.empty(3)
    a[0] = d0 / e_max
    a[1] = d1 / e_max
    a[2] = d2 / e_max
    return a, r / e_max, e_max


@jit
def associate(
    center: FloatArray,
    shape: FloatArray,
    alpha: float,
    lm_pos: FloatArray,
    lm_shape: FloatArray,
    walls: FloatArray,
    bound_alpha: float,
    margin: bool,
    max_range: float,
) -> tuple[int, int]:
    """(landmark index or −1, number of consistent candidates).

    A cheap, conservative angular pre-test (the set's heading half-width plus the angle subtended by
    its position extent and the landmark bound) skips landmarks that cannot be consistent before the
    strip test; a candidate must face the bearing and be visible from the set's centre.
    """
    best = -1
    n_cand = 0
    th = alpha + center[2]
    ct = math.cos(th)
    st = math.sin(th)
    w_psi = math.sqrt(max(shape[2, 2], 0.0))
    r_p = math.sqrt(max(shape[0, 0] + shape[1, 1], 0.0))
    for j in range(lm_pos.shape[0]):
        lx = lm_pos[j, 0]
        ly = lm_pos[j, 1]
        dx = lx - center[0]
        dy = ly - center[1]
        rng = math.hypot(dx, dy)
        if rng > max_range or rng == 0.0:
            continue
        along = ct * dx + st * dy
        if along <= 0.0:  # the right direction, not the back-projected ray
            continue
        r_lm = math.sqrt(max(lm_shape[j, 0, 0] + lm_shape[j, 1, 1], 0.0))
        reach = r_p + r_lm
        if reach < rng:
            ang = abs(math.atan2(ct * dy - st * dx, along))
            if ang > 1.5 * (w_psi + bound_alpha + math.asin(reach / rng)) + 1e-9:
                continue
        d0, d1, d2, r, e_max = bearing_strip(
            center, center, shape, alpha, lx, ly, lm_shape[j], bound_alpha, margin
        )
        # G = DᵀPD / e², ε = (r − Dᵀc) / e
        g = (
            d0 * (shape[0, 0] * d0 + shape[0, 1] * d1 + shape[0, 2] * d2)
            + d1 * (shape[1, 0] * d0 + shape[1, 1] * d1 + shape[1, 2] * d2)
            + d2 * (shape[2, 0] * d0 + shape[2, 1] * d1 + shape[2, 2] * d2)
        ) / (e_max * e_max)
        eps = (r - (d0 * center[0] + d1 * center[1] + d2 * center[2])) / e_max
        if abs(eps) > 1.0 + math.sqrt(max(g, 0.0)):
            continue
        if blocked(center[0], center[1], lx, ly, walls, 0.0):
            continue
        n_cand += 1
        best = j
    if n_cand != 1:
        return -1, n_cand
    return best, 1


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
def bearing_change(
    ref_c: FloatArray,
    ref_p: FloatArray,
    ref_alpha: float,
    ref_cum: FloatArray,
    cum: FloatArray,
    dw_psi: float,
    dw_xy: float,
    d_len: float,
    lx: float,
    ly: float,
    r_lm: float,
    bound_alpha: float,
    margin: float,
) -> tuple[float, float]:
    """Predicted bearing of a static landmark from its reference bearing, and the tolerance.

    The reference bearing ``ref_alpha`` was taken at a posture z_1 inside the set (ref_c, ref_p);
    dead reckoning since then is ``Δ̂ = ref_cum⁻¹ ⊕ cum`` with heading and position error bounds
    ``dw_psi`` and ``dw_xy + dw_psi · d_len`` (d_len the path length). With θ(u) the direction
    of u, the bearing now is ``α_1 + θ(L − p_1 − R(ψ_1) Δ_t) − θ(L − p_1) − Δψ`` (+ noise); it is
    evaluated at the set's centre and the nominal landmark. The landmark's offset and the posture's
    error enter only through the difference of two directions: since ‖∇θ(u)‖ = 1/|u| and
    ‖∇²θ(u)‖ = 1/|u|², they move the prediction by at most ``|Δ_t| (r_p + r_lm)/d² + |Δ_t| w_ψ/d``,
    d the smallest landmark distance over the set. Adding the noise of both bearings (2 δα) and the
    dead-reckoning error (``dw_psi + (dw_xy + dw_psi d_len)/d``) gives the tolerance. Returns
    (predicted bearing, tolerance); the tolerance is inf when the landmark may be within reach.
    """
    dcx = cum[0] - ref_cum[0]
    dcy = cum[1] - ref_cum[1]
    co = math.cos(ref_cum[2])
    si = math.sin(ref_cum[2])
    tx = co * dcx + si * dcy  # Δ_t in the robot frame at the reference
    ty = -si * dcx + co * dcy
    dpsi = cum[2] - ref_cum[2]
    c1 = math.cos(ref_c[2])
    s1 = math.sin(ref_c[2])
    px = ref_c[0] + c1 * tx - s1 * ty
    py = ref_c[1] + s1 * tx + c1 * ty
    th_ref = math.atan2(ly - ref_c[1], lx - ref_c[0])
    th_now = math.atan2(ly - py, lx - px)
    pred = ref_alpha + (th_now - th_ref) - dpsi
    pred = wrap(pred)
    t = math.hypot(tx, ty)
    r_p = math.sqrt(max(ref_p[0, 0] + ref_p[1, 1], 0.0))
    w_psi = math.sqrt(max(ref_p[2, 2], 0.0))
    e_t = dw_xy + dw_psi * d_len
    d_lo = min(math.hypot(lx - ref_c[0], ly - ref_c[1]), math.hypot(lx - px, ly - py)) - (r_p + r_lm + e_t)
    if not d_lo > 0.0:
        return pred, math.inf
    tol = 2.0 * bound_alpha + dw_psi + e_t / d_lo + t * (r_p + r_lm) / (d_lo * d_lo) + t * w_psi / d_lo
    return pred, tol + margin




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


#: `classify`: associated to one landmark, ready for the temporal test and the fusion
PENDING = -1


@jit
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
    jj, n_cand = associate(pc, pp, alpha, lm_pos, lm_shape, walls, bound_alpha, margin, max_range)
    if n_cand == 0:
        return ST_INCONSISTENT, -1, False
    if jj < 0:
        return ST_AMBIGUOUS, -1, False
    if math.isfinite(next_alpha):
        j2, _ = associate(pc, pp, next_alpha, lm_pos, lm_shape, walls, bound_alpha, margin, max_range)
        if j2 == jj:
            return ST_AMBIGUOUS, -1, True
    return PENDING, jj, False


@jit
def conclude(
    pc: FloatArray,
    pp: FloatArray,
    alpha: float,
    jj: int,
    lm_pos: FloatArray,
    lm_shape: FloatArray,
    params: FloatArray,
) -> tuple[FloatArray, FloatArray, int, int, float]:  # pragma: no cover - jitted
    """Fuse the bearing associated to landmark ``jj``: (ẑ^E, C^E, status, landmark or −1, CM)."""
    nc, npp, case, cm, _ = fuse(pc, pp, alpha, lm_pos[jj, 0], lm_pos[jj, 1], lm_shape[jj], params)
    if case == CASE_INCONSISTENT:
        return pc, pp, ST_INCONSISTENT, -1, 0.0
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


@jit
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
    status, jj, dup = classify(pc, pp, alpha, usable, next_alpha, lm_pos, lm_shape, walls, params)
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
    c, p, status, j, cm = conclude(pc, pp, alpha, jj, lm_pos, lm_shape, params)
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
) -> int:  # pragma: no cover - jitted
    """Run `event` from ``start`` into ``out`` = (centres, shapes, status, landmark, CM).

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
            lm_shape, walls, params, refs, cum, cw,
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
