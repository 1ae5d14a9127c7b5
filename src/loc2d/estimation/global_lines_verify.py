"""Verification of pose hypotheses against a whole scan by ray casting the line map.

For each hypothesis the map is ray cast along the scan's beams (`loc2d.sensors.lrf.cast_ranges`,
batched over the poses). Of the beams that returned (finite range ``z``):

* explained: ``|z − ẑ| ≤ verify_tolerance + verify_range_fraction · z`` (ẑ the cast range);
* through a wall: ``z > ẑ + through_margin`` — the beam reached past a wall the map puts in its way,
  i.e. the pose puts a wall in space the scan saw as free.

Beams shorter than the cast range (people, furniture) are neither.
"""

from __future__ import annotations

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.estimation.global_lines_config import GlobalConfig
from loc2d.estimation.line_ekf import LineEkfModel
from loc2d.sensors.lrf import LaserScanner, cast_ranges

__all__ = ["scan_arrays", "verify_poses"]

#: A cast range beyond any scanner: beams that hit no wall come back ``inf``.
_FAR = 1e6


def scan_arrays(scan: tuple[ArrayLike, ArrayLike]) -> tuple[FloatArray, FloatArray]:
    """``(ranges, angles)`` (n,) of a scan as float arrays; `InputError` naming ``scan`` otherwise."""
    try:
        ranges, angles = scan
    except (TypeError, ValueError):
        raise InputError("scan must be a pair (ranges, angles)") from None
    z = np.asarray(ranges, dtype=np.float64).reshape(-1)
    a = np.asarray(angles, dtype=np.float64).reshape(-1)
    if z.shape != a.shape:
        raise InputError(f"scan: ranges {z.shape} and angles {a.shape} must have one value per beam")
    if not np.all(np.isfinite(a)):
        raise InputError("scan: beam angles must be finite")
    z = np.where(np.isnan(z) | (z <= 0.0), np.inf, z)
    return z, a


def verify_poses(
    scan: tuple[ArrayLike, ArrayLike], model: LineEkfModel, poses: FloatArray, cfg: GlobalConfig
) -> tuple[FloatArray, FloatArray]:
    """Explained and through-wall fractions (H,) of the scan's returned beams at robot ``poses`` (H, 3).

    A scan without a returned beam explains nothing (fractions 0).
    """
    z, angles = scan_arrays(scan)
    h = poses.shape[0]
    fin = np.isfinite(z)
    n_fin = int(fin.sum())
    if h == 0 or n_fin == 0 or z.size < 2:
        return np.zeros(h), np.zeros(h)
    step = float(angles[1] - angles[0])
    if not step > 0:
        raise InputError("scan: beam angles must increase")
    scanner = LaserScanner(float(angles[0]), step * (z.size - 1), step, _FAR, model.mounting_pose)
    cast = cast_ranges(scanner, model.segments, poses, angles=angles)  # (H, n)
    zf = z[fin]
    cf = cast[:, fin]
    tol = cfg.verify_tolerance + cfg.verify_range_fraction * zf
    explained = np.abs(zf - cf) <= tol
    through = zf > cf + cfg.through_margin
    return explained.sum(axis=1) / n_fin, through.sum(axis=1) / n_fin
