"""``loc2d evaluate``: errors of an estimated trajectory against a reference trajectory or relations."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from loc2d.cli._common import (
    add_json_arg,
    add_progress_arg,
    finite_float,
    format_table,
    format_tables,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    progress_from_args,
    write_json,
)
from loc2d.errors import InputError

REFERENCE_FORMATS = ("auto", "tum", "relations", "carmen")


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "evaluate",
        help="errors of a trajectory against a reference (TUM, CARMEN log poses) or Kümmerle relations",
    )
    p.add_argument("--estimate", metavar="TRAJ", help="estimated trajectory (TUM)")
    p.add_argument(
        "--reference",
        metavar="TRAJ|RELATIONS",
        help="reference: TUM trajectory, .relations file, or a CARMEN log (its laser poses)",
    )
    p.add_argument("--reference-format", choices=REFERENCE_FORMATS, default="auto")
    p.add_argument(
        "--time-offset",
        type=finite_float,
        default=0.0,
        metavar="S",
        help="added to the reference stamps before matching (default 0)",
    )
    p.add_argument(
        "--max-dt", type=nonnegative_float, default=0.02, metavar="S", help="stamp match tolerance (0.02 s)"
    )
    p.add_argument("--interpolate", action="store_true", help="interpolate the estimate at reference stamps")
    p.add_argument(
        "--scans",
        metavar="LOG|BAG",
        default=None,
        help="with a CARMEN reference: the log the estimate was run on; each reference pose is tied to "
        "its scan with the same ranges, not the nearest stamp (a bag whose stamps come in bursts)",
    )
    add_progress_arg(p)
    add_json_arg(p)
    p.set_defaults(func=run)
    kinds = p.add_subparsers(dest="evaluate_kind", metavar="{global}")
    _register_global(kinds)


def _register_global(kinds: Any) -> None:
    g: argparse.ArgumentParser = kinds.add_parser(
        "global", help="global localization and kidnap recovery of each method on one log"
    )
    src = g.add_mutually_exclusive_group(required=True)
    src.add_argument("--log", metavar="FILE", help="CARMEN log with laser + odometry")
    src.add_argument("--bag", metavar="FILE", help="ROS 1 bag or ROS 2 bag folder")
    g.add_argument("--map", metavar="MAP", required=True, help="line map (loc2d map build) or map.yaml")
    g.add_argument("--reference", required=True, metavar="TUM|CARMEN",
                   help="reference poses: TUM, or a CARMEN log of corrected laser poses")  # fmt: skip
    g.add_argument("--time-offset", type=finite_float, default=0.0, metavar="S",
                   help="added to the reference stamps (Intel bag: 976052857.337)")  # fmt: skip
    g.add_argument("--max-dt", type=nonnegative_float, default=0.02, metavar="S", help="stamp match (0.02 s)")
    g.add_argument("--method", choices=("lines", "mcl", "both"), default="lines", help="methods (lines)")
    g.add_argument("--starts", type=nonnegative_int, default=200, help="global starts (200)")
    g.add_argument("--kidnaps", type=nonnegative_int, default=0, help="kidnap splices (0)")
    g.add_argument("--window", type=positive_float, default=60.0, metavar="S", help="log time per start (60)")
    g.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the windows (0)")
    g.add_argument("--beam-angles", choices=("message", "carmen"), default="message", help="bag beam angles")
    g.add_argument("--max-scans", type=positive_int, default=None, help="only the first N scans of the log")
    add_progress_arg(g)
    add_json_arg(g)
    g.set_defaults(func=run_global)


def run_global(args: argparse.Namespace) -> int:
    from loc2d.experiments.global_eval import EvalWindows
    from loc2d.experiments.global_runs import GlobalRunConfig
    from loc2d.experiments.global_runs import run as run_eval
    from loc2d.io.scanlog import LogKind, LogSource

    source = LogSource(
        args.log or args.bag, kind=LogKind.CARMEN if args.log else LogKind.BAG,
        beam_angles=args.beam_angles, max_scans=args.max_scans,
    )  # fmt: skip
    methods = ("lines", "mcl") if args.method == "both" else (args.method,)
    cfg = GlobalRunConfig(
        source, args.map, args.reference, methods,
        EvalWindows(starts=args.starts, kidnaps=args.kidnaps, window_s=args.window),
        time_offset=args.time_offset, max_dt=args.max_dt,
    )  # fmt: skip
    res = run_eval(cfg, rng=args.seed, progress=progress_from_args(args))
    print(format_tables(res.tables()))
    write_json(args.json, res.summary())
    return 0


def reference_format(path: str) -> str:
    name = Path(path).name.lower()
    if name.endswith(".relations"):
        return "relations"
    if name.endswith((".log", ".clf", ".log.gz", ".clf.gz", ".log.bz2", ".clf.bz2")):
        return "carmen"
    return "tum"


def _paired(args: argparse.Namespace, log: Any, t_ref: Any, p_ref: Any) -> tuple[Any, Any, int]:
    """The reference re-stamped onto the ``--scans`` log's scans with the same ranges."""
    from loc2d.experiments.scan_pairing import ScanKeys, paired_reference
    from loc2d.io.scanlog import LogSource

    with LogSource(args.scans).open(progress_from_args(args)) as stream:
        keys = ScanKeys.of(stream)
    paired = paired_reference(keys, t_ref, p_ref, [s.ranges for s in log.scans])
    return paired.stamps, paired.poses, paired.n_unpaired


