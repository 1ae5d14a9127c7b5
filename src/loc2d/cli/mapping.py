"""``loc2d map``: line maps from a corrected log (``build``), from and to ROS map_server occupancy grids
(``from-grid``, ``to-grid``) and the grid a SLAM package would write from a corrected log
(``grid-from-log``)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from loc2d.cli._common import (
    add_json_arg,
    add_progress_arg,
    format_tables,
    fraction,
    nonnegative_float,
    positive_float,
    positive_int,
    progress_from_args,
    write_json,
    wrote,
)
from loc2d.errors import InputError


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "map", help="line maps: build from a corrected log, from/to occupancy grids (ROS map_server)"
    )
    msub = p.add_subparsers(dest="map_command", metavar="ACTION", required=True)
    b: argparse.ArgumentParser = msub.add_parser(
        "build", help="extract lines of each scan at its corrected pose and merge them into a line map"
    )
    b.add_argument(
        "--log", required=True, help="CARMEN log (.log/.clf, gz ok) whose laser records carry poses"
    )
    b.add_argument("--out", required=True, metavar="MAP.json", help="the map to write")
    b.add_argument("--png", default=None, metavar="PATH", help="figure of the map over the scan points")
    b.add_argument(
        "--fit",
        "--method",
        dest="fit",
        choices=("clsq", "olsq"),
        default="clsq",
        help="line fit of the scans: classic (clsq, default) or orthogonal (olsq) LSQ (--method: old name)",
    )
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
    b.add_argument(
        "--no-carve", dest="carve", action="store_false",
        help="keep the parts of segments that the scans' beams went through (default: cut them out)",
    )  # fmt: skip
    b.add_argument("--strict", action="store_true", help="stop at the first corrupt record")
    add_progress_arg(b)
    add_json_arg(b)
    b.set_defaults(func=run_build)
    _register_grids(msub)


def run_build(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from loc2d.experiments.logs import LOG_EXTRACTION, MapFromLogConfig, build_map
    from loc2d.io.linemaps import save_line_map
    from loc2d.io.scanlog import LogKind, LogSource
    from loc2d.maps.build import MapBuildConfig
    from loc2d.maps.carving import CarveConfig

    if not args.max_angle_deg < 90:
        raise InputError(f"--max-angle-deg must be in [0, 90), got {args.max_angle_deg}")
    cfg = MapBuildConfig(
        max_angle=math.radians(args.max_angle_deg),
        max_distance=args.max_distance,
        max_gap=args.max_gap,
        min_support=args.min_support,
        min_length=args.min_length,
        carve=CarveConfig(enabled=args.carve, min_length_m=args.min_length),
    )
    source = LogSource(
        args.log,
        kind=LogKind.CARMEN,
        on_error="error" if args.strict else "skip",  # type: ignore[arg-type]
        max_range=args.max_range,
    )
    config = MapFromLogConfig(
        source, build=cfg, extraction=replace(LOG_EXTRACTION, method=args.fit), name=Path(args.out).stem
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


def _register_grids(msub: Any) -> None:
    f: argparse.ArgumentParser = msub.add_parser(
        "from-grid", help="wall line segments of a ROS map_server occupancy grid (map.yaml + image)"
    )
    f.add_argument("grid", metavar="MAP.yaml", help="map_server YAML (its image: PGM or PNG)")
    f.add_argument("--out", required=True, metavar="MAP.json", help="the line map to write")
    f.add_argument("--png", default=None, metavar="PATH", help="figure of the lines over the occupied cells")
    f.add_argument(
        "--min-length", type=nonnegative_float, default=None, help="drop shorter segments [m] (0.15)"
    )
    add_json_arg(f)
    f.set_defaults(func=run_from_grid)
    t: argparse.ArgumentParser = msub.add_parser(
        "to-grid", help="render a line map as a ROS map_server occupancy grid (YAML + PGM)"
    )
    t.add_argument("map", metavar="MAP", help="line map (.json, or a map_server .yaml)")
    t.add_argument("--resolution", type=positive_float, required=True, metavar="R", help="cell size [m]")
    t.add_argument("--out", required=True, metavar="map.yaml", help="the YAML to write (the PGM beside it)")
    t.add_argument("--margin", type=nonnegative_float, default=1.0, help="free border [m] (1.0)")
    add_json_arg(t)
    t.set_defaults(func=run_to_grid)
    g: argparse.ArgumentParser = msub.add_parser(
        "grid-from-log", help="ray-cast a corrected log into an occupancy grid (as a SLAM package writes)"
    )
    g.add_argument(
        "--log", required=True, help="CARMEN log (.log/.clf, gz ok) whose laser records carry poses"
    )
    g.add_argument("--resolution", type=positive_float, required=True, metavar="R", help="cell size [m]")
    g.add_argument("--out", required=True, metavar="map.yaml", help="the YAML to write (the PGM beside it)")
    g.add_argument(
        "--occupied-ratio", type=fraction, default=0.25, help="hits/visits at or above: occupied (0.25)"
    )
    g.add_argument("--margin", type=nonnegative_float, default=1.0, help="border [m] around the data (1.0)")
    g.add_argument(
        "--max-range", type=positive_float, default=None, help="readings at/above are no return [m]"
    )
    g.add_argument("--strict", action="store_true", help="stop at the first corrupt record")
    add_progress_arg(g)
    add_json_arg(g)
    g.set_defaults(func=run_grid_from_log)


def _check_yaml_out(path: str) -> None:
    if not path.lower().endswith((".yaml", ".yml")):
        raise InputError(f"--out must name a .yaml file (map_server format), got {path!r}")


def run_from_grid(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from loc2d.features.grid_lines import GridLinesConfig, extract_grid_lines
    from loc2d.io.linemaps import save_line_map
    from loc2d.io.occupancy import read_occupancy_grid

    grid = read_occupancy_grid(args.grid)
    cfg = GridLinesConfig()
    if args.min_length is not None:
        cfg = replace(cfg, min_length=args.min_length)
    res = extract_grid_lines(grid, cfg, name=Path(args.out).stem, meta={"source": str(args.grid)})
    s = res.summary()
    rows = [
        ("grid [cells]", f"{grid.shape[1]} x {grid.shape[0]}"),
        ("resolution [m]", grid.resolution),
        ("boundary cells", s["boundary_cells"]),
        ("chains", s["chains"]),
        ("segments", s["segments"]),
        ("total length [m]", round(s["total_length_m"], 1)),
    ]
    from loc2d._result import Table

    print(format_tables((Table.of("wall lines", ("figure", "value"), rows),)))
    wrote(save_line_map(res.line_map, args.out))
    if args.png:
        from loc2d.plot.logs import plot_map

        points = grid.cell_centers()[grid.occupied()]
        wrote(plot_map(res.line_map, args.png, points=points))
    if args.json:
        write_json(args.json, {"map": str(args.out), "grid": str(args.grid), **s})
    return 0


def run_to_grid(args: argparse.Namespace) -> int:
    from loc2d.io.linemaps import load_line_map
    from loc2d.io.occupancy import write_occupancy_grid
    from loc2d.maps.grid import render_line_map

    _check_yaml_out(args.out)
    line_map = load_line_map(args.map)
    grid = render_line_map(line_map, args.resolution, margin=args.margin)
    yaml_path, image_path = write_occupancy_grid(grid, args.out)
    occupied = int(grid.occupied().sum())
    print(f"{len(line_map)} segments -> {grid.shape[1]} x {grid.shape[0]} cells, {occupied} occupied")
    wrote(image_path)
    wrote(yaml_path)
    if args.json:
        write_json(
            args.json,
            {
                "map": str(args.map),
                "grid": str(yaml_path),
                "image": str(image_path),
                "shape": list(grid.shape),
                "resolution_m": grid.resolution,
                "origin": [float(v) for v in grid.origin],
                "occupied_cells": occupied,
            },
        )
    return 0


def run_grid_from_log(args: argparse.Namespace) -> int:
    from loc2d.experiments.grid_from_log import GridFromLogConfig, run
    from loc2d.io.occupancy import write_occupancy_grid
    from loc2d.io.scanlog import LogKind, LogSource

    _check_yaml_out(args.out)
    source = LogSource(
        args.log,
        kind=LogKind.CARMEN,
        on_error="error" if args.strict else "skip",  # type: ignore[arg-type]
        max_range=args.max_range,
    )
    config = GridFromLogConfig(
        source, resolution=args.resolution, occupied_ratio=args.occupied_ratio, margin=args.margin
    )
    res = run(config, progress=progress_from_args(args))
    print(res.report.summary())
    print(format_tables(res.tables()))
    yaml_path, image_path = write_occupancy_grid(res.grid, args.out)
    wrote(image_path)
    wrote(yaml_path)
    if args.json:
        write_json(args.json, {"grid": str(yaml_path), **res.summary()})
    return 0
