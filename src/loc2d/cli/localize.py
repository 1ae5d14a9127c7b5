"""``loc2d localize``: localization over a CARMEN log or ROS bag against a line map.

``--method`` picks the estimator (`METHODS`; ``lines``: the line EKF, run through the streaming
`loc2d.estimation.localizer.Localizer`), ``--fit`` its line fit. Writes ``trajectory.tum`` and
``odometry.tum`` (sorted by stamp, the format evo reads), ``status.csv``
(one row per scan) and a figure into ``--out``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from loc2d.cli._common import (
    add_json_arg,
    add_out_arg,
    add_progress_arg,
    ensure_dir,
    format_tables,
    nonnegative_float,
    parse_numbers,
    positive_float,
    positive_int,
    progress_from_args,
    write_json,
    wrote,
)
from loc2d.errors import InputError

#: The localization methods (``--method``); `loc2d.experiments.logs.localizer_for` builds each.
METHODS = ("lines",)

#: The header of ``status.csv``.
STATUS_COLUMNS = (
    "stamp",
    "status",
    "x",
    "y",
    "heading",
    "sigma_xy_m",
    "sigma_heading_deg",
    "protection_m",
    "matched",
    "explained",
)


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "localize", help="localization over a CARMEN log or ROS bag against a line map (line EKF)"
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--log", metavar="FILE", help="CARMEN log (.log/.clf, gz ok) with laser + odometry")
    src.add_argument("--bag", metavar="FILE", help="ROS 1 bag or ROS 2 bag folder (needs loc2d[logs])")
    p.add_argument("--map", metavar="MAP.json", required=True, help="line map (loc2d map build)")
    p.add_argument(
        "--method", choices=METHODS, default="lines", help="estimator: lines = the line-map EKF (lines)"
    )
    p.add_argument("--fit", choices=("clsq", "olsq"), default="clsq", help="line fit, --method lines (clsq)")
    p.add_argument(
        "--initial-pose",
        metavar="X,Y,DEG",
        default=None,
        help="robot pose in the map at the first scan (default: the odometry pose, when the log's "
        "odometry frame is the map's)",
    )
    p.add_argument(
        "--start", type=nonnegative_float, default=0.0, metavar="SECONDS", help="skip the first seconds"
    )
    p.add_argument("--scan-topic", default=None, help="LaserScan topic (default: the only one)")
    p.add_argument("--odom-topic", default=None, help="Odometry topic (default: the only one)")
    p.add_argument("--order", choices=("auto", "seq", "stamp", "bag"), default="auto", help="bag order")
    p.add_argument(
        "--beam-angles",
        choices=("message", "carmen"),
        default="message",
        help="bag beam angles: the message's, or CARMEN's rule for bags converted from CARMEN",
    )
    p.add_argument("--sigma-d", type=positive_float, default=0.02, help="range noise σd [m] (0.02)")
    p.add_argument("--max-scans", type=positive_int, default=None, help="only the first N scans")
    p.add_argument("--strict", action="store_true", help="stop at the first corrupt record")
    add_progress_arg(p)
    add_json_arg(p)
    add_out_arg(p, "loc2d_localize")
    p.set_defaults(func=run)


def _initial_pose(text: str | None) -> tuple[float, float, float] | None:
    if text is None:
        return None
    x, y, deg = parse_numbers(text, 3, "--initial-pose", "X,Y,DEG")
    return (x, y, math.radians(deg))


def write_status(path: Path, result: Any, order: Any) -> Path:
    """``status.csv``: one row per scan in ``order`` (the TUM files' order).

    ``protection_m`` is for now a 3-sigma position radius (3 × the largest position standard deviation),
    not yet a protection level with a stated integrity risk; ``explained`` is the share of the scan's
    extracted lines that matched the map (empty where the scan had no line).
    """
    import numpy as np

    from loc2d._files import atomic_write

    run_ = result.run
    sp = run_.sigma_position
    sh = np.degrees(np.sqrt(np.maximum(run_.covs[:, 2, 2], 0.0)))
    status = run_.statuses
    with atomic_write(path) as fh:
        fh.write(",".join(STATUS_COLUMNS) + "\n")
        for k in order:
            x, y, th = run_.poses[k]
            n_lines, n_match = int(run_.n_lines[k]), int(run_.n_matched[k])
            explained = f"{n_match / n_lines:.4f}" if n_lines else ""
            fh.write(
                f"{run_.stamps[k]:.9f},{status[k]},{x:.9f},{y:.9f},{th:.9f},"
                f"{sp[k]:.6f},{sh[k]:.6f},{3.0 * sp[k]:.6f},{n_match},{explained}\n"
            )
    return path


def _log_config(args: argparse.Namespace, source: Any, x0: tuple[float, float, float] | None) -> Any:
    """The batch run's configuration for ``--method`` (one branch per method)."""
    from dataclasses import replace

    from loc2d.experiments.logs import LOG_EXTRACTION, LocalizeConfig, LogLocalizeConfig

    if args.method == "lines":
        cfg = LocalizeConfig(extraction=replace(LOG_EXTRACTION, method=args.fit, sigma_d=args.sigma_d))
        return LogLocalizeConfig(source, args.map, cfg, x0, method="lines")
    raise InputError(f"--method: unknown method {args.method!r}")  # pragma: no cover - argparse choices


def _label(args: argparse.Namespace) -> str:
    """The figure's name for the method."""
    return f"line EKF ({args.fit})" if args.method == "lines" else str(args.method)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from loc2d.experiments.logs import run as run_log
    from loc2d.io.scanlog import LogKind, LogSource
    from loc2d.io.tum import write_tum

    x0 = _initial_pose(args.initial_pose)
    path = args.log or args.bag
    source = LogSource(
        path,
        kind=LogKind.CARMEN if args.log else LogKind.BAG,
        on_error="error" if args.strict else "skip",  # type: ignore[arg-type]
        scan_topic=args.scan_topic,
        odom_topic=args.odom_topic,
        order=args.order,
        beam_angles=args.beam_angles,
        max_scans=args.max_scans,
        start=args.start,
    )
    res = run_log(_log_config(args, source, x0), progress=progress_from_args(args))
    print(res.report.summary())
    print(format_tables(res.tables()))
    run_ = res.run
    out_dir = ensure_dir(args.out)
    order = np.argsort(run_.stamps, kind="stable")
    stamps = run_.stamps[order]
    wrote(write_tum(out_dir / "trajectory.tum", stamps, run_.poses[order], header="loc2d localize: line EKF"))
    wrote(
        write_tum(out_dir / "odometry.tum", stamps, run_.odometry[order], header="raw odometry at the scans")
    )
    wrote(write_status(out_dir / "status.csv", res, order))
    try:
        from loc2d.plot.logs import plot_trajectories

        png = plot_trajectories(
            out_dir / "trajectory.png",
            run_.poses,
            odometry=run_.odometry,
            line_map=res.line_map,
            title=f"{Path(path).name}: {_label(args)}",
        )
        wrote(png)
    except ImportError:  # pragma: no cover
        pass
    if args.json:
        data = res.summary()
        traj = str(out_dir / "trajectory.tum")
        data.update({"map": args.map, "method": args.method, "fit": args.fit, "trajectory": traj})
        write_json(args.json, data)
    return 0
