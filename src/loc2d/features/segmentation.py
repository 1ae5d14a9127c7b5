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
from numba import njit

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError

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
# numba kernel
# ----------------------------------------------------------------------------------------------


@njit(cache=True)
def _rss(ps: FloatArray, i: int, j: int) -> float:  # pragma: no cover - jitted
    """Total least-squares residual sum of squares of points [i, j) from prefix sums (6, N+1)."""
    n = j - i
    if n < 3:
        return 0.0
    sx = ps[0, j] - ps[0, i]
    sy = ps[1, j] - ps[1, i]
    sxx = ps[2, j] - ps[2, i] - sx * sx / n
    syy = ps[3, j] - ps[3, i] - sy * sy / n
    sxy = ps[4, j] - ps[4, i] - sx * sy / n
    half = 0.5 * (sxx - syy)
    lam = 0.5 * (sxx + syy) - math.sqrt(half * half + sxy * sxy)
    return lam if lam > 0.0 else 0.0


@njit(cache=True)
def _sin_incidence(x: FloatArray, y: FloatArray, ps: FloatArray, i: int, j: int) -> float:  # pragma: no cover
    """Sine of the steepest angle between a beam and the total least-squares line of points
    [i, j): the line's distance from the sensor over the nearest point's range."""
    n = j - i
    mx = (ps[0, j] - ps[0, i]) / n
    my = (ps[1, j] - ps[1, i]) / n
    cxx = (ps[2, j] - ps[2, i]) / n - mx * mx
    cyy = (ps[3, j] - ps[3, i]) / n - my * my
    cxy = (ps[4, j] - ps[4, i]) / n - mx * my
    phi = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)  # direction of the line
    r_line = abs(-mx * math.sin(phi) + my * math.cos(phi))
    d_min = math.inf
    for k in range(i, j):
        d = math.sqrt(x[k] * x[k] + y[k] * y[k])
        if d < d_min:
            d_min = d
    return r_line / d_min if d_min > 0.0 else 0.0


@njit(cache=True)
def _residual(
    x: FloatArray, y: FloatArray, ps: FloatArray, i: int, j: int, k: int
) -> float:  # pragma: no cover - jitted
    """Distance of point k from the total least-squares line of points [i, j)."""
    n = j - i
    mx = (ps[0, j] - ps[0, i]) / n
    my = (ps[1, j] - ps[1, i]) / n
    cxx = (ps[2, j] - ps[2, i]) / n - mx * mx
    cyy = (ps[3, j] - ps[3, i]) / n - my * my
    cxy = (ps[4, j] - ps[4, i]) / n - mx * my
    phi = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)  # direction of the line
    d: float = abs(-(x[k] - mx) * math.sin(phi) + (y[k] - my) * math.cos(phi))
    return d


