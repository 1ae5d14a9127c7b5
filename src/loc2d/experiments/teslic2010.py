"""Reproduction of Teslić, Škrjanc, Klančar 2010, §2.4 and §3: Tables 1–5 and Fig. 2.

Table 3's three line segments (r_e, ψ_e) are seen by n = 36 beams at 1° resolution. Every trial
draws the LRF noise of eq. (26) (see `simulate_line_points`; σd = 30 mm; σθ = 0 for Table 4,
σθ = 0.0017 rad for Table 5 — the caption's 17×10⁻³ is a typo, see DESIGN.md), fits both methods
and their covariances, and the tables compare

* the reference σ_ru, σ_ψu, cov(r_u, ψ_u) of the fitted parameters about the true line (eq. 27),
* mean/std over trials of the covariance each method predicts from the points alone (cLSQ eq. 17,
  oLSQ eq. 31; oLSQ with σθ ≠ 0 is empty in the paper and here),
* mean/std of the a-priori covariance from the true σd, σθ (cLSQ eqs. 28–30 "paper"; oLSQ 21–23).

The exactly propagated cLSQ covariance (`loc2d.features.linefit`, ``covariance="propagated"``) is
reported beside them. Everything is vectorised over trials (one batched `fit_line` per cell).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any

import numpy as np

from loc2d._progress import Progress, track
from loc2d._result import Table
from loc2d._rng import RngLike, as_generator
from loc2d._typing import BoolArray, FloatArray
from loc2d.errors import InputError
from loc2d.features.cost import TABLE1_OLSQ, TABLE2_CLSQ, cost_clsq, cost_olsq, cost_ratio
from loc2d.features.linefit import LineFit, Method, fit_line
from loc2d.geometry.angles import wrap_angle

__all__ = [
    "LINES",
    "METHODS",
    "PUBLISHED",
    "ROWS",
    "SIGMA_D",
    "SIGMA_THETA",
    "Cell",
    "Teslic2010Config",
    "Teslic2010Result",
    "cost_tables",
    "published_tolerance",
    "run",
    "simulate_line_points",
]

#: Table 3: (r_e [m], ψ_e [rad], first beam [deg]); 36 beams at 1°.
LINES: tuple[tuple[float, float, float], ...] = (
    (2.0, np.pi / 2, 60.0),
    (50.0, 130.0 * np.pi / 180.0, 80.0),
    (10.0, 170.0 * np.pi / 180.0, 97.0),
)
N_POINTS = 36
SIGMA_D = 0.030  # m (Tables 4 and 5)
#: σθ per table [rad]: Table 4 noise-free angle, Table 5 0.0017 rad (DESIGN note on the caption).
SIGMA_THETA: dict[int, float] = {4: 0.0, 5: 0.0017}
METHODS: tuple[Method, ...] = ("clsq", "olsq")

#: Row keys of Tables 4 and 5, their printed label and unit (values in mm, rad, mm·rad).
ROWS: tuple[tuple[str, str, str], ...] = (
    ("sigma_ru", "σ_ru", "mm"),
    ("mean_sigma_r", "mean(σ_r)", "mm"),
    ("std_sigma_r", "std(σ_r)", "mm"),
    ("ap_mean_sigma_r", "a-priori: mean(σ_r)", "mm"),
    ("ap_std_sigma_r", "a-priori: std(σ_r)", "mm"),
    ("sigma_psiu", "σ_ψu", "rad"),
    ("mean_sigma_psi", "mean(σ_ψ)", "rad"),
    ("std_sigma_psi", "std(σ_ψ)", "rad"),
    ("ap_mean_sigma_psi", "a-priori: mean(σ_ψ)", "rad"),
    ("ap_std_sigma_psi", "a-priori: std(σ_ψ)", "rad"),
    ("cov_u", "cov(r_u, ψ_u)", "mm rad"),
    ("mean_cov", "mean(cov(r, ψ))", "mm rad"),
    ("std_cov", "std(cov(r, ψ))", "mm rad"),
    ("ap_mean_cov", "a-priori: mean(cov(r, ψ))", "mm rad"),
    ("ap_std_cov", "a-priori: std(cov(r, ψ))", "mm rad"),
)

# Published cells, columns (line 1 cLSQ, line 1 oLSQ, line 2 cLSQ, line 2 oLSQ, line 3 cLSQ, line 3
# oLSQ), as printed (strings keep the last printed digit); None = empty in the paper.
_T4: dict[str, tuple[str | None, ...]] = {
    "sigma_ru": ("7.8", "7.9", "11.9", "11.9", "7.9", "7.9"),
    "mean_sigma_r": ("7.3", "7.5", "11.0", "11.5", "7.2", "7.9"),
    "std_sigma_r": ("0.9", "0.9", "1.4", "1.4", "1.0", "1.0"),
    "ap_mean_sigma_r": ("7.4", "7.7", "11.2", "11.8", "7.4", "8.0"),
    "ap_std_sigma_r": ("0.2", "0.2", "9e-4", "0.001", "0.006", "0.006"),
    "sigma_psiu": ("0.012", "0.012", "3e-4", "3e-4", "4e-4", "4e-4"),
    "mean_sigma_psi": ("0.012", "0.012", "3e-4", "3e-4", "4e-4", "4e-4"),
    "std_sigma_psi": ("0.001", "0.001", "4e-5", "4e-5", "6e-5", "5e-5"),
    "ap_mean_sigma_psi": ("0.012", "0.012", "3e-4", "3e-4", "4e-4", "4e-4"),
    "ap_std_sigma_psi": ("8e-5", "8e-5", "1e-7", "1e-7", "4e-7", "4e-7"),
    "cov_u": ("-0.076", "-0.077", "-0.003", "-0.003", "-0.003", "-0.003"),
    "mean_cov": ("-0.068", "-0.071", "-0.003", "-0.003", "-0.003", "-0.003"),
    "std_cov": ("0.017", "0.018", "8e-4", "8e-4", "7e-4", "7e-4"),
    "ap_mean_cov": ("-0.070", "-0.073", "-0.003", "-0.003", "-0.003", "-0.003"),
    "ap_std_cov": ("0.003", "0.003", "1e-6", "1e-6", "5e-6", "5e-6"),
}
_T5: dict[str, tuple[str | None, ...]] = {
    "sigma_ru": ("7.7", "7.7", "26.9", "26.9", "15.6", "15.6"),
    "mean_sigma_r": ("7.3", None, "28.7", None, "14.4", None),
    "std_sigma_r": ("0.9", None, "4.0", None, "2.0", None),
    "ap_mean_sigma_r": ("7.5", "7.7", "29.5", "26.9", "14.8", "15.5"),
    "ap_std_sigma_r": ("0.2", "0.2", "0.1", "0.1", "0.01", "0.02"),
    "sigma_psiu": ("0.012", "0.012", "9e-4", "9e-4", "0.001", "0.001"),
    "mean_sigma_psi": ("0.012", None, "8e-4", None, "8e-4", None),
    "std_sigma_psi": ("0.001", None, "1e-4", None, "1e-4", None),
    "ap_mean_sigma_psi": ("0.012", "0.012", "8e-4", "9e-4", "8e-4", "0.001"),
    "ap_std_sigma_psi": ("7e-5", "8e-5", "3e-7", "6e-7", "2e-6", "1e-6"),
    "cov_u": ("-0.074", "-0.075", "-0.023", "-0.023", "-0.015", "-0.015"),
    "mean_cov": ("-0.068", None, "-0.022", None, "-0.011", None),
    "std_cov": ("0.017", None, "0.006", None, "0.003", None),
    "ap_mean_cov": ("-0.070", "-0.074", "-0.022", "-0.023", "-0.011", "-0.015"),
    "ap_std_cov": ("0.003", "0.003", "5e-5", "7e-5", "4e-5", "4e-5"),
}


def _published_table(raw: dict[str, tuple[str | None, ...]]) -> dict[tuple[str, int, str], str | None]:
    out: dict[tuple[str, int, str], str | None] = {}
    for key, cells in raw.items():
        for col, text in enumerate(cells):
            out[(key, col // 2 + 1, METHODS[col % 2])] = text
    return out


#: ``PUBLISHED[table][(row_key, line 1..3, method)]`` → the printed string or None (empty cell).
PUBLISHED: dict[int, dict[tuple[str, int, str], str | None]] = {
    4: _published_table(_T4),
    5: _published_table(_T5),
}


def published_tolerance(text: str) -> float:
    """The goal's tolerance for a printed cell: max(10 % of it, one unit of its last printed digit)."""
    dec = Decimal(text)
    exponent = dec.as_tuple().exponent
    if not isinstance(exponent, int):
        raise InputError(f"not a finite published number: {text!r}")
    return max(0.1 * abs(float(dec)), 10.0**exponent)


