"""Compiled beam–segment counts of the free-space carving (`loc2d.maps.carving`)."""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit
from loc2d._typing import FloatArray


@jit
def carve_counts(
    seg: FloatArray, n_bins: np.ndarray, origin: FloatArray, heading: FloatArray, z: FloatArray,
    params: FloatArray,
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Hits and crossings per segment bin.

    seg (M, 4) segments ``x0, y0, x1, y1``; n_bins (M,) bins per segment (≤ B); origin (K, 2) beam
    origins, heading (K,) world directions, z (K,) finite ranges; params ``(hit_tol, hit_frac,
    margin, margin_frac)``. A beam meets a segment at range λ and segment parameter t ∈ [0, 1]:
    a *hit* when ``|λ − z| ≤ hit_tol + hit_frac·z``, a *crossing* when ``λ < z − (margin +
    margin_frac·z)`` (the beam went on through it). Returns hits and crossings, (M, B), per bin of t.
    """
    m = seg.shape[0]
    b_max = 1
    for i in range(m):
        b_max = max(b_max, n_bins[i])
    hits = np.zeros((m, b_max))
    cross = np.zeros((m, b_max))
    hit_tol, hit_frac, margin, margin_frac = params[0], params[1], params[2], params[3]
    # per segment bounding box, for the quick reject
    lo_x = np.minimum(seg[:, 0], seg[:, 2])
    hi_x = np.maximum(seg[:, 0], seg[:, 2])
    lo_y = np.minimum(seg[:, 1], seg[:, 3])
    hi_y = np.maximum(seg[:, 1], seg[:, 3])
    for k in range(z.shape[0]):
        ox, oy, zk = origin[k, 0], origin[k, 1], z[k]
        ux, uy = math.cos(heading[k]), math.sin(heading[k])
        reach = zk + hit_tol + hit_frac * zk
        ex, ey = ox + reach * ux, oy + reach * uy
        bx0, bx1 = min(ox, ex), max(ox, ex)
        by0, by1 = min(oy, ey), max(oy, ey)
        tol_hit = hit_tol + hit_frac * zk
        tol_cross = margin + margin_frac * zk
        for i in range(m):
            if hi_x[i] < bx0 or lo_x[i] > bx1 or hi_y[i] < by0 or lo_y[i] > by1:
                continue
            dx, dy = seg[i, 2] - seg[i, 0], seg[i, 3] - seg[i, 1]
            den = ux * dy - uy * dx
            if abs(den) < 1e-12:
                continue
            wx, wy = seg[i, 0] - ox, seg[i, 1] - oy
            lam = (wx * dy - wy * dx) / den
            t = (wx * uy - wy * ux) / den
            if t < 0.0 or t > 1.0 or lam <= 0.0:
                continue
            j = min(int(t * n_bins[i]), n_bins[i] - 1)
            if abs(lam - zk) <= tol_hit:
                hits[i, j] += 1.0
            elif lam < zk - tol_cross:
                cross[i, j] += 1.0
    return hits, cross
