"""The occupancy grid a SLAM package would write, from a log whose laser records carry corrected poses.

Every beam of every scan is cast from the laser's pose into the grid (`loc2d.maps.grid.cast_rays_into`):
the cells it passes through are visited, the cell of its return is hit. A visited cell is occupied when
``hits / visits ≥ occupied_ratio`` (gmapping's ``occ_thresh``, 0.25), else free; cells no beam reached
stay unknown (grey in the image). Beams without a return are cast as free space up to
``no_return_range`` (0: not at all, the default, as a return-less beam says little about where it went).

The log is read twice, streamed: once for the grid's extent (every laser pose and return, plus
``margin``), once to cast the rays.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from loc2d._progress import Progress
from loc2d._result import Table
from loc2d.errors import InputError, LogFormatError
from loc2d.io.records import LaserRecord, ReadReport
from loc2d.io.scanlog import LogSource
from loc2d.io.streaming import interruptible, track_records
from loc2d.maps.grid import OccupancyGrid, cast_rays_into, grid_from_counts

__all__ = ["GridFromLogConfig", "GridFromLogResult", "run"]

#: the largest grid built [cells] (a 100 m × 100 m floor at 2 cm)
MAX_CELLS = 25_000_000


@dataclass(frozen=True)
class GridFromLogConfig:
    """What `run` builds.

    Attributes
    ----------
    source : LogSource
        A log whose laser records carry their (corrected) laser poses (CARMEN FLASER).
    resolution : float
        Cell size [m] (``--resolution``).
    occupied_ratio : float
        Hit fraction of a visited cell at or above which it is occupied (``--occupied-ratio``).
    margin : float
        Free border [m] around every pose and return (``--margin``).
    no_return_range : float
        Beams without a return mark free space up to this range [m]; 0: they are skipped.
    """

    source: LogSource
    resolution: float = 0.05
    occupied_ratio: float = 0.25
    margin: float = 1.0
    no_return_range: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise InputError(f"--resolution must be > 0, got {self.resolution}")
        if not 0.0 < self.occupied_ratio <= 1.0:
            raise InputError(f"--occupied-ratio must be in (0, 1], got {self.occupied_ratio}")
        for key, v in (("--margin", self.margin), ("no_return_range", self.no_return_range)):
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"{key} must be a finite number >= 0, got {v}")


@dataclass(frozen=True, eq=False)
class GridFromLogResult:
    """The grid and how it was made."""

    grid: OccupancyGrid
    n_scans: int
    n_beams: int
    n_returns: int
    report: ReadReport
    seconds: float

    def summary(self) -> dict[str, Any]:
        c = self.grid.cells
        return {
            "scans": self.n_scans,
            "beams": self.n_beams,
            "returns": self.n_returns,
            "shape": list(self.grid.shape),
            "resolution_m": self.grid.resolution,
            "origin": [float(v) for v in self.grid.origin],
            "occupied_cells": int(np.count_nonzero(c == 100)),
            "free_cells": int(np.count_nonzero(c == 0)),
            "unknown_cells": int(np.count_nonzero(c < 0)),
            "seconds": self.seconds,
            "read_report": self.report.to_dict(),
        }

    def tables(self) -> tuple[Table, ...]:
        s = self.summary()
        rows = [
            ("scans", s["scans"]),
            ("beams cast", s["beams"]),
            ("grid [cells]", f"{s['shape'][1]} x {s['shape'][0]}"),
            ("resolution [m]", s["resolution_m"]),
            ("occupied cells", s["occupied_cells"]),
            ("free cells", s["free_cells"]),
            ("unknown cells", s["unknown_cells"]),
            ("seconds", round(self.seconds, 2)),
        ]
        return (Table.of("occupancy grid", ("figure", "value"), rows),)


def _beams(
    rec: LaserRecord, pose: np.ndarray, no_return_range: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World end points (B, 2) and hit flags (B,) of one scan's beams from the laser pose ``pose``
    (3,), and the laser position (2,)."""
    r = np.asarray(rec.ranges, dtype=np.float64)
    a = np.asarray(rec.angles, dtype=np.float64)
    hit = (r < rec.max_range) & np.isfinite(r) & (r > 0)
    use = hit | ((no_return_range > 0) & ~hit & np.isfinite(a))
    rr = np.where(hit, r, no_return_range)[use]
    th = pose[2] + a[use]
    ends = np.stack([pose[0] + rr * np.cos(th), pose[1] + rr * np.sin(th)], axis=-1)
    return ends, hit[use], np.asarray(pose[:2], dtype=np.float64)


def _scans(config: GridFromLogConfig, progress: Progress | None, desc: str) -> Any:
    with config.source.open() as stream:
        for rec in interruptible(track_records(stream, progress, total=stream.n_scans, desc=desc)):
            if rec.pose_sensor is None:
                raise LogFormatError(
                    config.source.path, rec.line, None, "laser records carry no pose: cannot cast rays"
                )
            yield rec, rec.pose_sensor, stream.report


def run(
    config: GridFromLogConfig, *, rng: Any = None, progress: Progress | None = None
) -> GridFromLogResult:
    """Cast every beam of the log into a grid (module notes). ``rng`` is unused (deterministic)."""
    t0 = time.perf_counter()
    lo = np.full(2, np.inf)
    hi = np.full(2, -np.inf)
    for rec, pose, _ in _scans(config, progress, "grid extent"):
        ends, _, start = _beams(rec, pose, config.no_return_range)
        pts = np.vstack([ends, start[None]])
        lo = np.minimum(lo, pts.min(axis=0))
        hi = np.maximum(hi, pts.max(axis=0))
    if not np.all(np.isfinite(lo)):
        raise LogFormatError(config.source.path, None, None, "the log has no laser scans")
    res = config.resolution
    corner = np.floor((lo - config.margin) / res) * res
    w, h = (np.ceil((hi + config.margin - corner) / res).astype(int) + 1).tolist()
    if w * h > MAX_CELLS:
        raise InputError(f"--resolution {res}: the grid would have {w} x {h} cells (more than {MAX_CELLS})")
    hits = np.zeros((h, w), dtype=np.int32)
    visits = np.zeros((h, w), dtype=np.int32)
    n_scans = n_beams = n_returns = 0
    report: ReadReport | None = None
    for rec, pose, rep in _scans(config, progress, "ray casting"):
        report = rep
        ends, hit, start = _beams(rec, pose, config.no_return_range)
        cast_rays_into(hits, visits, corner, res, start, ends, hit)
        n_scans += 1
        n_beams += int(ends.shape[0])
        n_returns += int(np.count_nonzero(hit))
    if report is None:  # the log changed between the passes
        raise LogFormatError(config.source.path, None, None, "the log has no laser scans")
    grid = grid_from_counts(hits, visits, res, corner, config.occupied_ratio)
    return GridFromLogResult(grid, n_scans, n_beams, n_returns, report, time.perf_counter() - t0)