@dataclass(frozen=True)
class Cell:
    """One cell of Table 4/5: our value beside the published one (None where the paper is empty)."""

    table: int
    row: str
    line: int
    method: Method
    value: float | None
    published: str | None

    @property
    def tolerance(self) -> float | None:
        return None if self.published is None else published_tolerance(self.published)

    @property
    def within(self) -> bool | None:
        """Whether |value − published| ≤ tolerance (None where there is nothing to compare)."""
        if self.published is None or self.value is None:
            return None
        tol = published_tolerance(self.published)
        return bool(abs(self.value - float(self.published)) <= tol * (1 + 1e-9))


@dataclass(frozen=True)
class Teslic2010Config:
    """The reproduction's settings: N_tr trials per line and noise case (paper: 10,000), the seed,
    and the point count at which Tables 1–2 and eq. (25) are evaluated (Table 3: n = 36)."""

    trials: int = 10_000
    seed: int = 0
    cost_n: int = N_POINTS

    def __post_init__(self) -> None:
        if not isinstance(self.trials, int | np.integer) or self.trials < 2:
            raise InputError(f"trials must be an integer >= 2, got {self.trials!r}")
        if not isinstance(self.cost_n, int | np.integer) or self.cost_n < 2:
            raise InputError(f"cost_n must be an integer >= 2, got {self.cost_n!r}")