@njit(cache=True)
def _split_merge(
    x: FloatArray,
    y: FloatArray,
    ps: FloatArray,
    a: int,
    b: int,
    split_distance: float,
    merge_chi2: float,
    var_floor: float,
    out_s: IntArray,
    out_e: IntArray,
    n_out: int,
    stack: IntArray,
    part_s: IntArray,
    part_e: IntArray,
) -> int:  # pragma: no cover - jitted
    """Split-and-merge of cluster [a, b); appends parts to out_s/out_e from n_out on."""
    # --- split (iterative end-point fit), parts emitted in order
    n_parts = 0
    top = 0
    stack[0] = a
    stack[1] = b
    top = 1
    while top > 0:
        top -= 1
        i = stack[2 * top]
        j = stack[2 * top + 1]
        k_best = -1
        if j - i >= 3:
            x0 = x[i]
            y0 = y[i]
            dx = x[j - 1] - x0
            dy = y[j - 1] - y0
            length = math.sqrt(dx * dx + dy * dy)
            d_best = split_distance
            for k in range(i + 1, j - 1):
                if length > 1e-12:
                    d = abs(dx * (y[k] - y0) - dy * (x[k] - x0)) / length
                else:  # closed ring opened at one point: distance to that point
                    ex = x[k] - x0
                    ey = y[k] - y0
                    d = math.sqrt(ex * ex + ey * ey)
                if d > d_best:
                    d_best = d
                    k_best = k
        if k_best < 0:
            part_s[n_parts] = i
            part_e[n_parts] = j
            n_parts += 1
        else:
            # right part below, left part on top: the left is processed (and emitted) first
            stack[2 * top] = k_best + 1
            stack[2 * top + 1] = j
            stack[2 * top + 2] = i
            stack[2 * top + 3] = k_best + 1
            top += 2
    # --- merge adjacent parts while one line explains both
    changed = True
    while changed and n_parts > 1:
        changed = False
        m = 0
        cs = part_s[0]
        ce = part_e[0]
        for q in range(1, n_parts):
            ns = part_s[q]
            ne = part_e[q]
            rss_a = _rss(ps, cs, ce)
            rss_b = _rss(ps, ns, ne)
            dof = (ce - cs) + (ne - ns) - 4
            var = (rss_a + rss_b) / dof if dof > 0 else 0.0
            if var < var_floor:
                var = var_floor
            if _rss(ps, cs, ne) - rss_a - rss_b <= merge_chi2 * var:
                ce = ne
                changed = True
            else:
                part_s[m] = cs
                part_e[m] = ce
                m += 1
                cs = ns
                ce = ne
        part_s[m] = cs
        part_e[m] = ce
        n_parts = m + 1
    # --- trim end points that lie off the line of the rest (a corner point at a part's end
    #     tilts the chord, so the split cannot see it); noise alone trims an end point with the
    #     probability of a > split_distance deviation (≈ 0.1 % at σ = split_distance / 3.3)
    trim_distance = split_distance
    for q in range(n_parts):
        i = part_s[q]
        j = part_e[q]
        for _ in range(2):
            if j - i >= 4 and _residual(x, y, ps, i, j - 1, j - 1) > trim_distance:
                j -= 1
        for _ in range(2):
            if j - i >= 4 and _residual(x, y, ps, i + 1, j, i) > trim_distance:
                i += 1
        out_s[n_out] = i
        out_e[n_out] = j
        n_out += 1
    return n_out


@njit(cache=True)
def _far(
    x0: float,
    y0: float,
    r0: float,
    t0: float,
    b0: int,
    x1: float,
    y1: float,
    t1: float,
    b1: int,
    n_beams: int,
    hops: int,
    cd: float,
    lam: float,
) -> bool:  # pragma: no cover - jitted
    """Whether points 0 and 1 (x, y, range r, angle t, beam index b) are farther apart than the
    clustering threshold.

    The threshold is ``cd``, plus (when ``lam`` > 0) the adaptive breakpoint term
    ``r0 sin Δφ / sin(λ − Δφ)`` (Borges & Aldon 2004): the spacing of consecutive points on a
    wall seen at incidence λ from the wall's direction. The term applies only when the two points
    are at most ``hops`` beams apart (a beam between them that returned nothing is a gap).
    Scalars only: array arguments would cost reference counting on every call.
    """
    ex = x1 - x0
    ey = y1 - y0
    d2 = ex * ex + ey * ey
    if d2 <= cd * cd:  # the common case: no need for the adaptive term
        return False
    thr = cd
    if lam > 0.0:
        db = b1 - b0
        if db < 0:
            db += n_beams
        if db <= hops:
            dphi = abs(t1 - t0)
            if dphi > math.pi:
                dphi = 2.0 * math.pi - dphi
            if dphi < 0.5 * lam:
                thr += r0 * math.sin(dphi) / math.sin(lam - dphi)
    return d2 > thr * thr


