"""Compiled scoring of the reference registration (front end: `loc2d.experiments.global_reference_fit`).

`fit_scores`: for each candidate sensor pose, ``Σ_i exp(−d_i² / 2σ²)`` over the scan's end points,
``d_i`` read from a distance transform (the cell containing the end point; ``outside`` off the grid).
One loop over poses and end points: the numpy form of the same sum builds (P, K, 2) temporaries and
is ~20× slower on the Intel scans.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit
from loc2d._typing import FloatArray

__all__ = ["fit_scores"]


@jit
def fit_scores(
    poses: FloatArray,
    ends: FloatArray,
    distances: FloatArray,
    grid_origin: FloatArray,
    resolution: float,
    outside: float,
    sigma: float,
) -> FloatArray:  # pragma: no cover - compiled
    """Scores (P,) of the end points ``ends`` (K, 2, in the pose's frame) seen from ``poses`` (P, 3)
    on the distance field ``distances`` (H, W) with lower-left corner pose ``grid_origin`` (3,)."""
    n = poses.shape[0]
    k = ends.shape[0]
    h = distances.shape[0]
    w = distances.shape[1]
    inv_res = 1.0 / resolution
    inv_two_s2 = 0.5 / (sigma * sigma)
    far = math.exp(-outside * outside * inv_two_s2)
    cg = math.cos(grid_origin[2])
    sg = math.sin(grid_origin[2])
    out = np.empty(n)
    for i in range(n):
        c = math.cos(poses[i, 2])
        s = math.sin(poses[i, 2])
        px = poses[i, 0] - grid_origin[0]
        py = poses[i, 1] - grid_origin[1]
        acc = 0.0
        for j in range(k):
            wx = px + c * ends[j, 0] - s * ends[j, 1]
            wy = py + s * ends[j, 0] + c * ends[j, 1]
            u = (cg * wx + sg * wy) * inv_res
            v = (-sg * wx + cg * wy) * inv_res
            if u >= 0.0 and v >= 0.0 and u < w and v < h:
                d = distances[int(v), int(u)]
                acc += math.exp(-d * d * inv_two_s2)
            else:
                acc += far
        out[i] = acc
    return out