@dataclass(frozen=True)
class Teslic2010Result:
    """The reproduction's figures.

    ``cells`` are every Table 4 and 5 cell; ``propagated`` the mean of the exactly propagated cLSQ
    a-priori σ_r [mm], σ_ψ [rad], cov [mm rad] per (table, line); ``fig2`` the curves of Fig. 2;
    ``cost`` Tables 1–2 and eq. (25) (`cost_tables`).
    """

    trials: int
    seed: int | None
    cells: tuple[Cell, ...]
    propagated: dict[tuple[int, int], dict[str, float]]
    fig2: dict[str, FloatArray]
    cost: dict[str, Any] = field(default_factory=dict)
    failures: int = 0

    def cell(self, table: int, row: str, line: int, method: str) -> Cell:
        for c in self.cells:
            if (c.table, c.row, c.line, c.method) == (table, row, line, method):
                return c
        raise KeyError((table, row, line, method))

    @property
    def n_compared(self) -> int:
        return sum(c.within is not None for c in self.cells)

    @property
    def n_within(self) -> int:
        return sum(bool(c.within) for c in self.cells)

    def summary(self) -> dict[str, Any]:
        """The figures as JSON-ready data (``loc2d reproduce teslic2010 --json``)."""
        return {
            "paper": "teslic2010",
            "trials": self.trials,
            "seed": self.seed,
            "cost": self.cost,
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
                    for c in self.cells
                    if c.table == table
                ]
                for table in SIGMA_THETA
            },
            "propagated_clsq": [
                {"table": t, "line": line, **vals} for (t, line), vals in sorted(self.propagated.items())
            ],
            "summary": {"within": self.n_within, "compared": self.n_compared, "failures": self.failures},
            "fig2": {k: self.fig2[k] for k in ("n", "C_r1", "C_r2")},
        }

    def tables(self) -> tuple[Table, ...]:
        """Tables 1–5 beside the published values (Table 4–5 cells as ``ours / paper``)."""
        cost = self.cost
        n = cost["n"]
        out = [
            Table.of(
                "Table 1 - oLSQ operation counts (N_eq; sigma_theta != 0 / = 0)",
                ["term", "eq.", "N_eq", f"n={n}", f"n={n} (st=0)"],
                [
                    (r["term"], r["equation"], r["n_eq"], r["at_n"], r["at_n_zero_theta"])
                    for r in cost["table1"]
                ]
                + [("overall", "", "69n + 36 / 58n + 36", cost["C_ols1"], cost["C_ols2"])],
            ),
            Table.of(
                "Table 2 - cLSQ operation counts",
                ["term", "eq.", "N_eq", f"n={n}"],
                [(r["term"], r["equation"], r["n_eq"], r["at_n"]) for r in cost["table2"]]
                + [("overall", "", "12n + 52", cost["C_ls"])],
                notes=[f"eq. (25) at n = {n}: C_r1 = {cost['C_r1']:.2f}, C_r2 = {cost['C_r2']:.2f}"],
            ),
            Table.of(
                f"Table 3 - line segments ({N_POINTS} beams at 1 deg)",
                ["line", "r_e (m)", "psi_e (deg)", "beams (deg)"],
                [
                    (i, r, float(np.rad2deg(psi)), f"{first:g} ... {first + N_POINTS - 1:g}")
                    for i, (r, psi, first) in enumerate(LINES, start=1)
                ],
            ),
        ]
        headers = ["row", "unit"] + [f"L{i} {m} ours/paper" for i in (1, 2, 3) for m in METHODS]
        for table, sigma_t in SIGMA_THETA.items():
            rows = []
            for key, label, unit in ROWS:
                cells = []
                for line in (1, 2, 3):
                    for method in METHODS:
                        c = self.cell(table, key, line, method)
                        mark = "" if c.within is not False else " *"
                        cells.append(f"{_fmt(c.value)} / {c.published or '-'}{mark}")
                rows.append((label, unit, *cells))
            prop = ", ".join(
                f"L{line}: sigma_r {self.propagated[(table, line)]['mean_sigma_r']:.3g} mm, "
                f"sigma_psi {self.propagated[(table, line)]['mean_sigma_psi']:.2g} rad"
                for line in (1, 2, 3)
            )
            out.append(
                Table.of(
                    f"Table {table} - sigma_d = {SIGMA_D * 1000:g} mm, sigma_theta = {sigma_t:g} rad, "
                    f"N_tr = {self.trials} ('*' = outside 10 % / one last-digit unit)",
                    headers,
                    rows,
                    notes=[f"cLSQ propagated a-priori (calibrated default): {prop}"],
                )
            )
        return tuple(out)


