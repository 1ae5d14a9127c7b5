"""``loc2d reproduce hanebeck``: the office run of Hanebeck & Schmidt §5 (Fig. 4), three estimators."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from loc2d.cli._common import add_json_arg, add_out_arg, ensure_dir, format_table, write_json
from loc2d.errors import InputError

if TYPE_CHECKING:
    from loc2d.experiments.hanebeck import HanebeckResult


def register_reproduce(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "hanebeck",
        help="Hanebeck & Schmidt: fast omni robot, bearings + set-membership tracker vs EKF (Fig. 4)",
    )
    p.add_argument("--cycles", type=int, default=10, help="cycles of the office course (default 10)")
    p.add_argument("--speed", type=float, default=2.0, help="top speed in m/s (default 2.0)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--false-rate", type=float, default=0.0,
                   help="false bearings as a fraction of the detections (e.g. 0.05)")
    p.add_argument("--p-miss", type=float, default=0.0, help="missed-detection probability (e.g. 0.1)")
    p.add_argument("--kidnap-at", type=float, default=None, metavar="SECONDS",
                   help="carry the robot half a cycle along the course at this time (no odometry)")
    p.add_argument("--variants", action="store_true",
                   help="also run tracker variants (no consistency weighting, κ/λ choices) on the same data")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    add_json_arg(p)
    add_out_arg(p, "out/hanebeck")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from loc2d.experiments.hanebeck import TABLE_HEADERS, HanebeckConfig, format_percent, run_hanebeck

    if args.cycles < 1:
        raise InputError(f"--cycles must be >= 1, got {args.cycles}")
    if not (math.isfinite(args.speed) and 0 < args.speed <= 10):
        raise InputError(f"--speed must lie in (0, 10] m/s, got {args.speed}")
    if not (0 <= args.false_rate <= 1):
        raise InputError(f"--false-rate must lie in [0, 1], got {args.false_rate}")
    if not (0 <= args.p_miss < 1):
        raise InputError(f"--p-miss must lie in [0, 1), got {args.p_miss}")
    if args.kidnap_at is not None and not args.kidnap_at > 0:
        raise InputError(f"--kidnap-at must be positive, got {args.kidnap_at}")
    cfg = HanebeckConfig(
        cycles=args.cycles, speed=args.speed, seed=args.seed, false_rate=args.false_rate,
        p_miss=args.p_miss, kidnap_time=args.kidnap_at, variants=args.variants,
    )
    res = run_hanebeck(cfg)
    run_ = res.run
    print(
        f"Hanebeck & Schmidt office run: {cfg.cycles} cycles of {run_.course.length:.1f} m at up to "
        f"{cfg.speed:g} m/s, {cfg.rate_hz:g} scans/s, δα = {cfg.bound_alpha_deg:g}°, landmark bounds "
        f"±{cfg.bound_landmark * 100:g} cm; {run_.stamps.size} bearings "
        f"({int(np.count_nonzero(run_.landmark_ids < 0))} false), seed {cfg.seed}"
    )
    if not res.init_ok:
        print(f"initialisation failed ({res.init_reason}); tracking from the coarse prior")
    print(format_table(TABLE_HEADERS, res.table_rows()))
    c = res.counts
    print(
        f"tracker: {c['fused']} fused, {c['no_reduction']} without reduction, {c['inconsistent']} "
        f"inconsistent, {c['ambiguous']} ambiguous, {c.get('unconfirmed', 0)} unconfirmed, "
        f"{c['skipped']} skipped, {c['reinitialized']} "
        f"re-initialisations; {c['wrong_associations']} wrong associations"
    )
    if cfg.kidnap_time is not None:
        rec = res.recovery_time_s
        print(
            f"kidnapping at {cfg.kidnap_time:g} s: "
            + (f"recovered after {rec:.2f} s" if rec is not None else "not recovered")
            + f" (re-initialisation nodes {res.reinit_nodes})"
        )
    if res.variants:
        print("\ntracker variants on the same run:")
        headers = ["variant", "pos RMS [cm]", "pos max [cm]", "head max [deg]", "inside [%]", "xy area [cm2]",
                   "wrong assoc."]
        rows = [
            [name, m["pos_rms_m"] * 100, m["pos_max_m"] * 100, m["head_max_deg"], format_percent(m["inside"]),
             m["area_m2"] * 1e4, int(m["wrong_associations"])]
            for name, m in res.variants.items()
        ]
        print(format_table(headers, rows))
    t = res.timings_s
    print("time [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in t.items()))
    data = res.to_json()
    if not args.no_figures:
        data["figures"] = [str(p) for p in _figures(res, args.out)]
        for p in data["figures"]:
            print(f"wrote {p}")
    write_json(args.json, data)
    return 0


def _figures(res: HanebeckResult, out: str) -> list[Path]:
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
    paths = [
        plot_course(
            run_.nominal_map, out_dir / "hanebeck_fig4_course.png",
            true_xy=run_.true_poses[:, :2], set_membership_xy=sm.centers[:, :2],
            dead_reckoning_xy=dr.centers[:, :2], ekf_xy=ekf.means[:, :2],
            sets=[(sm.centers[k], sm.shapes[k]) for k in picks],
        )
    ]
    step = max(1, k_all // 20000)
    err = sm.centers - run_.true_poses
    err[:, 2] = angle_diff(sm.centers[:, 2], run_.true_poses[:, 2])
    eerr = ekf.means - run_.true_poses
    eerr[:, 2] = angle_diff(ekf.means[:, 2], run_.true_poses[:, 2])
    bound = np.sqrt(np.diagonal(sm.shapes, axis1=1, axis2=2))
    ebound = np.sqrt(CHI2_3_997 * np.diagonal(ekf.covs, axis1=1, axis2=2))
    paths.append(
        plot_errors(
            out_dir / "hanebeck_errors.png", t=run_.stamps[::step], error=err[::step], bound=bound[::step],
            ekf_error=eerr[::step], ekf_bound=ebound[::step],
        )
    )
    paths.append(plot_fusion_comparison(out_dir / "hanebeck_fig2_fusion.png"))
    return paths
