"""Scan segmentation: clustering and split-and-merge (Teslić 2010 §2.2), all in one numba kernel.

Pipeline (`segment_scan`)
-------------------------
1. Drop invalid beams: NaN or infinite range or angle, range ≤ ``min_range`` (default 0) or
   ``> max_range`` (R_LRF). The remaining beams give points ``(d cos θ, d sin θ)`` (eq. (9)), in
   beam order.
2. Cluster consecutive points whose distance is at most a threshold: ``cluster_distance``
   (default 15 cm, the paper's) plus, beyond the paper, the adaptive breakpoint term of Borges &
   Aldon (2004) ``r sin Δφ / sin(λ − Δφ)``: the spacing of consecutive points on a wall seen at
   the grazing angle λ (``grazing_angle``, default 10°; None for the paper's fixed threshold).
   It applies between points of neighbouring beams only (a beam that returned nothing is a gap);
   without it a wall seen at grazing incidence far away falls apart into many clusters. A long
   link is also bridged when skipping one point gives a short one (a single noisy point does not
   cut a wall; a real gap spans both hops). A scan that wraps around (a 360° scanner, ``wrap``)
   joins its last and first clusters when they are neighbours across the wrap; a scan whose
   points all chain together is a closed ring, opened at its farthest point (a corner, for a
   convex room).
3. Drop clusters of fewer than ``n_min`` points (default 5).
4. Split each cluster at the point farthest from the chord joining its end points while that
   distance exceeds ``split_distance`` (iterative end-point fit). The split point goes to the
   first part, so no point is lost.
5. Merge adjacent parts of a cluster while one line explains both: the increase of the total
   least-squares residual sum of squares, ``ΔRSS = RSS(A ∪ B) − RSS(A) − RSS(B)``, is at most
   ``merge_chi2 · σ̂²``, σ̂² the parts' pooled residual variance (at least
   ``merge_sigma_floor²``). Under the hypothesis "one line" ΔRSS/σ² is about χ²(2), but the split
   point was chosen where the deviation is largest, so the default (30) sits well above the
   χ²(2) 99.9 % point (13.8); on simulated office scans (σd = 30 mm) 13.8 leaves ~3 % of the
   walls over-split, 30 under 1 %. This rejoins a wall cut at a noise spike, while a corner
   (ΔRSS ≫ σ̂²) stays cut.
6. Trim a part's first or last point when it lies beyond ``split_distance`` from the line of
   the part's other points (a corner point at the very end of a cluster tilts the chord, so the
   split cannot find it). Drop segments of fewer than ``n_min`` points, and (beyond the paper,
   ``min_incidence``, default 5°) segments of a wall seen edge-on, whose every beam meets the
   line at a smaller angle.

Limits: a structure whose deviation from a line is below ``split_distance`` (e.g. the 15 cm step
between a wall and a niche seen nearly edge-on) can end up inside one segment; a wall seen below
the grazing angle far away may come in two pieces.

The result keeps, per segment, its points as a contiguous range of a (possibly rotated, for a
wrapped scan) point order together with the beam index of each point.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from loc2d._kernels.core import readonly
from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.features._segmentation_kernel import segment_kernel

__all__ = ["Segmentation", "SegmentationConfig", "segment_scan"]


@dataclass(frozen=True)
class SegmentationConfig:
    """Parameters of the §2.2 segmentation (defaults follow the paper where it gives one).

    Attributes
    ----------
    max_range : float
        R_LRF [m]: beams beyond it are dropped (default inf: only non-finite ranges).
    min_range : float
        Beams at or below it are dropped [m] (default 0).
    cluster_distance : float
        Largest distance between consecutive points of one cluster [m] (paper: 15 cm).
    n_min : int
        Minimum number of points of a cluster and of a segment (paper: N_min = 5).
    split_distance : float
        A part is split while its farthest point from the chord is beyond this [m].
    merge_chi2 : float
        Adjacent parts merge while ``ΔRSS ≤ merge_chi2 · σ̂²`` (see the module notes).
    merge_sigma_floor : float
        Lower bound on σ̂ in the merge test [m] (for noise-free scans).
    wrap : bool or None
        Whether the scan wraps around (last beam neighbours the first). None: detect from the
        angles (they cover a full turn).
    grazing_angle : float or None
        λ [rad] of the adaptive breakpoint term added to ``cluster_distance`` (see the module
        notes); None keeps the paper's fixed threshold.
    min_incidence : float or None
        Drop segments whose wall every beam meets at less than this angle [rad] (default 5°): seen
        edge-on, the range noise lies along the line and the points do not define it. None keeps
        them (the paper has no such rule).
    """

    max_range: float = math.inf
    min_range: float = 0.0
    cluster_distance: float = 0.15
    n_min: int = 5
    split_distance: float = 0.10
    merge_chi2: float = 30.0
    merge_sigma_floor: float = 0.005
    wrap: bool | None = None
    grazing_angle: float | None = math.radians(10.0)
    min_incidence: float | None = math.radians(5.0)

    def __post_init__(self) -> None:
        if not (self.max_range > 0):
            raise InputError(f"SegmentationConfig: max_range must be > 0, got {self.max_range}")
        if not (math.isfinite(self.min_range) and 0 <= self.min_range < self.max_range):
            raise InputError(
                f"SegmentationConfig: min_range must be finite, >= 0 and < max_range, got {self.min_range}"
            )
        for name in ("cluster_distance", "split_distance", "merge_chi2", "merge_sigma_floor"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"SegmentationConfig: {name} must be finite and > 0, got {v!r}")
        if isinstance(self.n_min, bool) or not isinstance(self.n_min, int | np.integer) or self.n_min < 2:
            raise InputError(f"SegmentationConfig: n_min must be an integer >= 2, got {self.n_min!r}")
        lam = self.grazing_angle
        if lam is not None and not (isinstance(lam, int | float) and 0 < lam < math.pi / 2):
            raise InputError(f"SegmentationConfig: grazing_angle must be in (0, π/2) or None, got {lam!r}")
        inc = self.min_incidence
        if inc is not None and not (isinstance(inc, int | float) and 0 <= inc < math.pi / 2):
            raise InputError(f"SegmentationConfig: min_incidence must be in [0, π/2) or None, got {inc!r}")
        if self.wrap is not None and not isinstance(self.wrap, bool):
            raise InputError(f"SegmentationConfig: wrap must be True, False or None, got {self.wrap!r}")


    @functools.cached_property
    def kernel_params(self) -> FloatArray:
        """The segmentation kernel's packed parameters (computed once per config)."""
        p = np.array(
            [
                self.max_range,
                self.min_range,
                self.cluster_distance,
                self.n_min,
                self.split_distance,
                self.merge_chi2,
                self.merge_sigma_floor,
                -1.0 if self.wrap is None else (1.0 if self.wrap else 0.0),
                0.0 if self.grazing_angle is None else self.grazing_angle,
                0.0 if self.min_incidence is None else self.min_incidence,
            ]
        )
        p.setflags(write=False)
        return p

    @classmethod
    def paper(cls, max_range: float = math.inf) -> SegmentationConfig:
        """The paper's rules only where they differ: a fixed 15 cm clustering threshold and no
        edge-on filter (the one-point bridging, merge and end trimming stay)."""
        return cls(max_range=max_range, grazing_angle=None, min_incidence=None)


