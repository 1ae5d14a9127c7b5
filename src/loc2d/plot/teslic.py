"""Figures of the Teslić 2010 reproduction (matplotlib imported inside, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from loc2d._typing import ArrayLike
from loc2d.errors import InputError
from loc2d.plot._mpl import pyplot


def plot_fig2(
    path: str | Path,
    n: ArrayLike,
    c_r1: ArrayLike,
    c_r2: ArrayLike,
    *,
    mark_n: int | None = 36,
) -> Path:
    """Teslić Fig. 2: relative complexities ``C_r1(n)``, ``C_r2(n)`` (eq. 25) versus n, as PNG.

    Parameters
    ----------
    path : output PNG path (its folder must exist).
    n, c_r1, c_r2 : array_like, shape (m,)
    mark_n : a point count to mark on both curves (None: no mark).
    """
    plt = pyplot()

    n_ = np.asarray(n, dtype=np.float64)
    r1 = np.asarray(c_r1, dtype=np.float64)
    r2 = np.asarray(c_r2, dtype=np.float64)
    if n_.ndim != 1 or r1.shape != n_.shape or r2.shape != n_.shape:
        raise InputError("plot_fig2: n, c_r1 and c_r2 must be 1-D of equal length")
    out = Path(path)
    fig, ax = plt.subplots(figsize=(6.0, 4.0), dpi=120)
    try:
        ax.plot(n_, r1, label=r"$C_{r1}(n) = (69n+36)/(12n+52)$, $\sigma_\theta \neq 0$")
        ax.plot(n_, r2, "--", label=r"$C_{r2}(n) = (58n+36)/(12n+52)$, $\sigma_\theta = 0$")
        if mark_n is not None and n_.size and n_[0] <= mark_n <= n_[-1]:
            for curve in (r1, r2):
                v = float(np.interp(mark_n, n_, curve))
                ax.plot([mark_n], [v], "ko", ms=4)
                ax.annotate(f"{v:.2f}", (mark_n, v), textcoords="offset points", xytext=(5, -12))
        ax.set_xlabel("number of line-segment points n")
        ax.set_ylabel("relative computational complexity")
        ax.set_title("Teslić et al. 2010, Fig. 2 (oLSQ / cLSQ operation counts)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
        fig.tight_layout()
        try:
            fig.savefig(out)
        except OSError as exc:
            raise InputError(f"{out}: cannot write figure: {exc.strerror}") from None
    finally:
        plt.close(fig)
    return out
