"""Monte-Carlo localization (AMCL's design, `loc2d.estimation.mcl`) over a log, against a line map.

The baseline of the line method on the same data: the line map is rendered into an occupancy grid
at ``MclConfig.laser.resolution`` (5 cm), its distance transform is the likelihood field, and the
scans are streamed from `loc2d.io.scanlog` through `loc2d.estimation.mcl_localizer.MonteCarloLocalizer`
with the raw odometry at each scan. Without an initial pose the start is global (uniform over the
free cells of the map's bounding box).

- `localize_mcl`: records → `MclRun` (the shape of `loc2d.experiments.logs.LocalizationRun`);
- `run`: a log file and a map file (`MclLogConfig`) → `MclLogResult`;
- `mcl_runner`: the `loc2d.experiments.global_eval.Runner` of MCL (windows of records → `Trace`);
- `run_intel`: the Intel Research Lab evaluation of `loc2d.experiments.intel` with MCL in place of
  the line EKF (same map, same initial pose, same corrected poses and relations).

Times are CPU time (process time) without numba compilation (`loc2d._kernels.compile_watch.Stopwatch`)
and without the reading.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from loc2d._kernels.compile_watch import Stopwatch
from loc2d._progress import Progress
from loc2d._result import Table
from loc2d._rng import RngLike, as_generator
from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError, LogFormatError
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.mcl import LikelihoodField
from loc2d.estimation.mcl_config import MclConfig
from loc2d.estimation.mcl_localizer import MclStatus, MonteCarloLocalizer
from loc2d.experiments.global_scoring import Trace
from loc2d.io.linemaps import load_line_map
from loc2d.io.records import LaserRecord, ReadReport
from loc2d.io.scanlog import LogSource
from loc2d.io.streaming import interruptible, track_records
from loc2d.maps.linemap import LineMap

__all__ = [
    "IntelMclConfig",
    "IntelMclResult",
    "MclLogConfig",
    "MclLogResult",
    "MclRun",
    "localize_mcl",
    "mcl_runner",
    "run",
    "run_intel",
]

#: The default pose prior's standard deviations with an initial pose: x, y [m], heading [rad]
#: (those of the line EKF's log pipeline, `loc2d.experiments.logs.LocalizeConfig`).
DEFAULT_INITIAL_SIGMA = (0.1, 0.1, math.radians(3.0))


@dataclass(frozen=True, eq=False)
class MclRun:
    """MCL's path over a log (the fields of `loc2d.experiments.logs.LocalizationRun` and MCL's own).

    Attributes
    ----------
    stamps : (N,) scan stamps as recorded
    poses : (N, 3) estimates (robot in the map frame)
    covs : (N, 3, 3) the dominant cluster's covariance at the last filter update
    odometry : (N, 3) raw odometry at each scan
    n_particles : (N,) particles after each scan
    status : (N,) str, ``initializing | tracking | lost``
    protection : (N,) protection radius [m] (3 σ of the dominant cluster)
    updated : (N,) bool, a filter update ran on the scan
    injection : (N,) the recovery's injection probability
    n_beams : (N,) beams the last filter update used
    n_explained : (N,) of those, beams ending within 2 σ_hit of a wall at the estimate
    seconds : CPU time in the localizer (compilation and reading excluded)
    update_seconds : (U,) CPU time of each filter update
    update_tracking : (U,) bool, the filter was ``tracking`` when that update began (else it was a
        global attempt: initializing or lost)
    """

    stamps: FloatArray
    poses: FloatArray
    covs: FloatArray
    odometry: FloatArray
    n_particles: IntArray
    status: np.ndarray
    protection: FloatArray
    updated: np.ndarray
    injection: FloatArray
    n_beams: IntArray
    n_explained: IntArray
    seconds: float
    update_seconds: FloatArray
    update_tracking: np.ndarray

    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    @property
    def sigma_position(self) -> FloatArray:
        """sqrt of the largest eigenvalue of each position covariance, (N,)."""
        ev = np.linalg.eigvalsh(self.covs[:, :2, :2])
        return np.asarray(np.sqrt(np.maximum(ev[:, -1], 0.0)))

    @property
    def lost(self) -> np.ndarray:
        """(N,) bool: status ``lost``."""
        return np.asarray(self.status == MclStatus.LOST.value)

    # the names ``status.csv`` is written from (`loc2d.cli.localize`): for MCL, "lines" are the beams
    # used and "matched" the beams the map explains at the estimate
    @property
    def statuses(self) -> np.ndarray:
        return self.status

    @property
    def n_lines(self) -> IntArray:
        return self.n_beams

    @property
    def n_matched(self) -> IntArray:
        return self.n_explained

    @property
    def has_pose(self) -> np.ndarray:
        """(N,) True: the particle cloud gives a pose at every scan."""
        return np.ones(len(self), dtype=bool)

    def matched_segments(self, k: int) -> IntArray:
        """None: MCL weighs beams, it matches no map segments (a ROS 2 bag's line marker is empty)."""
        return np.zeros(0, dtype=np.intp)

    @property
    def explained(self) -> FloatArray:
        """(N,) share of the used beams that end near a wall at the estimate (as ``status.csv`` has it)."""
        return np.asarray(self.n_explained / np.maximum(self.n_beams, 1), dtype=np.float64)

    def summary(self) -> dict[str, Any]:
        n = len(self)
        upd = self.update_seconds
        trk = self.update_tracking
        share = {s.value: float(np.mean(self.status == s.value)) if n else 0.0 for s in MclStatus}
        return {
            "n_scans": n,
            "n_updates": int(upd.size),
            "seconds": self.seconds,
            "ms_per_scan": 1e3 * self.seconds / max(n, 1),
            "ms_per_update_tracking_median": 1e3 * float(np.median(upd[trk])) if trk.any() else math.nan,
            "ms_per_update_global_median": 1e3 * float(np.median(upd[~trk])) if (~trk).any() else math.nan,
            "particles_median": float(np.median(self.n_particles)) if n else 0.0,
            "particles_max": int(self.n_particles.max()) if n else 0,
            "explained_mean": float(np.mean(self.n_explained / np.maximum(self.n_beams, 1))) if n else 0.0,
            "status_share": share,
            "sigma_position_max_m": float(self.sigma_position.max()) if n else 0.0,
            "lost": bool(np.any(self.lost)),
        }


class _Rows:
    """Per-scan outputs, appended to lists (a few numbers per scan)."""

    def __init__(self) -> None:
        self.cols: dict[str, list[Any]] = {
            k: []
            for k in ("stamps", "poses", "covs", "odometry", "n_particles", "status", "protection",
                      "updated", "injection", "n_beams", "n_explained")
        }  # fmt: skip
        self.update_seconds: list[float] = []
        self.update_tracking: list[bool] = []
        self.seconds = 0.0

    def add(self, est: Any, odometry: FloatArray) -> None:
        c = self.cols
        c["stamps"].append(est.stamp)
        c["poses"].append(est.pose)
        c["covs"].append(est.cov)
        c["odometry"].append(odometry)
        c["n_particles"].append(est.n_particles)
        c["status"].append(est.status.value)
        c["protection"].append(est.protection_m)
        c["updated"].append(est.updated)
        c["injection"].append(est.injection)
        c["n_beams"].append(est.n_beams)
        c["n_explained"].append(est.n_explained)

    def run(self) -> MclRun:
        c = self.cols
        n = len(c["stamps"])
        return MclRun(
            np.array(c["stamps"], dtype=np.float64),
            np.array(c["poses"], dtype=np.float64).reshape(n, 3),
            np.array(c["covs"], dtype=np.float64).reshape(n, 3, 3),
            np.array(c["odometry"], dtype=np.float64).reshape(n, 3),
            np.array(c["n_particles"], dtype=np.intp),
            np.array(c["status"], dtype="<U12"),
            np.array(c["protection"], dtype=np.float64),
            np.array(c["updated"], dtype=bool),
            np.array(c["injection"], dtype=np.float64),
            np.array(c["n_beams"], dtype=np.intp),
            np.array(c["n_explained"], dtype=np.intp),
            self.seconds,
            np.array(self.update_seconds, dtype=np.float64),
            np.array(self.update_tracking, dtype=bool),
        )


def _prior_cov(sigma: Sequence[float]) -> FloatArray:
    s = np.asarray(sigma, dtype=np.float64).reshape(-1)
    if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s < 0):
        raise InputError(f"initial sigma must be 3 numbers >= 0 (x [m], y [m], heading [rad]), got {sigma!r}")
    return np.diag(s**2)


