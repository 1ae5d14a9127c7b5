"""``loc2d demo``: the main job on the built-in default, in seconds.

1. A line-map EKF localization run in the built-in office (Teslić 2010 §2.1): a differential-drive
   robot with an LMS200 drives a loop for 60 s; dead reckoning and the EKF (cLSQ lines) run on the
   same simulated data; a metrics table and figures (paths with 3σ ellipses, errors with ±3σ bands,
   NEES with its χ² band) and TUM trajectories are written.
2. One LMS200 scan of the office → its lines with both fits and their covariances (§2.2–2.3).
"""

from __future__ import annotations

import argparse
from typing import Any

from loc2d.cli._common import add_json_arg, add_out_arg, ensure_dir, format_table, write_json
from loc2d.errors import InputError
from loc2d.experiments.ekf_sim import run_demo as run_ekf_demo
from loc2d.experiments.scan_lines import BAND_SCALE, DEMO_POSE, run_scan_lines


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "demo",
        help="localize a simulated robot in the built-in office (line-map EKF) and show one scan's lines",
    )
    p.add_argument("--seed", type=int, default=1, help="random seed of the run (default 1)")
    p.add_argument("--seconds", type=float, default=60.0, help="simulated driving time (default 60)")
    add_json_arg(p)
    add_out_arg(p, "loc2d_demo")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.seed < 0:
        raise InputError(f"--seed must be >= 0, got {args.seed}")
    if not args.seconds > 0:
        raise InputError(f"--seconds must be > 0, got {args.seconds}")
    out = ensure_dir(args.out)

    print("== 1. line-map EKF localization in the built-in office (simulated LMS200 + wheel odometry)")
    ekf_result, paths, text = run_ekf_demo(out, seed=args.seed, seconds=args.seconds)
    print(text)
    print("files:")
    for p in paths.values():
        print(f"  {p}")

    print(f"\n== 2. one LMS200 scan from pose {DEMO_POSE}: extracted lines with covariances")
    result = run_scan_lines(args.seed, out)
    print(f"{result['n_returns']} of {result['scanner']['n_beams']} beams returned")
    headers = ["#", "r [m]", "psi [deg]", "sigma_r [mm]", "sigma_psi [deg]", "points"]
    for method, res in result["methods"].items():
        print(f"\n{method} ({len(res['lines'])} lines, covariance: {res['covariance']})")
        rows = [
            (k, ln["r_m"], ln["psi_deg"], ln["sigma_r_mm"], ln["sigma_psi_deg"], ln["points"])
            for k, ln in enumerate(res["lines"])
        ]
        print(format_table(headers, rows))
    print(f"\nfigures (3σ bands drawn ×{BAND_SCALE:g}):")
    for f in result["figures"]:
        print(f"  {f}")
    summary = ekf_result.summary()
    summary["files"] = {k: str(v) for k, v in paths.items()}
    write_json(args.json, {"ekf": summary, "scan_lines": result})
    return 0
