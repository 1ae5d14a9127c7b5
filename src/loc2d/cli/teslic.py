"""``loc2d reproduce teslic2010``: Tables 1–5 and Fig. 2 of Teslić, Škrjanc, Klančar 2010."""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from loc2d.cli._common import add_json_arg, add_out_arg, ensure_dir, format_table, write_json
from loc2d.errors import InputError


def register_reproduce(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "teslic2010",
        help="Teslić 2010: cost model (Tables 1-2, Fig. 2) and line-covariance Monte Carlo (Tables 3-5)",
    )
    p.add_argument("--trials", type=int, default=10_000, help="Monte Carlo trials N_tr (default 10000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    add_json_arg(p)
    add_out_arg(p, "out/teslic2010")
    p.set_defaults(func=run)


def _fmt(v: float | None) -> str:
    if v is None:
        return "-"
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 0.1:
        return f"{v:.3g}" if a < 100 else f"{v:.1f}"
    return f"{v:.2g}"


def run(args: argparse.Namespace) -> int:
    from loc2d.experiments.teslic2010 import (
        LINES,
        METHODS,
        ROWS,
        SIGMA_D,
        SIGMA_THETA,
        cost_tables,
        run_teslic2010,
    )
    from loc2d.plot.teslic import plot_fig2

    if args.trials < 2:
        raise InputError(f"--trials must be >= 2, got {args.trials}")
    out_dir = ensure_dir(args.out)
    cost = cost_tables(36)
    print("Table 1 - oLSQ operation counts (N_eq; sigma_theta != 0 / = 0)")
    print(
        format_table(
            ["term", "eq.", "N_eq", "n=36", "n=36 (st=0)"],
            [(r["term"], r["equation"], r["n_eq"], r["at_n"], r["at_n_zero_theta"]) for r in cost["table1"]]
            + [("overall", "", "69n + 36 / 58n + 36", cost["C_ols1"], cost["C_ols2"])],
        )
    )
    print("\nTable 2 - cLSQ operation counts")
    print(
        format_table(
            ["term", "eq.", "N_eq", "n=36"],
            [(r["term"], r["equation"], r["n_eq"], r["at_n"]) for r in cost["table2"]]
            + [("overall", "", "12n + 52", cost["C_ls"])],
        )
    )
    print(f"eq. (25) at n = 36: C_r1 = {cost['C_r1']:.2f}, C_r2 = {cost['C_r2']:.2f}")
    print("\nTable 3 - line segments (36 beams at 1 deg)")
    print(
        format_table(
            ["line", "r_e (m)", "psi_e (deg)", "beams (deg)"],
            [
                (i, r, float(np.rad2deg(psi)), f"{first:g} ... {first + 35:g}")
                for i, (r, psi, first) in enumerate(LINES, start=1)
            ],
        )
    )
    t0 = time.perf_counter()
    res = run_teslic2010(args.trials, args.seed)
    elapsed = time.perf_counter() - t0
    headers = ["row", "unit"] + [f"L{i} {m} ours/paper" for i in (1, 2, 3) for m in METHODS]
    for table, sigma_t in SIGMA_THETA.items():
        rows = []
        for key, label, unit in ROWS:
            cells = []
            for line in (1, 2, 3):
                for method in METHODS:
                    c = res.cell(table, key, line, method)
                    mark = "" if c.within is not False else " *"
                    cells.append(f"{_fmt(c.value)} / {c.published or '-'}{mark}")
            rows.append((label, unit, *cells))
        print(
            f"\nTable {table} - sigma_d = {SIGMA_D * 1000:g} mm, sigma_theta = {sigma_t:g} rad, "
            f"N_tr = {res.trials} ('*' = outside 10 % / one last-digit unit)"
        )
        print(format_table(headers, rows))
        prop = ", ".join(
            f"L{line}: sigma_r {res.propagated[(table, line)]['mean_sigma_r']:.3g} mm, "
            f"sigma_psi {res.propagated[(table, line)]['mean_sigma_psi']:.2g} rad"
            for line in (1, 2, 3)
        )
        print(f"cLSQ propagated a-priori (calibrated default): {prop}")
    print(
        f"\n{res.n_within}/{res.n_compared} published Table 4-5 cells reproduced within tolerance "
        f"({res.trials} trials, seed {args.seed}, {elapsed:.2f} s, {res.failures} failed fits)"
    )
    fig_path = plot_fig2(
        out_dir / "fig2_relative_complexity.png", res.fig2["n"], res.fig2["C_r1"], res.fig2["C_r2"]
    )
    print(f"wrote {fig_path}")
    write_json(
        args.json,
        {
            "paper": "teslic2010",
            "trials": res.trials,
            "seed": args.seed,
            "elapsed_s": elapsed,
            "cost": cost,
            "tables": {
                str(table): [
                    {
                        "row": c.row,
                        "line": c.line,
                        "method": c.method,
                        "value": c.value,
                        "published": None if c.published is None else float(c.published),
                        "published_text": c.published,
                        "tolerance": c.tolerance,
                        "within": c.within,
                    }
                    for c in res.cells
                    if c.table == table
                ]
                for table in SIGMA_THETA
            },
            "propagated_clsq": [
                {"table": t, "line": line, **vals} for (t, line), vals in sorted(res.propagated.items())
            ],
            "summary": {"within": res.n_within, "compared": res.n_compared, "failures": res.failures},
            "fig2": {"n": res.fig2["n"], "C_r1": res.fig2["C_r1"], "C_r2": res.fig2["C_r2"], "png": fig_path},
        },
    )
    return 0
