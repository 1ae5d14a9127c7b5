"""Groups of landmarks closer together than a radius (greedy, in map order).

On the UTIAS MRCLAM Dataset 7 map (Leung et al., IJRR 30(8), 2011) the 15 landmarks stand in 6 groups
of 2–3 a few decimetres apart: at the camera's ranges the members of a group are a few hundredths of
a radian apart, about the bearing error, so an association is also scored at the group level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError

__all__ = ["LandmarkGroups", "cluster_landmarks"]


@dataclass(frozen=True, eq=False)
class LandmarkGroups:
    """centroids (C, 2) of the groups, radii (C,) (largest member distance from the centroid) and
    member (M,) the group of each landmark."""

    centroids: FloatArray
    radii: FloatArray
    member: IntArray


def cluster_landmarks(positions: ArrayLike, radius: float) -> LandmarkGroups:
    """Group landmarks (M, 2): a landmark joins the first group whose current centroid lies within
    ``radius`` [m], else it starts a new group. ``radius = 0`` keeps every landmark on its own."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 2 or not np.all(np.isfinite(pos)):
        raise InputError(f"landmark positions must be finite (M, 2), got shape {pos.shape}")
    if not (math.isfinite(radius) and radius >= 0):
        raise InputError(f"the grouping radius must be a finite number >= 0, got {radius}")
    m = pos.shape[0]
    member = np.full(m, -1, dtype=np.intp)
    groups: list[list[int]] = []
    for i in range(m):
        for g, idx in enumerate(groups):
            c = pos[idx].mean(axis=0)
            if math.hypot(*(pos[i] - c)) <= radius:
                idx.append(i)
                member[i] = g
                break
        else:
            member[i] = len(groups)
            groups.append([i])
    cent = np.array([pos[idx].mean(axis=0) for idx in groups]).reshape(-1, 2)
    rad = np.array([float(np.max(np.hypot(*(pos[idx] - cent[g]).T))) for g, idx in enumerate(groups)])
    return LandmarkGroups(cent, rad, member)
