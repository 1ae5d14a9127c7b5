"""The Intel Research Lab evaluation (issue 5): map from the corrected log, line-EKF localization of the
raw bag, errors against the corrected poses and the relations.

Only `IntelConfig` / `run_intel` (and `initial_pose_from_reference`) know the Intel files; the generic
CARMEN / ROS-bag pipelines they call live in `loc2d.experiments.logs`. Their public names are
re-exported here for existing callers; new code should import them from `loc2d.experiments.logs`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from loc2d._typing import FloatArray
from loc2d.estimation.metrics import PoseErrors, RelationError, pose_errors, relation_error
from loc2d.experiments.logs import (
    BAG_SUFFIXES,
    ExtractionConfig,
    LocalizationRun,
    LocalizeConfig,
    MapBuildResult,
    ScanLog,
    build_map_from_log,
    detect_log_kind,
    iter_log_scans,
    load_scan_log,
    localize,
    parse_pose_deg,
)
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import compose_poses, inverse_pose
from loc2d.io.carmen import read_carmen
from loc2d.io.records import ReadReport
from loc2d.io.relations import read_relations
from loc2d.maps.build import MapBuildConfig

__all__ = [
    "BAG_SUFFIXES",
    "ExtractionConfig",
    "IntelConfig",
    "IntelResult",
    "LocalizationRun",
    "LocalizeConfig",
    "MapBuildResult",
    "ScanLog",
    "build_map_from_log",
    "detect_log_kind",
    "initial_pose_from_reference",
    "iter_log_scans",
    "load_scan_log",
    "localize",
    "parse_pose_deg",
    "run_intel",
]


# ---------------------------------------------------------------------------------------- Intel Lab
@dataclass(frozen=True)
class IntelConfig:
    """The Intel Research Lab evaluation (files in ``datasets/intel_lab``).

    ``time_offset``: the corrected log's stamps are seconds since the log's start; the bag's stamps are
    Unix seconds: bag = corrected + 976052857.337 (dataset README, ±0.01 s), matched within ``max_dt``.
    The bag's ``angle_increment`` is the converter's π/179; CARMEN's rule (1°) is used instead.
    """

    corrected_log: str = "intel-corrected.log.gz"
    bag: str = "intel.orig.bag"
    relations: str = "intel.relations"
    time_offset: float = 976052857.337
    max_dt: float = 0.02
    beam_angles: str = "carmen"
    map_build: MapBuildConfig = field(default_factory=MapBuildConfig)
    localize: LocalizeConfig = field(default_factory=LocalizeConfig)
    max_scans: int | None = None


def initial_pose_from_reference(
    log: ScanLog, ref_stamps: FloatArray, ref_poses: FloatArray, max_dt: float
) -> FloatArray | None:
    """The map-frame pose at the first scan, from the first reference pose matched to a scan: the
    reference pose composed with the odometry from that scan back to the first (None if no match)."""
    from loc2d.estimation.metrics import match_stamps

    idx, found = match_stamps(ref_stamps, log.stamps, max_dt)
    if not np.any(found):
        return None
    j = int(np.flatnonzero(found)[0])
    k = int(idx[j])
    back = compose_poses(inverse_pose(log.odometry[k]), log.odometry[0])
    out = compose_poses(ref_poses[j], back)
    out[2] = float(wrap_angle(out[2]))
    return out


@dataclass(frozen=True, eq=False)
class IntelResult:
    """What `run_intel` measured."""

    map_result: MapBuildResult
    run: LocalizationRun
    pose_errors: PoseErrors
    relation_error: RelationError
    read_seconds: float
    log_report: ReadReport

    def summary(self) -> dict[str, Any]:
        return {
            "map": {
                "segments": len(self.map_result.line_map),
                "raw_segments": self.map_result.n_segments,
                "seconds": self.map_result.seconds,
            },
            "read_seconds": self.read_seconds,
            "localization": self.run.summary(),
            "pose_errors": self.pose_errors.summary(),
            "relations": self.relation_error.summary(),
            "read_report": self.log_report.to_dict(),
        }


def run_intel(
    datasets_dir: str | Path, config: IntelConfig | None = None, *, progress: bool = False
) -> IntelResult:
    """Build the map from the corrected log, localize all bag scans with the raw odometry, evaluate
    against the corrected poses and the relations."""
    cfg = config or IntelConfig()
    d = Path(datasets_dir)
    if (d / "intel_lab").is_dir():
        d = d / "intel_lab"
    mres = build_map_from_log(d / cfg.corrected_log, config=cfg.map_build, extraction=cfg.localize.extraction)
    t0 = time.perf_counter()
    log = load_scan_log(d / cfg.bag, beam_angles=cfg.beam_angles)
    read_s = time.perf_counter() - t0
    if cfg.max_scans is not None:
        log = log.head(cfg.max_scans)
    ref = read_carmen(d / cfg.corrected_log, odometry=False)
    ref_t = ref.scan_stamps + cfg.time_offset
    ref_p = ref.scan_poses
    x0 = initial_pose_from_reference(log, ref_t, ref_p, cfg.max_dt)
    run = localize(log, mres.line_map, config=cfg.localize, initial_pose=x0, progress=progress)
    perr = pose_errors(run.stamps, run.poses, ref_t, ref_p, max_dt=cfg.max_dt)
    rel = read_relations(d / cfg.relations)
    rerr = relation_error(run.stamps, run.poses, rel, max_dt=1e-3)
    return IntelResult(mres, run, perr, rerr, read_s, log.report)
