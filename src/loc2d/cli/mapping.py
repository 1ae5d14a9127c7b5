"""``loc2d map build``: a line map from a corrected log (scans at their corrected poses)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from loc2d.cli._common import (
    add_json_arg,
    add_progress_arg,
    format_tables,
    nonnegative_float,
    positive_float,
    positive_int,
    progress_from_args,
    write_json,
    wrote,
)
from loc2d.errors import InputError


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("map", help="line maps: build from a corrected log")
    msub = p.add_subparsers(dest="map_command", metavar="ACTION", required=True)
    b: argparse.ArgumentParser = msub.add_parser(
        "build", help="extract lines of each scan at its corrected pose and merge them into a line map"
    )
    b.add_argument(
        "--log", required=True, help="CARMEN log (.log/.clf, gz ok) whose laser records carry poses"
    )
    b.add_argument("--out", required=True, metavar="MAP.json", help="the map to write")
    b.add_argument("--png", default=None, metavar="PATH", help="figure of the map over the scan points")
    b.add_argument("--method", choices=("clsq", "olsq"), default="clsq")
    b.add_argument("--min-support", type=positive_int, default=3, help="drop segments seen fewer times (3)")
    b.add_argument(
        "--min-length", type=nonnegative_float, default=0.3, help="drop segments shorter than this [m] (0.3)"
    )
    b.add_argument(
        "--max-angle-deg", type=nonnegative_float, default=4.0, help="merge: direction difference (4 deg)"
    )
    b.add_argument(
        "--max-distance", type=nonnegative_float, default=0.06, help="merge: end point to line (0.06 m)"
    )
    b.add_argument(
        "--max-gap", type=nonnegative_float, default=0.25, help="merge: gap along the line (0.25 m)"
    )
    b.add_argument(
        "--max-range", type=positive_float, default=None, help="readings at/above are no return [m]"
    )
    b.add_argument("--strict", action="store_true", help="stop at the first corrupt record")
    add_progress_arg(b)
    add_json_arg(b)
    b.set_defaults(func=run_build)


def run_build(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from loc2d.experiments.logs import LOG_EXTRACTION, MapFromLogConfig, build_map
    from loc2d.io.linemaps import save_line_map
    from loc2d.io.scanlog import LogKind, LogSource
    from loc2d.maps.build import MapBuildConfig

    if not args.max_angle_deg < 90:
        raise InputError(f"--max-angle-deg must be in [0, 90), got {args.max_angle_deg}")
    cfg = MapBuildConfig(
        max_angle=math.radians(args.max_angle_deg),
        max_distance=args.max_distance,
        max_gap=args.max_gap,
        min_support=args.min_support,
        min_length=args.min_length,
    )
    source = LogSource(
        args.log,
        kind=LogKind.CARMEN,
        on_error="error" if args.strict else "skip",  # type: ignore[arg-type]
        max_range=args.max_range,
    )
    config = MapFromLogConfig(
        source, build=cfg, extraction=replace(LOG_EXTRACTION, method=args.method), name=Path(args.out).stem
    )
    res = build_map(config, progress=progress_from_args(args))
    print(res.report.summary())
    print(format_tables(res.tables()))
    wrote(save_line_map(res.line_map, args.out))
    if args.png:
        from loc2d.plot.logs import plot_map

        wrote(plot_map(res.line_map, args.png, points=res.points, poses=res.poses))
    if args.json:
        write_json(args.json, {"map": str(args.out), **res.summary()})
    return 0