def localize_mcl(
    scans: Iterable[LaserRecord],
    field: LikelihoodField,
    *,
    config: MclConfig | None = None,
    rng: RngLike = None,
    initial_pose: ArrayLike | None = None,
    initial_cov: ArrayLike | None = None,
    mounting_pose: ArrayLike = (0.0, 0.0, 0.0),
) -> MclRun:
    """Run MCL over ``scans`` (records with ``pose_odometry``; without it the robot is taken as
    standing still). ``initial_pose`` (robot in the map at the first scan) with ``initial_cov``
    (default diag of `DEFAULT_INITIAL_SIGMA`²) is a Gaussian prior; None starts globally."""
    cov = None
    if initial_pose is not None:
        cov = (
            _prior_cov(DEFAULT_INITIAL_SIGMA) if initial_cov is None else np.asarray(initial_cov, dtype=float)
        )
    loc = MonteCarloLocalizer(
        field,
        config,
        rng=as_generator(rng),
        initial_pose=initial_pose,
        initial_cov=cov,
        mounting_pose=mounting_pose,
    )
    rows = _Rows()
    for rec in interruptible(scans):
        odo = rec.pose_odometry if rec.pose_odometry is not None else np.zeros(3)
        tracking_before = loc.status is MclStatus.TRACKING
        with Stopwatch(cpu=True) as sw:  # CPU time, as the line method's runs are timed
            loc.add_odometry(rec.stamp, odo)
            est = loc.add_scan(rec.stamp, rec.ranges_inf(), rec.angles, max_range=rec.max_range)
        rows.seconds += sw.seconds
        if est.updated:
            rows.update_seconds.append(sw.seconds)
            rows.update_tracking.append(tracking_before)
        rows.add(est, odo)
    return rows.run()