@njit(cache=True)
def _segment_kernel(
    ranges: FloatArray, angles: FloatArray, params: FloatArray
) -> tuple[FloatArray, IntArray]:  # pragma: no cover - jitted
    """``params`` = (max_range, min_range, cluster_distance, n_min, split_distance, merge_chi2,
    merge_sigma_floor, wrap (1, 0, or -1 to detect), grazing_angle or 0, min_incidence or 0)
    packed as floats (one array keeps the call overhead low).

    Returns ``pts`` (3, N): rows x, y and the beam index (as float) of the valid points in
    processing order, and ``ss`` (2, K): segment starts and stops into that order. (Two arrays:
    each returned array costs about a microsecond of boxing.)"""
    max_range = params[0]
    min_range = params[1]
    cluster_distance = params[2]
    n_min = int(params[3])
    split_distance = params[4]
    merge_chi2 = params[5]
    merge_sigma_floor = params[6]
    wrap_mode = params[7]  # 1: wraps, 0: does not, -1: detect from the angles
    lam = params[8]
    sin_min_inc = math.sin(params[9])
    n_beams = ranges.shape[0]
    wrap = wrap_mode > 0.0
    if wrap_mode < 0.0 and n_beams >= 3:  # detect: the beams cover a full turn
        step_w = abs((angles[n_beams - 1] - angles[0]) / (n_beams - 1))
        wrap = step_w > 0.0 and abs(step_w * n_beams - 2.0 * math.pi) <= 0.5 * step_w
    # an evenly spaced beam grid lets cos/sin follow by rotation (much cheaper than n cos + sin)
    grid = n_beams >= 2
    step = 0.0
    if grid:
        step = (angles[n_beams - 1] - angles[0]) / (n_beams - 1)
        for i in range(n_beams):
            if not abs(angles[i] - (angles[0] + i * step)) <= 1e-12:
                grid = False
                break
    cs = math.cos(step)
    sn = math.sin(step)
    c = math.cos(angles[0]) if n_beams > 0 else 1.0
    s = math.sin(angles[0]) if n_beams > 0 else 0.0
    # 1. valid points in beam order
    xs = np.empty(n_beams)
    ys = np.empty(n_beams)
    bi = np.empty(n_beams, dtype=np.intp)
    rs = np.empty(n_beams)
    ts = np.empty(n_beams)
    n = 0
    for i in range(n_beams):
        r = ranges[i]
        t = angles[i]
        if grid and i > 0:
            c, s = c * cs - s * sn, s * cs + c * sn
            if i % 64 == 0:  # re-anchor against drift
                c = math.cos(t)
                s = math.sin(t)
        if math.isfinite(r) and math.isfinite(t) and r > min_range and r <= max_range:
            if grid:
                xs[n] = r * c
                ys[n] = r * s
            else:
                xs[n] = r * math.cos(t)
                ys[n] = r * math.sin(t)
            bi[n] = i
            rs[n] = r
            ts[n] = t
            n += 1
    if n == 0:
        return np.empty((3, 0)), np.empty((2, 0), dtype=np.intp)
    # 2. cluster breaks: brk[i] is True where point i starts a new cluster (i ≥ 1). A long link
    #    (i-1, i) is bridged when one point may be skipped, (i-2, i) or (i-1, i+1) short: a single
    #    noisy point does not cut a wall, while a real gap spans both hops.
    brk = np.zeros(n, dtype=np.bool_)
    n_breaks = 0
    first_break = -1
    wrap_joined = False
    n_links = n if (wrap and n >= 2) else n - 1
    for link in range(1, n_links + 1):
        i = link - 1
        j = link % n  # link n - 1 -> 0 only for a wrapped scan
        # (written out here: a helper taking the arrays costs reference counting per call)
        cut = _far(xs[i], ys[i], rs[i], ts[i], bi[i], xs[j], ys[j], ts[j], bi[j], n_beams, 1,
                   cluster_distance, lam)
        if cut and n >= 3:
            ip = i - 1
            jn = j + 1
            if wrap:
                ip %= n
                jn %= n
            short_before = (
                ip >= 0
                and ip != j
                and not _far(xs[ip], ys[ip], rs[ip], ts[ip], bi[ip], xs[j], ys[j], ts[j], bi[j],
                             n_beams, 2, cluster_distance, lam)
            )
            short_after = (
                jn < n
                and jn != i
                and not _far(xs[i], ys[i], rs[i], ts[i], bi[i], xs[jn], ys[jn], ts[jn], bi[jn],
                             n_beams, 2, cluster_distance, lam)
            )
            if short_before or short_after:
                cut = False
        if j == 0:
            wrap_joined = not cut
        elif cut:
            brk[j] = True
            n_breaks += 1
            if first_break < 0:
                first_break = j
    # order of processing: rotate for a wrapped scan so the wrap-around cluster is contiguous
    shift = 0
    ring = False
    if wrap_joined:
        if n_breaks == 0:
            ring = True  # open the ring at its farthest point
            best = -1.0
            for i in range(n):
                d = xs[i] * xs[i] + ys[i] * ys[i]
                if d > best:
                    best = d
                    shift = i
        else:
            shift = first_break
    pts = np.empty((3, n))
    x = pts[0]
    y = pts[1]
    beam = pts[2]
    is_start = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        src = (i + shift) % n
        x[i] = xs[src]
        y[i] = ys[src]
        beam[i] = bi[src]
        is_start[i] = brk[src]
    is_start[0] = True
    if ring:
        for i in range(1, n):
            is_start[i] = False
    # prefix sums for O(1) residuals of any range
    ps = np.zeros((5, n + 1))
    for i in range(n):
        ps[0, i + 1] = ps[0, i] + x[i]
        ps[1, i + 1] = ps[1, i] + y[i]
        ps[2, i + 1] = ps[2, i] + x[i] * x[i]
        ps[3, i + 1] = ps[3, i] + y[i] * y[i]
        ps[4, i + 1] = ps[4, i] + x[i] * y[i]
    # 3.-5. clusters with ≥ n_min points, split-and-merge each
    out_s = np.empty(n, dtype=np.intp)
    out_e = np.empty(n, dtype=np.intp)
    stack = np.empty(2 * n + 4, dtype=np.intp)
    part_s = np.empty(n, dtype=np.intp)
    part_e = np.empty(n, dtype=np.intp)
    n_out = 0
    var_floor = merge_sigma_floor * merge_sigma_floor
    a = 0
    for i in range(1, n + 1):
        if i == n or is_start[i]:
            if i - a >= n_min:
                n_out = _split_merge(
                    x, y, ps, a, i, split_distance, merge_chi2, var_floor,
                    out_s, out_e, n_out, stack, part_s, part_e,
                )
            a = i
    # 6. drop short segments, and (min_incidence > 0) walls seen edge-on
    k = 0
    for q in range(n_out):
        if out_e[q] - out_s[q] >= n_min and (
            sin_min_inc <= 0.0 or _sin_incidence(x, y, ps, out_s[q], out_e[q]) >= sin_min_inc
        ):
            out_s[k] = out_s[q]
            out_e[k] = out_e[q]
            k += 1
    ss = np.empty((2, k), dtype=np.intp)
    ss[0] = out_s[:k]
    ss[1] = out_e[:k]
    return pts, ss


