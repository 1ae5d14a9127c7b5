"""Configuration and event outcomes of the set-membership tracker (Hanebeck & Schmidt §4).

Re-exported by `loc2d.estimation.set_membership`, where they are documented for users.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum, StrEnum

import numpy as np

from loc2d._typing import FloatArray
from loc2d.errors import InputError
from loc2d.estimation._set_membership_kernel import (
    N_PARAMS,
    P_BOUND_ALPHA,
    P_BOUND_RANGE,
    P_BOUND_RANGE_REL,
    P_CLIP,
    P_CRITERION,
    P_ITERATIONS,
    P_LOST_BETA,
    P_LOST_RATE,
    P_MARGIN,
    P_MAX_INCONSISTENT,
    P_MAX_RANGE,
    P_MIDPOINT,
    P_SIZE,
    P_STEEPNESS,
    P_TEMPORAL,
    P_TEMPORAL_MARGIN,
    P_TEMPORAL_MAX_AGE,
    P_WEIGHTING,
    ST_AMBIGUOUS,
    ST_FUSED,
    ST_INCONSISTENT,
    ST_LOST,
    ST_NO_REDUCTION,
    ST_REINITIALIZED,
    ST_SKIPPED,
    ST_UNBOUNDED,
    ST_UNCONFIRMED,
    TEMPORAL_CHECK,
    TEMPORAL_CONFIRM,
    TEMPORAL_OFF,
)
from loc2d.sets._kernels import CRIT_PROJECTION, CRIT_VOLUME, WEIGHT_LOGISTIC, WEIGHT_NONE
from loc2d.sets.minkowski import SizeMeasure
from loc2d.sets.strips import Criterion, Weighting


class EventStatus(IntEnum):
    """What the tracker did with a bearing event."""

    FUSED = ST_FUSED  # associated and fused (the set shrank)
    NO_REDUCTION = ST_NO_REDUCTION  # associated; the strip contained the whole set (Fig. 1.1 a)
    AMBIGUOUS = ST_AMBIGUOUS  # several landmarks consistent: skipped
    SKIPPED = ST_SKIPPED  # too close to a neighbouring bearing of the same scan, or not a number
    INCONSISTENT = ST_INCONSISTENT  # no landmark consistent: skipped (false bearing, or lost)
    LOST = ST_LOST  # the consecutive-inconsistency limit was hit here
    REINITIALIZED = ST_REINITIALIZED  # the set was replaced by a re-initialisation after this event
    UNCONFIRMED = ST_UNCONFIRMED  # associated, not confirmed by the landmark's previous bearing
    UNBOUNDED = ST_UNBOUNDED  # the set had saturated (no heading bound left): bearing not used


class TemporalTest(StrEnum):
    """Temporal consistency of a landmark's bearings (`TrackerConfig.temporal`)."""

    OFF = "off"
    CHECK = "check"  # a bearing outside the predicted change is not fused
    CONFIRM = "confirm"  # also defer a landmark's first bearing until the next one confirms it

    @property
    def code(self) -> int:
        return {
            TemporalTest.OFF: TEMPORAL_OFF,
            TemporalTest.CHECK: TEMPORAL_CHECK,
            TemporalTest.CONFIRM: TEMPORAL_CONFIRM,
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

    def kernel_params(
        self, bound_alpha: float, *, temporal: bool = True, bound_range: float = 0.0,
        bound_range_relative: float = 0.0,
    ) -> FloatArray:  # fmt: skip
        """The packed settings array of `loc2d.estimation._set_membership_kernel` (``P_*`` layout); the
        range bound δρ = bound_range + bound_range_relative · ρ is used by range–bearing tracks only."""
        p = np.zeros(N_PARAMS)
        p[P_BOUND_RANGE] = bound_range
        p[P_BOUND_RANGE_REL] = bound_range_relative
        p[P_BOUND_ALPHA] = bound_alpha
        p[P_SIZE] = self.size.code
        p[P_CRITERION] = CRIT_VOLUME if self.criterion == Criterion.VOLUME else CRIT_PROJECTION
        p[P_WEIGHTING] = WEIGHT_LOGISTIC if self.weighting == Weighting.LOGISTIC else WEIGHT_NONE
        p[P_STEEPNESS] = self.steepness
        p[P_MIDPOINT] = self.midpoint
        p[P_CLIP] = float(self.clip)
        p[P_ITERATIONS] = self.n_iterations
        p[P_MARGIN] = float(self.linearization_margin)
        p[P_MAX_RANGE] = self.max_range
        p[P_MAX_INCONSISTENT] = self.max_inconsistent
        p[P_LOST_RATE] = self.lost_rate
        p[P_LOST_BETA] = self.lost_beta
        p[P_TEMPORAL] = self.temporal.code if temporal else TEMPORAL_OFF
        p[P_TEMPORAL_MARGIN] = self.temporal_margin
        p[P_TEMPORAL_MAX_AGE] = self.temporal_max_age
        return p
