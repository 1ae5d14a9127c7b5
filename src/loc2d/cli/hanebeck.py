"""``loc2d reproduce hanebeck``: the office run of Hanebeck & Schmidt §5 (Fig. 4), three estimators."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from loc2d.cli._common import (
    add_json_arg,
    add_out_arg,
    add_progress_arg,
    ensure_dir,
    format_tables,
    fraction,
    nonnegative_int,
    positive_float,
    positive_int,
    progress_from_args,
    write_json,
    wrote,
)
from loc2d.errors import InputError

if TYPE_CHECKING:
    from loc2d.experiments.hanebeck import HanebeckConfig, HanebeckResult


def register_reproduce(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "hanebeck",
        help="Hanebeck & Schmidt: fast omni robot, bearings + set-membership tracker vs EKF (Fig. 4)",
    )
    # defaults live in HanebeckConfig / Goniometer (the paper's setting); None here means "not given"
    p.add_argument("--cycles", type=positive_int, help="cycles of the office course (default 10)")
    p.add_argument("--speed", type=positive_float, help="top speed in m/s, at most 10 (default 2)")
    p.add_argument("--seed", type=nonnegative_int, help="random seed (default 0)")
    p.add_argument("--false-rate", type=fraction,
                   help="false bearings as a fraction of the detections, in [0, 1] (default 0; e.g. 0.05)")
    p.add_argument("--p-miss", type=fraction,
                   help="missed-detection probability, in [0, 1) (default 0; e.g. 0.1)")
    p.add_argument("--kidnap-at", type=positive_float, default=None, metavar="SECONDS",
                   help="carry the robot half a cycle along the course at this time (no odometry)")
    p.add_argument("--variants", action="store_true",
                   help="also run tracker variants (no consistency weighting, κ/λ choices) on the same data")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--scheduler", metavar="ADDR", default=None,
                   help="run on this Dask scheduler (tcp://HOST:PORT; the same figures as here)")
    add_json_arg(p)
    add_out_arg(p, "loc2d_hanebeck")
    add_progress_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from loc2d.experiments.hanebeck import run as run_hanebeck

    if args.scheduler is None:
        res = run_hanebeck(config_from_args(args), progress=progress_from_args(args))
    else:
        from loc2d.experiments.campaign import Executor
        from loc2d.experiments.campaign_mc import run_hanebeck as run_on_cluster

        res = run_on_cluster(config_from_args(args), Executor(workers=0, scheduler=args.scheduler))
    print(format_tables(res.tables()))
    data = res.summary()
    if not args.no_figures:
        paths = _figures(res, args.out)
        data["figures"] = [str(p) for p in paths]
        for p in paths:
            wrote(p)
    write_json(args.json, data)
    return 0


def config_from_args(args: argparse.Namespace) -> HanebeckConfig:
    """The run's configuration: the flags given, every other setting from `HanebeckConfig`'s defaults."""
    from loc2d.experiments.hanebeck import HanebeckConfig
    from loc2d.sensors.goniometer import Goniometer

    if args.speed is not None and not args.speed <= 10:
        raise InputError(f"--speed must lie in (0, 10] m/s, got {args.speed:g}")
    if args.p_miss is not None and not args.p_miss < 1:
        raise InputError(f"--p-miss must lie in [0, 1), got {args.p_miss:g}")
    given = {"cycles": args.cycles, "speed": args.speed, "seed": args.seed}
    sensor = {"p_miss": args.p_miss, "false_rate": args.false_rate}
    cfg = HanebeckConfig(
        **{k: v for k, v in given.items() if v is not None},
        goniometer=Goniometer(**{k: v for k, v in sensor.items() if v is not None}),
        kidnap_time=args.kidnap_at, variants=args.variants,
    )
    return cfg


def _figures(res: HanebeckResult, out: str) -> list[Path]:
    """Fig. 4 (course, paths, bounding sets), the errors against time and Fig. 2, each written atomically."""
    import numpy as np

    from loc2d._files import atomic_path
    from loc2d.experiments.hanebeck import CHI2_3_997
    from loc2d.geometry.angles import angle_diff
    from loc2d.plot.hanebeck import plot_course, plot_errors, plot_fusion_comparison

    out_dir = ensure_dir(out)
    run_ = res.run
    sm, ekf, dr = res.set_membership, res.ekf, res.dead_reckoning
    k_all = run_.stamps.size
    # one cycle for the map figure, a few ellipses along it
    last_cycle = run_.stamps >= run_.stamps[-1] - run_.course.period
    picks = np.flatnonzero(last_cycle)[:: max(1, int(np.count_nonzero(last_cycle)) // 8)]
    step = max(1, k_all // 20000)
    err = sm.centers - run_.true_poses
    err[:, 2] = angle_diff(sm.centers[:, 2], run_.true_poses[:, 2])
    eerr = ekf.means - run_.true_poses
    eerr[:, 2] = angle_diff(ekf.means[:, 2], run_.true_poses[:, 2])
    bound = np.sqrt(np.diagonal(sm.shapes, axis1=1, axis2=2))
    ebound = np.sqrt(CHI2_3_997 * np.diagonal(ekf.covs, axis1=1, axis2=2))
    names = ("hanebeck_fig4_course.png", "hanebeck_errors.png", "hanebeck_fig2_fusion.png")
    paths = [out_dir / name for name in names]
    with atomic_path(paths[0]) as tmp:
        plot_course(
            run_.nominal_map, tmp,
            true_xy=run_.true_poses[:, :2], set_membership_xy=sm.centers[:, :2],
            dead_reckoning_xy=dr.centers[:, :2], ekf_xy=ekf.means[:, :2],
            sets=[(sm.centers[k], sm.shapes[k]) for k in picks],
        )
    with atomic_path(paths[1]) as tmp:
        plot_errors(
            tmp, t=run_.stamps[::step], error=err[::step], bound=bound[::step],
            ekf_error=eerr[::step], ekf_bound=ebound[::step],
        )
    with atomic_path(paths[2]) as tmp:
        plot_fusion_comparison(tmp)
    return paths
