"""Settings of the streaming line-EKF localizer (`loc2d.estimation.localizer.Localizer`) for real logs.

`LocalizeConfig` nests the line EKF's settings (`LineEkfConfig`) and the odometry noise
(`IncrementNoise`); the batch log pipeline (`loc2d.experiments.logs`) re-exports it. The status words
are the integrity vocabulary shared by every estimator (`LocalizerStatus`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from loc2d.errors import InputError
from loc2d.estimation.global_lines_config import GlobalConfig
from loc2d.estimation.line_ekf import LineEkfConfig
from loc2d.estimation.line_integrity import IntegrityConfig
from loc2d.estimation.line_tracker import TrackerConfig
from loc2d.features.config import ExtractionConfig
from loc2d.sensors.odometry import IncrementNoise

__all__ = [
    "LOG_EXTRACTION",
    "LocalizeConfig",
    "LocalizerStatus",
    "StampPolicy",
    "StartMode",
    "log_filter_config",
    "log_integrity_config",
    "log_odometry_noise",
]

#: The log pipelines' extraction: the paper's (`ExtractionConfig`) with a laser of σd = 2 cm,
#: σθ = 1 mrad (map building; localization runs the filter's refined pipeline with its method,
#: segmentation and sigmas).
LOG_EXTRACTION = ExtractionConfig(sigma_d=0.02, sigma_theta=1e-3)


class LocalizerStatus(StrEnum):
    """The integrity vocabulary of every estimator's per-scan status.

    The line EKF reports ``tracking`` or ``lost`` for now (the position σ rule of
    `LocalizeConfig.lost_sigma`); ``initializing``, ``degraded`` and ``ambiguous`` belong to a global
    start and an integrity monitor.
    """

    INITIALIZING = "initializing"
    TRACKING = "tracking"
    DEGRADED = "degraded"
    LOST = "lost"
    AMBIGUOUS = "ambiguous"


class StartMode(StrEnum):
    """How the localizer starts without an initial pose.

    ``global``: it searches the map for the pose from the scans' lines (`loc2d.estimation.global_lines`,
    `loc2d.estimation.line_tracker`), reporting ``initializing`` until a hypothesis wins.
    ``odometry``: the map frame is the odometry frame (the belief starts at the odometry pose).
    """

    GLOBAL = "global"
    ODOMETRY = "odometry"


class StampPolicy(StrEnum):
    """What a stamp earlier than the previous one of its stream (scans, odometry) does.

    ``count``: the item is processed in arrival order and counted (`Localizer.backward_stamps`); logs
    whose stamps are not monotonic (the Intel bag, read in ``header.seq`` order) run as recorded.
    ``error``: `loc2d.errors.InputError`.
    """

    COUNT = "count"
    ERROR = "error"


#: The built map's line offset uncertainty [m] (`log_filter_config`).
_MAP_R = 0.04


def log_filter_config() -> LineEkfConfig:
    """The line EKF for real logs: the refined extraction with segments of 5 points after dropping 1 at
    each end, and a built map's line uncertainty of 4 cm / 0.03 rad added to each line's covariance (a
    built map is only good to a few cm / a degree; without this the filter reads the map's small
    inconsistencies, two corridor walls a degree off parallel, as information along a corridor)."""
    return LineEkfConfig(
        extraction=ExtractionConfig.refined(min_points=5, trim_points=1),
        sigma_map_r=_MAP_R,
        sigma_map_psi=0.03,
    )


def log_integrity_config() -> IntegrityConfig:
    """The integrity monitor for a map built from a log: the explained-beam test's null is a beta-
    binomial with mean 0.8 (the fit below, rounded down) and intra-scan correlation ρ = 0.12 (at a
    correct pose the share of beams a built line map explains varies from place to place: unmapped
    clutter, people, glass, open doors and short walls that the line fit left out hide or open whole
    sectors). The two figures are the moments of the explained share over the Intel Research Lab scans
    tracked within 15 cm of the reference (mean 0.83, ρ 0.12, with the incidence-aware gate of
    `loc2d.estimation.line_integrity`). At the stated 0.1 % those scans fail the binomial at p = 0.6
    (the exact-map default) 1.5 % of the time (4.3 % with a gate blind to the incidence angle), this
    beta-binomial 0.4 % (the share's lower tail is heavier than a beta's).

    The windowed NIS test takes the map's line error as common to the window's scans: its share of a
    line innovation's variance is taken as ``σ_map_r² / (σ_map_r² + σd²)`` = 0.8 (4 cm of the built map,
    `log_filter_config`, against a beam's σd = 2 cm; the prior's spread and the fit's error are the rest)."""
    f = _MAP_R**2 / (_MAP_R**2 + LOG_EXTRACTION.sigma_d**2)  # type: ignore[operator]
    return IntegrityConfig(explained_prob=0.8, explained_rho=0.12, nis_map_share=f)


