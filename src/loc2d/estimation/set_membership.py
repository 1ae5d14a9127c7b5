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

import numpy as np

from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation._set_membership_config import EventStatus, TemporalTest, TrackerConfig
from loc2d.estimation._set_membership_kernel import step, track_segment
from loc2d.estimation._set_membership_ops import is_unbounded, range_strip_arrays, strip_arrays
from loc2d.estimation._set_membership_ops import propagate as kernel_propagate
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.landmarks import LandmarkMap
from loc2d.sets.ellipsoid import Ellipsoid
from loc2d.sets.minkowski import SizeMeasure
from loc2d.sets.strips import FusionCase, Strip, StripFusion, intersect_strip

__all__ = [
    "EventStatus",
    "KernelMap",
    "Reinitializer",
    "StepResult",
    "TemporalTest",
    "TrackResult",
    "TrackerConfig",
    "bearing_strip",
    "close_bearing_mask",
    "fuse_bearing",
    "fuse_range",
    "propagate",
    "propagation_jacobians",
    "range_strip",
    "track",
    "tracker_step",
]


def _state_arrays(state: Ellipsoid) -> tuple[FloatArray, FloatArray]:
    """Writable copies of the set's centre and shape (the kernels' one specialisation: an
    `Ellipsoid`'s arrays are read-only, and numba compiles read-only arguments separately)."""
    if state.dim != 3:
        raise InputError(f"the posture set must be 3-D (x, y, ψ), got dimension {state.dim}")
    return np.array(state.center), np.array(state.shape)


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
    nc, np_ = kernel_propagate(c, p, dz, cd, code, bool(linearization_margin))
    if is_unbounded(np_):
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
    a, b, _ = strip_arrays(c, c, p, float(bearing), float(lm[0]), float(lm[1]), clm, float(bound_alpha),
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


def range_strip(
    state: Ellipsoid,
    rho: float,
    landmark_xy: ArrayLike,
    shape_landmark: ArrayLike,
    bound_range: float,
    *,
    linearization_margin: bool = True,
) -> Strip:
    """The strip of one range ``rho`` [m] to a landmark (range–bearing sensors), ``|ρ − |L − p|| ≤ δρ``.

    Linearised at the set's centre beside the bearing's strip; with ``linearization_margin`` the exact
    remainder of the norm over the set is added (one-sided, see
    `loc2d.estimation._set_membership_ops.range_strip`), so every posture of the set consistent with
    the range lies in the strip. ``bound_range`` is δρ [m], ``shape_landmark`` the landmark's bound (m²).
    """
    c, p = _state_arrays(state)
    lm = np.asarray(landmark_xy, dtype=np.float64).reshape(-1)
    clm = np.ascontiguousarray(shape_landmark, dtype=np.float64)
    if lm.shape != (2,) or clm.shape != (2, 2):
        raise InputError("landmark_xy must be (2,) and shape_landmark (2, 2)")
    if not (math.isfinite(rho) and rho >= 0 and bound_range >= 0 and np.all(np.isfinite(lm))):
        raise InputError("range must be finite and ≥ 0, bound_range ≥ 0 and the landmark finite")
    a, b, e_max = range_strip_arrays(c, c, p, float(rho), float(lm[0]), float(lm[1]), clm, float(bound_range),
                                     bool(linearization_margin))  # fmt: skip
    if not math.isfinite(e_max):
        raise InputError("the set's centre is at the landmark: the range strip is undefined")
    return Strip(a, b)


def fuse_range(
    state: Ellipsoid,
    rho: float,
    landmark_xy: ArrayLike,
    shape_landmark: ArrayLike,
    bound_range: float,
    config: TrackerConfig | None = None,
) -> StripFusion:
    """Fuse one associated range into the set (its `range_strip`, then eqs. (24)–(30) as for a bearing,
    relinearised ``n_iterations`` times); falsy when inconsistent. Fuse a range–bearing measurement as
    `fuse_bearing` followed by `fuse_range` on its result."""
    cfg = config or TrackerConfig()
    strip = range_strip(state, rho, landmark_xy, shape_landmark, bound_range,
                        linearization_margin=cfg.linearization_margin)

    def cut(normal: FloatArray, offset: float) -> StripFusion:
        return intersect_strip(state, normal, offset, criterion=cfg.criterion, axes=(0, 1),
                               weighting=cfg.weighting, steepness=cfg.steepness, midpoint=cfg.midpoint,
                               clip=cfg.clip)  # fmt: skip

    out = cut(strip.normal, strip.offset)
    c, p = _state_arrays(state)
    lm = np.asarray(landmark_xy, dtype=np.float64).reshape(-1)
    clm = np.ascontiguousarray(shape_landmark, dtype=np.float64)
    for _ in range(cfg.n_iterations - 1):
        if out.case in (FusionCase.INCONSISTENT, FusionCase.NO_REDUCTION):
            break
        a, b, _ = range_strip_arrays(np.array(out.center), c, p, float(rho), float(lm[0]), float(lm[1]), clm,
                                     float(bound_range), bool(cfg.linearization_margin))  # fmt: skip
        out = cut(a, b)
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
    nc, np_, status, j, cm = step(
        c, p, dz, cd, float(bearing), km.positions, km.shape_bounds, km.walls, params
    )
    out = Ellipsoid.unbounded(nc) if is_unbounded(np_) else Ellipsoid(nc, np_)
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
    ranges: ArrayLike | None = None,
    bound_range: float = 0.0,
    bound_range_relative: float = 0.0,
) -> TrackResult:
    """Track the posture set over K bearing events (range–bearing events with ``ranges``).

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
    ranges : array_like, shape (K,), optional
        The range of each bearing [m] (NaN: none): a candidate landmark must also meet the range's
        strip (`range_strip`), which is fused after the bearing's (skipped if it contradicts the set),
        with the bound δρ = ``bound_range`` + ``bound_range_relative`` · ρ [m, -].
    """
    cfg = config or TrackerConfig()
    km = KernelMap.from_map(landmark_map)
    c, p = _state_arrays(initial)
    alphas = np.ascontiguousarray(bearings, dtype=np.float64).reshape(-1)
    k_all = alphas.shape[0]
    dz, cd = _increment_arrays(increments, shape_increments, k_all)
    if not (math.isfinite(bound_alpha) and bound_alpha >= 0):
        raise InputError(f"bound_alpha must be finite and ≥ 0, got {bound_alpha}")
    t_events, usable, next_close = _scan_masks(alphas, stamps, cfg)
    rho = np.full(k_all, np.nan)
    if ranges is not None:
        rho = np.ascontiguousarray(ranges, dtype=np.float64).reshape(-1)
    if rho.shape != (k_all,) or np.any(np.isinf(rho)) or np.any(rho < 0):
        raise InputError(f"ranges must be {k_all} values ≥ 0 (NaN: none), got shape {rho.shape}")
    if not (bound_range >= 0 and bound_range_relative >= 0):
        raise InputError("bound_range and bound_range_relative must be ≥ 0")
    params = cfg.kernel_params(float(bound_alpha), bound_range=float(bound_range),
                               bound_range_relative=float(bound_range_relative))  # fmt: skip
    out = (
        np.zeros((k_all, 3)), np.zeros((k_all, 3, 3)), np.zeros(k_all, dtype=np.intp),
        np.full(k_all, -1, dtype=np.intp), np.zeros(k_all),
    )
    out_c, out_p, out_s, out_l, out_cm = out
    reinits: list[int] = []
    start = 0
    while start < k_all:
        stop = track_segment(
            c, p, start, alphas, usable, next_close, dz, cd, t_events, km.positions, km.shape_bounds,
            km.walls, params, out, rho,
        )
        if stop >= k_all:
            break
        res = reinitialize(stop) if reinitialize is not None else None
        if res is None:  # go on from the lost set
            c, p = out_c[stop].copy(), out_p[stop].copy()
            start = stop + 1
            continue
        new_set, valid_after = res
        if not (stop <= valid_after < k_all):
            raise InputError(f"reinitialize returned event index {valid_after}, expected {stop}…{k_all - 1}")
        c, p = _state_arrays(new_set)
        out_c[stop + 1 : valid_after + 1] = c
        out_p[stop + 1 : valid_after + 1] = p
        out_s[stop + 1 : valid_after] = EventStatus.SKIPPED
        out_c[valid_after] = c
        out_p[valid_after] = p
        out_s[valid_after] = EventStatus.REINITIALIZED
        reinits.append(int(valid_after))
        start = valid_after + 1
    return TrackResult(out_c, out_p, out_s, out_l, out_cm, tuple(reinits))


