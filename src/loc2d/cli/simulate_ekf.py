"""``loc2d simulate ekf``: dead reckoning vs the line-map EKF on one simulated run."""

from __future__ import annotations

import argparse
from typing import Any

from loc2d.cli._common import add_json_arg, add_out_arg, write_json
from loc2d.experiments.ekf_sim import (
    EkfSimConfig,
    Method,
    format_result,
    run_ekf_simulation,
    write_outputs,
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
    p.add_argument("--seconds", type=float, default=120.0, help="length of the run [s] (default 120)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--process-every",
        type=int,
        default=1,
        metavar="N",
        help="correct with every N-th scan of the 75 Hz mirror (default 1 = every scan)",
    )
    p.add_argument(
        "--line-cov-scale",
        type=float,
        default=1.0,
        metavar="F",
        help="factor on the line covariances (default 1: the fits' own covariances)",
    )
    p.add_argument(
        "--clutter", type=int, default=0, metavar="K", help="K boxes not in the map along the course"
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    add_json_arg(p)
    add_out_arg(p, "out/simulate_ekf")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    methods: tuple[Method, ...] = ("clsq", "olsq") if args.method == "both" else (args.method,)
    summaries: dict[str, Any] = {}
    for method in methods:
        cfg = EkfSimConfig(
            map=args.map,
            method=method,
            seconds=float(args.seconds),
            seed=int(args.seed),
            process_every=int(args.process_every),
            clutter_boxes=int(args.clutter),
            line_cov_scale=float(args.line_cov_scale),
        )
        result = run_ekf_simulation(cfg)
        print(format_result(result))
        paths = write_outputs(result, args.out, figures=not args.no_figures)
        for name, path in paths.items():
            print(f"wrote {path}  ({name})")
        summary = result.summary()
        summary["files"] = {k: str(v) for k, v in paths.items()}
        summaries[method] = summary
        print()
    write_json(args.json, summaries)
    return 0
