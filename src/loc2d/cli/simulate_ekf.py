"""``loc2d simulate ekf``: dead reckoning vs the line-map EKF on one simulated run."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from loc2d.cli._common import (
    add_json_arg,
    add_out_arg,
    add_progress_arg,
    format_tables,
    nonnegative_int,
    positive_float,
    positive_int,
    progress_from_args,
    write_json,
    wrote,
)


def register_simulate(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "ekf",
        help="line-map EKF vs dead reckoning on a simulated LMS200 run",
        description="Simulate a differential-drive robot with an LMS200 in a line map, run dead "
        "reckoning and the line EKF (Teslić 2010) on the same readings, print the errors and write "
        "figures and TUM trajectories.",
    )
    p.add_argument("--map", default="office", metavar="NAME|FILE", help="built-in map name or JSON map file")
    p.add_argument(
        "--method", choices=("clsq", "olsq", "both"), default="clsq", help="line fit (default clsq)"
    )
    p.add_argument(
        "--seconds", type=positive_float, default=120.0, help="length of the run [s] (default 120)"
    )
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--process-every",
        type=positive_int,
        default=1,
        metavar="N",
        help="correct with every N-th scan of the 75 Hz mirror (default 1 = every scan)",
    )
    p.add_argument(
        "--line-cov-scale",
        type=positive_float,
        default=1.0,
        metavar="F",
        help="factor on the line covariances (default 1: the fits' own covariances)",
    )
    p.add_argument(
        "--clutter",
        type=nonnegative_int,
        default=0,
        metavar="K",
        help="K boxes not in the map along the course",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    add_json_arg(p)
    add_out_arg(p, "loc2d_simulate_ekf")
    add_progress_arg(p)
    p.set_defaults(func=run)


def write_run_files(result: Any, out: Path, *, figures: bool = True) -> dict[str, Path]:
    """The TUM trajectories (truth, dead reckoning, EKF) and the figures of one simulated run; prints
    "wrote PATH" for each and returns them by name."""
    from loc2d.io.tum import write_tum

    tag = str(result.config.method)
    paths: dict[str, Path] = {
        "tum_truth": write_tum(out / "truth.tum", result.stamps, result.truth, header="ground truth"),
        "tum_dead_reckoning": write_tum(
            out / "dead_reckoning.tum", result.stamps, result.dead_reckoning.means, header="dead reckoning"
        ),
        "tum_ekf": write_tum(
            out / f"ekf_{tag}.tum", result.stamps, result.ekf.means, header=f"line EKF ({tag})"
        ),
    }
    if figures:
        from loc2d.plot.ekf import plot_errors, plot_nees, plot_paths

        paths["fig_paths"] = plot_paths(result, out / f"ekf_{tag}_paths.png")
        paths["fig_errors"] = plot_errors(result, out / f"ekf_{tag}_errors.png")
        paths["fig_nees"] = plot_nees(result, out / f"ekf_{tag}_nees.png")
    for path in paths.values():
        wrote(path)
    return paths


def run(args: argparse.Namespace) -> int:
    from loc2d.cli._common import ensure_dir
    from loc2d.experiments import ekf_sim

    methods = ("clsq", "olsq") if args.method == "both" else (args.method,)
    out = ensure_dir(args.out)
    summaries: dict[str, Any] = {}
    for method in methods:
        cfg = ekf_sim.EkfSimConfig(
            map=args.map,
            seconds=float(args.seconds),
            seed=int(args.seed),
            process_every=int(args.process_every),
            clutter_boxes=int(args.clutter),
            filter=ekf_sim.default_filter(method, float(args.line_cov_scale)),
        )
        result = ekf_sim.run(cfg, progress=progress_from_args(args))
        print(format_tables(result.tables()))
        paths = write_run_files(result, out, figures=not args.no_figures)
        summary = result.summary()
        summary["files"] = {k: str(v) for k, v in paths.items()}
        summaries[method] = summary
        print()
    write_json(args.json, summaries)
    return 0
