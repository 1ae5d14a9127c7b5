"""ROS 2 bag output: what ``localize --rosbag2`` adds to a run of the Intel Research Lab bag.

The same localization (`loc2d.experiments.logs.run`, the bag streamed) is timed without and with a
`loc2d.io.rosbag2_out.LocalizationBag` in the same process, alternating, the median of each kept; the
added share is measured in process CPU time (what the bag costs, whatever else the machine runs) and
reported in wall time beside it. ``quick`` localizes the first 3,000 scans.
"""

from __future__ import annotations

import contextlib
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from loc2d.bench import BenchRow, find_datasets

GROUP = "rosbag2"


def _timed(source: Any, map_path: str, bag_dir: Path | None) -> tuple[float, float, Any, int]:
    """(CPU s, wall s, bag summary or None, scans) of one localization run, with a bag when ``bag_dir``."""
    from loc2d.experiments.logs import LogLocalizeConfig
    from loc2d.experiments.logs import run as run_log
    from loc2d.io.rosbag2_out import LocalizationBag

    c0, w0 = time.process_time(), time.perf_counter()
    bag = LocalizationBag(bag_dir) if bag_dir is not None else None
    with bag or contextlib.nullcontext():
        res = run_log(LogLocalizeConfig(bag.observe(source) if bag else source, map_path))
        if bag:
            bag.write_run(res.run, res.line_map, status=res.run.statuses)
    n_posed = int(np.count_nonzero(np.asarray(res.run.has_pose, dtype=bool)))
    return time.process_time() - c0, time.perf_counter() - w0, (bag.summary if bag else None), n_posed


def run(quick: bool) -> list[BenchRow]:
    from loc2d.experiments.logs import MapFromLogConfig, build_map
    from loc2d.io.scanlog import LogSource

    d = find_datasets()
    if d is None or not (d / "intel_lab" / "intel.orig.bag").is_file():
        note = "datasets not found (loc2d bench --datasets DIR, or LOC2D_DATASETS)"
        return [BenchRow(GROUP, "rosbag2", float("nan"), "", note=note)]
    folder = d / "intel_lab"
    source = LogSource(
        str(folder / "intel.orig.bag"), beam_angles="carmen", max_scans=3000 if quick else None
    )
    with tempfile.TemporaryDirectory(prefix="loc2d_bench_rosbag2_") as tmp:
        map_path = Path(tmp) / "intel_map.json"
        build_map(MapFromLogConfig(LogSource(str(folder / "intel-corrected.log.gz")))).line_map.save(map_path)
        warm = LogSource(source.path, beam_angles="carmen", max_scans=50)
        _timed(warm, str(map_path), Path(tmp) / "warm")
        plain, with_bag, summary, n = [], [], None, 0
        for i in range(2):
            plain.append(_timed(source, str(map_path), None)[:2])
            cpu, wall, summary, n = _timed(source, str(map_path), Path(tmp) / f"bag{i}")
            with_bag.append((cpu, wall))
    return rows_from_timings(plain, with_bag, summary, n)


def rows_from_timings(
    plain: list[tuple[float, float]], with_bag: list[tuple[float, float]], summary: Any, n: int
) -> list[BenchRow]:
    """The rows from (CPU s, wall s) of the runs without and with a bag (medians of each), the last
    bag's `BagSummary` and the number of scans with a pose (one ``/loc2d/pose`` each)."""
    cpu0, cpu1 = (statistics.median(c for c, _ in x) for x in (plain, with_bag))
    wall0, wall1 = (statistics.median(w for _, w in x) for x in (plain, with_bag))
    added = cpu1 / cpu0 - 1.0
    counts = summary.counts
    return [
        BenchRow(GROUP, f"localize without bag ({n} scans), CPU", cpu0, "s", note=f"wall {wall0:.1f} s"),
        BenchRow(GROUP, f"localize with --rosbag2 ({n} scans), CPU", cpu1, "s", note=f"wall {wall1:.1f} s"),
        BenchRow(
            GROUP,
            "time added by the bag (CPU)",
            added,
            "ratio",
            "<= 0.20",
            added <= 0.20,
            f"wall {wall1 / wall0 - 1.0:+.1%}; the writer's own time {summary.seconds:.2f} s",
        ),
        BenchRow(
            GROUP, "bag size", summary.size_bytes / 1e6, "MB", note=f"{sum(counts.values())} messages, MCAP"
        ),
        BenchRow(
            GROUP,
            "one pose per scan",
            float(counts["/loc2d/pose"] == n),
            "bool",
            "1",
            counts["/loc2d/pose"] == n,
        ),
    ]