# ----------------------------------------------------------------------------------------------
# Python front end
# ----------------------------------------------------------------------------------------------


def as_scan_arrays(ranges: ArrayLike, angles: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Validate ``ranges`` and ``angles`` as 1-D float arrays of equal length."""
    r = np.ascontiguousarray(ranges, dtype=np.float64)
    a = np.ascontiguousarray(angles, dtype=np.float64)
    if r.ndim != 1 or r.shape != a.shape:
        raise InputError(f"ranges and angles must be 1-D of equal length, got {r.shape} and {a.shape}")
    return r, a


@functools.lru_cache(maxsize=64)
def _params(config: SegmentationConfig, wrap: bool | None) -> FloatArray:
    p = np.array(
        [
            config.max_range,
            config.min_range,
            config.cluster_distance,
            config.n_min,
            config.split_distance,
            config.merge_chi2,
            config.merge_sigma_floor,
            -1.0 if wrap is None else (1.0 if wrap else 0.0),
            0.0 if config.grazing_angle is None else config.grazing_angle,
            0.0 if config.min_incidence is None else config.min_incidence,
        ]
    )
    p.setflags(write=False)
    return p


def run_segmentation(
    r: FloatArray, a: FloatArray, config: SegmentationConfig
) -> tuple[FloatArray, IntArray]:
    """The kernel on validated arrays: ``pts`` (3, N) = x, y, beam index; ``ss`` (2, K) =
    segment starts, stops."""
    out: tuple[FloatArray, IntArray] = _segment_kernel(
        r, a, _params(config, config.wrap)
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