@dataclass(frozen=True)
class MclLogConfig:
    """MCL over the scans of ``source`` against the line map file ``map_path``.

    ``initial_pose`` (x [m], y [m], heading [rad]) is a prior's mean at the first scan with standard
    deviations ``initial_sigma`` (x, y [m], heading [rad]); None starts globally. ``mounting_pose``
    is the laser in the robot frame.
    """

    source: LogSource
    map_path: str
    mcl: MclConfig = field(default_factory=MclConfig)
    initial_pose: tuple[float, float, float] | None = None
    initial_sigma: tuple[float, float, float] = DEFAULT_INITIAL_SIGMA
    mounting_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True, eq=False)
class MclLogResult:
    """What `run` measured: the run, the map, the read report, the field's setup time [s]."""

    run: MclRun
    line_map: LineMap
    report: ReadReport
    source: str
    setup_seconds: float

    def summary(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "method": "mcl",
            "summary": self.run.summary(),
            "setup_seconds": self.setup_seconds,
            "read_report": self.report.to_dict(),
            "final_pose": np.asarray(self.run.poses[-1]).tolist() if len(self.run) else None,
        }

    def tables(self) -> tuple[Table, ...]:
        s = self.run.summary()
        share = s["status_share"]
        rows = [
            ("scans", s["n_scans"]),
            ("filter updates", s["n_updates"]),
            ("corrupt records skipped", self.report.total_skipped),
            ("likelihood field setup [s]", self.setup_seconds),
            ("filter time [s]", s["seconds"]),
            ("time per scan [ms]", s["ms_per_scan"]),
            ("time per update, tracking (median) [ms]", s["ms_per_update_tracking_median"]),
            ("time per update, global (median) [ms]", s["ms_per_update_global_median"]),
            ("particles (median)", s["particles_median"]),
            *[(f"time {k}", v) for k, v in share.items()],
            ("largest position sigma [m]", s["sigma_position_max_m"]),
        ]
        return (Table.of("MCL", ["figure", "value"], rows),)


def _field(line_map: LineMap, cfg: MclConfig) -> tuple[LikelihoodField, float]:
    t0 = time.perf_counter()
    f = LikelihoodField.from_line_map(line_map, cfg.laser)
    return f, time.perf_counter() - t0


def run(config: MclLogConfig, *, rng: RngLike = None, progress: Progress | None = None) -> MclLogResult:
    """Load the map, build the likelihood field, stream the log's scans through `localize_mcl`."""
    line_map = load_line_map(config.map_path)
    if len(line_map) == 0:
        raise InputError(f"{config.map_path}: the map has no segments")
    field, setup = _field(line_map, config.mcl)
    cov = _prior_cov(config.initial_sigma) if config.initial_pose is not None else None
    with config.source.open(progress) as stream:
        scans = track_records(stream, progress, total=stream.n_scans, desc="localize (mcl)")
        result = localize_mcl(
            scans, field, config=config.mcl, rng=rng, initial_pose=config.initial_pose, initial_cov=cov,
            mounting_pose=config.mounting_pose,
        )  # fmt: skip
    if not len(result):
        raise LogFormatError(config.source.path, None, None, "the log has no laser scans")
    return MclLogResult(result, line_map, stream.report, config.source.path, setup)


def mcl_runner(
    field: LikelihoodField, config: MclConfig | None = None, *, seed: int = 0
) -> Callable[[Sequence[LaserRecord], Gaussian | None], Trace]:
    """MCL as a `loc2d.experiments.global_eval.Runner`: each window runs a fresh localizer (seeded
    from ``seed`` and the window's first stamp), globally or from the window's prior; a global
    attempt is a filter update begun while not ``tracking``."""

    def runner(window: Sequence[LaserRecord], prior: Gaussian | None) -> Trace:
        stamp0 = float(window[0].stamp) if len(window) else 0.0
        rng = np.random.default_rng([seed, int(abs(stamp0) * 1e3) % (2**32)])
        mean, cov = (None, None) if prior is None else (prior.mean, prior.cov)
        r = localize_mcl(window, field, config=config, rng=rng, initial_pose=mean, initial_cov=cov)
        return Trace(
            r.stamps, r.poses, r.status, r.protection,
            r.update_seconds[~r.update_tracking], r.seconds,
        )  # fmt: skip

    return runner


