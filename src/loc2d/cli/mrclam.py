"""``loc2d mrclam``: bearing-only localization of the robots of a UTIAS MRCLAM dataset folder."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from loc2d.cli._common import (
    add_json_arg,
    add_out_arg,
    add_progress_arg,
    ensure_dir,
    format_tables,
    parse_numbers,
    positive_int,
    progress_from_args,
    write_json,
    wrote,
)
from loc2d.errors import InputError

#: ``--estimator`` choices that name several estimators.
NAMED_ESTIMATORS = {"all": ("sm", "ekf", "smoother"), "both": ("sm", "ekf")}


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "mrclam",
        help="bearing-only localization of MRCLAM robots (set-membership, EKF bank, offline smoother)",
        description="Localize the robots of a UTIAS MRCLAM dataset folder from their commanded velocities "
        "and camera bearings (ranges unused, barcodes only to score); writes one TUM trajectory per robot "
        "and estimator, and beside each tracker's a status.csv (status initializing|tracking|degraded|"
        "lost|ambiguous and protection radius per pose; time shares in --json).",
    )
    p.add_argument(
        "dataset", metavar="DIR", help="MRCLAM dataset folder (Barcodes.dat, RobotN_*.dat[.gz], ...)"
    )
    p.add_argument("--robot", default="all", help="robot number 1-5 or 'all' (all)")
    p.add_argument(
        "--estimator",
        choices=("all", "both", "sm", "ekf", "smoother", "snapshot"),
        default="all",
        help="set-membership, EKF bank, offline smoother (needs the bank), both trackers, or all; "
        "with --association barcodes also 'snapshot' (each frame's N-bearing solve alone, no tracking)",
    )
    p.add_argument(
        "--mrclam-init",
        "--init",
        dest="mrclam_init",
        choices=("groundtruth", "bearings"),
        default="bearings",
        help="start: the multi-frame bearing-window initialiser (default) or, labelled as "
        "tracking only, the Vicon pose at the first bearing",
    )
    p.add_argument("--no-reinit", action="store_true", help="never re-initialise a lost tracker")
    p.add_argument(
        "--association",
        choices=("bearings", "barcodes"),
        default="bearings",
        help="associate by bearing (default, the result) or, labelled [barcodes], use the barcode "
        "identities (tagged landmarks; the ceiling of a bearing tracker once association is solved; with "
        "--init groundtruth and no --ranges the EKF also self-calibrates the camera and the odometry)",
    )
    p.add_argument(
        "--ranges",
        action="store_true",
        help="also use the camera's ranges (range-bearing; labelled [ranges], not the bearing-only result)",
    )
    p.add_argument(
        "--team",
        action="store_true",
        help="run every robot twice; the second pass gives each bank the others' first-pass poses as "
        "moving objects (a team sharing its poses; labelled [team])",
    )
    p.add_argument(
        "--estimate-camera-offset",
        action="store_true",
        help="the smoother also estimates the camera's position in the robot frame (self-calibrates)",
    )
    p.add_argument(
        "--camera-offset",
        metavar="X,Y",
        default="0,0",
        help="the camera's position in the robot frame [m] (known extrinsic; all estimators)",
    )
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=None,
        help="robots localized in parallel processes (default: one per CPU core, at most the robots; "
        "the results do not depend on it)",
    )
    p.add_argument("--strict", action="store_true", help="stop at the first corrupt record")
    p.add_argument(
        "--rosbag2", metavar="OUT_DIR", default=None, help="also write the run as a ROS 2 bag (Foxglove/RViz)"
    )
    p.add_argument("--rosbag2-storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage")
    add_progress_arg(p)
    add_json_arg(p)
    add_out_arg(p, "loc2d_mrclam")
    p.set_defaults(func=run)


def _robots(text: str) -> tuple[int, ...]:
    if text == "all":
        return (1, 2, 3, 4, 5)
    try:
        return (int(text),)
    except ValueError:
        raise InputError(f"--robot must be 1-5 or 'all', got {text!r}") from None


def run(args: argparse.Namespace) -> int:
    from loc2d.estimation.bearing_smoother import SmootherConfig
    from loc2d.experiments import mrclam as experiment
    from loc2d.experiments.mrclam_config import Association, Estimator, InitConfig, ReseedConfig, Start

    robots = _robots(args.robot)
    if args.estimator == "snapshot" and args.association != "barcodes":
        raise InputError("--estimator snapshot needs --association barcodes (it solves frames alone)")
    x, y = parse_numbers(args.camera_offset, 2, "--camera-offset", "X,Y [m]")
    cfg = experiment.MrclamConfig(
        estimators=tuple(Estimator(e) for e in NAMED_ESTIMATORS.get(args.estimator, (args.estimator,))),
        association=Association(args.association),
        use_ranges=args.ranges,
        team=args.team,
        camera_offset=(x, y),
        init=InitConfig(start=Start(args.mrclam_init)),
        reseed=ReseedConfig(enabled=not args.no_reinit),
        smoother=SmootherConfig(estimate_camera_offset=args.estimate_camera_offset),
    )
    if args.mrclam_init == "groundtruth":
        print("MRCLAM: trackers start at the Vicon pose of each robot's first bearing (tracking only)")
    if args.association == "barcodes":
        print("MRCLAM: association given by the barcodes (the association ceiling, not bearing-only results)")
    out_dir = ensure_dir(args.out)
    result = experiment.run(
        cfg,
        dataset=args.dataset,
        robots=robots,
        progress=progress_from_args(args),
        on_error="error" if args.strict else "skip",
        jobs=args.jobs or min(len(robots), os.cpu_count() or 1),
    )
    print(format_tables(result.tables()))
    _write_trajectories(result, out_dir)
    if args.rosbag2:
        from loc2d.io.rosbag2_out import Rosbag2Config
        from loc2d.io.rosbag2_out_mrclam import write_mrclam_bag

        wrote(write_mrclam_bag(args.rosbag2, result, Rosbag2Config(storage=args.rosbag2_storage)).line())
    write_json(args.json, result.summary())
    return 0


def _status_csv(rows: list[tuple[Any, ...]]) -> str:
    """The ``status.csv`` text: `STATUS_HEADER`, then one line per trajectory row."""
    from loc2d.experiments.mrclam_result import STATUS_HEADER

    lines = [",".join(STATUS_HEADER)]
    for t, st, x, y, h, sxy, sh, prot, m, ex in rows:
        lines.append(f"{t:.9f},{st},{x:.6f},{y:.6f},{h:.6f},{sxy:.6g},{sh:.6g},{prot:.6g},{m},{ex:.4f}")
    return "\n".join(lines) + "\n"


def _write_trajectories(result: Any, out_dir: Path) -> None:
    """One TUM file per robot and estimator (sorted by stamp) with, for the trackers, its
    ``<name>.status.csv`` beside it (status and protection radius per TUM row), and a figure per robot."""
    from loc2d._files import atomic_path, write_text
    from loc2d.io.tum import write_tum

    for r in result.robots:
        for e in r.estimators:
            path = out_dir / f"robot{r.robot}_{e.file_stem()}.tum"
            stamps, poses = e.trajectory()
            with atomic_path(path) as tmp:
                write_tum(tmp, stamps, poses, header=f"loc2d mrclam: robot {r.robot}, {e.name}")
            wrote(path)
            if e.integrity is not None:
                wrote(write_text(path.with_suffix(".status.csv"), _status_csv(e.status_rows())))
        if not r.estimators:
            continue
        try:
            from loc2d.plot.logs import plot_trajectories
        except ImportError:  # pragma: no cover - matplotlib is optional
            continue
        est = r.estimators[-1]
        png = plot_trajectories(
            out_dir / f"mrclam_robot{r.robot}.png",
            est.poses,
            reference=r.groundtruth[::20],
            landmarks=result.landmarks,
            title=f"MRCLAM 7 robot {r.robot}: {est.name}",
        )
        wrote(png)
