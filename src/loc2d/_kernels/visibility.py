"""The one wall-crossing test: does the sight line from a point to a landmark cross a wall?

Used by landmark visibility (`loc2d.maps.landmarks.line_of_sight`), the goniometer simulation, the
interpretation-tree initialisation, the set-membership association and the bearing EKF. Walls are
segments ``(W, 2, 2)``. A crossing counts when it lies strictly after the origin and before
``SIGHT_END`` of the sight line's length (a landmark mounted on a wall's face is not hidden by the
wall it sits on) and, on the wall, at least ``margin`` from its end points (a lenient test for
uncertain origins: the sight line may pass the wall's end).
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit
from loc2d._typing import BoolArray, FloatArray

#: A crossing beyond this fraction of the sight line's length does not block it.
SIGHT_END = 1.0 - 1e-9


@jit
def blocked(
    px: float, py: float, qx: float, qy: float, walls: FloatArray, margin: float
) -> bool:  # pragma: no cover - jitted
    """Whether a wall properly crosses the segment from (px, py) to (qx, qy)."""
    dx = qx - px
    dy = qy - py
    for w in range(walls.shape[0]):
        ax = walls[w, 0, 0]
        ay = walls[w, 0, 1]
        ex = walls[w, 1, 0] - ax
        ey = walls[w, 1, 1] - ay
        den = dx * ey - dy * ex
        if den == 0.0:
            continue
        aox = ax - px
        aoy = ay - py
        t = (aox * ey - aoy * ex) / den
        u = (aox * dy - aoy * dx) / den
        lim = margin / max(math.sqrt(ex * ex + ey * ey), 1e-300)
        if t > 1e-12 and t < SIGHT_END and u >= lim and u <= 1.0 - lim:
            return True
    return False


@jit
def clear_lines(
    origins: FloatArray, targets: FloatArray, walls: FloatArray, margin: float
) -> BoolArray:  # pragma: no cover - jitted
    """Row-wise ``not blocked`` for origins and targets (N, 2) → (N,) bool."""
    n = origins.shape[0]
    out = np.empty(n, dtype=np.bool_)
    for i in range(n):
        out[i] = not blocked(origins[i, 0], origins[i, 1], targets[i, 0], targets[i, 1], walls, margin)
    return out
