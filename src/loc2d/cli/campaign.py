"""``loc2d campaign run|show``: many runs of one experiment over a parameter grid, on Dask.

``run`` expands a campaign file (``docs/campaign.md``), executes the runs not yet done on a local
cluster of worker processes (``--workers N``), an existing Dask cluster (``--scheduler ADDR``) or
serially (``--workers 0`` / ``--serial``), appends each run's row to the results table as it finishes
and prints the table; ``show`` prints the table of a campaign folder.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from loc2d.cli._common import (
    add_json_arg,
    add_progress_arg,
    format_table,
    nonnegative_int,
    progress_from_args,
    write_json,
    wrote,
)
from loc2d.errors import InputError


def _default_workers() -> int:
    return max(1, min(os.cpu_count() or 2, 8))


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "campaign", help="run an experiment over a parameter grid and seeds (locally or on a Dask cluster)"
    )
    csub = p.add_subparsers(dest="campaign_command", metavar="ACTION", required=True)
    r: argparse.ArgumentParser = csub.add_parser("run", help="execute a campaign file's runs not yet done")
    r.add_argument("campaign", metavar="CAMPAIGN.toml", help="the campaign file (docs/campaign.md)")
    r.add_argument(
        "--out", metavar="DIR", default=None,
        help="campaign folder: results table and per-run outputs (default ./loc2d_campaign/<name>)",
    )  # fmt: skip
    where = r.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=nonnegative_int, default=None, metavar="N",
        help=f"local Dask worker processes (default {_default_workers()}: the CPUs); 0 runs serially",
    )  # fmt: skip
    where.add_argument("--serial", action="store_true", help="run serially in this process (no Dask)")
    where.add_argument("--scheduler", metavar="ADDR", default=None, help="an existing Dask scheduler")
    add_progress_arg(r)
    add_json_arg(r)
    r.set_defaults(func=run)
    s: argparse.ArgumentParser = csub.add_parser("show", help="print the results table of a campaign folder")
    s.add_argument("folder", metavar="DIR", help="a campaign folder (loc2d campaign run --out)")
    s.add_argument(
        "--columns",
        metavar="A,B,...",
        default=None,
        help="figure columns to print (default: the kind's headline figures; 'all': every one)",
    )
    add_json_arg(s)
    s.set_defaults(func=show)


def run(args: argparse.Namespace) -> int:
    from loc2d.cli._common import format_tables
    from loc2d.experiments.campaign import Executor, run_campaign
    from loc2d.experiments.campaign_spec import load_campaign

    campaign = load_campaign(args.campaign)
    workers = 0 if args.serial else (_default_workers() if args.workers is None else args.workers)
    executor = Executor(workers=workers, scheduler=args.scheduler, retries=campaign.retries)
    out = Path(args.out) if args.out else Path("loc2d_campaign") / campaign.name
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    runs = campaign.runs()
    print(f"campaign {campaign.name}: {len(runs)} runs of {campaign.kind} on {executor.describe()}")
    res = run_campaign(campaign, out, executor, progress=progress_from_args(args))
    print(format_tables(res.tables()))
    wrote(res.table)
    write_json(args.json, res.summary())
    return 1 if res.n_failed else 0


def show(args: argparse.Namespace) -> int:
    from loc2d.experiments.campaign import row_table
    from loc2d.experiments.campaign_table import BASE_COLUMNS, read_rows

    folder = Path(args.folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a campaign folder")
    manifest: dict[str, Any] = {}
    mpath = folder / "campaign.json"
    if mpath.is_file():
        from loc2d._files import read_json

        manifest = read_json(mpath, "campaign manifest")
    order = [r["id"] for r in manifest.get("runs", [])]
    rows = read_rows(folder, order)
    if not rows:
        raise InputError(f"{folder}: no results yet (no {folder / 'results'} parts)")
    grid = manifest.get("grid") or sorted({k[6:] for r in rows for k in r if k.startswith("param.")})
    if args.columns == "all":
        skip = set(BASE_COLUMNS) | {f"param.{k}" for k in grid}
        headline = list(dict.fromkeys(k for r in rows for k in r if k not in skip))
    elif args.columns:
        headline = [c.strip() for c in args.columns.split(",") if c.strip()]
    else:
        headline = list(manifest.get("headline", []))
    headers, cells = row_table(rows, grid, headline)
    n_ok = sum(r.get("status") == "ok" for r in rows)
    title = f"campaign {manifest.get('name', folder.name)} ({manifest.get('kind', '?')})"
    print(title)
    print(format_table(headers, cells))
    missing = len(set(order) - {r["id"] for r in rows})
    tail = f"; {missing} not run yet" if missing else ""
    print(f"{len(rows)} rows: {n_ok} ok, {len(rows) - n_ok} failed{tail}")
    write_json(args.json, {"folder": str(folder), "manifest": manifest, "rows": rows})
    return 0
