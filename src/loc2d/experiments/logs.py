"""Generic real-log pipelines: a line map from a corrected log, and line-EKF localization over a log.

Nothing here knows a particular data set (the Intel Research Lab evaluation is
`loc2d.experiments.intel`); any CARMEN log or ROS bag with LaserScan + Odometry works. The scans are
streamed from `loc2d.io.scanlog.open_scan_log` and processed as they come (memory does not grow with
the log beyond a few numbers per scan):

- `build_map` extracts the lines of each scan of a *corrected* log at its stored laser pose, moves
  them to the world and merges them (`loc2d.maps.build`).
- `localize` feeds a stream of scans with their raw odometry poses, one record at a time, to the
  streaming localizer (`loc2d.estimation.localizer.Localizer`, the line EKF of
  `loc2d.estimation.line_ekf`): the batch run and a live loop are one implementation. `run` does it
  for a log and a map file.

A Ctrl-C while a pipeline runs is taken between two scans (never inside a compiled kernel), so it
surfaces as a plain `KeyboardInterrupt` (`loc2d.io.streaming.interruptible`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from loc2d._progress import Progress
from loc2d._result import Table
from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError, LogFormatError
from loc2d.estimation.localizer import Estimate, Localizer
from loc2d.estimation.localizer_config import (
    LOG_EXTRACTION,
    LocalizeConfig,
    LocalizerStatus,
)
from loc2d.features.config import ExtractionConfig
from loc2d.features.extract import extract_lines
from loc2d.geometry.poses import transform_points
from loc2d.io.linemaps import load_line_map
from loc2d.io.records import LaserRecord, ReadReport
from loc2d.io.scanlog import LogSource
from loc2d.io.streaming import interruptible, track_records
from loc2d.maps.build import MapBuildConfig, merge_segments, merged_to_map
from loc2d.maps.carving import beams_from_scans, carve_map
from loc2d.maps.linemap import LineMap

__all__ = [
    "LOG_EXTRACTION",
    "LocalizationRun",
    "LocalizeConfig",
    "LogLocalization",
    "LogLocalizeConfig",
    "MapBuildResult",
    "MapFromLogConfig",
    "build_map",
    "localize",
    "localizer_for",
    "run",
]


# ------------------------------------------------------------------------------------------ mapping
@dataclass(frozen=True)
class MapFromLogConfig:
    """A line map from a corrected log: the log, the merge rules, the extraction, and every
    ``point_stride``-th scan's points kept for the figure (0: none)."""

    source: LogSource
    build: MapBuildConfig = field(default_factory=MapBuildConfig)
    extraction: ExtractionConfig = LOG_EXTRACTION
    point_stride: int = 4
    name: str | None = None


