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

The per-event work is one compiled kernel (`loc2d.estimation._set_membership_kernel.event`, used by
both `tracker_step` and `track`): about 2 µs per event.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum, StrEnum

import numpy as np

from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation import _set_membership_kernel as _sk
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.landmarks import LandmarkMap
from loc2d.sets import _kernels as _k
from loc2d.sets.ellipsoid import Ellipsoid
from loc2d.sets.minkowski import SizeMeasure
from loc2d.sets.strips import Criterion, FusionCase, Strip, StripFusion, Weighting, intersect_strip


class EventStatus(IntEnum):
    """What the tracker did with a bearing event."""

    FUSED = _sk.ST_FUSED  # associated and fused (the set shrank)
    NO_REDUCTION = _sk.ST_NO_REDUCTION  # associated; the strip contained the whole set (Fig. 1.1 a)
    AMBIGUOUS = _sk.ST_AMBIGUOUS  # several landmarks consistent: skipped
    SKIPPED = _sk.ST_SKIPPED  # too close to a neighbouring bearing of the same scan, or not a number
    INCONSISTENT = _sk.ST_INCONSISTENT  # no landmark consistent: skipped (false bearing, or lost)
    LOST = _sk.ST_LOST  # the consecutive-inconsistency limit was hit here
    REINITIALIZED = _sk.ST_REINITIALIZED  # the set was replaced by a re-initialisation after this event
    UNCONFIRMED = _sk.ST_UNCONFIRMED  # associated, not confirmed by the landmark's previous bearing
    UNBOUNDED = _sk.ST_UNBOUNDED  # the set had saturated (no heading bound left): bearing not used


class TemporalTest(StrEnum):
    """Temporal consistency of a landmark's bearings (`TrackerConfig.temporal`)."""

    OFF = "off"
    CHECK = "check"  # a bearing outside the predicted change is not fused
    CONFIRM = "confirm"  # also defer a landmark's first bearing until the next one confirms it

    @property
    def code(self) -> int:
        return {
            TemporalTest.OFF: _sk.TEMPORAL_OFF,
            TemporalTest.CHECK: _sk.TEMPORAL_CHECK,
            TemporalTest.CONFIRM: _sk.TEMPORAL_CONFIRM,
        }[self]