def _fmt(v: float | None) -> str:
    """A Table 4–5 value with the paper's precision (2–3 significant digits)."""
    if v is None:
        return "-"
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 0.1:
        return f"{v:.3g}" if a < 100 else f"{v:.1f}"
    return f"{v:.2g}"


def simulate_line_points(
    r_e: float,
    psi_e: float,
    theta_nominal: FloatArray,
    sigma_d: float,
    sigma_theta: float,
    trials: int,
    rng: RngLike = None,
) -> tuple[FloatArray, FloatArray]:
    """Noisy LRF points on the line (r_e, ψ_e) as the paper simulates them; x, y of shape (trials, n).

    Eq. (26) with the reading of the text after eq. (30): the algorithm uses the *nominal* beam
    angles θ_s (the 1° grid), while the true beam deviates, ``θ = θ_s + N(0, σθ)``; the range is the
    distance to the line along the true beam plus ``N(0, σd)``; the points are
    ``d_s (cos θ_s, sin θ_s)`` (eq. 9). (Drawing the noise the other way round — true beams on the
    grid, reported angles noisy — gives the same σ_ru to first order but a-priori std rows of
    Table 5 that are 2–5× off; this reading reproduces every published cell.)
    """
    gen = as_generator(rng)
    n = theta_nominal.size
    shape = (trials, n)
    theta_true = theta_nominal + gen.normal(0.0, sigma_theta, shape) if sigma_theta > 0 else theta_nominal
    cos_inc = np.cos(theta_true - psi_e)
    if np.any(cos_inc <= 0):
        raise InputError("a beam does not hit the line")
    d_s = np.broadcast_to(r_e / cos_inc, shape)
    if sigma_d > 0:
        d_s = d_s + gen.normal(0.0, sigma_d, shape)
    return np.asarray(d_s * np.cos(theta_nominal)), np.asarray(d_s * np.sin(theta_nominal))


def _stats(values: FloatArray) -> tuple[float, float]:
    return float(np.mean(values)), float(np.std(values))


def _cell_values(
    plain: LineFit, prior: LineFit, ok: BoolArray, r_e: float, psi_e: float, *, own: bool
) -> dict[str, float | None]:
    """One (table, line, method) column of Tables 4–5 from the trials' fits (mm, rad, mm·rad).

    ``own``: the method's covariance from the points alone is reported (cLSQ eq. 17 always; oLSQ
    eq. 31 only for σθ = 0, empty in the paper otherwise).
    """
    mm = 1000.0
    dr = plain.r[ok] - r_e
    dpsi = wrap_angle(plain.psi[ok] - psi_e)
    values: dict[str, float | None] = {
        "sigma_ru": mm * float(np.sqrt(np.mean(dr**2))),  # eq. (27)
        "sigma_psiu": float(np.sqrt(np.mean(dpsi**2))),
        "cov_u": mm * float(np.mean(dr * dpsi)),
    }
    groups: list[tuple[str, LineFit]] = [("ap_", prior)]
    if own:
        groups.append(("", plain))
    else:
        for key in ("mean_sigma_r", "std_sigma_r", "mean_sigma_psi", "std_sigma_psi", "mean_cov", "std_cov"):
            values[key] = None
    for prefix, fit in groups:
        m_r, s_r = _stats(mm * fit.sigma_r[ok])
        m_p, s_p = _stats(fit.sigma_psi[ok])
        m_c, s_c = _stats(mm * fit.cov[ok][:, 0, 1])
        values.update(
            {
                f"{prefix}mean_sigma_r": m_r,
                f"{prefix}std_sigma_r": s_r,
                f"{prefix}mean_sigma_psi": m_p,
                f"{prefix}std_sigma_psi": s_p,
                f"{prefix}mean_cov": m_c,
                f"{prefix}std_cov": s_c,
            }
        )
    return values


