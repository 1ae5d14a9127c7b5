"""``loc2d localize``: line-EKF localization over a CARMEN log or ROS bag against a line map, or
bearing-only localization of an MRCLAM robot."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from loc2d.cli._common import add_json_arg, add_out_arg, ensure_dir, format_table, write_json
from loc2d.errors import InputError


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "localize",
        help="localize over a real log: line EKF on a CARMEN log / ROS bag, or bearings on MRCLAM",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--log", metavar="FILE", help="CARMEN log (.log/.clf, gz ok) with laser + odometry")
    src.add_argument("--bag", metavar="FILE", help="ROS 1 bag or ROS 2 bag folder (needs loc2d[logs])")
    src.add_argument("--mrclam", metavar="DIR", help="MRCLAM dataset folder (bearing-only localization)")
    p.add_argument("--map", metavar="MAP.json", help="line map (loc2d map build) for --log/--bag")
    p.add_argument("--method", choices=("clsq", "olsq"), default="clsq", help="line fit (clsq)")
    p.add_argument("--initial-pose", metavar="x,y,deg", default=None, help="robot pose at the first scan")
    p.add_argument("--scan-topic", default=None, help="LaserScan topic (default: the only one)")
    p.add_argument("--odom-topic", default=None, help="Odometry topic (default: the only one)")
    p.add_argument("--order", choices=("auto", "seq", "stamp", "bag"), default="auto", help="bag order")
    p.add_argument(
        "--beam-angles",
        choices=("message", "carmen"),
        default="message",
        help="bag beam angles: the message's, or CARMEN's rule for bags converted from CARMEN",
    )
    p.add_argument("--sigma-d", type=float, default=0.02, help="range noise σd [m] (0.02)")
    p.add_argument("--max-scans", type=int, default=None, help="only the first N scans")
    p.add_argument("--robot", default="all", help="MRCLAM robot number 1-5 or 'all' (all)")
    p.add_argument(
        "--estimator",
        choices=("all", "both", "sm", "ekf", "smoother", "snapshot"),
        default="all",
        help="MRCLAM: set-membership, EKF bank, offline smoother (needs the bank), both trackers, or all; "
        "with --association barcodes also 'snapshot' (each frame's N-bearing solve alone, no tracking)",
    )
    p.add_argument(
        "--mrclam-init",
        choices=("groundtruth", "bearings"),
        default="bearings",
        help="MRCLAM start: the multi-frame bearing-window initialiser (default) or, labelled as "
        "tracking only, the Vicon pose at the first bearing",
    )
    p.add_argument(
        "--no-reinit", action="store_true", help="MRCLAM: never re-initialise a lost tracker (bearings)"
    )
    p.add_argument(
        "--association",
        choices=("bearings", "barcodes"),
        default="bearings",
        help="MRCLAM: associate by bearing (default, the result) or, labelled [barcodes], use the barcode "
        "identities to measure the ceiling a bearing tracker reaches when association is solved",
    )
    p.add_argument(
        "--estimate-camera-offset",
        action="store_true",
        help="MRCLAM: the smoother also estimates the camera's position in the robot frame (self-calibrates)",
    )
    p.add_argument(
        "--camera-offset",
        metavar="X,Y",
        default="0,0",
        help="MRCLAM: the camera's position in the robot frame [m] (known extrinsic; all estimators)",
    )
    p.add_argument("--strict", action="store_true", help="stop at the first corrupt record")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_json_arg(p)
    add_out_arg(p, "out/localize")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.mrclam:
        return _run_mrclam(args)
    return _run_lines(args)


def _run_lines(args: argparse.Namespace) -> int:
    from dataclasses import replace

    import numpy as np

    from loc2d.experiments.logs import (
        LOG_EXTRACTION,
        LocalizeConfig,
        load_scan_log,
        localize,
        parse_pose_deg,
    )
    from loc2d.io.tum import write_tum
    from loc2d.maps.linemap import LineMap

    if not args.map:
        raise InputError("--map MAP.json is needed with --log/--bag (build one with 'loc2d map build')")
    if args.max_scans is not None and args.max_scans < 1:
        raise InputError(f"--max-scans must be >= 1, got {args.max_scans}")
    if not args.sigma_d > 0:
        raise InputError(f"--sigma-d must be > 0, got {args.sigma_d}")
    line_map = LineMap.load(args.map)
    if len(line_map) == 0:
        raise InputError(f"{args.map}: the map has no segments")
    path = args.log or args.bag
    log = load_scan_log(
        path,
        kind="carmen" if args.log else "bag",
        on_error="error" if args.strict else "skip",
        scan_topic=args.scan_topic,
        odom_topic=args.odom_topic,
        order=args.order,
        beam_angles=args.beam_angles,
    )
    print(log.report.summary())
    if args.max_scans is not None:
        log = log.head(args.max_scans)
    x0 = parse_pose_deg(args.initial_pose) if args.initial_pose else None
    cfg = LocalizeConfig(extraction=replace(LOG_EXTRACTION, method=args.method, sigma_d=args.sigma_d))
    run_ = localize(log, line_map, config=cfg, initial_pose=x0, progress=not args.no_progress)
    out_dir = ensure_dir(args.out)
    traj = write_tum(out_dir / "trajectory.tum", run_.stamps, run_.poses, header="loc2d localize: line EKF")
    odo = write_tum(out_dir / "odometry.tum", run_.stamps, run_.odometry, header="raw odometry at the scans")
    s = run_.summary()
    rows = [
        ("scans", s["n_scans"]),
        ("corrupt records skipped", log.report.total_skipped),
        ("filter time [s]", s["seconds"]),
        ("time per scan [ms]", s["ms_per_scan"]),
        ("matched lines per scan (mean)", s["matched_lines_mean"]),
        ("scans without a match", s["scans_without_match"]),
        ("largest position sigma [m]", s["sigma_position_max_m"]),
        ("lost (sigma > 1 m)", "yes" if s["lost"] else "no"),
    ]
    print(format_table(["figure", "value"], rows))
    print(f"wrote {traj}\nwrote {odo}")
    try:
        from loc2d.plot.logs import plot_trajectories

        png = plot_trajectories(
            out_dir / "trajectory.png",
            run_.poses,
            odometry=run_.odometry,
            line_map=line_map,
            title=f"{Path(path).name}: line EKF ({args.method})",
        )
        print(f"wrote {png}")
    except ImportError:  # pragma: no cover
        pass
    write_json(
        args.json,
        {
            "source": str(path),
            "map": args.map,
            "method": args.method,
            "summary": s,
            "read_report": log.report.to_dict(),
            "trajectory": str(traj),
            "final_pose": np.asarray(run_.poses[-1]).tolist(),
        },
    )
    return 0


def _offset(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--camera-offset must be X,Y in metres, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"--camera-offset must be finite, got {text!r}")
    return x, y


def _run_mrclam(args: argparse.Namespace) -> int:
    from loc2d.cli import mrclam

    args.dataset = args.mrclam
    return mrclam.run(args)
