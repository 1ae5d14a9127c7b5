"""``loc2d localize``: localization over a CARMEN log or ROS bag against a line map.

``--method`` picks the estimator (`METHODS`; ``lines``: the line EKF, run through the streaming
`loc2d.estimation.localizer.Localizer`; ``mcl``: Monte-Carlo localization with AMCL's design and
defaults, `loc2d.experiments.mcl_log`, seeded 0, a global start without ``--initial-pose``),
``--fit`` its line fit. Writes ``trajectory.tum`` and ``odometry.tum`` (sorted by stamp, the format
evo reads), ``status.csv`` (one row per scan) and a figure into ``--out``.
"""

from __future__ import annotations

import argparse
import contextlib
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
METHODS = ("lines", "mcl")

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
        "--method",
        choices=METHODS,
        default="lines",
        help="estimator: lines = the line-map EKF, mcl = Monte-Carlo localization, AMCL's design (lines)",
    )
    p.add_argument("--fit", choices=("clsq", "olsq"), default="clsq", help="line fit, --method lines (clsq)")
    p.add_argument(
        "--initial-pose",
        metavar="X,Y,DEG",
        default=None,
        help="prior: the robot's pose in the map at the first scan (default: none, the pose is found "
        "by a global search on the map; see --start-mode)",
    )
    p.add_argument(
        "--initial-sigma",
        metavar="X,Y,DEG",
        default=None,
        help="standard deviations of --initial-pose [m, m, deg] (default 0.1,0.1,3)",
    )
    p.add_argument(
        "--start-mode",
        choices=("global", "odometry"),
        default="global",
        help="without --initial-pose: search the map (global, default) or take the log's odometry "
        "frame as the map's (odometry)",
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
    p.add_argument(
        "--rosbag2", metavar="OUT_DIR", default=None, help="also write the run as a ROS 2 bag (Foxglove/RViz)"
    )
    p.add_argument("--rosbag2-storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage")
    add_progress_arg(p)
    add_json_arg(p)
    add_out_arg(p, "loc2d_localize")
    p.set_defaults(func=run)


def _initial_pose(text: str | None) -> tuple[float, float, float] | None:
    if text is None:
        return None
    x, y, deg = parse_numbers(text, 3, "--initial-pose", "X,Y,DEG")
    return (x, y, math.radians(deg))


def _initial_sigma(
    text: str | None, pose: tuple[float, float, float] | None
) -> tuple[float, float, float] | None:
    if text is None:
        return None
    if pose is None:
        raise InputError("--initial-sigma needs --initial-pose")
    sx, sy, deg = parse_numbers(text, 3, "--initial-sigma", "X,Y,DEG")
    if not (sx > 0 and sy > 0 and deg > 0):
        raise InputError(f"--initial-sigma: standard deviations must be positive, got {text!r}")
    return (sx, sy, math.radians(deg))


def write_status(path: Path, result: Any, order: Any) -> Path:
    """``status.csv``: one row per scan in ``order`` (the TUM files' order).

    ``status``: the integrity vocabulary; ``protection_m``: the monitor's protection radius (a bound on
    the position error at its stated integrity risk, ``inf`` unless ``tracking``); ``explained``: the
    share of the scan's returned beams that the map explains at the pose (empty where not computed);
    x, y, heading and the sigmas are empty before a global start has any hypothesis.
    """
    import numpy as np

    from loc2d._files import atomic_write

    run_ = result.run
    sp = run_.sigma_position
    sh = np.degrees(np.sqrt(np.maximum(run_.covs[:, 2, 2], 0.0)))
    status = run_.statuses
    has_pose = np.asarray(run_.has_pose, dtype=bool)
    protection = np.asarray(run_.protection, dtype=np.float64)
    explained_all = np.asarray(run_.explained, dtype=np.float64)
    with atomic_write(path) as fh:
        fh.write(",".join(STATUS_COLUMNS) + "\n")
        for k in order:
            x, y, th = run_.poses[k]
            ex = float(explained_all[k])
            explained = f"{ex:.4f}" if math.isfinite(ex) else ""
            pose = f"{x:.9f},{y:.9f},{th:.9f},{sp[k]:.6f},{sh[k]:.6f}" if has_pose[k] else ",,,,"
            fh.write(
                f"{run_.stamps[k]:.9f},{status[k]},{pose},{float(protection[k]):.6f},"
                f"{int(run_.n_matched[k])},{explained}\n"
            )
    return path


def time_shares(stamps: Any, status: Any) -> dict[str, float]:
    """The share of log time in each status: each scan holds its status until the next scan (the
    last scan for the median interval); stamps (N,) sorted, status (N,) words."""
    import numpy as np

    t = np.asarray(stamps, dtype=np.float64)
    st = np.asarray(status).astype(str)
    words = ("initializing", "tracking", "degraded", "lost", "ambiguous")
    if t.size == 0:
        return dict.fromkeys(words, 0.0)
    dt = np.diff(t)
    last = float(np.median(dt)) if dt.size else 1.0
    w = np.append(dt, last)
    total = float(w.sum()) or 1.0
    return {k: float(w[st == k].sum() / total) for k in words}


def _log_config(args: argparse.Namespace, source: Any, x0: tuple[float, float, float] | None) -> Any:
    """The batch run's configuration for ``--method`` (one branch per method)."""
    return _method_config(args, source, x0, _initial_sigma(args.initial_sigma, x0))


def _method_config(
    args: argparse.Namespace, source: Any, x0: tuple[float, float, float] | None, sigma0: Any
) -> Any:
    """The batch run's configuration for ``--method`` (one branch per method)."""
    from dataclasses import replace

    from loc2d.experiments.logs import LOG_EXTRACTION, LocalizeConfig, LogLocalizeConfig

    if args.method == "lines":
        cfg = LocalizeConfig(
            extraction=replace(LOG_EXTRACTION, method=args.fit, sigma_d=args.sigma_d), start=args.start_mode
        )
        return LogLocalizeConfig(source, args.map, cfg, x0, method="lines", initial_sigma=sigma0)
    if args.method == "mcl":
        from loc2d.experiments.mcl_log import MclLogConfig

        return MclLogConfig(source, args.map, initial_pose=x0)
    raise InputError(f"--method: unknown method {args.method!r}")  # pragma: no cover - argparse choices


def _label(args: argparse.Namespace) -> str:
    """The figure's name for the method."""
    return f"line EKF ({args.fit})" if args.method == "lines" else "MCL (AMCL's design)"


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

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
    config = _log_config(args, source, x0)
    mount = config.localize.mounting_pose if args.method == "lines" else (0.0, 0.0, 0.0)
    bag = _rosbag2(args, mount)
    if args.method == "mcl":
        from loc2d.experiments.mcl_log import run as run_log  # type: ignore[assignment]
    with bag or contextlib.nullcontext():  # the bag's /scan is written as the run reads the scans
        if bag:
            config = replace(config, source=bag.observe(source))
        res = run_log(config, progress=progress_from_args(args), rng=0)
        if bag:
            prot = np.asarray(res.run.protection, dtype=np.float64)
            bag.write_run(res.run, res.line_map, status=res.run.statuses, protection=prot,
                          explained=np.asarray(res.run.explained, dtype=np.float64))  # fmt: skip
    print(res.report.summary())
    print(format_tables(res.tables()))
    run_ = res.run
    out_dir = ensure_dir(args.out)
    order = np.argsort(run_.stamps, kind="stable")
    stamps = run_.stamps[order]
    posed = order[np.asarray(run_.has_pose, dtype=bool)[order]]
    header = f"loc2d localize: {_label(args)}"
    wrote(write_tum(out_dir / "trajectory.tum", run_.stamps[posed], run_.poses[posed], header=header))
    wrote(
        write_tum(out_dir / "odometry.tum", stamps, run_.odometry[order], header="raw odometry at the scans")
    )
    wrote(write_status(out_dir / "status.csv", res, order))
    try:
        from loc2d.plot.logs import plot_status, plot_trajectories

        png = plot_trajectories(
            out_dir / "trajectory.png",
            run_.poses[posed],
            odometry=run_.odometry,
            line_map=res.line_map,
            title=f"{Path(path).name}: {_label(args)}",
        )
        wrote(png)
        radius = np.asarray(run_.protection, dtype=np.float64)[posed]
        wrote(plot_status(out_dir / "status.png", run_.stamps[posed], run_.poses[posed],
                          run_.statuses[posed], radius, line_map=res.line_map,
                          title=f"{Path(path).name}: integrity status"))  # fmt: skip
    except ImportError:  # pragma: no cover
        pass
    shares = time_shares(stamps, run_.statuses[order])
    print("time per status: " + ", ".join(f"{k} {v:.1%}" for k, v in shares.items() if v))
    if bag:
        wrote(bag.summary.line())
    if args.json:
        data = res.summary()
        traj = str(out_dir / "trajectory.tum")
        data.update({"map": args.map, "method": args.method, "fit": args.fit, "trajectory": traj,
                     "status_time_share": shares})  # fmt: skip
        if bag:
            data["rosbag2"] = bag.summary.summary()
        write_json(args.json, data)
    return 0


def _rosbag2(args: argparse.Namespace, mounting_pose: tuple[float, float, float]) -> Any:
    """The `LocalizationBag` that ``--rosbag2`` asks for, or None."""
    if not args.rosbag2:
        return None
    from loc2d.io.rosbag2_out import LocalizationBag, Rosbag2Config

    config = Rosbag2Config(storage=args.rosbag2_storage, mounting_pose=mounting_pose)
    return LocalizationBag(args.rosbag2, config)
