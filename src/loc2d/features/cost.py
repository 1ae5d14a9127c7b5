"""The operation-count model of Teslić, Škrjanc, Klančar 2010, §2.4 (Tables 1 and 2, eq. 25, Fig. 2).

Costs are equivalent elementary operations N_eq (additions, multiplications, divisions, square
roots count 1; a sine or cosine counts 4; an arctan counts 8), as functions of the number of
segment points n. Each table row is ``(term, equation, slope, intercept)`` meaning
``N_eq = slope·n + intercept``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError

__all__ = [
    "TABLE1_OLSQ",
    "TABLE2_CLSQ",
    "CostRow",
    "cost_clsq",
    "cost_olsq",
    "cost_ratio",
    "fig2_curves",
    "table_cost",
]


@dataclass(frozen=True)
class CostRow:
    """One row of Table 1 or 2: ``N_eq(n) = slope·n + intercept``.

    For Table 1, ``slope_zero_theta`` is the slope in the noise case σθ = 0 (the value after the
    '/' in the paper) where it differs.
    """

    term: str
    equation: str
    slope: int
    intercept: int
    slope_zero_theta: int | None = None

    def n_eq(self, n: ArrayLike, *, zero_theta: bool = False) -> FloatArray:
        """Equivalent operations for ``n`` points (shape of ``n``)."""
        slope = self.slope_zero_theta if (zero_theta and self.slope_zero_theta is not None) else self.slope
        return np.asarray(slope * np.asarray(n, dtype=np.float64) + self.intercept)

    def label(self) -> str:
        """The N_eq cell as printed in the paper, e.g. ``'11n / 8n'`` or ``'12n - 3'``."""

        def lin(slope: int) -> str:
            s = f"{slope}n" if slope else ""
            if self.intercept:
                sign = "+" if self.intercept > 0 else "-"
                s = f"{s} {sign} {abs(self.intercept)}" if s else str(self.intercept)
            return s or "0"

        if self.slope_zero_theta is not None:
            return f"{lin(self.slope)} / {lin(self.slope_zero_theta)}"
        return lin(self.slope)


#: Teslić Table 1: oLSQ (eqs. 13, 14, 21–23), nonzero / zero angular variance.
TABLE1_OLSQ: tuple[CostRow, ...] = (
    CostRow("B_j matrices n times", "(22)", 11, 0, 8),
    CostRow("A_j matrices n times", "(23)", 18, 19),
    CostRow("(A_j B_j) C_mj n times", "(21)", 16, 0, 8),
    CostRow("(A_j B_j C_mj)(A_j B_j)' n times", "(21)", 9, 0),
    CostRow("n-1 matrix additions", "(21)", 3, -3),
    CostRow("x̄, ȳ, S_x², S_y², S_xy", "(14)", 12, -3),
    CostRow("r*, ψ*", "(13)", 0, 23),
)

#: Teslić Table 2: cLSQ (eqs. 11, 12, 16, 17, 19, 20).
TABLE2_CLSQ: tuple[CostRow, ...] = (
    CostRow("var(y(j))", "(17)", 5, 1),
    CostRow("matrix product UᵀU", "(16)", 3, -2),
    CostRow("var(y(j))·(UᵀU)⁻¹", "(16)", 0, 10),
    CostRow("K_rk, K_rc, K_ψk", "(19)", 0, 10),
    CostRow("var(ψ), var(r), cov(r, ψ)", "(20)", 0, 16),
    CostRow("(UᵀU)⁻¹ Uᵀ y", "(11)", 4, 4),
    CostRow("r, ψ", "(12)", 0, 13),
)


def _n(n: ArrayLike) -> FloatArray:
    a = np.asarray(n, dtype=np.float64)
    if not np.all(np.isfinite(a)) or np.any(a < 1):
        raise InputError("the number of points n must be finite and >= 1")
    return a


def table_cost(rows: tuple[CostRow, ...], n: ArrayLike, *, zero_theta: bool = False) -> FloatArray:
    """Sum of a table's rows for ``n`` points (shape of ``n``)."""
    a = _n(n)
    return np.asarray(sum(row.n_eq(a, zero_theta=zero_theta) for row in rows))


def cost_clsq(n: ArrayLike) -> FloatArray:
    """``C_ls(n) = 12n + 52`` (Table 2)."""
    return table_cost(TABLE2_CLSQ, n)


def cost_olsq(n: ArrayLike, *, zero_theta: bool = False) -> FloatArray:
    """``C_ols1(n) = 69n + 36`` (σθ ≠ 0) or ``C_ols2(n) = 58n + 36`` (σθ = 0) (Table 1)."""
    return table_cost(TABLE1_OLSQ, n, zero_theta=zero_theta)


def cost_ratio(n: ArrayLike, *, zero_theta: bool = False) -> FloatArray:
    """Eq. (25): ``C_r1(n) = C_ols1/C_ls`` or (``zero_theta``) ``C_r2(n) = C_ols2/C_ls``."""
    return np.asarray(cost_olsq(n, zero_theta=zero_theta) / cost_clsq(n))


def fig2_curves(n_min: int = 6, n_max: int = 200) -> dict[str, FloatArray]:
    """Data of Fig. 2: ``{"n": (m,), "C_r1": (m,), "C_r2": (m,)}`` for n = n_min … n_max."""
    if n_min < 1 or n_max < n_min:
        raise InputError(f"need 1 <= n_min <= n_max, got {n_min}, {n_max}")
    n = np.arange(n_min, n_max + 1, dtype=np.float64)
    return {"n": n, "C_r1": cost_ratio(n), "C_r2": cost_ratio(n, zero_theta=True)}