def run(
    config: Teslic2010Config | None = None, *, rng: RngLike = None, progress: Progress | None = None
) -> Teslic2010Result:
    """Run the Monte Carlo of §3 for Tables 4 and 5 (and the cost model of §2.4).

    Parameters
    ----------
    config : trials N_tr and seed (default `Teslic2010Config()`: 10,000 trials, seed 0).
    rng : Generator, int or None
        Overrides ``config.seed`` where given; the same noise drives both methods.
    progress : reports the 6 (table, line) cases.
    """
    cfg = Teslic2010Config() if config is None else config
    source: RngLike = cfg.seed if rng is None else rng
    seed = source if isinstance(source, int) else None
    gen = as_generator(source)
    trials = cfg.trials
    cells: list[Cell] = []
    propagated: dict[tuple[int, int], dict[str, float]] = {}
    failures = 0
    mm = 1000.0
    cases = [(t, s, k, line) for t, s in SIGMA_THETA.items() for k, line in enumerate(LINES, start=1)]
    for table, sigma_t, line_no, (r_e, psi_e, first_deg) in track(
        cases, progress, total=len(cases), desc="Tables 4-5 Monte Carlo"
    ):
        theta = np.deg2rad(first_deg + np.arange(N_POINTS, dtype=np.float64))
        x, y = simulate_line_points(r_e, psi_e, theta, SIGMA_D, sigma_t, int(trials), gen)
        for method in METHODS:
            plain = fit_line(x, y, method)
            prior = fit_line(x, y, method, sigma_d=SIGMA_D, sigma_theta=sigma_t, covariance="paper")
            ok = plain.ok & prior.ok
            failures += int(np.sum(~ok))
            values = _cell_values(plain, prior, ok, r_e, psi_e, own=method == "clsq" or sigma_t == 0.0)
            if method == "clsq":
                prop = fit_line(x, y, "clsq", sigma_d=SIGMA_D, sigma_theta=sigma_t)
                propagated[(table, line_no)] = {
                    "mean_sigma_r": mm * float(np.mean(prop.sigma_r[ok])),
                    "mean_sigma_psi": float(np.mean(prop.sigma_psi[ok])),
                    "mean_cov": mm * float(np.mean(prop.cov[ok][:, 0, 1])),
                }
            for key, _, _ in ROWS:
                cells.append(
                    Cell(
                        table=table,
                        row=key,
                        line=line_no,
                        method=method,
                        value=values[key],
                        published=PUBLISHED[table][(key, line_no, method)],
                    )
                )
    n = np.arange(6, 201, dtype=np.float64)
    fig2 = {"n": n, "C_r1": cost_ratio(n), "C_r2": cost_ratio(n, zero_theta=True)}
    return Teslic2010Result(
        trials=int(trials),
        seed=seed,
        cells=tuple(cells),
        propagated=propagated,
        fig2=fig2,
        cost=cost_tables(cfg.cost_n),
        failures=failures,
    )


def cost_tables(n: int = 36) -> dict[str, Any]:
    """Tables 1 and 2 (rows with N_eq labels and values at ``n``) and eq. (25) at ``n``."""
    return {
        "n": n,
        "table1": [
            {
                "term": row.term,
                "equation": row.equation,
                "n_eq": row.label(),
                "at_n": float(row.n_eq(n)),
                "at_n_zero_theta": float(row.n_eq(n, zero_theta=True)),
            }
            for row in TABLE1_OLSQ
        ],
        "table2": [
            {"term": row.term, "equation": row.equation, "n_eq": row.label(), "at_n": float(row.n_eq(n))}
            for row in TABLE2_CLSQ
        ],
        "C_ls": float(cost_clsq(n)),
        "C_ols1": float(cost_olsq(n)),
        "C_ols2": float(cost_olsq(n, zero_theta=True)),
        "C_r1": float(cost_ratio(n)),
        "C_r2": float(cost_ratio(n, zero_theta=True)),
    }
