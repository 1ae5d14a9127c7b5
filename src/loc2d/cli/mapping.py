"""``loc2d map build``: a line map from a corrected log (scans at their corrected poses)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from loc2d.cli._common import add_json_arg, format_table, write_json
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
    b.add_argument("--min-support", type=int, default=3, help="drop segments seen fewer times (3)")
    b.add_argument("--min-length", type=float, default=0.3, help="drop segments shorter than this [m] (0.3)")
    b.add_argument("--max-angle-deg", type=float, default=4.0, help="merge: direction difference (4 deg)")
    b.add_argument("--max-distance", type=float, default=0.06, help="merge: end point to line (0.06 m)")
    b.add_argument("--max-gap", type=float, default=0.25, help="merge: gap along the line (0.25 m)")
    b.add_argument("--max-range", type=float, default=None, help="readings at/above are no return [m]")
    b.add_argument("--strict", action="store_true", help="stop at the first corrupt record")
    add_json_arg(b)
    b.set_defaults(func=run_build)


def run_build(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from loc2d.experiments.logs import LOG_EXTRACTION, build_map_from_log
    from loc2d.maps.build import MapBuildConfig

    if not (args.max_angle_deg >= 0 and args.max_angle_deg < 90):
        raise InputError(f"--max-angle-deg must be in [0, 90), got {args.max_angle_deg}")
    cfg = MapBuildConfig(
        max_angle=math.radians(args.max_angle_deg),
        max_distance=args.max_distance,
        max_gap=args.max_gap,
        min_support=args.min_support,
        min_length=args.min_length,
    )
    res = build_map_from_log(
        args.log,
        config=cfg,
        extraction=replace(LOG_EXTRACTION, method=args.method),
        on_error="error" if args.strict else "skip",
        max_range=args.max_range,
        name=Path(args.out).stem,
    )
    print(res.report.summary())
    out = Path(args.out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    try:
        res.line_map.save(out)
    except OSError as exc:
        raise InputError(f"{out}: cannot write the map: {exc.strerror}") from None
    lm = res.line_map
    total = float(lm.lengths.sum()) if len(lm) else 0.0
    rows = [
        ("scans", len(res.poses)),
        ("raw segments", res.n_segments),
        ("map segments", len(lm)),
        ("total length [m]", total),
        ("median support", float(sorted(lm.support.tolist())[len(lm) // 2]) if len(lm) else 0.0),
        ("corrupt records skipped", res.report.total_skipped),
        ("seconds", res.seconds),
    ]
    print(format_table(["figure", "value"], rows))
    print(f"wrote {out}")
    if args.png:
        from loc2d.plot.logs import plot_map

        print(f"wrote {plot_map(lm, args.png, points=res.points, poses=res.poses)}")
    write_json(
        args.json,
        {
            "map": str(out),
            "n_scans": len(res.poses),
            "n_raw_segments": res.n_segments,
            "n_segments": len(lm),
            "total_length_m": total,
            "read_report": res.report.to_dict(),
            "seconds": res.seconds,
        },
    )
    return 0
