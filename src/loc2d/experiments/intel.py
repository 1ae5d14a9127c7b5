"""The Intel Research Lab evaluation: map from the corrected log, line-EKF localization of the raw bag,
errors against the corrected poses and the relations (Kümmerle et al. 2009).

Only `IntelConfig` / `run` (and `initial_pose_from_reference`) know the Intel files; the generic
CARMEN / ROS-bag pipelines they call live in `loc2d.experiments.logs`.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from loc2d._progress import Progress
from loc2d._result import Table
from loc2d._typing import FloatArray
from loc2d.errors import InputError
from loc2d.estimation.metrics import PoseErrors, RelationError, match_stamps, pose_errors, relation_error
from loc2d.experiments.logs import (
    LocalizationRun,
    LocalizeConfig,
    MapBuildResult,
    MapFromLogConfig,
    build_map,
    localize,
)
from loc2d.experiments.scan_pairing import ScanKeys, paired_reference
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import compose_poses, inverse_pose
from loc2d.io.carmen import read_carmen
from loc2d.io.records import LaserRecord, ReadReport
from loc2d.io.relations import read_relations
from loc2d.io.scanlog import LogSource
from loc2d.io.streaming import track_records
from loc2d.maps.build import MapBuildConfig

__all__ = ["IntelConfig", "IntelResult", "initial_pose_from_reference", "run"]


@dataclass(frozen=True)
class IntelConfig:
    """The Intel Research Lab evaluation (files in ``datasets/intel_lab``).

    ``datasets``: the datasets folder (or its ``intel_lab`` folder).
    ``time_offset``: the corrected log's stamps are seconds since the log's start; the bag's stamps are
    Unix seconds: bag = corrected + 976052857.337 (dataset README, ±0.01 s); the start pose comes from
    the first corrected pose within ``max_dt`` of a scan, the errors from each corrected pose tied to the
    bag's scan with the same ranges (the bag's stamps come in bursts).
    The bag's ``angle_increment`` is the converter's π/179; CARMEN's rule (1°) is used instead.
    """

    datasets: str
    corrected_log: str = "intel-corrected.log.gz"
    bag: str = "intel.orig.bag"
    relations: str = "intel.relations"
    time_offset: float = 976052857.337
    max_dt: float = 0.02
    beam_angles: str = "carmen"
    map_build: MapBuildConfig = field(default_factory=MapBuildConfig)
    localize: LocalizeConfig = field(default_factory=LocalizeConfig)
    max_scans: int | None = None

    @property
    def folder(self) -> Path:
        d = Path(self.datasets)
        return d / "intel_lab" if (d / "intel_lab").is_dir() else d


def initial_pose_from_reference(
    stamps: FloatArray, odometry: FloatArray, ref_stamps: FloatArray, ref_poses: FloatArray, max_dt: float
) -> FloatArray | None:
    """The map-frame pose at the first scan, from the first reference pose matched to a scan stamp
    (``stamps`` (N,), ``odometry`` (N, 3) at the scans): the reference pose composed with the odometry
    from that scan back to the first (None if no match)."""
    idx, found = match_stamps(ref_stamps, stamps, max_dt)
    if not np.any(found):
        return None
    j = int(np.flatnonzero(found)[0])
    k = int(idx[j])
    back = compose_poses(inverse_pose(odometry[k]), odometry[0])
    out = compose_poses(ref_poses[j], back)
    out[2] = float(wrap_angle(out[2]))
    return out


@dataclass(frozen=True, eq=False)
class IntelResult:
    """What `run` measured."""

    map_result: MapBuildResult
    run: LocalizationRun
    pose_errors: PoseErrors
    relation_error: RelationError
    read_seconds: float
    log_report: ReadReport
    reference_unpaired: int = 0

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
            "reference_unpaired": self.reference_unpaired,
            "relations": self.relation_error.summary(),
            "read_report": self.log_report.to_dict(),
        }

    def tables(self) -> tuple[Table, ...]:
        loc = self.run.summary()
        pe = self.pose_errors.summary()
        rel = self.relation_error.summary()
        rows = [
            ("map segments", len(self.map_result.line_map)),
            ("scans localized", loc["n_scans"]),
            ("bag read [s]", self.read_seconds),
            ("filter [ms/scan]", loc["ms_per_scan"]),
            ("lost", "yes" if loc["lost"] else "no"),
            ("position error median [m]", pe.get("position_median_m", float("nan"))),
            ("position error p95 [m]", pe.get("position_p95_m", float("nan"))),
            ("heading error median [deg]", pe.get("heading_median_deg", float("nan"))),
            ("relation error mean [m]", rel.get("trans_m_mean", float("nan"))),
            ("relation error mean [deg]", rel.get("rot_deg_mean", float("nan"))),
            ("relations used", rel["n_used"]),
        ]
        return (Table.of("Intel Research Lab", ["figure", "value"], rows),)


class _Timed:
    """Wraps an iterator and adds up the time spent in ``next`` (the reading, in a streamed run); keeps
    each scan's stamp and ranges (to pair the reference by identical scans)."""

    def __init__(self, items: Iterator[LaserRecord]) -> None:
        self.items = items
        self.seconds = 0.0
        self.stamps: list[float] = []
        self.ranges: list[np.ndarray] = []

    def __iter__(self) -> Iterator[LaserRecord]:
        while True:
            t0 = time.perf_counter()
            try:
                item = next(self.items)
            except StopIteration:
                self.seconds += time.perf_counter() - t0
                return
            self.seconds += time.perf_counter() - t0
            self.stamps.append(float(item.stamp))
            self.ranges.append(np.asarray(item.ranges, dtype=np.float32))
            yield item