def log_odometry_noise() -> IncrementNoise:
    """15 % of the distance and 30 % of the turn (σ), plus 0.3 rad per metre of heading drift (the
    Intel robot's raw odometry turns ≈ 0.1 rad/m too far, at times 0.13 rad/m), floors 5 mm / 2 mrad."""
    return IncrementNoise(
        sigma_trans_per_m=0.15,
        sigma_rot_per_rad=0.3,
        sigma_rot_per_m=0.3,
        sigma_trans_floor=0.005,
        sigma_rot_floor=0.002,
    )


@dataclass(frozen=True)
class LocalizeConfig:
    """Line-EKF localization over a log or a live stream of scans and odometry.

    Attributes
    ----------
    extraction : how the map's scans were cut into lines; the filter's refined extraction takes its
        ``method`` (``--fit``), ``segmentation`` and the scanner's sigmas (``--sigma-d``) from here
    filter : the line EKF's extraction, matching and correction (`LineEkfConfig`)
    odometry : the noise of the raw odometry increments between scans
    mounting_pose : (3,) the laser in the robot frame
    sigma_xy0, sigma_heading0 : initial standard deviations [m], [rad]
    lost_sigma : position σ [m] above which a scan's status is ``lost`` (diverged)
    backward_stamps : what a stamp going backwards does (`StampPolicy`)
    start : how to start without an initial pose (`StartMode`)
    tracker : the self-starting tracker's search, bank and relocalization rules (`TrackerConfig`)
    global_search : the global search on the line map (`GlobalConfig`)
    integrity : the integrity monitor's tests and protection radius (`IntegrityConfig`)
    integrity_entry : the monitor a global start's winner must pass before it is ``tracking``
        (hysteresis: the exact-map nulls, binomial beams at p = 0.6 and independent NIS terms, which
        fail a correct pose more often, 1.5 % of Intel scans, but pass fewer look-alikes); None: the
        tracking monitor's
    """

    extraction: ExtractionConfig = LOG_EXTRACTION
    filter: LineEkfConfig = field(default_factory=log_filter_config)
    odometry: IncrementNoise = field(default_factory=log_odometry_noise)
    mounting_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sigma_xy0: float = 0.1
    sigma_heading0: float = math.radians(3.0)
    lost_sigma: float = 1.0
    backward_stamps: StampPolicy = StampPolicy.COUNT
    start: StartMode = StartMode.GLOBAL
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    global_search: GlobalConfig = field(default_factory=GlobalConfig)
    integrity: IntegrityConfig = field(default_factory=log_integrity_config)
    integrity_entry: IntegrityConfig | None = field(default_factory=IntegrityConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.extraction, ExtractionConfig):
            raise InputError("localize.extraction must be an ExtractionConfig")
        if not isinstance(self.filter, LineEkfConfig):
            raise InputError("localize.filter must be a LineEkfConfig")
        if not isinstance(self.integrity, IntegrityConfig) or not isinstance(
            self.integrity_entry, IntegrityConfig | None
        ):
            raise InputError("localize.integrity and localize.integrity_entry must be IntegrityConfigs")
        if self.extraction.sigma_d is None and self.extraction.sigma_theta is None:
            raise InputError("localize.extraction needs sigma_d or sigma_theta (--sigma-d)")
        mount = tuple(self.mounting_pose)
        if len(mount) != 3 or not all(math.isfinite(float(v)) for v in mount):
            raise InputError(f"localize.mounting_pose must be 3 finite numbers, got {self.mounting_pose!r}")
        for key in ("sigma_xy0", "sigma_heading0", "lost_sigma"):
            v = getattr(self, key)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"localize.{key} must be positive, got {v!r}")
        try:
            object.__setattr__(self, "start", StartMode(self.start))
        except ValueError:
            raise InputError(f"localize.start must be global or odometry, got {self.start!r}") from None
        try:
            object.__setattr__(self, "backward_stamps", StampPolicy(self.backward_stamps))
        except ValueError:
            choices = ", ".join(p.value for p in StampPolicy)
            raise InputError(
                f"localize.backward_stamps must be one of {choices}, got {self.backward_stamps!r}"
            ) from None