def _as_enum(cls: type[StrEnum], value: object, name: str) -> StrEnum:
    try:
        return cls(str(value))
    except ValueError:
        raise InputError(f"{name} must be one of {', '.join(m.value for m in cls)}, got {value!r}") from None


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
        (≈ ρσψ) and the set keeps shrinking; a second-order margin (½Φ²ρ + Φ r_p) stopped every cut once
        Φ ≳ 0.1 rad at ρ = 6 m. Regime limit: with one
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

    size: SizeMeasure = SizeMeasure.TRACE
    criterion: Criterion = Criterion.PROJECTION
    weighting: Weighting = Weighting.LOGISTIC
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
    temporal: TemporalTest = TemporalTest.CONFIRM
    temporal_margin: float = 2e-4
    temporal_max_age: float = 0.075

    def __post_init__(self) -> None:
        for name, cls in (("size", SizeMeasure), ("criterion", Criterion), ("weighting", Weighting),
                          ("temporal", TemporalTest)):
            object.__setattr__(self, name, _as_enum(cls, getattr(self, name), f"tracker {name}"))
        if self.n_iterations < 1:
            raise InputError("tracker n_iterations must be ≥ 1")
        if self.max_inconsistent < 1:
            raise InputError("tracker max_inconsistent must be ≥ 1")
        if not (0 < self.lost_beta <= 1 and 0 < self.lost_rate <= 1):
            raise InputError("tracker lost_beta and lost_rate must lie in (0, 1]")
        if not (self.min_separation >= 0 and self.duplicate_window >= 0):
            raise InputError("tracker min_separation and duplicate_window must be ≥ 0")
        if not (self.scan_period > 0 and self.max_range > 0):
            raise InputError("tracker scan_period and max_range must be positive")
        if not (self.temporal_margin >= 0 and self.temporal_max_age > 0):
            raise InputError("tracker temporal_margin must be ≥ 0 and temporal_max_age positive")

    @classmethod
    def paper(cls) -> TrackerConfig:
        """The paper's choices: κ by M (eq. (15)), λ for the xy projection (27)–(28), logistic (30)."""
        return cls(size=SizeMeasure.M)

    def kernel_params(self, bound_alpha: float, *, temporal: bool = True) -> FloatArray:
        """The packed settings array of `loc2d.estimation._set_membership_kernel` (``P_*`` layout)."""
        p = np.zeros(_sk.N_PARAMS)
        p[_sk.P_BOUND_ALPHA] = bound_alpha
        p[_sk.P_SIZE] = self.size.code
        p[_sk.P_CRITERION] = _k.CRIT_VOLUME if self.criterion == Criterion.VOLUME else _k.CRIT_PROJECTION
        p[_sk.P_WEIGHTING] = _k.WEIGHT_LOGISTIC if self.weighting == Weighting.LOGISTIC else _k.WEIGHT_NONE
        p[_sk.P_STEEPNESS] = self.steepness
        p[_sk.P_MIDPOINT] = self.midpoint
        p[_sk.P_CLIP] = float(self.clip)
        p[_sk.P_ITERATIONS] = self.n_iterations
        p[_sk.P_MARGIN] = float(self.linearization_margin)
        p[_sk.P_MAX_RANGE] = self.max_range
        p[_sk.P_MAX_INCONSISTENT] = self.max_inconsistent
        p[_sk.P_LOST_RATE] = self.lost_rate
        p[_sk.P_LOST_BETA] = self.lost_beta
        p[_sk.P_TEMPORAL] = self.temporal.code if temporal else _sk.TEMPORAL_OFF
        p[_sk.P_TEMPORAL_MARGIN] = self.temporal_margin
        p[_sk.P_TEMPORAL_MAX_AGE] = self.temporal_max_age
        return p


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
    size: SizeMeasure | str = SizeMeasure.TRACE,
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
    code = SizeMeasure.parse(size).code
    nc, np_ = _sk.propagate(c, p, dz, cd, code, bool(linearization_margin))
    if _sk.is_unbounded(np_):
        return Ellipsoid.unbounded(nc)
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
    a, b, _ = _sk.strip_arrays(c, c, p, float(bearing), float(lm[0]), float(lm[1]), clm, float(bound_alpha),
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
        if out.case in (FusionCase.INCONSISTENT, FusionCase.NO_REDUCTION):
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
    dz = np.ascontiguousarray(increment, dtype=np.float64).reshape(3)
    cd = np.ascontiguousarray(shape_increment, dtype=np.float64).reshape(3, 3)
    params = cfg.kernel_params(float(bound_alpha), temporal=False)
    nc, np_, status, j, cm = _sk.step(
        c, p, dz, cd, float(bearing), km.positions, km.shape_bounds, km.walls, params
    )
    out = Ellipsoid.unbounded(nc) if _sk.is_unbounded(np_) else Ellipsoid(nc, np_)
    return StepResult(out, EventStatus(int(status)), int(j), float(cm))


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
    d = np.abs(wrap_angle(np.diff(a)))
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
            gap = np.abs(wrap_angle(np.diff(alphas)))
            next_close[:-1] = (gap < cfg.duplicate_window) & (np.diff(t) < 0.5 * cfg.scan_period)
    skip = skip | ~np.isfinite(alphas)
    t_events = np.zeros(k_all)
    if stamps is not None:
        t_events = np.ascontiguousarray(stamps, dtype=np.float64).reshape(-1)
    params = cfg.kernel_params(float(bound_alpha))
    usable = ~skip
    out_c = np.zeros((k_all, 3))
    out_p = np.zeros((k_all, 3, 3))
    out_s = np.zeros(k_all, dtype=np.intp)
    out_l = np.full(k_all, -1, dtype=np.intp)
    out_cm = np.zeros(k_all)
    out = (out_c, out_p, out_s, out_l, out_cm)
    reinits: list[int] = []
    start = 0
    c, p = c0, p0
    while start < k_all:
        stop = _sk.track_segment(
            c, p, start, alphas, usable, next_close, dz, cd, t_events, km.positions, km.shape_bounds,
            km.walls, params, out,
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
