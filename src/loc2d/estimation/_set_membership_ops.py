"""Compiled operations of one set-membership event (Hanebeck & Schmidt §4): the models.

`propagate` (eqs. (9)–(14) with bounded linearisation remainders and saturation to an unbounded
set), `bearing_strip` / `strip_arrays` (eqs. (18)–(23)), `associate` (the strip test against every
landmark, with facing and visibility) and `bearing_change` (the temporal test's prediction). The
event logic that chains them is `loc2d.estimation._set_membership_kernel`.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit, wrap
from loc2d._kernels.linalg import congruence
from loc2d._kernels.visibility import blocked
from loc2d._typing import FloatArray
from loc2d.sets._kernels import minkowski_shape

_XY = np.array([0, 1], dtype=np.intp)

#: A set whose heading variance term C_ψψ passes (2π)² no longer bounds the heading; beyond it the
#: linearised propagation feeds on itself (the heading remainder inflates the position, which
#: inflates κ's scaling of the heading) and grows exponentially until it overflows. Such a set is
#: saturated to `unbounded_shape` once its heading half-width passes 1000 turns: late enough that a
#: large but finite set stays as it was for callers that judge it themselves (e.g. by its trace),
#: a few steps before the overflow (inf, then NaN) that the saturation exists to prevent.
HEADING_SATURATION = (1000.0 * 2.0 * math.pi) ** 2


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
def normalised_strip(
    d0: float, d1: float, d2: float, r: float, e_max: float
) -> tuple[FloatArray, float, float]:
    """A strip |dᵀz − r| ≤ e_max as (A (3,), b, e_max) of |Aᵀz − b| ≤ 1 (eq. (23))."""
    a = np.empty(3)
    a[0] = d0 / e_max
    a[1] = d1 / e_max
    a[2] = d2 / e_max
    return a, r / e_max, e_max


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
    return normalised_strip(d0, d1, d2, r, e_max)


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
    rho: float = math.nan,
    bound_range: float = 0.0,
) -> tuple[int, int]:
    """(landmark index or −1, number of consistent candidates).

    A cheap, conservative angular pre-test (the set's heading half-width plus the angle subtended by
    its position extent and the landmark bound) skips landmarks that cannot be consistent before the
    strip test; a candidate must face the bearing and be visible from the set's centre. With a finite
    range ``rho`` it must also be consistent with its `range_strip` (bound ``bound_range``).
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
        if abs(dx) > max_range or abs(dy) > max_range:  # cheap box test before the distance
            continue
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
        if math.isfinite(rho) and not range_consistent(center, shape, rho, lx, ly, lm_shape[j], bound_range,
                                                       margin):  # fmt: skip
            continue
        if blocked(center[0], center[1], lx, ly, walls, 0.0):
            continue
        n_cand += 1
        best = j
    if n_cand != 1:
        return -1, n_cand
    return best, 1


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
def range_strip(
    lin: FloatArray,
    center: FloatArray,
    shape: FloatArray,
    rho: float,
    lx: float,
    ly: float,
    shape_lm: FloatArray,
    bound_range: float,
    margin: bool,
) -> tuple[float, float, float, float, float]:
    """A range ρ̃ = |L − p| + e, |e| ≤ δρ, as the strip ``|Dᵀz − r| ≤ e_max`` linearised at ``lin``.

    With u₀ = L̂ − p̂ (p̂ = lin's position), a = |u₀|, û = u₀/a and δ = (p − p̂) − δL, the range is
    exactly ``|u₀ − δ| = a − ûᵀδ + R`` with the one-sided remainder 0 ≤ R ≤ R_max (the norm lies above
    its tangent plane; |u₀ − δ| − (a − ûᵀδ) = s²/(|u₀ − δ| + a − ûᵀδ) ≤ |δ|²/(2(a − |δ|)) for the part
    s of δ across û, and ≤ 2|δ| always). Hence ``D = (−û, 0)``, ``r = ρ̃ − a − ûᵀp̂ − R_max/2``,
    ``e_max = δρ + √(ûᵀCû) + R_max/2`` (C the landmark bound), with |δ| bounded over the set (its largest
    position half-width, the offset of ``lin`` from the set's centre, the landmark's largest half-axis);
    without ``margin``, R_max = 0. The heading does not enter (D_ψ = 0).
    """
    dx = lx - lin[0]
    dy = ly - lin[1]
    a = math.hypot(dx, dy)
    if not a > 0.0:
        return 0.0, 0.0, 0.0, 0.0, math.inf
    ux = dx / a
    uy = dy / a
    q = ux * ux * shape_lm[0, 0] + 2.0 * ux * uy * shape_lm[0, 1] + uy * uy * shape_lm[1, 1]
    e_max = bound_range + math.sqrt(max(q, 0.0))
    r_max = 0.0
    if margin:
        tr = shape_lm[0, 0] + shape_lm[1, 1]
        det = shape_lm[0, 0] * shape_lm[1, 1] - shape_lm[0, 1] ** 2
        r_lm = math.sqrt(max(0.5 * tr + math.sqrt(max(0.25 * tr * tr - det, 0.0)), 0.0))
        tp = shape[0, 0] + shape[1, 1]
        dp = shape[0, 0] * shape[1, 1] - shape[0, 1] ** 2
        q_max = math.sqrt(max(0.5 * tp + math.sqrt(max(0.25 * tp * tp - dp, 0.0)), 0.0))
        b_off = math.hypot(lin[0] - center[0], lin[1] - center[1])
        dlt = q_max + b_off + r_lm
        r_max = 2.0 * dlt
        if a > dlt:
            r_max = min(r_max, dlt * dlt / (2.0 * (a - dlt)))
    r = rho - a - (ux * lin[0] + uy * lin[1]) - 0.5 * r_max
    return -ux, -uy, 0.0, r, e_max + 0.5 * r_max


@jit
def range_strip_arrays(
    lin: FloatArray,
    center: FloatArray,
    shape: FloatArray,
    rho: float,
    lx: float,
    ly: float,
    shape_lm: FloatArray,
    bound_range: float,
    margin: bool,
) -> tuple[FloatArray, float, float]:
    """`range_strip` as (A (3,), b, e_max) of the strip |Aᵀz − b| ≤ 1 (eq. (23)'s form)."""
    d0, d1, d2, r, e_max = range_strip(lin, center, shape, rho, lx, ly, shape_lm, bound_range, margin)
    return normalised_strip(d0, d1, d2, r, e_max)


@jit
def range_consistent(
    center: FloatArray, shape: FloatArray, rho: float, lx: float, ly: float, shape_lm: FloatArray,
    bound_range: float, margin: bool,
) -> bool:  # pragma: no cover - jitted
    """Whether the set meets the `range_strip` of range ``rho`` to the landmark at (lx, ly)."""
    d0, d1, d2, r, e_max = range_strip(center, center, shape, rho, lx, ly, shape_lm, bound_range, margin)
    if not math.isfinite(e_max):
        return True
    g = 0.0
    dv = (d0, d1, d2)
    for a in range(3):
        for b in range(3):
            g += dv[a] * shape[a, b] * dv[b]
    eps = (r - (d0 * center[0] + d1 * center[1] + d2 * center[2])) / e_max
    return bool(abs(eps) <= 1.0 + math.sqrt(max(g, 0.0)) / e_max)
