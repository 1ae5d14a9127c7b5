"""Free-space carving of a built line map: the parts of walls that the mapping scans saw through.

A map merged from many scans keeps what was seen often enough, and that includes lines that are not
walls: a person or a door caught in a few scans, or a second copy of a wall a little inside the
room where the scans' poses were off. Each such line puts a wall where the other scans saw free
space: their beams end behind it. Carving replays every returned beam of the mapping scans against
the map's segments. Along each segment, in bins of ``bin_m``, a beam that meets the segment within
``hit_tol_m + hit_fraction·z`` of its own range ``z`` is a *hit*; one that meets it more than
``margin_m + margin_fraction·z`` before its end went on through it, a *crossing*. A bin with at
least ``min_crossings`` crossings that make more than ``max_crossing_share`` of its hits and
crossings is free space, and is cut out; what remains of a segment is kept in runs of at least
``min_length_m`` (each piece keeps the segment's support). Bins no beam reached are kept.

Free-space carving is the occupancy-grid idea (cells a beam passes are free) applied to line maps:
evidence from every scan, not only from the scans that produced the line.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.maps._carving_kernel import carve_counts
from loc2d.maps.linemap import LineMap

__all__ = ["CarveConfig", "CarveResult", "beams_from_scans", "carve_map"]


@dataclass(frozen=True)
class CarveConfig:
    """Rules of the carving (SI units; see the module docstring).

    Attributes
    ----------
    enabled : carve at all (``loc2d map build --no-carve`` turns it off)
    bin_m : bin length along a segment (0.1 m)
    hit_tol_m, hit_fraction : a beam ending within ``hit_tol_m + hit_fraction·z`` of the segment hits
        it (0.1 m, 1 %: the Sick LMS200's few-cm noise plus the mapping poses' error)
    margin_m, margin_fraction : a beam meeting the segment more than ``margin_m + margin_fraction·z``
        before its end crossed it (0.15 m, 2 %)
    max_crossing_share : a bin whose crossings exceed this share of its hits and crossings is cut (0.5:
        more of the beams that reached it went through than stopped)
    min_crossings : and it needs at least this many crossings (3)
    min_length_m : pieces shorter than this are dropped (0.3 m, the build's ``min_length``)
    """

    enabled: bool = True
    bin_m: float = 0.1
    hit_tol_m: float = 0.1
    hit_fraction: float = 0.01
    margin_m: float = 0.15
    margin_fraction: float = 0.02
    max_crossing_share: float = 0.5
    min_crossings: int = 3
    min_length_m: float = 0.3

    def __post_init__(self) -> None:
        for name in ("bin_m", "hit_tol_m", "hit_fraction", "margin_m", "margin_fraction", "min_length_m"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InputError(f"CarveConfig.{name} must be a finite number >= 0, got {v!r}")
        if not self.bin_m > 0:
            raise InputError("CarveConfig.bin_m must be positive")
        if not 0.0 <= self.max_crossing_share < 1.0:
            share = self.max_crossing_share
            raise InputError(f"CarveConfig.max_crossing_share must be in [0, 1), got {share}")
        if int(self.min_crossings) < 1:
            raise InputError(f"CarveConfig.min_crossings must be >= 1, got {self.min_crossings}")


@dataclass(frozen=True, eq=False)
class CarveResult:
    """The carved map and what was cut: ``hits``/``crossings`` (M, B) per bin of the input segments,
    ``cut`` (M, B) the bins cut out, ``removed_m`` the length cut [m], ``n_beams`` the beams replayed."""

    line_map: LineMap
    hits: FloatArray
    crossings: FloatArray
    cut: np.ndarray
    removed_m: float
    n_beams: int


def beams_from_scans(
    poses: ArrayLike, ranges: Sequence[ArrayLike], angles: Sequence[ArrayLike]
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Returned beams of scans taken at laser poses (S, 3): origins (K, 2), world headings (K,) and
    ranges (K,), one per finite positive range (``ranges[s]``, ``angles[s]`` (n_s,) per scan)."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if len(ranges) != p.shape[0] or len(angles) != p.shape[0]:
        n_r, n_a = len(ranges), len(angles)
        raise InputError(f"carving: {p.shape[0]} poses but {n_r} scans of ranges, {n_a} of angles")
    org, hdg, zs = [], [], []
    for pose, r, a in zip(p, ranges, angles, strict=True):
        z = np.asarray(r, dtype=np.float64).reshape(-1)
        b = np.asarray(a, dtype=np.float64).reshape(-1)
        if z.shape != b.shape:
            raise InputError(f"carving: a scan has {z.size} ranges but {b.size} angles")
        ok = np.isfinite(z) & (z > 0)
        org.append(np.broadcast_to(pose[:2], (int(ok.sum()), 2)))
        hdg.append(pose[2] + b[ok])
        zs.append(z[ok])
    if not zs:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    return np.concatenate(org), np.concatenate(hdg), np.concatenate(zs)


def _runs(keep: np.ndarray) -> list[tuple[int, int]]:
    """Runs ``[i, j)`` of True in a 1-D mask."""
    d = np.diff(np.r_[0, keep.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def carve_map(
    line_map: LineMap,
    origins: ArrayLike,
    headings: ArrayLike,
    ranges: ArrayLike,
    config: CarveConfig | None = None,
) -> CarveResult:
    """Cut out of ``line_map`` the bins its mapping beams saw through (module docstring).

    origins (K, 2), headings (K,), ranges (K,): the returned beams (`beams_from_scans`).
    """
    cfg = config or CarveConfig()
    o = np.ascontiguousarray(np.asarray(origins, dtype=np.float64).reshape(-1, 2))
    h = np.ascontiguousarray(np.asarray(headings, dtype=np.float64).reshape(-1))
    z = np.ascontiguousarray(np.asarray(ranges, dtype=np.float64).reshape(-1))
    if not (o.shape[0] == h.shape[0] == z.shape[0]) or not np.all(np.isfinite(z) & (z > 0)):
        raise InputError("carving: beams need one origin, heading and finite positive range each")
    seg = np.ascontiguousarray(np.asarray(line_map.segments, dtype=np.float64).reshape(-1, 4))
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    n_bins = np.maximum(1, np.ceil(length / cfg.bin_m - 1e-9)).astype(np.int64)
    params = np.array([cfg.hit_tol_m, cfg.hit_fraction, cfg.margin_m, cfg.margin_fraction])
    hits, cross = carve_counts(seg, n_bins, o, h, z, params)
    total = hits + cross
    cut = (cross >= cfg.min_crossings) & (cross > cfg.max_crossing_share * total)
    if not cfg.enabled:
        cut[:] = False
    pieces, support = [], []
    removed = 0.0
    sup = np.asarray(line_map.support, dtype=np.int64).reshape(-1)
    for i in range(seg.shape[0]):
        nb = int(n_bins[i])
        a, b = seg[i, :2], seg[i, 2:]
        kept_len = 0.0
        for j0, j1 in _runs(~cut[i, :nb]):
            t0, t1 = j0 / nb, j1 / nb
            if (t1 - t0) * length[i] < cfg.min_length_m and (j0, j1) != (0, nb):
                continue
            pieces.append(np.r_[a + t0 * (b - a), a + t1 * (b - a)])
            support.append(sup[i])
            kept_len += (t1 - t0) * length[i]
        removed += length[i] - kept_len
    segs = np.array(pieces).reshape(-1, 2, 2)
    meta = dict(line_map.meta)
    meta.update({"carved_m": round(float(removed), 3), "carve_beams": int(z.size)})
    out = LineMap.from_segments(
        segs, name=line_map.name, support=np.array(support, dtype=np.int64), meta=meta,
        extraction=line_map.extraction,
    )  # fmt: skip
    return CarveResult(out, hits, cross, cut, float(removed), int(z.size))
