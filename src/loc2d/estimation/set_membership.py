"""Set-membership posture tracker fusing every bearing (Hanebeck & Schmidt §4, Fig. 3).

The posture z = (x, y, ψ) is kept in an ellipsoidal bounding set Ω^E = (ẑ^E, C^E) (eq. (7)).
For every bearing event k:

1. **Propagation** (eqs. (8)–(14)): the dead-reckoning set Ω_k^Δ = (ẑ_k^Δ, C_k^Δ) of the increment since
   the previous event is added: ``ẑ^P = ẑ^E + B̂ ẑ^Δ``, ``C^P = Ξ/(1−κ) + Γ/κ`` with
   ``Ξ = J^E C^E J^Eᵀ`` (eq. (12)), ``Γ = B̂ C^Δ B̂ᵀ`` (eq. (10)) and κ minimising a size measure
   (trace by default; the paper's M, eqs. (15)–(17), and the volume are options). The second-order
   remainder of linearising (9) is bounded and added (a disc in x, y), so the bound stays an outer
   bound.
2. **Association**: the bearing is paired with the landmark whose strip is consistent with Ω^P,
   faces the right way (not the back-projected ray) and is visible from the set's centre. No
   candidate: inconsistent, skipped and counted; several: ambiguous, skipped and counted. Two
   bearings of the same scan closer than ``min_separation``, or consecutive ones within
   ``duplicate_window`` that associate to the same landmark, are both skipped (a false bearing next
   to a true one, or two landmarks in line). In `track`, a candidate must also be confirmed by the
   landmark's previous bearing (``TrackerConfig.temporal``): the landmark is static, so its unknown
   offset within the map bound cancels in the bearing change, which dead reckoning predicts to
   within 2 δα plus its own bound (`_bearing_change`). This rejects the false bearing that falls
   inside the strip of a landmark whose real detection is missing from that scan, the one outlier
   the single-bearing tests cannot see (with 5 % false bearings and 10 % missed detections it was
   12–18 wrong fusions per 10-cycle run and the true pose left the set at 1–2 events).
3. **Measurement** (eqs. (18)–(23)): eq. (18) linearised at the predicted posture gives the strip
   ``|Dᵀz − r| ≤ e_max`` (eqs. (19)–(20)); the linearisation remainder over Ω^P is bounded and
   added to e_max (``linearization_margin``).
4. **Fusion** (eqs. (24)–(30)): Sabater–Thomas bound of Ω^P ∩ strip with λ minimising the volume of
   the projection onto the x, y plane (eqs. (27)–(28)), scaled by the logistic of the consistency
   measure (eq. (30)); optionally relinearised around the fused centre (Fig. 3's feedback).
5. **Re-initialisation**: after ``max_inconsistent`` consecutive inconsistent bearings, or when the
   exponentially weighted rate of inconsistent bearings exceeds ``lost_rate``, the tracker is lost
   (kidnapping); `track` calls the caller's ``reinitialize`` (e.g. the interpretation-tree
   initialisation of §3, `loc2d.estimation.association.initialize_pose`) and resumes.

The per-event work is one jitted kernel (`tracker_step` / `track`): about 5 µs per event.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

import numpy as np

from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.association import _blocked
from loc2d.maps.landmarks import LandmarkMap
from loc2d.sets import _kernels as _k
from loc2d.sets.ellipsoid import Ellipsoid
from loc2d.sets.strips import FusionCase as _FusionCase
from loc2d.sets.strips import Strip, StripFusion, intersect_strip

_jit = _k.jit


class EventStatus(IntEnum):
    """What the tracker did with a bearing event."""

    FUSED = 0  # associated and fused (the set shrank)
    NO_REDUCTION = 1  # associated; the strip contained the whole set (Fig. 1.1 a)
    AMBIGUOUS = 2  # several landmarks consistent: skipped
    SKIPPED = 3  # too close to a neighbouring bearing of the same scan, or not a number: skipped
    INCONSISTENT = 4  # no landmark consistent: skipped (a false bearing, or the robot is lost)
    LOST = 5  # the consecutive-inconsistency limit was hit here
    REINITIALIZED = 6  # the set was replaced by a re-initialisation after this event
    UNCONFIRMED = 7  # associated, but not confirmed by the landmark's previous bearing: not fused


SizeName = Literal["trace", "M", "volume"]
CriterionName = Literal["volume", "projection"]
WeightingName = Literal["none", "logistic"]
TemporalName = Literal["off", "check", "confirm"]
_TEMPORAL_CODES = {"off": 0, "check": 1, "confirm": 2}


@dataclass(frozen=True)
class TrackerConfig:
    """Configuration of the set-membership tracker.

    Attributes
    ----------
    size : {"trace", "M", "volume"}
        Size measure minimised by κ in the propagation (§4.1; "M" is eq. (15)). Default "trace": on
        the office runs it gave smaller maximum position errors than the paper's M (1.2–1.9 cm vs
        1.4–2.8 cm over seeds 0–3, with and without outliers) at similar heading errors.
    criterion : {"volume", "projection"}
        λ minimising the volume (26) or the x, y projection's area (27)–(28).
    weighting : {"none", "logistic"}
        Consistency weighting of λ (eqs. (29)–(30)).
    steepness, midpoint : float
        S and M of eq. (30) (10 and 0.5).
    clip : bool
        Narrow each strip to its overlap with the predicted set before fusing (tighter, still valid).
    n_iterations : int
        1 = single linearisation; > 1 relinearises eq. (18) around the fused centre (Fig. 3).
    linearization_margin : bool
        Add bounds of the linearisation remainders (propagation and measurement). Keep it on: without
        it the set is not a guaranteed bound (the truth left it on a sparse course). The measurement
        margin is third order in the heading half-width Φ for the range term (ρΦ³/6) plus a joint
        ψ–position cross term (≈ ½ σψ σ_p), so it stays below the set's width along the strip
        (≈ ρσψ) and the set keeps shrinking (issue 4: the former ½Φ²ρ + Φ r_p stopped every cut once
        Φ ≳ 0.1 rad at ρ = 6 m). Regime limit: with one
        bearing per event, the dead-reckoning heading bound added per event (√C^Δ_ψψ) must stay well
        below δα (e.g. 0.2° per event vs δα = 1° works on a ring of 8 landmarks at 6 m); when it is as
        large as δα (0.01 rad per event per axis with δα = 0.01 rad, H7's course) each bearing removes
        less than the propagation adds and the bound grows without limit — give more bearings per
        event, tighter odometry bounds or nearer landmarks, not a smaller margin.
    min_separation : float
        Bearings of one scan closer than this [rad] are skipped as ambiguous.
    duplicate_window : float
        Two consecutive bearings of one scan within this angle [rad] that associate to the same landmark
        are both skipped (one is false); 0 disables the check.
    scan_period : float
        Bearings closer in time than half of this count as the same scan [s].
    max_inconsistent : int
        Consecutive inconsistent bearings after which the tracker is lost.
    lost_rate, lost_beta : float
        The tracker is also lost when the exponentially weighted rate (factor ``lost_beta``) of
        inconsistent bearings among the associated-or-inconsistent ones exceeds ``lost_rate``.
    max_range : float
        Landmarks farther than this from the set's centre are not candidates [m].
    temporal : {"off", "check", "confirm"}
        Temporal consistency of a landmark's bearings (see `temporal_bearing_tolerance`). A false
        bearing that falls inside the strip of a landmark whose real detection is missing from that
        scan passes every single-bearing test; what tells it apart is that the landmark is static:
        its unknown offset within the map bound (±1 cm, the bulk of the strip's width) is the same
        in every scan, so the bearing *change* since the landmark's previous bearing is predicted by
        dead reckoning to within 2 δα plus the dead-reckoning bound of the interval (over one scan
        of the office run ≈ 0.1–0.3°, about half the angular window of the single-bearing test).
        "check": a bearing outside that tolerance is not fused (`UNCONFIRMED`);
        "confirm" (default) also defers a landmark's first bearing (no previous bearing in this
        track segment) until the next one confirms it. Every associated bearing, fused or not,
        becomes the landmark's reference, so a false reference costs one deferral, not a lock-out.
        Not fusing a bearing never invalidates the bound, only leaves it larger.
    temporal_margin : float
        Extra tolerance [rad] on the predicted bearing change (second-order terms).
    temporal_max_age : float
        Reference bearings older than this [s] (needs ``stamps``) are forgotten. Default 1.5 scan
        periods: only the previous scan's bearing confirms. Over longer gaps (a landmark back in view)
        the dead-reckoning heading bound grows (~0.15° per scan on the office run) until the test no
        longer separates a false bearing from the strip of a landmark within ~1 m, which is where
        the remaining wrong fusions came from; those bearings are deferred instead.
    """

    size: SizeName = "trace"
    criterion: CriterionName = "projection"
    weighting: WeightingName = "logistic"
    steepness: float = 10.0
    midpoint: float = 0.5
    clip: bool = True
    n_iterations: int = 1
    linearization_margin: bool = True
    min_separation: float = math.radians(1.0)
    duplicate_window: float = math.radians(10.0)
    scan_period: float = 0.05
    max_inconsistent: int = 8
    lost_rate: float = 0.35
    lost_beta: float = 0.1
    max_range: float = math.inf
    temporal: TemporalName = "confirm"
    temporal_margin: float = 2e-4
    temporal_max_age: float = 0.075

    def __post_init__(self) -> None:
        if self.size not in ("trace", "M", "volume"):
            raise InputError(f"TrackerConfig.size must be trace, M or volume, got {self.size!r}")
        if self.criterion not in ("volume", "projection"):
            raise InputError(f"TrackerConfig.criterion must be volume or projection, got {self.criterion!r}")
        if self.weighting not in ("none", "logistic"):
            raise InputError(f"TrackerConfig.weighting must be none or logistic, got {self.weighting!r}")
        if self.n_iterations < 1:
            raise InputError("TrackerConfig.n_iterations must be ≥ 1")
        if self.max_inconsistent < 1:
            raise InputError("TrackerConfig.max_inconsistent must be ≥ 1")
        if not (0 < self.lost_beta <= 1 and 0 < self.lost_rate <= 1):
            raise InputError("TrackerConfig: lost_beta and lost_rate must lie in (0, 1]")
        if not (self.min_separation >= 0 and self.duplicate_window >= 0):
            raise InputError("TrackerConfig: min_separation and duplicate_window must be ≥ 0")
        if not (self.scan_period > 0 and self.max_range > 0):
            raise InputError("TrackerConfig: scan_period and max_range must be positive")
        if self.temporal not in _TEMPORAL_CODES:
            raise InputError(f"TrackerConfig.temporal must be off, check or confirm, got {self.temporal!r}")
        if not (self.temporal_margin >= 0 and self.temporal_max_age > 0):
            raise InputError("TrackerConfig: temporal_margin must be ≥ 0 and temporal_max_age positive")

    def _codes(self) -> tuple[int, int, int]:
        size = {"trace": _k.SIZE_TRACE, "M": _k.SIZE_M, "volume": _k.SIZE_VOLUME}[self.size]
        crit = _k.CRIT_VOLUME if self.criterion == "volume" else _k.CRIT_PROJECTION
        weight = _k.WEIGHT_LOGISTIC if self.weighting == "logistic" else _k.WEIGHT_NONE
        return size, crit, weight


# ---------------------------------------------------------------------------------------- kernels

_XY = np.array([0, 1], dtype=np.intp)


@_jit
def _propagate(
    center: FloatArray, shape: FloatArray, dz: FloatArray, shape_dz: FloatArray, size: int, margin: bool
) -> tuple[FloatArray, FloatArray]:
    """Eqs. (9)–(14) with κ by ``size``; returns (ẑ^P, C^P)."""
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
    # eq. (12): J^E with (x̂^P − x̂^E, ŷ^P − ŷ^E) = B̂ ẑ^Δ
    j = np.eye(3)
    j[0, 2] = -dyw
    j[1, 2] = dxw
    xi = _k.congruence(j, shape)
    gamma = _k.congruence(b, shape_dz)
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
    new_p, _ = _k.minkowski_shape(xi, gamma, size, _XY, 2)
    return new_c, new_p


@_jit
def _bearing_strip(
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
        # set's width along the strip normal (≈ ρΦ) and stopped every cut once Φ ≳ 0.1 rad (issue 4).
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


@_jit
def _strip_arrays(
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
    """`_bearing_strip` as (A (3,), b, e_max) of the strip |Aᵀz − b| ≤ 1 (eq. (23))."""
    d0, d1, d2, r, e_max = _bearing_strip(lin, center, shape, alpha, lx, ly, shape_lm, bound_alpha, margin)
    a = np.empty(3)
    a[0] = d0 / e_max
    a[1] = d1 / e_max
    a[2] = d2 / e_max
    return a, r / e_max, e_max


@_jit
def _visible(px: float, py: float, lx: float, ly: float, walls: FloatArray) -> bool:
    """No wall properly crosses the sight line from (px, py) to the landmark (a touch at it is fine)."""
    return not _blocked(px, py, lx, ly, walls, 0.0)


@_jit
def _associate(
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
        d0, d1, d2, r, e_max = _bearing_strip(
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
        if not _visible(center[0], center[1], lx, ly, walls):
            continue
        n_cand += 1
        best = j
    if n_cand != 1:
        return -1, n_cand
    return best, 1


@_jit
def _fuse(
    pred_c: FloatArray,
    pred_p: FloatArray,
    alpha: float,
    lx: float,
    ly: float,
    shape_lm: FloatArray,
    bound_alpha: float,
    margin: bool,
    crit: int,
    weighting: int,
    steepness: float,
    midpoint: float,
    clip: bool,
    n_iter: int,
) -> tuple[FloatArray, FloatArray, int, float, float]:
    """Fusion (24)–(30) with optional relinearisation; returns (ẑ^E, C^E, case, CM, λ)."""
    lin = pred_c
    out_c = pred_c
    out_p = pred_p
    case = _k.CASE_NO_REDUCTION
    cm = 1.0
    lam = 0.0
    for _ in range(n_iter):
        a, b, _ = _strip_arrays(lin, pred_c, pred_p, alpha, lx, ly, shape_lm, bound_alpha, margin)
        out_c, out_p, lam, _, case, cm = _k.strip_fusion(
            pred_c, pred_p, a, b, crit, _XY, weighting, steepness, midpoint, clip, -1.0
        )
        if case == _k.CASE_INCONSISTENT or case == _k.CASE_NO_REDUCTION:
            break
        lin = out_c
    return out_c, out_p, case, cm, lam


@_jit
def _step(
    center: FloatArray,
    shape: FloatArray,
    dz: FloatArray,
    shape_dz: FloatArray,
    alpha: float,
    skip: bool,
    lm_pos: FloatArray,
    lm_shape: FloatArray,
    walls: FloatArray,
    bound_alpha: float,
    size: int,
    crit: int,
    weighting: int,
    steepness: float,
    midpoint: float,
    clip: bool,
    n_iter: int,
    margin: bool,
    max_range: float,
) -> tuple[FloatArray, FloatArray, int, int, float]:
    """One event: propagate, associate, fuse. Returns (ẑ, C, status, landmark, CM)."""
    pc, pp = _propagate(center, shape, dz, shape_dz, size, margin)
    if skip or not math.isfinite(alpha):
        return pc, pp, 3, -1, 0.0
    j, n_cand = _associate(pc, pp, alpha, lm_pos, lm_shape, walls, bound_alpha, margin, max_range)
    if n_cand == 0:
        return pc, pp, 4, -1, 0.0
    if j < 0:
        return pc, pp, 2, -1, 0.0
    nc, npp, case, cm, _ = _fuse(
        pc, pp, alpha, lm_pos[j, 0], lm_pos[j, 1], lm_shape[j], bound_alpha, margin,
        crit, weighting, steepness, midpoint, clip, n_iter,
    )
    if case == _k.CASE_INCONSISTENT:
        return pc, pp, 4, -1, 0.0
    # keep ψ wrapped
    nc[2] = (nc[2] + math.pi) % (2.0 * math.pi) - math.pi
    return nc, npp, 1 if case == _k.CASE_NO_REDUCTION else 0, j, cm


@_jit
def _repeat_step(
    n: int,
    center: FloatArray,
    shape: FloatArray,
    dz: FloatArray,
    shape_dz: FloatArray,
    alpha: float,
    lm_pos: FloatArray,
    lm_shape: FloatArray,
    walls: FloatArray,
    bound_alpha: float,
    size: int,
    crit: int,
    weighting: int,
    clip: bool,
) -> float:
    """Benchmark helper: ``n`` identical steps from the same state inside jitted code."""
    acc = 0.0
    for _ in range(n):
        _c, p, status, j, cm = _step(
            center, shape, dz, shape_dz, alpha, False, lm_pos, lm_shape, walls, bound_alpha, size, crit,
            weighting, 10.0, 0.5, clip, 1, True, np.inf,
        )
        acc += p[0, 0] + status + j + cm
    return acc


@_jit
def _bearing_change(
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
    pred = (pred + math.pi) % (2.0 * math.pi) - math.pi
    t = math.hypot(tx, ty)
    r_p = math.sqrt(max(ref_p[0, 0] + ref_p[1, 1], 0.0))
    w_psi = math.sqrt(max(ref_p[2, 2], 0.0))
    e_t = dw_xy + dw_psi * d_len
    d_lo = min(math.hypot(lx - ref_c[0], ly - ref_c[1]), math.hypot(lx - px, ly - py)) - (r_p + r_lm + e_t)
    if not d_lo > 0.0:
        return pred, math.inf
    tol = 2.0 * bound_alpha + dw_psi + e_t / d_lo + t * (r_p + r_lm) / (d_lo * d_lo) + t * w_psi / d_lo
    return pred, tol + margin


@_jit
def _track_kernel(
    center: FloatArray,
    shape: FloatArray,
    start: int,
    alphas: FloatArray,
    skip: BoolArray,
    next_close: BoolArray,
    dz: FloatArray,
    shape_dz: FloatArray,
    lm_pos: FloatArray,
    lm_shape: FloatArray,
    walls: FloatArray,
    bound_alpha: float,
    size: int,
    crit: int,
    weighting: int,
    steepness: float,
    midpoint: float,
    clip: bool,
    n_iter: int,
    margin: bool,
    max_range: float,
    max_inconsistent: int,
    lost_rate: float,
    lost_beta: float,
    out_c: FloatArray,
    out_p: FloatArray,
    out_status: IntArray,
    out_lm: IntArray,
    out_cm: FloatArray,
    stamps: FloatArray,
    temporal: int,
    temporal_margin: float,
    temporal_max_age: float,
) -> int:
    """Run events from ``start``; returns the index where the tracker got lost, or len(alphas).

    ``next_close[k]``: the next bearing belongs to the same scan and lies within the duplicate window;
    if it associates to the same landmark as bearing k, both are skipped (one of them is false).
    ``temporal``: 0 off, 1 check, 2 confirm (see `TrackerConfig.temporal`); the landmarks'
    reference bearings live in this call only (a re-initialisation starts afresh).
    """
    c = center.copy()
    p = shape.copy()
    n_lm = lm_pos.shape[0]
    has_ref = np.zeros(n_lm, dtype=np.bool_)
    ref_alpha = np.zeros(n_lm)
    ref_t = np.zeros(n_lm)
    ref_c = np.zeros((n_lm, 3))
    ref_p = np.zeros((n_lm, 3, 3))
    ref_cum = np.zeros((n_lm, 3))
    ref_w = np.zeros((n_lm, 3))  # cumulative heading bound, position bound, path length
    cum = np.zeros(3)  # dead-reckoning pose since ``start`` (composition of the increments)
    cw = np.zeros(3)
    n_bad = 0
    rate = 0.0
    n_seen = 0
    skip_next = False
    n_all = alphas.shape[0]
    for k in range(start, n_all):
        pc, pp = _propagate(c, p, dz[k], shape_dz[k], size, margin)
        c, p = pc, pp
        if temporal > 0:
            co = math.cos(cum[2])
            si = math.sin(cum[2])
            cum[0] += co * dz[k, 0] - si * dz[k, 1]
            cum[1] += si * dz[k, 0] + co * dz[k, 1]
            cum[2] += dz[k, 2]
            cw[0] += math.sqrt(max(shape_dz[k, 2, 2], 0.0))
            cw[1] += math.sqrt(max(shape_dz[k, 0, 0] + shape_dz[k, 1, 1], 0.0))
            cw[2] += math.hypot(dz[k, 0], dz[k, 1])
        j = -1
        cm = 0.0
        a = alphas[k]
        if skip_next:
            status = 2
            skip_next = False
        elif skip[k] or not math.isfinite(a):
            status = 3
        else:
            jj, n_cand = _associate(pc, pp, a, lm_pos, lm_shape, walls, bound_alpha, margin, max_range)
            if n_cand == 0:
                status = 4
            elif jj < 0:
                status = 2
            else:
                dup = False
                if next_close[k] and k + 1 < n_all and math.isfinite(alphas[k + 1]):
                    j2, _ = _associate(pc, pp, alphas[k + 1], lm_pos, lm_shape, walls, bound_alpha, margin,
                                       max_range)
                    dup = j2 == jj
                confirmed = True
                if temporal > 0 and not dup:
                    confirmed = temporal == 1
                    if has_ref[jj] and stamps[k] - ref_t[jj] <= temporal_max_age:
                        r_lm = math.sqrt(max(lm_shape[jj, 0, 0] + lm_shape[jj, 1, 1], 0.0))
                        pred, tol = _bearing_change(
                            ref_c[jj], ref_p[jj], ref_alpha[jj], ref_cum[jj], cum, cw[0] - ref_w[jj, 0],
                            cw[1] - ref_w[jj, 1], cw[2] - ref_w[jj, 2], lm_pos[jj, 0], lm_pos[jj, 1], r_lm,
                            bound_alpha, temporal_margin,
                        )
                        dev = abs((a - pred + math.pi) % (2.0 * math.pi) - math.pi)
                        confirmed = dev <= tol
                    has_ref[jj] = True
                    ref_alpha[jj] = a
                    ref_t[jj] = stamps[k]
                    ref_c[jj] = pc
                    ref_p[jj] = pp
                    ref_cum[jj] = cum
                    ref_w[jj] = cw
                if dup:
                    status = 2
                    skip_next = True
                elif not confirmed:
                    status = 7
                else:
                    nc, npp, case, cm_f, _ = _fuse(
                        pc, pp, a, lm_pos[jj, 0], lm_pos[jj, 1], lm_shape[jj], bound_alpha, margin,
                        crit, weighting, steepness, midpoint, clip, n_iter,
                    )
                    if case == _k.CASE_INCONSISTENT:
                        status = 4
                    else:
                        nc[2] = (nc[2] + math.pi) % (2.0 * math.pi) - math.pi
                        c, p = nc, npp
                        status = 1 if case == _k.CASE_NO_REDUCTION else 0
                        j = jj
                        cm = cm_f
        out_c[k] = c
        out_p[k] = p
        out_status[k] = status
        out_lm[k] = j
        out_cm[k] = cm
        if status == 4:
            n_bad += 1
        elif status == 0 or status == 1:
            n_bad = 0
        if status <= 1 or status == 4:
            n_seen += 1
            rate = (1.0 - lost_beta) * rate + lost_beta * (1.0 if status == 4 else 0.0)
        if n_bad >= max_inconsistent or (n_seen >= 2.0 / lost_beta and rate > lost_rate):
            out_status[k] = 5
            return k
    return int(n_all)


# ------------------------------------------------------------------------------------ public API


def _state_arrays(state: Ellipsoid) -> tuple[FloatArray, FloatArray]:
    if state.dim != 3:
        raise InputError(f"the posture set must be 3-D (x, y, ψ), got dimension {state.dim}")
    return np.ascontiguousarray(state.center), np.ascontiguousarray(state.shape)


def propagation_jacobians(center: ArrayLike, increment: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """J^E (eq. (12)) and B̂ (eq. (10)) at the posture ``center`` (3,) for the increment (3,).

    J^E = ∂(z ⊕ ẑ^Δ)/∂z at z = ẑ^E; B̂ = ∂(ẑ^E ⊕ z^Δ)/∂z^Δ.
    """
    c = np.asarray(center, dtype=np.float64).reshape(3)
    dz = np.asarray(increment, dtype=np.float64).reshape(3)
    co, si = math.cos(c[2]), math.sin(c[2])
    b = np.array([[co, -si, 0.0], [si, co, 0.0], [0.0, 0.0, 1.0]])
    dxw = co * dz[0] - si * dz[1]
    dyw = si * dz[0] + co * dz[1]
    j = np.array([[1.0, 0.0, -dyw], [0.0, 1.0, dxw], [0.0, 0.0, 1.0]])
    return j, b


def propagate(
    state: Ellipsoid,
    increment: ArrayLike,
    shape_increment: ArrayLike,
    *,
    size: SizeName = "trace",
    linearization_margin: bool = True,
) -> Ellipsoid:
    """Prediction set Ω_k^P (eqs. (9)–(14)) from Ω_{k−1}^E and the dead-reckoning set Ω_k^Δ.

    Parameters
    ----------
    state : Ellipsoid
        Ω_{k−1}^E, 3-D.
    increment : array_like, shape (3,)
        ẑ_k^Δ: relative posture in the robot frame at k−1.
    shape_increment : array_like, shape (3, 3)
        C_k^Δ.
    size : {"trace", "M", "volume"}
        The κ criterion.
    """
    c, p = _state_arrays(state)
    dz = np.ascontiguousarray(increment, dtype=np.float64).reshape(-1)
    cd = np.ascontiguousarray(shape_increment, dtype=np.float64)
    if dz.shape != (3,) or cd.shape != (3, 3):
        raise InputError(f"increment must be (3,) and its shape (3, 3), got {dz.shape} and {cd.shape}")
    if not (np.all(np.isfinite(dz)) and np.all(np.isfinite(cd))):
        raise InputError("increment and its shape matrix must be finite")
    code = TrackerConfig(size=size)._codes()[0]
    nc, np_ = _propagate(c, p, dz, cd, code, bool(linearization_margin))
    return Ellipsoid(nc, np_)


def bearing_strip(
    state: Ellipsoid,
    bearing: float,
    landmark_xy: ArrayLike,
    shape_landmark: ArrayLike,
    bound_alpha: float,
    *,
    linearization_margin: bool = True,
) -> Strip:
    """The measurement strip (eqs. (18)–(23)) of one bearing [rad, CCW from the robot's x-axis].

    Linearised at the set's centre; with ``linearization_margin`` the remainder over the set is added
    to e_max (eq. (20)), so every posture of the set consistent with the bearing lies in the strip.
    ``bound_alpha`` is δα in radians (not degrees) and ``shape_landmark`` the landmark's bound C (m²).
    """
    c, p = _state_arrays(state)
    lm = np.asarray(landmark_xy, dtype=np.float64).reshape(-1)
    clm = np.ascontiguousarray(shape_landmark, dtype=np.float64)
    if lm.shape != (2,) or clm.shape != (2, 2):
        raise InputError("landmark_xy must be (2,) and shape_landmark (2, 2)")
    if not (math.isfinite(bearing) and bound_alpha >= 0 and np.all(np.isfinite(lm))):
        raise InputError("bearing must be finite, bound_alpha ≥ 0 and the landmark finite")
    a, b, _ = _strip_arrays(c, c, p, float(bearing), float(lm[0]), float(lm[1]), clm, float(bound_alpha),
                             bool(linearization_margin))
    return Strip(a, b)


def fuse_bearing(
    state: Ellipsoid,
    bearing: float,
    landmark_xy: ArrayLike,
    shape_landmark: ArrayLike,
    bound_alpha: float,
    config: TrackerConfig | None = None,
) -> StripFusion:
    """Fuse one associated bearing into the set (eqs. (18)–(30)); falsy when inconsistent."""
    cfg = config or TrackerConfig()
    strip = bearing_strip(state, bearing, landmark_xy, shape_landmark, bound_alpha,
                          linearization_margin=cfg.linearization_margin)
    out = intersect_strip(
        state, strip.normal, strip.offset, criterion=cfg.criterion, axes=(0, 1), weighting=cfg.weighting,
        steepness=cfg.steepness, midpoint=cfg.midpoint, clip=cfg.clip,
    )
    for _ in range(cfg.n_iterations - 1):
        if out.case in (_FusionCase.INCONSISTENT, _FusionCase.NO_REDUCTION):
            break
        lin = Ellipsoid(out.center, state.shape)
        strip = bearing_strip(lin, bearing, landmark_xy, shape_landmark, bound_alpha,
                              linearization_margin=cfg.linearization_margin)
        out = intersect_strip(
            state, strip.normal, strip.offset, criterion=cfg.criterion, axes=(0, 1),
            weighting=cfg.weighting, steepness=cfg.steepness, midpoint=cfg.midpoint, clip=cfg.clip,
        )
    return out


@dataclass(frozen=True)
class KernelMap:
    """A landmark map as contiguous arrays for the jitted kernels."""

    positions: FloatArray
    shape_bounds: FloatArray
    walls: FloatArray

    @classmethod
    def from_map(cls, landmark_map: LandmarkMap) -> KernelMap:
        if len(landmark_map) == 0:
            raise InputError("the landmark map is empty")
        walls = landmark_map.walls if landmark_map.walls.size else np.zeros((0, 2, 2))
        return cls(
            np.ascontiguousarray(landmark_map.positions, dtype=np.float64),
            np.ascontiguousarray(landmark_map.shape_bounds, dtype=np.float64),
            np.ascontiguousarray(walls, dtype=np.float64),
        )


@dataclass(frozen=True, eq=False)
class StepResult:
    """One tracker event: the new set, what happened, the landmark used (−1 if none), CM."""

    state: Ellipsoid
    status: EventStatus
    landmark: int
    cm: float


def tracker_step(
    state: Ellipsoid,
    increment: ArrayLike,
    shape_increment: ArrayLike,
    bearing: float,
    landmark_map: LandmarkMap | KernelMap,
    bound_alpha: float,
    config: TrackerConfig | None = None,
) -> StepResult:
    """Propagate by one dead-reckoning increment, associate one bearing and fuse it."""
    cfg = config or TrackerConfig()
    km = landmark_map if isinstance(landmark_map, KernelMap) else KernelMap.from_map(landmark_map)
    c, p = _state_arrays(state)
    size, crit, weight = cfg._codes()
    dz = np.ascontiguousarray(increment, dtype=np.float64).reshape(3)
    cd = np.ascontiguousarray(shape_increment, dtype=np.float64).reshape(3, 3)
    nc, np_, status, j, cm = _step(
        c, p, dz, cd, float(bearing), False, km.positions, km.shape_bounds, km.walls, float(bound_alpha),
        size, crit, weight, cfg.steepness, cfg.midpoint, cfg.clip, cfg.n_iterations,
        cfg.linearization_margin, cfg.max_range,
    )
    return StepResult(Ellipsoid(nc, np_), EventStatus(int(status)), int(j), float(cm))


@dataclass(frozen=True, eq=False)
class TrackResult:
    """The tracker's output over K bearing events.

    Attributes
    ----------
    centers : ndarray, shape (K, 3)
        ẑ^E after each event (ψ wrapped).
    shapes : ndarray, shape (K, 3, 3)
        C^E after each event.
    status : ndarray of int, shape (K,)
        `EventStatus` codes.
    landmarks : ndarray of int, shape (K,)
        Associated landmark index, −1 where none.
    cm : ndarray, shape (K,)
        Consistency measure of fused events (0 elsewhere).
    reinit_events : tuple of int
        Events after which the set was re-initialised.
    """

    centers: FloatArray
    shapes: FloatArray
    status: IntArray
    landmarks: IntArray
    cm: FloatArray
    reinit_events: tuple[int, ...]

    def counts(self) -> dict[str, int]:
        """Number of events per status name."""
        return {s.name.lower(): int(np.count_nonzero(self.status == s)) for s in EventStatus}


#: ``reinitialize(k)`` is called when the tracker is lost at event k; it returns the new set and the
#: event index it is valid *after* (the tracker resumes with the following event), or None to go on.
Reinitializer = Callable[[int], "tuple[Ellipsoid, int] | None"]


def close_bearing_mask(
    bearings: ArrayLike, stamps: ArrayLike, *, min_separation: float, scan_period: float
) -> BoolArray:
    """Events (K,) with a neighbour of the same scan closer than ``min_separation`` in angle (bool)."""
    a = np.asarray(bearings, dtype=np.float64)
    t = np.asarray(stamps, dtype=np.float64)
    mask = np.zeros(a.shape[0], dtype=bool)
    if a.shape[0] < 2 or min_separation <= 0:
        return mask
    d = np.abs((np.diff(a) + np.pi) % (2 * np.pi) - np.pi)
    near = (d < min_separation) & (np.diff(t) < 0.5 * scan_period)
    mask[1:] |= near
    mask[:-1] |= near
    return mask


def track(
    initial: Ellipsoid,
    bearings: ArrayLike,
    increments: ArrayLike,
    shape_increments: ArrayLike,
    landmark_map: LandmarkMap,
    bound_alpha: float,
    *,
    stamps: ArrayLike | None = None,
    config: TrackerConfig | None = None,
    reinitialize: Reinitializer | None = None,
) -> TrackResult:
    """Track the posture set over K bearing events.

    Parameters
    ----------
    initial : Ellipsoid
        Ω^E at the instant before the first event (3-D).
    bearings : array_like, shape (K,)
        Bearings [rad, CCW from the robot x-axis], in time order.
    increments : array_like, shape (K, 3)
        ẑ_k^Δ from the previous event (or the initial instant) to event k.
    shape_increments : array_like, shape (K, 3, 3)
        C_k^Δ.
    landmark_map : LandmarkMap
    bound_alpha : float
        δα, the bearing-noise bound [rad].
    stamps : array_like, shape (K,), optional
        Event times, used to find bearings of the same scan (``min_separation``).
    reinitialize : callable, optional
        Called with the event index where the tracker got lost (see `Reinitializer`).
    """
    cfg = config or TrackerConfig()
    km = KernelMap.from_map(landmark_map)
    c0, p0 = _state_arrays(initial)
    alphas = np.ascontiguousarray(bearings, dtype=np.float64).reshape(-1)
    k_all = alphas.shape[0]
    dz = np.ascontiguousarray(increments, dtype=np.float64)
    cd = np.ascontiguousarray(shape_increments, dtype=np.float64)
    if dz.shape != (k_all, 3) or cd.shape != (k_all, 3, 3):
        raise InputError(
            f"increments must be ({k_all}, 3) and shape_increments ({k_all}, 3, 3), "
            f"got {dz.shape}, {cd.shape}"
        )
    if not (np.all(np.isfinite(dz)) and np.all(np.isfinite(cd))):
        raise InputError("dead-reckoning increments and shapes must be finite")
    if not (math.isfinite(bound_alpha) and bound_alpha >= 0):
        raise InputError(f"bound_alpha must be finite and ≥ 0, got {bound_alpha}")
    next_close = np.zeros(k_all, dtype=bool)
    if stamps is None:
        skip = np.zeros(k_all, dtype=bool)
    else:
        t = np.asarray(stamps, dtype=np.float64).reshape(-1)
        if t.shape != (k_all,):
            raise InputError(f"stamps must have shape ({k_all},), got {t.shape}")
        skip = np.asarray(
            close_bearing_mask(alphas, t, min_separation=cfg.min_separation, scan_period=cfg.scan_period),
            dtype=bool,
        )
        if k_all > 1 and cfg.duplicate_window > 0:
            gap = np.abs((np.diff(alphas) + np.pi) % (2 * np.pi) - np.pi)
            next_close[:-1] = (gap < cfg.duplicate_window) & (np.diff(t) < 0.5 * cfg.scan_period)
    skip = skip | ~np.isfinite(alphas)
    t_events = np.zeros(k_all)
    if stamps is not None:
        t_events = np.ascontiguousarray(stamps, dtype=np.float64).reshape(-1)
    size, crit, weight = cfg._codes()
    out_c = np.zeros((k_all, 3))
    out_p = np.zeros((k_all, 3, 3))
    out_s = np.zeros(k_all, dtype=np.intp)
    out_l = np.full(k_all, -1, dtype=np.intp)
    out_cm = np.zeros(k_all)
    reinits: list[int] = []
    start = 0
    c, p = c0, p0
    while start < k_all:
        stop = _track_kernel(
            c, p, start, alphas, skip, next_close, dz, cd, km.positions, km.shape_bounds, km.walls,
            float(bound_alpha),
            size, crit, weight, cfg.steepness, cfg.midpoint, cfg.clip, cfg.n_iterations,
            cfg.linearization_margin, cfg.max_range, cfg.max_inconsistent, cfg.lost_rate, cfg.lost_beta,
            out_c, out_p, out_s, out_l, out_cm, t_events, _TEMPORAL_CODES[cfg.temporal],
            float(cfg.temporal_margin), float(cfg.temporal_max_age),
        )
        if stop >= k_all:
            break
        res = reinitialize(stop) if reinitialize is not None else None
        if res is None:
            c, p = out_c[stop].copy(), out_p[stop].copy()
            start = stop + 1
            continue
        new_set, valid_after = res
        if not (stop <= valid_after < k_all):
            raise InputError(f"reinitialize returned event index {valid_after}, expected {stop}…{k_all - 1}")
        c, p = _state_arrays(new_set)
        out_c[stop + 1 : valid_after + 1] = c
        out_p[stop + 1 : valid_after + 1] = p
        out_s[stop + 1 : valid_after + 1] = EventStatus.SKIPPED
        out_c[valid_after] = c
        out_p[valid_after] = p
        out_s[valid_after] = EventStatus.REINITIALIZED
        reinits.append(int(valid_after))
        start = valid_after + 1
    return TrackResult(out_c, out_p, out_s, out_l, out_cm, tuple(reinits))
