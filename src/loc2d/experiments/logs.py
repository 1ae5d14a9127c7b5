"""Generic real-log pipelines: the CARMEN / ROS-bag line-EKF pipelines (map building, localization)
that any log of those kinds uses (issue 5).

Nothing here knows a particular data set (the Intel Research Lab evaluation is
`loc2d.experiments.intel`); any CARMEN log or ROS bag with LaserScan + Odometry works:

- `load_scan_log` reads a CARMEN log or a bag into a `ScanLog`: per scan its stamp, ranges (no return =
  ``inf``), beam angles and the odometry pose at the scan (CARMEN: the pose stored in the laser record;
  bags: the odometry stream interpolated at the scan stamps after both streams are put in ``header.seq``
  order and their stamp glitches repaired with `loc2d.io.records.monotone_stamps`).
- `build_map_from_log` extracts the lines of each scan of a *corrected* log at its stored laser pose,
  moves them to the world and merges them (`loc2d.maps.build`).
- `localize` runs the line EKF (`loc2d.estimation.line_ekf`) over a `ScanLog` with the raw odometry
  increments between scans.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError, LogFormatError
from loc2d.estimation.ekf import Gaussian
from loc2d.features.config import ExtractionConfig
from loc2d.features.extract import extract_lines
from loc2d.geometry.poses import transform_points
from loc2d.io.carmen import iter_carmen
from loc2d.io.records import (
    LaserRecord,
    OdometryRecord,
    OnError,
    ReadReport,
    interpolate_poses,
    monotone_stamps,
)
from loc2d.maps.build import MapBuildConfig, merge_segments, merged_to_map
from loc2d.maps.linemap import LineMap

__all__ = [
    "BAG_SUFFIXES",
    "ExtractionConfig",
    "LocalizationRun",
    "LocalizeConfig",
    "MapBuildResult",
    "ScanLog",
    "build_map_from_log",
    "detect_log_kind",
    "iter_log_scans",
    "load_scan_log",
    "localize",
    "parse_pose_deg",
]

BAG_SUFFIXES = (".bag", ".db3", ".mcap")


def detect_log_kind(path: str | Path) -> str:
    """``"bag"`` for a ROS bag (``.bag``/``.db3``/``.mcap`` file, or a folder with ``metadata.yaml``), else
    ``"carmen"``."""
    p = Path(path)
    if p.is_dir():
        return "bag"
    name = p.name.lower()
    return "bag" if name.endswith(BAG_SUFFIXES) else "carmen"


@dataclass(frozen=True, eq=False)
class ScanLog:
    """The scans of a log with the odometry pose at each.

    Attributes
    ----------
    stamps : (N,) [s] as recorded
    ranges : tuple of N arrays (n_k,) [m], no-return beams ``inf``
    angles : tuple of N arrays (n_k,) [rad], sensor frame
    odometry : (N, 3) odometry pose of the robot at each scan
    pose_sensor : (N, 3) or None, laser poses stored in the log (CARMEN)
    max_range : float
    report : ReadReport
    source : str
    """

    stamps: FloatArray
    ranges: tuple[FloatArray, ...]
    angles: tuple[FloatArray, ...]
    odometry: FloatArray
    pose_sensor: FloatArray | None
    max_range: float
    report: ReadReport
    source: str

    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    def head(self, n: int) -> ScanLog:
        """The first ``n`` scans."""
        ps = None if self.pose_sensor is None else self.pose_sensor[:n]
        return ScanLog(
            self.stamps[:n],
            self.ranges[:n],
            self.angles[:n],
            self.odometry[:n],
            ps,
            self.max_range,
            self.report,
            self.source,
        )


def iter_log_scans(
    path: str | Path,
    *,
    kind: str = "auto",
    on_error: OnError | str = OnError.SKIP,
    report: ReadReport | None = None,
    scan_topic: str | None = None,
    beam_angles: str = "message",
    max_range: float | None = None,
) -> Iterator[LaserRecord]:
    """Stream only the laser records of a CARMEN log or a bag (e.g. for map building)."""
    k = detect_log_kind(path) if kind == "auto" else kind
    if k == "carmen":
        for rec in iter_carmen(path, on_error=on_error, report=report, max_range=max_range, odometry=False):
            if isinstance(rec, LaserRecord):
                yield rec
    elif k == "bag":
        from loc2d.io.rosbag import iter_rosbag

        for rec in iter_rosbag(
            path,
            scan_topic=scan_topic,
            odom_topic="",
            beam_angles=beam_angles,
            on_error=on_error,
            report=report,
        ):
            if isinstance(rec, LaserRecord):
                yield rec
    else:
        raise InputError(f"log kind must be 'auto', 'carmen' or 'bag', got {kind!r}")


def load_scan_log(
    path: str | Path,
    *,
    kind: str = "auto",
    on_error: OnError | str = OnError.SKIP,
    scan_topic: str | None = None,
    odom_topic: str | None = None,
    order: str = "auto",
    beam_angles: str = "message",
    max_range: float | None = None,
) -> ScanLog:
    """Read the scans of a CARMEN log or a ROS bag with the odometry pose at each scan.

    CARMEN laser records carry the odometry pose; a bag's odometry topic is interpolated at the scan
    stamps (both streams in ``order``, stamp glitches repaired). Raises `LogFormatError` when the log has
    no scans or (bags) no odometry.
    """
    p = Path(path)
    k = detect_log_kind(p) if kind == "auto" else kind
    rep = ReadReport(str(p))
    stamps: list[float] = []
    ranges: list[FloatArray] = []
    angles: list[FloatArray] = []
    odo: list[FloatArray] = []
    sensor: list[FloatArray] = []
    od_stamps: list[float] = []
    od_poses: list[FloatArray] = []
    rmax = math.inf
    if k == "carmen":
        for rec in iter_carmen(p, on_error=on_error, report=rep, max_range=max_range, odometry=False):
            if isinstance(rec, LaserRecord):
                stamps.append(rec.stamp)
                ranges.append(rec.ranges_inf())
                angles.append(rec.angles)
                odo.append(rec.pose_odometry if rec.pose_odometry is not None else np.zeros(3))
                sensor.append(rec.pose_sensor if rec.pose_sensor is not None else np.zeros(3))
                rmax = rec.max_range
    elif k == "bag":
        from loc2d.io.rosbag import iter_rosbag

        for rec_any in iter_rosbag(
            p,
            scan_topic=scan_topic,
            odom_topic=odom_topic,
            order=order,
            beam_angles=beam_angles,
            on_error=on_error,
            report=rep,
        ):
            if isinstance(rec_any, LaserRecord):
                stamps.append(rec_any.stamp)
                ranges.append(rec_any.ranges_inf())
                angles.append(rec_any.angles)
                rmax = rec_any.max_range
            elif isinstance(rec_any, OdometryRecord):
                od_stamps.append(rec_any.stamp)
                od_poses.append(rec_any.pose)
        if not stamps:
            raise LogFormatError(str(p), None, None, "the bag has no laser scans")
        if not od_stamps:
            raise LogFormatError(
                str(p), None, None, "the bag has no odometry: choose the topic with --odom-topic"
            )
        t_scan, _ = monotone_stamps(np.array(stamps))
        t_odom, _ = monotone_stamps(np.array(od_stamps))
        odo = list(interpolate_poses(t_odom, np.array(od_poses), t_scan))
    else:
        raise InputError(f"log kind must be 'auto', 'carmen' or 'bag', got {kind!r}")
    if not stamps:
        raise LogFormatError(str(p), None, None, "the log has no laser scans")
    return ScanLog(
        np.array(stamps, dtype=np.float64),
        tuple(ranges),
        tuple(angles),
        np.array(odo, dtype=np.float64).reshape(-1, 3),
        np.array(sensor, dtype=np.float64).reshape(-1, 3) if sensor else None,
        float(rmax),
        rep,
        str(p),
    )


# ------------------------------------------------------------------------------------------ mapping
#: The log pipelines' extraction: the paper's (`ExtractionConfig`) with a laser of σd = 2 cm,
#: σθ = 1 mrad (map building; localization uses `ExtractionConfig.refined` with these sigmas).
LOG_EXTRACTION = ExtractionConfig(sigma_d=0.02, sigma_theta=1e-3)


@dataclass(frozen=True, eq=False)
class MapBuildResult:
    """A built map with what it was built from: the scan poses (N, 3), a subsample of world points
    (P, 2) for plotting, the number of raw segments, the read report."""

    line_map: LineMap
    poses: FloatArray
    points: FloatArray
    n_segments: int
    report: ReadReport
    seconds: float


def build_map_from_log(
    path: str | Path,
    *,
    config: MapBuildConfig | None = None,
    extraction: ExtractionConfig | None = None,
    on_error: OnError | str = OnError.SKIP,
    kind: str = "auto",
    max_range: float | None = None,
    point_stride: int = 4,
    name: str | None = None,
) -> MapBuildResult:
    """Build a line map from a log whose laser records carry (corrected) poses.

    Each scan is streamed, cut into lines (`loc2d.features.extract_lines` with ``extraction``), its
    segments moved to the world with the scan's stored laser pose, and all segments merged
    (`merge_segments`, weights = points per segment); segments seen fewer than
    ``config.min_support`` times are dropped.
    """
    cfg = config or MapBuildConfig()
    ext = extraction or LOG_EXTRACTION
    t0 = time.perf_counter()
    rep = ReadReport(str(path))
    segs: list[FloatArray] = []
    wts: list[FloatArray] = []
    poses: list[FloatArray] = []
    pts: list[FloatArray] = []
    for i, rec in enumerate(
        iter_log_scans(path, kind=kind, on_error=on_error, report=rep, max_range=max_range)
    ):
        if rec.pose_sensor is None:
            raise LogFormatError(str(path), rec.line, None, "laser records carry no pose: cannot build a map")
        r = rec.ranges_inf()
        lines = extract_lines(r, rec.angles, config=ext)
        poses.append(rec.pose_sensor)
        if len(lines):
            ok = np.asarray(lines.fits.ok, dtype=bool).reshape(-1)
            end = np.asarray(lines.endpoints, dtype=np.float64).reshape(-1, 2, 2)[ok]
            segs.append(transform_points(rec.pose_sensor, end.reshape(-1, 2)).reshape(-1, 2, 2))
            wts.append(np.asarray(lines.n_points, dtype=np.float64).reshape(-1)[ok])
        if point_stride > 0 and i % point_stride == 0:
            fin = np.isfinite(r)
            local = np.stack([r[fin] * np.cos(rec.angles[fin]), r[fin] * np.sin(rec.angles[fin])], axis=-1)
            pts.append(transform_points(rec.pose_sensor, local))
    if not poses:
        raise LogFormatError(str(path), None, None, "the log has no laser scans")
    all_segs = np.concatenate(segs) if segs else np.zeros((0, 2, 2))
    all_w = np.concatenate(wts) if wts else np.zeros(0)
    merged = merge_segments(all_segs, all_w, cfg)
    lm = merged_to_map(
        merged,
        cfg,
        name=name or Path(path).name.split(".")[0],
        meta={"source": str(path), "n_scans": len(poses), "n_raw_segments": int(all_segs.shape[0])},
        extraction=ext.to_dict(),
    )
    return MapBuildResult(
        lm,
        np.array(poses),
        np.concatenate(pts) if pts else np.zeros((0, 2)),
        int(all_segs.shape[0]),
        rep,
        time.perf_counter() - t0,
    )


# ------------------------------------------------------------------------------------- localization
@dataclass(frozen=True)
class LocalizeConfig:
    """Line-EKF localization over a log.

    Attributes
    ----------
    extraction : ExtractionConfig
    mounting_pose : (3,) the laser in the robot frame
    sigma_xy0, sigma_heading0 : initial standard deviations [m], [rad]
    odometry_noise : `loc2d.sensors.odometry.IncrementNoise` or None: 15 % of the distance and
        30 % of the turn (σ), plus 0.3 rad per metre of heading drift (the Intel robot's raw odometry
        turns ≈ 0.1 rad/m too far, at times 0.13 rad/m), floors 5 mm / 2 mrad per scan
    overlap_min, gate_prob : matching parameters of `LineEkfConfig`
    lost_sigma : position σ [m] above which the run counts as lost (diverged)
    sigma_map_r, sigma_map_psi : uncertainty [m], [rad] of the map's lines, added to each extracted
        line's covariance before matching: a built map is only good to a few cm / a degree, and
        without this term the filter reads the map's small inconsistencies (two corridor walls a
        degree off parallel) as information along a corridor.
    min_points, trim_points : segments with fewer points after dropping ``trim_points`` at each end
        are not used (`LineEkfConfig`).
    """

    extraction: ExtractionConfig = LOG_EXTRACTION
    mounting_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sigma_xy0: float = 0.1
    sigma_heading0: float = math.radians(3.0)
    odometry_noise: Any = None
    overlap_min: float = 0.5
    gate_prob: float = 0.999
    lost_sigma: float = 1.0
    sigma_map_r: float = 0.04
    sigma_map_psi: float = 0.03
    min_points: int = 5
    trim_points: int = 1


@dataclass(frozen=True, eq=False)
class LocalizationRun:
    """The EKF's path over a log.

    Attributes
    ----------
    stamps : (N,) scan stamps
    poses : (N, 3) posterior means (robot in the map frame)
    covs : (N, 3, 3)
    odometry : (N, 3) raw odometry at each scan
    n_lines, n_matched : (N,) extracted and matched lines per scan
    nis : (N,) normalised innovation squared (0 when nothing matched)
    seconds : wall time of the filter loop
    """

    stamps: FloatArray
    poses: FloatArray
    covs: FloatArray
    odometry: FloatArray
    n_lines: IntArray
    n_matched: IntArray
    nis: FloatArray
    seconds: float

    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    @property
    def sigma_position(self) -> FloatArray:
        """sqrt of the largest eigenvalue of each position covariance, (N,)."""
        ev = np.linalg.eigvalsh(self.covs[:, :2, :2])
        return np.asarray(np.sqrt(np.maximum(ev[:, -1], 0.0)))

    def summary(self, lost_sigma: float = 1.0) -> dict[str, float | int]:
        sp = self.sigma_position
        return {
            "n_scans": len(self),
            "seconds": self.seconds,
            "ms_per_scan": 1e3 * self.seconds / max(len(self), 1),
            "matched_lines_mean": float(np.mean(self.n_matched)) if len(self) else 0.0,
            "scans_without_match": int(np.count_nonzero(self.n_matched == 0)),
            "sigma_position_max_m": float(sp.max()) if len(self) else 0.0,
            "lost": bool(np.any(sp > lost_sigma)),
        }


def parse_pose_deg(text: str) -> FloatArray:
    """``"x,y,deg"`` → pose (3,) in radians; `InputError` otherwise."""
    parts = text.replace(" ", "").split(",")
    try:
        vals = [float(v) for v in parts]
    except ValueError:
        raise InputError(f"--initial-pose must be x,y,deg (numbers), got {text!r}") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise InputError(f"--initial-pose must be x,y,deg (three finite numbers), got {text!r}")
    return np.array([vals[0], vals[1], math.radians(vals[2])])


def localize(
    log: ScanLog,
    line_map: LineMap,
    *,
    config: LocalizeConfig | None = None,
    initial_pose: ArrayLike | None = None,
    progress: bool = False,
) -> LocalizationRun:
    """Run the line EKF over every scan of ``log`` against ``line_map``.

    Prediction: the raw odometry increment between consecutive scans (`PoseIncrement`, proportional
    noise); correction: the scan's lines matched to the map (`line_ekf.step`). ``initial_pose``
    (robot in the map frame, default: the first odometry pose, i.e. the map frame is the odometry frame
    at the start).
    """
    from loc2d.estimation.line_ekf import LineEkfConfig, LineEkfModel, correct, extract, predict_odometry
    from loc2d.sensors.odometry import IncrementNoise, PoseIncrement

    cfg = config or LocalizeConfig()
    ext = cfg.extraction
    ekf_cfg = LineEkfConfig(
        extraction=ExtractionConfig.refined(
            method=ext.method,
            segmentation=ext.segmentation,
            min_points=cfg.min_points,
            trim_points=cfg.trim_points,
        ),
        overlap_min=cfg.overlap_min,
        gate_prob=cfg.gate_prob,
        sigma_map_r=cfg.sigma_map_r,
        sigma_map_psi=cfg.sigma_map_psi,
    )
    model = LineEkfModel.create(
        line_map,
        mounting_pose=cfg.mounting_pose,
        sigma_d=ext.sigma_d or 0.0,
        sigma_theta=ext.sigma_theta or 0.0,
        max_range=log.max_range,
        config=ekf_cfg,
    )
    noise = cfg.odometry_noise or IncrementNoise(
        sigma_trans_per_m=0.15,
        sigma_rot_per_rad=0.3,
        sigma_rot_per_m=0.3,
        sigma_trans_floor=0.005,
        sigma_rot_floor=0.002,
    )
    n = len(log)
    x0 = log.odometry[0] if initial_pose is None else np.asarray(initial_pose, dtype=np.float64).reshape(3)
    p0 = np.diag([cfg.sigma_xy0**2, cfg.sigma_xy0**2, cfg.sigma_heading0**2])
    belief = Gaussian(np.array(x0, dtype=np.float64), p0)
    poses = np.zeros((n, 3))
    covs = np.zeros((n, 3, 3))
    n_lines = np.zeros(n, dtype=np.intp)
    n_match = np.zeros(n, dtype=np.intp)
    nis = np.zeros(n)
    bar = None
    if progress:
        try:
            from tqdm import tqdm

            bar = tqdm(total=n, unit="scan", desc="localize", mininterval=0.5)
        except ImportError:  # pragma: no cover
            bar = None
    t0 = time.perf_counter()
    for k in range(n):
        if k:
            inc = PoseIncrement.from_odometry_poses(log.odometry[k - 1], log.odometry[k], noise)
            predicted = predict_odometry(belief, inc)
        else:
            predicted = belief
        corr = correct(model, predicted, extract(model, log.ranges[k], log.angles[k]))
        belief = corr.belief
        poses[k] = belief.mean
        covs[k] = belief.cov
        n_lines[k] = len(corr.matches)
        n_match[k] = corr.n_matched
        nis[k] = corr.nis
        if bar is not None:
            bar.update(1)
    seconds = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    return LocalizationRun(
        log.stamps.copy(), poses, covs, log.odometry.copy(), n_lines, n_match, nis, seconds
    )
