"""The streaming localizer on the Intel bag: the time of one `Localizer.add_scan` call.

Each scan of the bag (raw odometry, start at the odometry pose, as ``loc2d localize --bag``) is given
to a `loc2d.estimation.localizer.Localizer` the way a live loop does: ``add_odometry`` with the
scan's odometry pose, then ``add_scan``, each call timed on its own. ``add_scan`` includes the
prediction through the odometry received since the previous scan, the extraction and the
correction. The map is built from the corrected log first (`loc2d.experiments.logs.build_map`) and
the scans are read into memory before timing (reading is not timed). The kernels are warmed on the
first 50 scans. ``quick`` times the first 3,000 scans once; the full row times the whole bag in two
passes and reports the lower median (the machine is shared: the less disturbed pass).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from loc2d.bench import BenchRow, find_datasets

GROUP = "localizer"

#: The goal for the median time of one ``add_scan`` call on the Intel bag [ms].
GOAL_MS = 0.3


def _records(bag: Path, max_scans: int | None) -> list[Any]:
    from loc2d.io.scanlog import open_scan_log

    with open_scan_log(bag, beam_angles="carmen", max_scans=max_scans) as stream:
        return list(stream)


def _pass(line_map: Any, records: list[Any]) -> tuple[np.ndarray, np.ndarray]:
    """Per-call wall times [s] of ``add_odometry`` and ``add_scan`` over ``records``."""
    from loc2d.estimation.localizer import Localizer

    loc = Localizer(line_map)
    t_odo = np.empty(len(records))
    t_scan = np.empty(len(records))
    clock = time.perf_counter
    for k, rec in enumerate(records):
        t0 = clock()
        loc.add_odometry(rec.stamp, rec.pose_odometry)
        t1 = clock()
        loc.add_scan(rec.stamp, rec.ranges, rec.angles, max_range=rec.max_range)
        t2 = clock()
        t_odo[k] = t1 - t0
        t_scan[k] = t2 - t1
    return t_odo, t_scan


def run(quick: bool) -> list[BenchRow]:
    from loc2d.experiments.logs import MapFromLogConfig, build_map
    from loc2d.io.scanlog import LogSource

    d = find_datasets()
    if d is None or not (d / "intel_lab" / "intel.orig.bag").is_file():
        note = "datasets not found (loc2d bench --datasets DIR, or LOC2D_DATASETS)"
        return [BenchRow(GROUP, "Localizer.add_scan (Intel bag)", float("nan"), "", note=note)]
    folder = d / "intel_lab"
    line_map = build_map(MapFromLogConfig(LogSource(str(folder / "intel-corrected.log.gz")))).line_map
    records = _records(folder / "intel.orig.bag", 3000 if quick else None)
    _pass(line_map, records[:50])  # warm-up: numba caches, first-call costs
    passes = [_pass(line_map, records) for _ in range(1 if quick else 2)]
    t_odo, t_scan = min(passes, key=lambda p: float(np.median(p[1])))
    med = 1e3 * float(np.median(t_scan))
    n = len(records)
    full = n == 13631
    return [
        BenchRow(
            GROUP,
            f"Localizer.add_scan median per call (Intel bag, {n} scans)",
            med,
            "ms",
            f"<= {GOAL_MS:g} ms",
            (med <= GOAL_MS) if full else None,
            f"p90 {1e3 * np.percentile(t_scan, 90):.3f} ms, mean {1e3 * t_scan.mean():.3f} ms, "
            f"lowest median of {len(passes)} pass(es)",
        ),
        BenchRow(
            GROUP,
            "Localizer.add_odometry median per call",
            1e3 * float(np.median(t_odo)),
            "ms",
            note="stores the pose; the prediction runs in add_scan",
        ),
        BenchRow(
            GROUP,
            "Localizer add_odometry + add_scan, whole pass",
            float(t_odo.sum() + t_scan.sum()),
            "s",
            note=f"{1e3 * (t_odo.sum() + t_scan.sum()) / max(n, 1):.3f} ms/scan",
        ),
    ]