DEFAULT_CONFIG = SegmentationConfig()


@dataclass(frozen=True, eq=False)
class Segmentation:
    """Segments of one scan as index ranges into a point order.

    Attributes
    ----------
    x, y : ndarray, shape (N,)
        The valid points in the sensor frame, in processing order (beam order, rotated for a
        wrapped scan so every segment is contiguous).
    beam_index : ndarray of int, shape (N,)
        Beam index of each point.
    starts, stops : ndarray of int, shape (K,)
        Segment k is points ``starts[k]:stops[k]``; segments are in processing order.
    """

    x: FloatArray
    y: FloatArray
    beam_index: IntArray
    starts: IntArray
    stops: IntArray

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    @property
    def n_points(self) -> IntArray:
        """Points per segment, shape (K,)."""
        return self.stops - self.starts

    def indices(self) -> tuple[IntArray, ...]:
        """Beam indices of each segment's points (K arrays)."""
        bi = self.beam_index
        return tuple(bi[a:b] for a, b in zip(self.starts.tolist(), self.stops.tolist(), strict=True))


# ----------------------------------------------------------------------------------------------
# Python front end
# ----------------------------------------------------------------------------------------------


def as_scan_arrays(ranges: ArrayLike, angles: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Validate ``ranges`` and ``angles`` as 1-D float arrays of equal length."""
    r = np.ascontiguousarray(ranges, dtype=np.float64)
    a = np.ascontiguousarray(angles, dtype=np.float64)
    if r.ndim != 1 or r.shape != a.shape:
        raise InputError(f"ranges and angles must be 1-D of equal length, got {r.shape} and {a.shape}")
    return readonly(r), readonly(a)


def run_segmentation(
    r: FloatArray, a: FloatArray, config: SegmentationConfig
) -> tuple[FloatArray, IntArray]:
    """The kernel on validated arrays: ``pts`` (3, N) = x, y, beam index; ``ss`` (2, K) =
    segment starts, stops."""
    out: tuple[FloatArray, IntArray] = segment_kernel(
        r, a, config.kernel_params
    )
    return out


def segment_scan(
    ranges: ArrayLike, angles: ArrayLike, config: SegmentationConfig | None = None
) -> Segmentation:
    """Segment one scan into line segments (Teslić §2.2; see the module notes).

    Parameters
    ----------
    ranges : array_like, shape (n,)
        Beam ranges [m]; NaN/inf/≤ min_range/> max_range beams are dropped.
    angles : array_like, shape (n,)
        Beam angles in the sensor frame [rad], in scan order.
    config : SegmentationConfig, optional

    Returns
    -------
    Segmentation
    """
    r, a = as_scan_arrays(ranges, angles)
    pts, ss = run_segmentation(r, a, DEFAULT_CONFIG if config is None else config)
    return Segmentation(pts[0], pts[1], pts[2].astype(np.intp), ss[0], ss[1])