def _increment_arrays(
    increments: ArrayLike, shape_increments: ArrayLike, k_all: int
) -> tuple[FloatArray, FloatArray]:
    """The dead-reckoning increments (K, 3) and their shapes (K, 3, 3), checked."""
    dz = np.ascontiguousarray(increments, dtype=np.float64)
    cd = np.ascontiguousarray(shape_increments, dtype=np.float64)
    if dz.shape != (k_all, 3) or cd.shape != (k_all, 3, 3):
        raise InputError(
            f"increments must be ({k_all}, 3) and shape_increments ({k_all}, 3, 3), "
            f"got {dz.shape}, {cd.shape}"
        )
    if not (np.all(np.isfinite(dz)) and np.all(np.isfinite(cd))):
        raise InputError("dead-reckoning increments and shapes must be finite")
    return dz, cd


def _scan_masks(
    alphas: FloatArray, stamps: ArrayLike | None, cfg: TrackerConfig
) -> tuple[FloatArray, BoolArray, BoolArray]:
    """Event times (zeros without stamps), usable bearings, and "the next bearing may duplicate this one".

    Bearings of one scan closer than ``min_separation`` are not usable; ``next_close[k]``: bearing
    k+1 is of the same scan and within ``duplicate_window`` (see `TrackerConfig`).
    """
    k_all = alphas.shape[0]
    next_close = np.zeros(k_all, dtype=bool)
    if stamps is None:
        return np.zeros(k_all), np.isfinite(alphas), next_close
    t = np.ascontiguousarray(stamps, dtype=np.float64).reshape(-1)
    if t.shape != (k_all,):
        raise InputError(f"stamps must have shape ({k_all},), got {t.shape}")
    skip = close_bearing_mask(alphas, t, min_separation=cfg.min_separation, scan_period=cfg.scan_period)
    if k_all > 1 and cfg.duplicate_window > 0:
        gap = np.abs(wrap_angle(np.diff(alphas)))
        next_close[:-1] = (gap < cfg.duplicate_window) & (np.diff(t) < 0.5 * cfg.scan_period)
    return t, ~(np.asarray(skip, dtype=bool) | ~np.isfinite(alphas)), next_close