def run(config: IntelConfig, *, rng: Any = None, progress: Progress | None = None) -> IntelResult:
    """Build the map from the corrected log, localize the bag's scans (streamed) with the raw odometry,
    evaluate against the corrected poses (each tied to the bag's scan with the same ranges,
    `loc2d.experiments.scan_pairing`) and the relations. ``rng`` is unused (deterministic)."""
    d = config.folder
    if not (d / config.bag).exists():
        raise InputError(
            f"{d / config.bag}: the Intel bag is not there (datasets folder {config.datasets!r})"
        )
    mres = build_map(
        MapFromLogConfig(
            LogSource(str(d / config.corrected_log)),
            build=config.map_build,
            extraction=config.localize.extraction,
        )
    )
    ref = read_carmen(d / config.corrected_log, odometry=False)
    ref_t = ref.scan_stamps + config.time_offset
    ref_p = ref.scan_poses
    source = LogSource(str(d / config.bag), beam_angles=config.beam_angles, max_scans=config.max_scans)
    t0 = time.perf_counter()
    with source.open(progress) as stream:
        timed = _Timed(iter(stream))
        index_seconds = time.perf_counter() - t0
        if stream.stamps is None or stream.odometry is None:
            raise InputError(f"{source.path}: the Intel log must be the bag")
        x0 = initial_pose_from_reference(stream.stamps, stream.odometry, ref_t, ref_p, config.max_dt)
        scans = track_records(timed, progress, total=stream.n_scans, desc="localize")
        result = localize(scans, mres.line_map, config=config.localize, initial_pose=x0)
    keys = ScanKeys(np.asarray(timed.stamps), tuple(timed.ranges))
    paired = paired_reference(keys, ref_t, ref_p, [s.ranges for s in ref.scans])
    perr = pose_errors(result.stamps, result.poses, paired.stamps, paired.poses, max_dt=1e-6)
    rel = read_relations(d / config.relations)
    rerr = relation_error(result.stamps, result.poses, rel, max_dt=1e-3)
    return IntelResult(
        mres, result, perr, rerr, index_seconds + timed.seconds, stream.report, paired.n_unpaired
    )
