"""Compiled per-scan arithmetic of the line-EKF integrity monitor.

Private module; the typed front end is `loc2d.estimation.line_integrity` (`integrity_step`), which
holds the derivation of every figure. One kernel does the window sums, the beam test, the position
information of the matched lines, the protection radius and the dead-reckoning drift, so that the
monitor adds little to the filter's own cost per scan (measured in `loc2d.bench.integrity`).
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit
from loc2d._typing import FloatArray, IntArray

#: Layout of the packed parameters of `integrity_kernel`.
(
    P_GATE_SIGMA,  # k of the per-beam gate
    P_VAR_D,  # σd² of the scanner's range noise [m²]
    P_VAR_THETA,  # σθ² of its beam-angle noise [rad²]
    P_K_PROTECT,  # k of the protection radius (χ²₂ quantile of the integrity risk)
    P_VAR_MAP,  # σ_map² added to the position covariance [m²]
    P_DRIFT_PER_M,  # dead-reckoning drift bound along an unobserved direction [m/m]
    P_INFO_MIN,  # smallest eigenvalue of the window's position information for "observed" [1/m²]
) = range(7)
N_PARAMS = 7

#: Layout of the kernel's output vector.
(
    O_NIS_SUM,
    O_DOF_SUM,
    O_EXPLAINED,
    O_COUNTED,
    O_NO_RETURN,
    O_INFO_MIN,
    O_INFO_MAX,
    O_DIR_X,
    O_DIR_Y,
    O_SIGMA_XY,
    O_SIGMA_HEADING,
    O_INFLATION,
    O_SIGMA_PROTECT,
    O_DRIFT,
    O_UNOBSERVED_M,
) = range(15)
N_OUT = 15


@jit
def _inv3(a: FloatArray) -> FloatArray:  # pragma: no cover - compiled
    """Inverse of a symmetric 3×3 matrix by cofactors (zeros when singular)."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    out = np.zeros((3, 3))
    if det == 0.0 or not math.isfinite(det):
        return out
    out[0, 0] = c00 / det
    out[1, 0] = c01 / det
    out[2, 0] = c02 / det
    out[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) / det
    out[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) / det
    out[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) / det
    out[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) / det
    out[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) / det
    out[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) / det
    return out


@jit
def eig2(a: float, b: float, c: float) -> tuple[float, float, float, float]:  # pragma: no cover
    """Eigenvalues (smallest, largest) of ``[[a, b], [b, c]]`` and the unit eigenvector of the smallest."""
    half = 0.5 * (a - c)
    root = math.sqrt(half * half + b * b)
    mid = 0.5 * (a + c)
    lo = mid - root
    hi = mid + root
    # eigenvector of lo: (b, lo - a) or (lo - c, b), whichever is better conditioned
    vx, vy = b, lo - a
    wx, wy = lo - c, b
    if wx * wx + wy * wy > vx * vx + vy * vy:
        vx, vy = wx, wy
    n = math.hypot(vx, vy)
    if n == 0.0:
        vx, vy, n = (1.0, 0.0, 1.0) if a <= c else (0.0, 1.0, 1.0)
    return lo, hi, vx / n, vy / n


@jit
def integrity_kernel(
    prior_cov: FloatArray,
    post_cov: FloatArray,
    step_m: float,
    nis: float,
    n_matched: int,
    measured: FloatArray,
    cast: FloatArray,
    nis_ring: FloatArray,
    dof_ring: IntArray,
    info_ring: FloatArray,
    slot: int,
    unobserved_m: float,
    params: FloatArray,
    out: FloatArray,
) -> None:  # pragma: no cover - compiled
    """One scan of the monitor; writes the scan into ring slot ``slot`` and the figures into ``out``.

    Rings (length W): ``nis_ring``, ``dof_ring`` and ``info_ring`` (W, 3) = the position information
    (xx, xy, yy) of each scan's matched lines, ``P_post⁻¹ − P_prior⁻¹`` (the EKF update adds
    ``Σ Hᵢᵀ Rᵢ⁻¹ Hᵢ`` to the information) marginalised over heading (Schur complement). ``step_m``
    is the distance moved since the last scan, ``unobserved_m`` the distance moved so far with an
    unobserved direction. ``measured``, ``cast`` (n,) are the scan's and the map's ranges (inf: no
    return). One function: numba cannot share the intermediate 3×3 matrices with helpers cheaply.
    """
    # --- windowed NIS
    nis_ring[slot] = nis
    dof_ring[slot] = 2 * n_matched
    out[O_NIS_SUM] = nis_ring.sum()
    out[O_DOF_SUM] = float(dof_ring.sum())
    # --- position information of the matched lines (marginal over heading)
    jxx = jxy = jyy = 0.0
    if n_matched > 0:
        a = _inv3(post_cov)
        b = _inv3(prior_cov)
        j = 0.5 * ((a - b) + (a - b).T)
        if j[2, 2] > 0.0:
            jxx = j[0, 0] - j[0, 2] * j[0, 2] / j[2, 2]
            jxy = j[0, 1] - j[0, 2] * j[1, 2] / j[2, 2]
            jyy = j[1, 1] - j[1, 2] * j[1, 2] / j[2, 2]
        else:
            jxx, jxy, jyy = j[0, 0], j[0, 1], j[1, 1]
    info_ring[slot, 0] = jxx
    info_ring[slot, 1] = jxy
    info_ring[slot, 2] = jyy
    s = info_ring.sum(axis=0)
    lo, hi, dx, dy = eig2(s[0], s[1], s[2])
    out[O_INFO_MIN] = lo
    out[O_INFO_MAX] = hi
    out[O_DIR_X] = dx
    out[O_DIR_Y] = dy
    if lo < params[P_INFO_MIN]:
        unobserved_m += step_m
    else:
        unobserved_m = 0.0
    out[O_UNOBSERVED_M] = unobserved_m
    # --- the posterior's spread, the NIS inflation and the protection radius
    _, pmax, _, _ = eig2(post_cov[0, 0], post_cov[0, 1], post_cov[1, 1])
    pmax = max(pmax, 0.0)
    out[O_SIGMA_XY] = math.sqrt(pmax)
    out[O_SIGMA_HEADING] = math.sqrt(max(post_cov[2, 2], 0.0))
    infl = out[O_NIS_SUM] / out[O_DOF_SUM] if out[O_DOF_SUM] > 0 else 1.0
    infl = max(infl, 1.0)
    out[O_INFLATION] = infl
    out[O_SIGMA_PROTECT] = math.sqrt(infl * pmax + params[P_VAR_MAP])
    out[O_DRIFT] = params[P_DRIFT_PER_M] * unobserved_m
    # --- beams the map explains (cast from the posterior)
    k2 = params[P_GATE_SIGMA] ** 2
    base = params[P_VAR_D] + params[P_VAR_MAP] + pmax
    var_turn = max(post_cov[2, 2], 0.0) + params[P_VAR_THETA]
    explained = 0
    counted = 0
    no_return = 0
    for i in range(measured.shape[0]):
        m = measured[i]
        if not math.isfinite(m):
            no_return += 1
            continue
        counted += 1
        c = cast[i]
        if math.isfinite(c):
            d = m - c
            if d * d <= k2 * (base + c * c * var_turn):
                explained += 1
    out[O_EXPLAINED] = float(explained)
    out[O_COUNTED] = float(counted)
    out[O_NO_RETURN] = float(no_return)