def run(args: argparse.Namespace) -> int:
    import numpy as np

    if args.estimate is None or args.reference is None:
        raise InputError("loc2d evaluate needs --estimate TRAJ and --reference REF (or: evaluate global)")
    from loc2d.estimation.metrics import pose_errors, relation_error
    from loc2d.io.carmen import read_carmen
    from loc2d.io.relations import read_relations
    from loc2d.io.tum import read_tum

    t_est, p_est = read_tum(args.estimate)
    if t_est.size == 0:
        raise InputError(f"{args.estimate}: the estimate has no poses")
    fmt = reference_format(args.reference) if args.reference_format == "auto" else args.reference_format
    out: dict[str, Any] = {"estimate": args.estimate, "reference": args.reference, "format": fmt}
    if fmt == "relations":
        rel = read_relations(args.reference)
        if args.time_offset:
            from loc2d.estimation.metrics import Relations

            rel = Relations(rel.t1 + args.time_offset, rel.t2 + args.time_offset, rel.delta)
        err = relation_error(t_est, p_est, rel, max_dt=args.max_dt)
        s = err.summary()
        rows = [
            ("relations used", s["n_used"]),
            ("relations missing", s["n_missing"]),
            ("translational error mean [m]", s.get("trans_m_mean", float("nan"))),
            ("translational error std [m]", s.get("trans_m_std", float("nan"))),
            ("rotational error mean [deg]", s.get("rot_deg_mean", float("nan"))),
            ("rotational error std [deg]", s.get("rot_deg_std", float("nan"))),
        ]
        out["relations"] = s
        used = int(s["n_used"])
    else:
        max_dt = args.max_dt
        if fmt == "carmen":
            log = read_carmen(args.reference, odometry=False)
            t_ref, p_ref = log.scan_stamps + args.time_offset, log.scan_poses
            if args.scans is not None:
                t_ref, p_ref, out["reference_unpaired"] = _paired(args, log, t_ref, p_ref)
                max_dt = 1e-6
        else:
            if args.scans is not None:
                raise InputError("--scans needs a CARMEN log as --reference (its scans' ranges)")
            t_ref, p_ref = read_tum(args.reference)
            t_ref = np.asarray(t_ref) + args.time_offset
        perr = pose_errors(t_est, p_est, t_ref, p_ref, max_dt=max_dt, interpolate=args.interpolate)
        s = perr.summary()
        rows = [(k, v) for k, v in s.items()]
        out["pose_errors"] = s
        used = perr.n_used
    print(format_table(["figure", "value"], rows))
    write_json(args.json, out)
    if used == 0:
        raise InputError(
            "no reference stamp matched the estimate's stamps (check --time-offset and --max-dt)"
        )
    return 0