# ------------------------------------------------------------------------------------------- Intel
@dataclass(frozen=True)
class IntelMclConfig:
    """The Intel Research Lab evaluation (`loc2d.experiments.intel.IntelConfig`: files, time offset,
    map building) with MCL: from the line method's initial pose (the first corrected pose carried back
    to the first scan by odometry) with ``initial_sigma``, or globally with ``global_start``."""

    intel: Any  # loc2d.experiments.intel.IntelConfig (typed loosely: the import is deferred)
    mcl: MclConfig = field(default_factory=MclConfig)
    initial_sigma: tuple[float, float, float] = DEFAULT_INITIAL_SIGMA
    global_start: bool = False


@dataclass(frozen=True, eq=False)
class IntelMclResult:
    """MCL on the Intel bag: the run, errors against the corrected poses and the relations."""

    run: MclRun
    pose_errors: Any
    relation_error: Any
    n_segments: int
    setup_seconds: float

    def summary(self) -> dict[str, Any]:
        return {
            "map_segments": self.n_segments,
            "setup_seconds": self.setup_seconds,
            "localization": self.run.summary(),
            "pose_errors": self.pose_errors.summary(),
            "relations": self.relation_error.summary(),
        }

    def tables(self) -> tuple[Table, ...]:
        loc = self.run.summary()
        pe = self.pose_errors.summary()
        rel = self.relation_error.summary()
        rows = [
            ("scans localized", loc["n_scans"]),
            ("filter updates", loc["n_updates"]),
            ("filter [ms/scan]", loc["ms_per_scan"]),
            ("update while tracking (median) [ms]", loc["ms_per_update_tracking_median"]),
            ("particles (median)", loc["particles_median"]),
            ("time tracking", loc["status_share"]["tracking"]),
            ("time lost", loc["status_share"]["lost"]),
            ("position error median [m]", pe.get("position_median_m", math.nan)),
            ("position error p95 [m]", pe.get("position_p95_m", math.nan)),
            ("heading error median [deg]", pe.get("heading_median_deg", math.nan)),
            ("relation error mean [m]", rel.get("trans_m_mean", math.nan)),
            ("relation error mean [deg]", rel.get("rot_deg_mean", math.nan)),
        ]
        return (Table.of("Intel Research Lab, MCL", ["figure", "value"], rows),)


def run_intel(
    config: IntelMclConfig, *, rng: RngLike = None, progress: Progress | None = None
) -> IntelMclResult:
    """Build the line map from the corrected log, render its likelihood field, run MCL over the
    bag's scans (streamed) with the raw odometry, evaluate as `loc2d.experiments.intel.run` does."""
    from loc2d.estimation.metrics import pose_errors, relation_error
    from loc2d.experiments.intel import initial_pose_from_reference
    from loc2d.experiments.logs import MapFromLogConfig, build_map
    from loc2d.io.carmen import read_carmen
    from loc2d.io.relations import read_relations

    ic = config.intel
    d = ic.folder
    if not (d / ic.bag).exists():
        raise InputError(f"{d / ic.bag}: the Intel bag is not there (datasets folder {ic.datasets!r})")
    mres = build_map(
        MapFromLogConfig(
            LogSource(str(d / ic.corrected_log)), build=ic.map_build, extraction=ic.localize.extraction
        )
    )
    field, setup = _field(mres.line_map, config.mcl)
    ref = read_carmen(d / ic.corrected_log, odometry=False)
    ref_t = ref.scan_stamps + ic.time_offset
    source = LogSource(str(d / ic.bag), beam_angles=ic.beam_angles, max_scans=ic.max_scans)
    with source.open(progress) as stream:
        if stream.stamps is None or stream.odometry is None:
            raise InputError(f"{source.path}: the Intel log must be the bag")
        x0 = None
        if not config.global_start:
            x0 = initial_pose_from_reference(stream.stamps, stream.odometry, ref_t, ref.scan_poses, ic.max_dt)
        scans = track_records(stream, progress, total=stream.n_scans, desc="localize (mcl)")
        cov = _prior_cov(config.initial_sigma) if x0 is not None else None
        result = localize_mcl(scans, field, config=config.mcl, rng=rng, initial_pose=x0, initial_cov=cov)
    perr = pose_errors(result.stamps, result.poses, ref_t, ref.scan_poses, max_dt=ic.max_dt)
    rerr = relation_error(result.stamps, result.poses, read_relations(d / ic.relations), max_dt=1e-3)
    return IntelMclResult(result, perr, rerr, len(mres.line_map), setup)
