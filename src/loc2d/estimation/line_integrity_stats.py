"""The statistics of the line-EKF integrity monitor (`loc2d.estimation.line_integrity`): the bounds
its tests compare against, each the quantile of a stated noise model.

- `protection_k`: the Rayleigh quantile of a 2-D Gaussian error, the protection radius' k.
- `nis_window_bound`: the window's NIS under a map error common to the window's scans
  (Satterthwaite's scaled χ²).
- `line_information`: the pose information of matched lines (the numpy reference of the kernel's).
- `explained_min`: the passing count of the explained-beam test under a binomial or, with beams
  correlated within a scan, a beta-binomial null.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy import stats

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.estimation.line_ekf import LineEkfModel
from loc2d.estimation.line_matching import map_lines_in_sensor

__all__ = ["explained_min", "line_information", "nis_window_bound", "protection_k"]


def protection_k(risk: float) -> float:
    """``k`` with ``P(χ²₂ > k²) = exp(−k²/2) = risk``: the Rayleigh quantile of a 2-D Gaussian error."""
    if not (isinstance(risk, int | float) and 0.0 < risk < 1.0):
        raise InputError(f"integrity.integrity_risk must be in (0, 1), got {risk!r}")
    return math.sqrt(-2.0 * math.log(risk))


@lru_cache(maxsize=4096)
def nis_window_bound(dof: int, alpha: float, map_share: float = 0.0, scans: int = 1) -> float:
    """The ``1 − alpha`` quantile of the window's NIS over ``dof`` (D) degrees of freedom from ``scans``
    (W) scans when a share f = ``map_share`` of each innovation's variance is the map line's own error,
    the same in every scan that sees the line. Each line's W normalized innovations then have
    correlation f, their summed squares the covariance Σ = (1 − f) I + f 11ᵀ per dof: mean tr Σ = W,
    variance 2 tr Σ² = 2 W (1 + f² (W − 1)). Satterthwaite's scaled χ² with those moments,
    ``c · χ²_{D/c}`` with ``c = 1 + f² (W − 1)``, is the bound (f = 0 or W = 1: χ²_D). It takes every
    line as seen in every scan of the window, the largest correlation."""
    if dof <= 0:
        return math.inf
    c = 1.0 + map_share * map_share * max(scans - 1, 0)
    return _scaled_chi2(dof, alpha, c)


@lru_cache(maxsize=4096)
def _scaled_chi2(dof: int, alpha: float, c: float) -> float:
    return c * float(stats.chi2.ppf(1.0 - alpha, dof / c))


@lru_cache(maxsize=4096)
def explained_min(n: int, p: float, alpha: float, rho: float = 0.0) -> int:
    """The smallest explained count of ``n`` beams that passes the beam test at level ``alpha``: the
    ``alpha`` quantile k of the null ``Bin(n, p)`` (``rho`` = 0) or of the beta-binomial with mean
    ``p`` and intra-scan correlation ``rho`` (``π ~ Beta(p (1/ρ − 1), (1 − p)(1/ρ − 1))``, then
    ``Bin(n, π)``; variance ``n p (1 − p) (1 + (n − 1) ρ)``), so that ``P(count < k) ≤ alpha``."""
    if n == 0:
        return 0
    if rho <= 0.0:
        return int(stats.binom.ppf(alpha, n, p))
    c = 1.0 / rho - 1.0
    return int(stats.betabinom.ppf(alpha, n, p * c, (1.0 - p) * c))


def line_information(
    model: LineEkfModel, pose_robot_in_world: ArrayLike, segments: ArrayLike, cov_lines: ArrayLike
) -> FloatArray:
    """``Σ Hᵢᵀ Cᵢ⁻¹ Hᵢ`` (3, 3): the pose information of lines matched to map ``segments`` (K,) with
    (r, ψ) covariances ``cov_lines`` (K, 2, 2), H of Teslić eq. (6) at the pose (3,)
    (`map_lines_in_sensor`). The numpy reference of the information the kernel reads off the
    EKF update."""
    seg = np.asarray(segments, dtype=np.intp).reshape(-1)
    cov = np.asarray(cov_lines, dtype=np.float64).reshape(seg.shape[0], 2, 2)
    if seg.size and (seg.min() < 0 or seg.max() >= len(model)):
        raise InputError(f"line_information: segment index out of range 0..{len(model) - 1}")
    _, _, h = map_lines_in_sensor(model, pose_robot_in_world)
    hs = h[seg]  # (K, 2, 3)
    return np.asarray(np.einsum("kji,kjl,klm->im", hs, np.linalg.inv(cov), hs))
