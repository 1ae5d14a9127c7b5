"""``loc2d reproduce teslic2010``: Tables 1–5 and Fig. 2 of Teslić, Škrjanc, Klančar 2010."""

from __future__ import annotations

import argparse
from typing import Any

from loc2d.cli._common import (
    add_json_arg,
    add_out_arg,
    add_progress_arg,
    ensure_dir,
    format_tables,
    nonnegative_int,
    positive_int,
    progress_from_args,
    write_json,
    wrote,
)
from loc2d.errors import InputError


def register_reproduce(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "teslic2010",
        help="Teslić 2010: cost model (Tables 1-2, Fig. 2) and line-covariance Monte Carlo (Tables 3-5)",
    )
    p.add_argument("--trials", type=int, default=10_000, help="Monte Carlo trials N_tr (default 10000)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    p.add_argument("--scheduler", metavar="ADDR", default=None,
                   help="run the Monte Carlo in chunks on this Dask scheduler (tcp://HOST:PORT)")
    p.add_argument("--chunks", type=positive_int, default=None, metavar="N",
                   help="split the trials into N chunks with derived seeds (default 8 with --scheduler; "
                   "without it the chunks run here: the same figures as on a cluster)")
    add_json_arg(p)
    add_out_arg(p, "loc2d_teslic2010")
    add_progress_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from loc2d._files import atomic_path
    from loc2d._kernels.compile_watch import Stopwatch
    from loc2d.experiments.teslic2010 import Teslic2010Config
    from loc2d.experiments.teslic2010 import run as run_teslic
    from loc2d.plot.teslic import plot_fig2

    if args.trials < 2:
        raise InputError(f"--trials must be >= 2, got {args.trials}")
    out_dir = ensure_dir(args.out)
    config = Teslic2010Config(trials=args.trials, seed=args.seed)
    with Stopwatch() as sw:  # run time without a first run's kernel compilation
        if args.scheduler is None and args.chunks is None:
            res = run_teslic(config, progress=progress_from_args(args))
        else:  # chunks with derived seeds (loc2d.experiments.campaign_mc), here or on the cluster
            from loc2d.experiments.campaign import Executor
            from loc2d.experiments.campaign_mc import run_teslic_chunked

            executor = Executor(workers=0, scheduler=args.scheduler)
            chunks = args.chunks or min(8, args.trials)
            res = run_teslic_chunked(config, chunks, executor, progress=progress_from_args(args))
    elapsed = sw.seconds
    print(format_tables(res.tables()))
    print(
        f"\n{res.n_within}/{res.n_compared} published Table 4-5 cells reproduced within tolerance "
        f"({res.trials} trials, seed {args.seed}, {elapsed:.2f} s, {res.failures} failed fits)"
    )
    fig_path = out_dir / "fig2_relative_complexity.png"
    with atomic_path(fig_path) as tmp:
        plot_fig2(tmp, res.fig2["n"], res.fig2["C_r1"], res.fig2["C_r2"])
    wrote(fig_path)
    summary = res.summary()
    summary["elapsed_s"] = elapsed
    summary["fig2"]["png"] = fig_path
    write_json(args.json, summary)
    return 0