@dataclass(frozen=True, eq=False)
class MapBuildResult:
    """A built map with what it was built from: the scan poses (N, 3), a subsample of world points
    (P, 2) for plotting, the number of raw segments, the read report, the wall time [s]."""

    line_map: LineMap
    poses: FloatArray
    points: FloatArray
    n_segments: int
    report: ReadReport
    seconds: float

    def summary(self) -> dict[str, Any]:
        lm = self.line_map
        return {
            "n_scans": len(self.poses),
            "n_raw_segments": self.n_segments,
            "n_segments": len(lm),
            "total_length_m": float(lm.lengths.sum()) if len(lm) else 0.0,
            "median_support": float(sorted(lm.support.tolist())[len(lm) // 2]) if len(lm) else 0.0,
            "carved_m": float(lm.meta.get("carved_m", 0.0)),
            "read_report": self.report.to_dict(),
            "seconds": self.seconds,
        }

    def tables(self) -> tuple[Table, ...]:
        s = self.summary()
        rows = [
            ("scans", s["n_scans"]),
            ("raw segments", s["n_raw_segments"]),
            ("map segments", s["n_segments"]),
            ("total length [m]", s["total_length_m"]),
            ("median support", s["median_support"]),
            ("carved out [m]", s["carved_m"]),
            ("corrupt records skipped", self.report.total_skipped),
            ("seconds", s["seconds"]),
        ]
        return (Table.of("", ["figure", "value"], rows),)


def _scan_segments(
    rec: LaserRecord, pose_sensor: FloatArray, ext: ExtractionConfig
) -> tuple[FloatArray, FloatArray]:
    """The scan's segments in the world (S, 2, 2) at its laser pose (3,) and their point counts (S,)."""
    lines = extract_lines(rec.ranges_inf(), rec.angles, config=ext)
    if not len(lines):
        return np.zeros((0, 2, 2)), np.zeros(0)
    ok = np.asarray(lines.fits.ok, dtype=bool).reshape(-1)
    end = np.asarray(lines.endpoints, dtype=np.float64).reshape(-1, 2, 2)[ok]
    world = transform_points(pose_sensor, end.reshape(-1, 2)).reshape(-1, 2, 2)
    return world, np.asarray(lines.n_points, dtype=np.float64).reshape(-1)[ok]


def build_map(
    config: MapFromLogConfig, *, rng: Any = None, progress: Progress | None = None
) -> MapBuildResult:
    """Build a line map from a log whose laser records carry (corrected) poses.

    Each scan is streamed, cut into lines (`loc2d.features.extract_lines`), its segments moved
    to the world with the scan's stored laser pose, and all segments merged (`merge_segments`, weights =
    points per segment); segments seen fewer than ``config.build.min_support`` times are dropped.
    ``rng`` is unused (the pipeline is deterministic).
    """
    path = config.source.path
    t0 = time.perf_counter()
    segs: list[FloatArray] = []
    wts: list[FloatArray] = []
    poses: list[FloatArray] = []
    pts: list[FloatArray] = []
    beams: tuple[list[FloatArray], list[FloatArray]] = ([], [])
    with config.source.open() as stream:
        scans = track_records(stream, progress, total=stream.n_scans, desc="map build")
        for i, rec in enumerate(interruptible(scans)):
            if rec.pose_sensor is None:
                raise LogFormatError(path, rec.line, None, "laser records carry no pose: cannot build a map")
            seg, w = _scan_segments(rec, rec.pose_sensor, config.extraction)
            poses.append(rec.pose_sensor)
            beams[0].append(rec.ranges_inf().astype(np.float32))  # 4 bytes a beam: a long log stays small
            beams[1].append(rec.angles)
            segs.append(seg)
            wts.append(w)
            if config.point_stride > 0 and i % config.point_stride == 0:
                r = rec.ranges_inf()
                fin = np.isfinite(r)
                local = np.stack(
                    [r[fin] * np.cos(rec.angles[fin]), r[fin] * np.sin(rec.angles[fin])], axis=-1
                )
                pts.append(transform_points(rec.pose_sensor, local))
    if not poses:
        raise LogFormatError(path, None, None, "the log has no laser scans")
    all_segs = np.concatenate(segs)
    merged = merge_segments(all_segs, np.concatenate(wts), config.build)
    lm = merged_to_map(
        merged,
        config.build,
        name=config.name or Path(path).name.split(".")[0],
        meta={"source": str(path), "n_scans": len(poses), "n_raw_segments": int(all_segs.shape[0])},
        extraction=config.extraction.to_dict(),
    )
    if config.build.carve.enabled:
        lm = carve_map(lm, *beams_from_scans(np.array(poses), *beams), config.build.carve).line_map
    points = np.concatenate(pts) if pts else np.zeros((0, 2))
    return MapBuildResult(
        lm, np.array(poses), points, int(all_segs.shape[0]), stream.report, time.perf_counter() - t0
    )


# ------------------------------------------------------------------------------------- localization
# `LocalizeConfig` and `LOG_EXTRACTION` live in `loc2d.estimation.localizer_config` (the real-log
# filter `log_filter_config` and odometry noise `log_odometry_noise` with them); re-exported here.


@dataclass(frozen=True, eq=False)
class LocalizationRun:
    """The EKF's path over a log.

    Attributes
    ----------
    stamps : (N,) scan stamps as recorded
    poses : (N, 3) posterior means (robot in the map frame)
    covs : (N, 3, 3)
    odometry : (N, 3) raw odometry at each scan
    n_lines, n_matched : (N,) extracted and matched lines per scan
    nis : (N,) normalised innovation squared (0 when nothing matched)
    seconds : time spent in the filter (prediction, extraction, correction), reading excluded
    lost_sigma : position σ [m] above which a scan counts as lost
    match_ids : (total,) int, ragged over the scans: scan k's entries are
        ``match_ids[match_offsets[k]:match_offsets[k + 1]]``, one per extracted line, the map segment it
        matched or −1 (`loc2d.estimation.line_ekf.Correction.matches`); total = ``n_lines.sum()``
    match_offsets : (N + 1,) int, starts at 0 and ends at ``len(match_ids)``
    protection, explained, has_pose : (N,) the protection radius [m] (inf unless ``tracking``), the
        share of returned beams the map explains (NaN: not computed), whether the scan has a pose (False
        before a global start's first hypothesis); None: inf, NaN, True
    status : (N,) str, each scan's `LocalizerStatus` word as the localizer reported it (None: from the
        σ rule, ``lost`` where the position σ exceeds ``lost_sigma``)
    """

    stamps: FloatArray
    poses: FloatArray
    covs: FloatArray
    odometry: FloatArray
    n_lines: IntArray
    n_matched: IntArray
    nis: FloatArray
    seconds: float
    lost_sigma: float = 1.0
    match_ids: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    match_offsets: IntArray | None = None
    status: np.ndarray | None = None
    protection: FloatArray | None = None
    explained: FloatArray | None = None
    has_pose: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = int(self.stamps.shape[0])
        for name, fill in (("protection", math.inf), ("explained", math.nan), ("has_pose", True)):
            v = getattr(self, name)
            if v is None:
                object.__setattr__(self, name, np.full(n, fill))
            elif np.shape(v) != (n,):
                raise InputError(f"LocalizationRun: {name} must be ({n},), got {np.shape(v)}")
        if self.status is None:
            words = np.where(self._sigma_lost(), LocalizerStatus.LOST.value, LocalizerStatus.TRACKING.value)
            object.__setattr__(self, "status", words.astype(_STATUS_DTYPE))
        elif np.shape(self.status) != (n,):
            raise InputError(f"LocalizationRun: status must be ({n},), got {np.shape(self.status)}")
        if self.match_offsets is None:
            if self.match_ids.size:
                raise InputError("LocalizationRun: match_ids without match_offsets")
            object.__setattr__(self, "match_offsets", np.zeros(n + 1, dtype=np.intp))
        off = self.offsets
        total = self.match_ids.shape[0]
        if off.shape != (n + 1,) or off[0] != 0 or off[-1] != total or np.any(np.diff(off) < 0):
            raise InputError(
                f"LocalizationRun: match_offsets must be (N + 1,) = ({n + 1},), rising from 0 to "
                f"len(match_ids) = {total}"
            )

    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    @property
    def offsets(self) -> IntArray:
        """``match_offsets`` (N + 1,) as an array (never None after construction)."""
        return cast(IntArray, self.match_offsets)

    def line_matches(self, k: int) -> IntArray:
        """Scan k's matches, one per extracted line: the map segment index or −1 (unmatched), (K,)."""
        if not 0 <= k < len(self):
            raise IndexError(f"scan {k} out of range for a run of {len(self)} scans")
        off = self.offsets
        return self.match_ids[off[k] : off[k + 1]]

    def matched_segments(self, k: int) -> IntArray:
        """The map segments (indices into the map's segments) that scan k's lines matched, (n_matched[k],),
        in the order of the scan's lines."""
        m = self.line_matches(k)
        return m[m >= 0]

    @property
    def sigma_position(self) -> FloatArray:
        """sqrt of the largest eigenvalue of each position covariance, (N,)."""
        ev = np.linalg.eigvalsh(self.covs[:, :2, :2])
        return np.asarray(np.sqrt(np.maximum(ev[:, -1], 0.0)))

    def _sigma_lost(self) -> np.ndarray:
        return np.asarray(self.sigma_position > self.lost_sigma)

    @property
    def statuses(self) -> np.ndarray:
        """(N,) str: each scan's status word (``status``, never None after construction)."""
        return cast(np.ndarray, self.status)

    @property
    def lost(self) -> np.ndarray:
        """(N,) bool: the scan's status is ``lost`` (the position σ exceeded ``lost_sigma``)."""
        return np.asarray(self.statuses == LocalizerStatus.LOST.value)

    def summary(self) -> dict[str, Any]:
        sp = self.sigma_position
        posed = np.asarray(self.has_pose, dtype=bool)  # scans before a global start's first pose have none
        return {
            "n_scans": len(self),
            "seconds": self.seconds,
            "ms_per_scan": 1e3 * self.seconds / max(len(self), 1),
            "matched_lines_mean": float(np.mean(self.n_matched)) if len(self) else 0.0,
            "scans_without_match": int(np.count_nonzero(self.n_matched == 0)),
            "sigma_position_max_m": float(sp[posed].max()) if posed.any() else 0.0,
            "lost": bool(np.any(self.lost)),
            "status_share": self.status_share(),
        }

    def status_share(self) -> dict[str, float]:
        """The share of scans in each status word (the integrity vocabulary)."""
        st = self.statuses
        return {w: float(np.mean(st == w)) if len(self) else 0.0 for w in _STATUS_WORDS}


#: The status words in `LocalizationRun.status`, and their array dtype.
_STATUS_WORDS = tuple(s.value for s in LocalizerStatus)
_STATUS_DTYPE = f"<U{max(len(w) for w in _STATUS_WORDS)}"
_STATUS_CODE = {w: i for i, w in enumerate(_STATUS_WORDS)}


def _grown(a: np.ndarray, cap: int) -> np.ndarray:
    """``a`` copied into a zero array of ``cap`` rows (same trailing shape and dtype)."""
    out = np.zeros((cap, *a.shape[1:]), dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


class _Rows:
    """Per-scan outputs in arrays that grow by doubling (no Python object per scan)."""

    def __init__(self) -> None:
        self.n = 0
        self.cap = 1024
        self.stamps = np.zeros(self.cap)
        self.poses = np.zeros((self.cap, 3))
        self.covs = np.zeros((self.cap, 3, 3))
        self.odometry = np.zeros((self.cap, 3))
        self.n_lines = np.zeros(self.cap, dtype=np.intp)
        self.n_matched = np.zeros(self.cap, dtype=np.intp)
        self.nis = np.zeros(self.cap)
        self.offsets = np.zeros(self.cap + 1, dtype=np.intp)
        self.match_ids = np.zeros(4 * self.cap, dtype=np.intp)
        self.status = np.zeros(self.cap, dtype=np.int8)
        self.protection = np.zeros(self.cap)
        self.explained = np.zeros(self.cap)
        self.has_pose = np.zeros(self.cap, dtype=bool)

    def add(self, est: Estimate, odometry: FloatArray) -> None:
        if self.n == self.cap:
            self.cap *= 2
            for name in ("stamps", "poses", "covs", "odometry", "n_lines", "n_matched", "nis", "status",
                         "protection", "explained", "has_pose"):  # fmt: skip
                setattr(self, name, _grown(getattr(self, name), self.cap))
            self.offsets = _grown(self.offsets, self.cap + 1)
        k = self.n
        start = int(self.offsets[k])
        end = start + est.n_lines
        if end > self.match_ids.shape[0]:
            self.match_ids = _grown(self.match_ids, max(2 * self.match_ids.shape[0], end))
        self.match_ids[start:end] = est.matches
        self.offsets[k + 1] = end
        self.stamps[k] = est.stamp
        self.poses[k] = est.pose
        self.covs[k] = est.cov
        self.odometry[k] = odometry
        self.n_lines[k] = est.n_lines
        self.n_matched[k] = est.n_matched
        self.nis[k] = est.nis
        self.status[k] = _STATUS_CODE[est.status]
        self.protection[k] = est.protection_m
        self.explained[k] = est.explained
        self.has_pose[k] = est.has_pose
        self.n += 1

    def run(self, seconds: float, lost_sigma: float) -> LocalizationRun:
        n = self.n
        words = np.asarray(_STATUS_WORDS, dtype=_STATUS_DTYPE)[self.status[:n]]
        return LocalizationRun(
            self.stamps[:n].copy(), self.poses[:n].copy(), self.covs[:n].copy(), self.odometry[:n].copy(),
            self.n_lines[:n].copy(), self.n_matched[:n].copy(), self.nis[:n].copy(), seconds, lost_sigma,
            self.match_ids[: self.offsets[n]].copy(), self.offsets[: n + 1].copy(), words,
            self.protection[:n].copy(), self.explained[:n].copy(), self.has_pose[:n].copy(),
        )  # fmt: skip


def localizer_for(
    method: str,
    line_map: LineMap,
    config: LocalizeConfig,
    initial_pose: ArrayLike | None,
    initial_cov: ArrayLike | None = None,
) -> Localizer:
    """The streaming localizer of ``method`` (``lines``: the line EKF, `loc2d.estimation.localizer`)."""
    if method == "lines":
        return Localizer(line_map, config, initial_pose=initial_pose, initial_cov=initial_cov)
    raise InputError(f"unknown localization method {method!r} (--method): lines")


def localize(
    scans: Iterable[LaserRecord],
    line_map: LineMap,
    *,
    config: LocalizeConfig | None = None,
    initial_pose: ArrayLike | None = None,
    method: str = "lines",
    initial_cov: ArrayLike | None = None,
) -> LocalizationRun:
    """Run the streaming localizer over ``scans`` (records with ``pose_odometry``) against ``line_map``.

    Each record is given to the localizer (`localizer_for`) as it comes: its odometry pose
    (``add_odometry``; the origin when the record has none, so the filter still adds the odometry
    noise floor between scans), then its scan (``add_scan``). For the line EKF the prediction is the
    raw odometry increment between consecutive scans (`PoseIncrement`, proportional noise) and the
    correction the scan's lines matched to the map (`line_ekf.correct`). ``initial_pose`` (robot in
    the map frame, with ``initial_cov``) is a prior; without it the localizer starts as
    ``config.start`` says (a global search by default).
    """
    cfg = config or LocalizeConfig()
    loc = localizer_for(method, line_map, cfg, initial_pose, initial_cov)
    rows = _Rows()
    seconds = 0.0
    for rec in interruptible(scans):
        odo = rec.pose_odometry if rec.pose_odometry is not None else np.zeros(3)
        t0 = time.perf_counter()
        loc.add_odometry(rec.stamp, odo)
        est = loc.add_scan(rec.stamp, rec.ranges, rec.angles, max_range=rec.max_range)
        seconds += time.perf_counter() - t0
        rows.add(est, odo)
    return rows.run(seconds, cfg.lost_sigma)


@dataclass(frozen=True)
class LogLocalizeConfig:
    """Localize the scans of ``source`` against the map file ``map_path`` (`loc2d.maps.linemap.LineMap`).

    ``initial_pose`` (x [m], y [m], heading [rad]) is the robot's pose in the map at the first scan,
    a prior with standard deviations ``initial_sigma`` (x [m], y [m], heading [rad]; default the
    config's); None starts as `LocalizeConfig.start` says: a global search, or the odometry pose.
    Either way a start that matches nothing is found out by the integrity monitor and recovered by
    the background relocalization. ``method`` picks the localizer (`localizer_for`).
    """

    source: LogSource
    map_path: str
    localize: LocalizeConfig = field(default_factory=LocalizeConfig)
    initial_pose: tuple[float, float, float] | None = None
    method: str = "lines"
    initial_sigma: tuple[float, float, float] | None = None


@dataclass(frozen=True, eq=False)
class LogLocalization:
    """What `run` measured: the run, the map, the read report."""

    run: LocalizationRun
    line_map: LineMap
    report: ReadReport
    source: str

    def summary(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "summary": self.run.summary(),
            "read_report": self.report.to_dict(),
            "final_pose": np.asarray(self.run.poses[-1]).tolist() if len(self.run) else None,
        }

    def tables(self) -> tuple[Table, ...]:
        s = self.run.summary()
        rows = [
            ("scans", s["n_scans"]),
            ("corrupt records skipped", self.report.total_skipped),
            ("filter time [s]", s["seconds"]),
            ("time per scan [ms]", s["ms_per_scan"]),
            ("matched lines per scan (mean)", s["matched_lines_mean"]),
            ("scans without a match", s["scans_without_match"]),
            ("largest position sigma [m]", s["sigma_position_max_m"]),
            (f"lost (sigma > {self.run.lost_sigma:g} m)", "yes" if s["lost"] else "no"),
        ]
        return (Table.of("", ["figure", "value"], rows),)


def run(config: LogLocalizeConfig, *, rng: Any = None, progress: Progress | None = None) -> LogLocalization:
    """Load the map, stream the log's scans through `localize`. ``rng`` is unused (deterministic)."""
    line_map = load_line_map(config.map_path)
    if len(line_map) == 0:
        raise InputError(f"{config.map_path}: the map has no segments")
    sig = config.initial_sigma
    cov0 = None if sig is None else np.diag(np.square(np.asarray(sig, dtype=np.float64)))
    with config.source.open(progress) as stream:
        scans = track_records(stream, progress, total=stream.n_scans, desc="localize")
        result = localize(
            scans,
            line_map,
            config=config.localize,
            initial_pose=config.initial_pose,
            method=config.method,
            initial_cov=cov0,
        )
    if not len(result):
        raise LogFormatError(config.source.path, None, None, "the log has no laser scans")
    return LogLocalization(result, line_map, stream.report, config.source.path)
