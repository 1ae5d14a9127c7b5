"""Configuration of the MRCLAM runs (`loc2d.experiments.mrclam`): nested parts, one default per setting.

Parts: the odometry error model and its box bound (`loc2d.sensors.velocity_odometry`), the
initialisation (`InitConfig`, nesting the vote of `loc2d.estimation.window_init`), the re-seeding of a
lost bank (`ReseedConfig`), the EKF bank (`BankConfig`, nesting `loc2d.estimation.bearing_mht.MhtConfig`),
the set-membership tracker (`SetMembershipConfig`, nesting `loc2d.estimation.set_membership.TrackerConfig`)
and the offline smoother (`loc2d.estimation.bearing_smoother.SmootherConfig`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

from loc2d.errors import InputError
from loc2d.estimation.bearing_integrity import BearingIntegrityConfig
from loc2d.estimation.bearing_mht import MhtConfig
from loc2d.estimation.bearing_smoother import SmootherConfig
from loc2d.estimation.range_window_init import RangeVoteConfig
from loc2d.estimation.set_membership import TrackerConfig
from loc2d.estimation.window_init import WindowVoteConfig
from loc2d.sensors.velocity_odometry import IncrementBounds, VelocityNoise

__all__ = [
    "Association",
    "BankConfig",
    "Estimator",
    "InitConfig",
    "MrclamConfig",
    "ReseedConfig",
    "SetMembershipConfig",
    "Start",
]


class Estimator(enum.StrEnum):
    """The estimators of a run (reported in this order)."""

    SET_MEMBERSHIP = "sm"
    EKF_BANK = "ekf"
    SMOOTHER = "smoother"
    SNAPSHOT = "snapshot"


class Start(enum.StrEnum):
    """How the trackers start: the bearing-window vote, or (labelled "tracking only") at Vicon."""

    BEARINGS = "bearings"
    GROUNDTRUTH = "groundtruth"


class Association(enum.StrEnum):
    """Association by bearing (the result), or given by the barcodes (the association ceiling)."""

    BEARINGS = "bearings"
    BARCODES = "barcodes"


#: Decimals of the χ² quantile of `BankConfig.inside_threshold`.
INSIDE_DECIMALS = 2


def _positive(values: dict[str, float], what: str) -> None:
    for name, v in values.items():
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise InputError(f"{what} {name} must be a finite number > 0, got {v}")


@dataclass(frozen=True)
class InitConfig:
    """The start of the trackers.

    start : `Start`.
    window : the bearings of this many seconds form one vote window (also the re-seed window).
    gains : turn gains of the odometry tried by the vote (the Creates turn less than commanded).
    modes : distinct vote modes that enter the bank.
    sigma_xy, sigma_heading : the covariance of each mode's hypothesis.
    area_margin : the voted area is the landmarks' bounding box grown by this [m].
    vote : the grid vote.
    range_vote : with ranges, the pairwise range-consistency vote that replaces the grid vote.
    """

    start: Start = Start.BEARINGS
    window: float = 10.0
    gains: tuple[float, ...] = (0.85, 0.9, 0.95, 1.0)
    modes: int = 12
    sigma_xy: float = 0.15
    sigma_heading: float = 0.06
    area_margin: float = 1.5
    vote: WindowVoteConfig = field(default_factory=WindowVoteConfig)
    range_vote: RangeVoteConfig = field(default_factory=RangeVoteConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _enum(Start, self.start, "init"))
        _positive(
            {"window": self.window, "sigma_xy": self.sigma_xy, "sigma_heading": self.sigma_heading}, "init"
        )
        if self.modes < 1 or not self.gains:
            raise InputError("init modes must be >= 1 and at least one turn gain given")


@dataclass(frozen=True)
class ReseedConfig:
    """Re-seeding a lost bank (``enabled``).

    By bearings: while fewer than ``explained`` of the bank's last ``count`` bearings are explained by
    landmarks, or its position spread exceeds ``spread`` [m], the ``modes`` best vote modes of the last
    window are added every ``interval`` seconds, ``penalty`` nats below the best. With the barcodes: a
    bank that rejected most of its last ``count`` identified bearings (or spread out) is re-seeded from
    the N-bearing solve of a frame with ≥ 3 distinct identified landmarks, with covariance
    ``sigma_xy``, ``sigma_heading``.
    """

    enabled: bool = True
    interval: float = 10.0
    count: int = 12
    explained: float = 0.4
    spread: float = 0.5
    modes: int = 4
    penalty: float = 3.0
    sigma_xy: float = 0.3
    sigma_heading: float = 0.1

    def __post_init__(self) -> None:
        _positive(
            {
                "interval": self.interval,
                "spread": self.spread,
                "sigma_xy": self.sigma_xy,
                "sigma_heading": self.sigma_heading,
            },
            "reseed",
        )
        if self.count < 1 or self.modes < 1 or not 0 <= self.explained <= 1 or not self.penalty >= 0:
            raise InputError("reseed count and modes must be >= 1, explained in [0, 1] and penalty >= 0")


@dataclass(frozen=True)
class BankConfig:
    """The EKF bank: the tracker, the priors of the turn gain and translation scale of each new
    hypothesis, and the probability of the ellipsoid that scores "inside"."""

    mht: MhtConfig = field(default_factory=MhtConfig)
    sigma_gain: float = 0.1
    sigma_scale: float = 0.1
    inside_probability: float = 0.99

    def __post_init__(self) -> None:
        if not (0.0 < self.inside_probability < 1.0):
            raise InputError(f"bank inside_probability must be in (0, 1), got {self.inside_probability}")

    @property
    def inside_threshold(self) -> float:
        """χ²(3) quantile of ``inside_probability``, to the two decimals of a printed χ² table (11.34 at
        99 %; the published MRCLAM figures were scored with it: the unrounded 11.3449 moves the bank's
        "inside" of robots 1, 4 and 5 in the fourth digit)."""
        # χ²(k) quantile 2·P⁻¹(k/2, p) (P the regularised lower incomplete gamma function), as
        # scipy.stats.chi2.ppf computes it, without importing scipy.stats (~1 s)
        from scipy.special import gammaincinv

        return round(2.0 * float(gammaincinv(1.5, self.inside_probability)), INSIDE_DECIMALS)


@dataclass(frozen=True)
class SetMembershipConfig:
    """The set-membership tracker (Hanebeck & Schmidt §4) fed with the bank's associations.

    bound_alpha : bearing error bound δα [rad]; landmark_radius : the landmark disc [m].
    fuse_ranges : with ranges, also fuse each range's strip (`loc2d.estimation.set_membership.fuse_range`)
        with the bound δρ = bound_range + bound_range_relative · ρ [m, -]. Off by default: MRCLAM's camera
        ranges are heavy-tailed (p90 |error| 0.18–0.40 m, outliers beyond any useful bound), and fused
        as bounded strips they cost the tracker (robot 1, barcodes, Vicon start: median 0.128 → 0.187 m,
        p90 0.32 → 0.94 m); the tracker still gains from the bank's range-aided associations.
    seed_scale : the set starts (and restarts) from the bank's covariance times this.
    reseed_distance : restart when the bank's estimate lies farther out of the set (squared set distance).
    max_inconsistent : restart after this many contradicting bearings in a row.
    max_trace : restart when the set's trace grows beyond this (a long gap without bearings).
    """

    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    bound_alpha: float = 0.08
    landmark_radius: float = 0.03
    fuse_ranges: bool = False
    bound_range: float = 0.15
    bound_range_relative: float = 0.1
    seed_scale: float = 11.34
    reseed_distance: float = 4.0
    max_trace: float = 100.0
    max_inconsistent: int = 12

    def __post_init__(self) -> None:
        _positive(
            {
                "bound_alpha": self.bound_alpha,
                "landmark_radius": self.landmark_radius,
                "bound_range": self.bound_range,
                "seed_scale": self.seed_scale,
                "reseed_distance": self.reseed_distance,
                "max_trace": self.max_trace,
            },
            "set-membership",
        )
        if not (math.isfinite(self.bound_range_relative) and self.bound_range_relative >= 0):
            raise InputError(
                f"set-membership bound_range_relative must be >= 0, got {self.bound_range_relative}"
            )
        if self.max_inconsistent < 1:
            raise InputError(f"set-membership max_inconsistent must be >= 1, got {self.max_inconsistent}")


def _enum(kind: type[Any], value: Any, what: str) -> Any:
    try:
        return kind(value)
    except ValueError:
        allowed = ", ".join(repr(str(m)) for m in kind)
        raise InputError(f"{what} must be one of {allowed}, got {value!r}") from None


@dataclass(frozen=True)
class MrclamConfig:
    """Parameters of the MRCLAM runs (SI units, radians); see `loc2d.experiments.mrclam`.

    estimators : `Estimator` values, reported in `Estimator` order ("snapshot" needs the barcodes).
    association : `Association`.
    use_robot_bearings : feed the bearings to the other robots too (false bearings for a landmark map).
    use_ranges : also feed the camera's ranges (range–bearing measurements; the EKF bank fuses them
        with ``bank.mht.sigma_range``, the set-membership tracker with ``set_membership.bound_range``).
        Off by default: the bearing-only run is the result.
    camera_offset : (x, y) [m] of the camera in the robot frame (every estimator; the smoother's own
        ``camera_offset`` must be left at its default, this one is used).
    calibrate_camera : with the barcodes and the Vicon start (one known start, identities given), the
        EKF is the self-calibrating EKF of `loc2d.estimation.camera_calibration` (pose, turn gain, speed
        scale and the camera's position and yaw in the robot frame, online) instead of the bank; its
        bearing noise, gate, gain and scale priors and walks are the bank's (``bank``).
    calibration_spin_noise : its odometry's extra heading noise while turning on the spot
        (``odometry.sigma_rot_spin_per_sqrt_s`` for that EKF and the set it feeds) [rad/√s]. Rule: the
        smallest value in steps of 0.01 for which the 1-s heading NEES of the commanded increments
        against Vicon, turning on the spot, is ≤ 1.2 on every robot of Dataset 7 (robots 2–5: 2.6–4.7
        without, 0.63–1.19 with 0.08; driving 0.21–0.56 either way). The association paths keep
        ``odometry``'s 0: the wider heading gates cost the bearing-only association more than the honest
        covariance gains (measured on Dataset 7, Vicon start: medians move both ways by metres).
    calibration_scale_walk : its speed scale's random walk [1/√s]. Rule: the rms change of the speed
        scale fitted (Vicon against commanded distance) over consecutive 60-s windows, / √(2·60 s),
        median over the five robots of Dataset 7 (0.004–0.009 per robot; the per-minute scale spans
        0.74–1.05). Its gain walk is the bank's (the measured gain drift, 0.004–0.011, gave no gain).
    sigma_camera_offset, sigma_camera_yaw : its prior σ of the camera's position [m] (around
        ``camera_offset``) and yaw [rad]: mounting tolerances (a camera on a ~0.35 m robot, ~1°).
    cluster_radius : landmarks closer than this form one group for the group-level association score.
    team : run every robot twice; in the second pass each robot's EKF bank is given the other robots'
        EKF-bank poses of the first pass (their own estimates, as a team sharing its poses) as moving
        objects (`loc2d.experiments.mrclam_team`); needs the "ekf" estimator. Labelled " [team]".
    integrity : the trackers' integrity monitors (`loc2d.estimation.bearing_integrity`); their window
        and lost tests are taken from ``reseed`` and ``set_membership`` (one setting each).
    """

    estimators: tuple[Estimator, ...] = (Estimator.SET_MEMBERSHIP, Estimator.EKF_BANK, Estimator.SMOOTHER)
    association: Association = Association.BEARINGS
    use_robot_bearings: bool = True
    use_ranges: bool = False
    camera_offset: tuple[float, float] = (0.0, 0.0)
    calibrate_camera: bool = True
    calibration_spin_noise: float = 0.08
    calibration_scale_walk: float = 0.007
    sigma_camera_offset: float = 0.1
    sigma_camera_yaw: float = 0.02
    cluster_radius: float = 0.3
    team: bool = False
    odometry: VelocityNoise = field(default_factory=VelocityNoise)
    bounds: IncrementBounds = field(default_factory=IncrementBounds)
    init: InitConfig = field(default_factory=InitConfig)
    reseed: ReseedConfig = field(default_factory=ReseedConfig)
    bank: BankConfig = field(default_factory=BankConfig)
    set_membership: SetMembershipConfig = field(default_factory=SetMembershipConfig)
    smoother: SmootherConfig = field(default_factory=SmootherConfig)
    integrity: BearingIntegrityConfig = field(default_factory=BearingIntegrityConfig)

    def __post_init__(self) -> None:
        est = tuple(_enum(Estimator, e, "estimator") for e in self.estimators)
        object.__setattr__(self, "estimators", est)
        object.__setattr__(self, "association", _enum(Association, self.association, "association"))
        if Estimator.SNAPSHOT in est and self.association != Association.BARCODES:
            raise InputError("the snapshot estimator needs association 'barcodes' (it solves frames alone)")
        off = self.camera_offset
        if not (len(off) == 2 and all(isinstance(v, int | float) and math.isfinite(v) for v in off)):
            raise InputError(f"camera_offset must be two finite numbers (x, y) [m], got {off}")
        sig = {
            "sigma_camera_offset": self.sigma_camera_offset,
            "sigma_camera_yaw": self.sigma_camera_yaw,
            "calibration_spin_noise": self.calibration_spin_noise,
            "calibration_scale_walk": self.calibration_scale_walk,
        }
        _positive(sig, "camera calibration")
        if tuple(self.smoother.camera_offset) != (0.0, 0.0):
            raise InputError("give the camera offset once, as camera_offset (it applies to every estimator)")
        if self.team and Estimator.EKF_BANK not in est:
            raise InputError("team needs the EKF bank estimator (its poses are shared with the teammates)")
        if not (math.isfinite(self.cluster_radius) and self.cluster_radius >= 0):
            raise InputError(f"cluster_radius must be a finite number >= 0, got {self.cluster_radius}")

    @property
    def labels(self) -> str:
        """Suffix of the estimator names: " [barcodes]" for the association ceiling, " [ranges]" with
        ranges, else empty."""
        rng = " [ranges]" if self.use_ranges else ""
        team = " [team]" if self.team else ""
        return (" [barcodes]" if self.association == Association.BARCODES else "") + rng + team
