"""``loc2d bench``: speed and memory figures of every layer."""

from __future__ import annotations

import argparse
import dataclasses
import os
from typing import Any

from loc2d.cli._common import add_json_arg, format_table, write_json
from loc2d.errors import InputError


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("bench", help="benchmarks (speed goals)")
    p.add_argument("--only", nargs="*", default=None, help="run only these groups")
    p.add_argument("--quick", action="store_true", help="fewer repeats (noisier)")
    p.add_argument(
        "--datasets",
        metavar="DIR",
        default=None,
        help="real datasets folder for the log rows (default: $LOC2D_DATASETS, else ../shared/datasets "
        "or shared/datasets from the current folder)",
    )
    add_json_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from loc2d.bench import BenchRow, bench_modules, find_datasets

    datasets = find_datasets(args.datasets)
    if datasets is not None and args.datasets is not None and not datasets.is_dir():
        raise InputError(f"--datasets: {args.datasets} is not a folder")
    if datasets is None:
        print("[bench] datasets: none found (the log rows are skipped; pass --datasets DIR)")
    else:
        os.environ["LOC2D_DATASETS"] = str(datasets)
        print(f"[bench] datasets: {datasets}")
    mods = bench_modules()
    if args.only:
        unknown = set(args.only) - {n for n, _ in mods}
        if unknown:
            raise InputError(f"--only: unknown bench group(s) {sorted(unknown)}")
        mods = [(n, m) for n, m in mods if n in args.only]
    rows: list[BenchRow] = []
    for name, mod in mods:
        print(f"[bench] {name} ...", flush=True)
        rows.extend(mod.run(bool(args.quick)))
    table = [
        (
            r.group,
            r.name,
            r.value,
            r.unit,
            r.goal,
            "" if r.met is None else ("yes" if r.met else "NO"),
            r.note,
        )
        for r in rows
    ]
    print(format_table(["group", "figure", "value", "unit", "goal", "met", "note"], table))
    write_json(
        args.json,
        {
            "cpu_count": os.cpu_count(),
            "datasets": None if datasets is None else str(datasets),
            "rows": [dataclasses.asdict(r) for r in rows],
        },
    )
    return 0
