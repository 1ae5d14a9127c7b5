"""``loc2d demo``: the main job on the built-in default, in seconds.

1. A line-map EKF localization run in the built-in office (Teslić 2010 §2.1): a differential-drive
   robot with an LMS200 drives a loop for 60 s; dead reckoning and the EKF (cLSQ lines) run on the
   same simulated data; a metrics table and figures (paths with 3σ ellipses, errors with ±3σ bands,
   NEES with its χ² band) and TUM trajectories are written.
2. One LMS200 scan of the office → its lines with both fits and their covariances (§2.2–2.3).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from loc2d.cli._common import (
    add_json_arg,
    add_out_arg,
    add_progress_arg,
    ensure_dir,
    format_tables,
    nonnegative_int,
    positive_float,
    progress_from_args,
    write_json,
    wrote,
)


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "demo",
        help="localize a simulated robot in the built-in office (line-map EKF) and show one scan's lines",
    )
    p.add_argument("--seed", type=nonnegative_int, default=1, help="random seed of the run (default 1)")
    p.add_argument("--seconds", type=positive_float, default=60.0, help="simulated driving time (default 60)")
    add_json_arg(p)
    add_out_arg(p, "loc2d_demo")
    add_progress_arg(p)
    p.set_defaults(func=run)


def _scan_figures(result: Any, out: Path) -> list[str]:
    from loc2d.experiments.scan_lines import BAND_SCALE
    from loc2d.geometry.poses import compose_poses
    from loc2d.plot.scan import plot_scan

    paths = []
    for method, lines in result.lines.items():
        path = plot_scan(
            out / f"demo_scan_{method}.png",
            result.scan.ranges,
            result.scan.angles,
            lines,
            pose_sensor_in_world=compose_poses(result.pose, result.scanner.mounting_pose),
            map_segments=result.line_map.segments,
            title=f"LMS200 scan in the office, {method} fits (seed {result.config.seed})",
            band_scale=BAND_SCALE,
        )
        wrote(path)
        paths.append(str(path))
    return paths


def run(args: argparse.Namespace) -> int:
    from loc2d.cli.simulate_ekf import write_run_files
    from loc2d.experiments import ekf_sim, scan_lines

    out = ensure_dir(args.out)
    print("== 1. line-map EKF localization in the built-in office (simulated LMS200 + wheel odometry)")
    cfg = ekf_sim.EkfSimConfig(seed=args.seed, seconds=float(args.seconds))
    ekf_result = ekf_sim.run(cfg, progress=progress_from_args(args))
    print(format_tables(ekf_result.tables()))
    paths = write_run_files(ekf_result, out)

    print(f"\n== 2. one LMS200 scan from pose {scan_lines.DEMO_POSE}: extracted lines with covariances")
    result = scan_lines.run(scan_lines.ScanLinesConfig(seed=args.seed))
    print(format_tables(result.tables()))
    print(f"\nfigures (3σ bands drawn ×{scan_lines.BAND_SCALE:g}):")
    figures = _scan_figures(result, out)
    summary = ekf_result.summary()
    summary["files"] = {k: str(v) for k, v in paths.items()}
    write_json(args.json, {"ekf": summary, "scan_lines": {**result.summary(), "figures": figures}})
    return 0
