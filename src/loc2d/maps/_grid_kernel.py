"""Compiled ray casting into hit / visit counts of an axis-aligned grid (Amanatides & Woo 1987).

Private module: the typed front end is `loc2d.maps.grid.cast_rays_into`.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit
from loc2d._typing import FloatArray


@jit
def cast_rays_kernel(
    hits: np.ndarray,
    visits: np.ndarray,
    geometry: FloatArray,
    start: FloatArray,
    ends: FloatArray,
    hit: np.ndarray,
) -> None:  # pragma: no cover - jitted
    """Count every cell each ray ``start → ends[b]`` passes through as a visit; the end cell of a
    ray with ``hit[b]`` also as a hit (the other end cells only as visits: a beam that returned
    nothing, cut at a range). Cells are traversed exactly in order along the ray (the voxel walk of
    Amanatides & Woo 1987); a ray leaving the grid stops there.

    ``geometry`` = (x0, y0, resolution) of the axis-aligned grid whose cell (i, j) covers
    ``[x0 + j·res, x0 + (j+1)·res) × [y0 + i·res, …)``; ``start`` (2,), ``ends`` (B, 2), ``hit`` (B,)."""
    h, w = hits.shape
    x0 = geometry[0]
    y0 = geometry[1]
    res = geometry[2]
    u0 = (start[0] - x0) / res
    v0 = (start[1] - y0) / res
    for b in range(ends.shape[0]):
        u1 = (ends[b, 0] - x0) / res
        v1 = (ends[b, 1] - y0) / res
        j = math.floor(u0)
        i = math.floor(v0)
        j1 = math.floor(u1)
        i1 = math.floor(v1)
        du = u1 - u0
        dv = v1 - v0
        sj = 1 if du > 0 else -1
        si = 1 if dv > 0 else -1
        t_du = abs(1.0 / du) if du != 0.0 else math.inf
        t_dv = abs(1.0 / dv) if dv != 0.0 else math.inf
        if du > 0:
            t_u = (j + 1 - u0) * t_du
        elif du < 0:
            t_u = (u0 - j) * t_du
        else:
            t_u = math.inf
        if dv > 0:
            t_v = (i + 1 - v0) * t_dv
        elif dv < 0:
            t_v = (v0 - i) * t_dv
        else:
            t_v = math.inf
        n_steps = abs(j1 - j) + abs(i1 - i)
        for _ in range(n_steps + 1):
            if i < 0 or i >= h or j < 0 or j >= w:
                break
            visits[i, j] += 1
            if i == i1 and j == j1:
                if hit[b]:
                    hits[i, j] += 1
                break
            if t_u < t_v:
                t_u += t_du
                j += sj
            else:
                t_v += t_dv
                i += si
