"""Compiled vote of the bearing-window initialiser (`loc2d.estimation.window_init`)."""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from loc2d._kernels.core import jit, wrap
from loc2d._typing import FloatArray, IntArray

__all__ = ["SCREEN_MARGIN", "VoteParam", "count_misses", "vote_kernel", "vote_params", "vote_wedges"]


#: Margin [m] added to each side of a grid column's span in `vote_wedges` (the span is computed for a
#: cone 1e-7 rad wider than the screen's; this covers the rounding of the grid coordinates and of the
#: cells next to the landmark, where that angular margin is no distance at all).
SPAN_PAD = 1e-6

#: Angular margin [rad] of the screen that skips landmarks far off a bearing's direction: far larger
#: than the rounding of the screen's products, so a skipped landmark's error is ≥ the tolerance.
SCREEN_MARGIN = 1e-6


class VoteParam(IntEnum):
    """Indices into the packed scalar parameters of `vote_kernel`."""

    TOLERANCE = 0
    MAX_RANGE = 1
    FOV = 2
    SEEN_RANGE = 3
    MISS_WEIGHT = 4


def vote_params(
    tolerance: float, max_range: float, fov: float, seen_range: float, miss_weight: float
) -> FloatArray:
    """The packed parameters (5,) of `vote_kernel`, in `VoteParam` order."""
    return np.array([tolerance, max_range, fov, seen_range, miss_weight], dtype=np.float64)


@jit
def vote_kernel(
    gx: FloatArray,
    gy: FloatArray,
    headings: FloatArray,
    bearings: FloatArray,
    rel: FloatArray,
    landmarks: FloatArray,
    frame_start: IntArray,
    params: FloatArray,
) -> tuple[IntArray, FloatArray]:  # pragma: no cover - jitted
    """Votes (H, G) and residual costs of every grid pose (heading h, position g) for K bearings taken at
    odometry offsets ``rel`` (K, 3) from the window start.

    A vote is a bearing explained by some landmark within the tolerance; a landmark predicted inside the
    field of view ``|α| < fov`` and within ``seen_range`` in a frame without a bearing explaining it is
    a miss and costs ``miss_weight`` votes (negative evidence; 0 disables it). ``frame_start`` (F + 1,)
    indexes the bearings of each frame. The landmark offsets are computed once per run of equal offsets
    (the bearings of one frame); a landmark whose direction is provably more than the tolerance off a
    bearing's (dot and cross products with a `SCREEN_MARGIN` margin) cannot earn or improve its vote and
    is skipped, the others' errors are computed exactly as a plain per-bearing loop computes them.
    The loop nest stays in one function (over 80 lines): it runs H·G·K·M times per window, and a call
    per grid pose or bearing would cost more than the screen saves.
    """
    tol = params[VoteParam.TOLERANCE]
    max_range = params[VoteParam.MAX_RANGE]
    max_r2 = max_range * max_range
    fov = params[VoteParam.FOV]
    seen_range = params[VoteParam.SEEN_RANGE]
    seen_r2 = seen_range * seen_range
    miss_weight = params[VoteParam.MISS_WEIGHT]
    n_h, n_g, k, m = headings.shape[0], gx.shape[0], bearings.shape[0], landmarks.shape[0]
    votes = np.zeros((n_h, n_g), dtype=np.intp)
    cost = np.zeros((n_h, n_g))
    ldx = np.zeros(m)  # landmark offsets from the current pose
    ldy = np.zeros(m)
    near = np.zeros(m, dtype=np.bool_)
    cu = np.zeros(k)  # world direction of each bearing from its pose
    su = np.zeros(k)
    # a landmark more than tol + SCREEN_MARGIN off a bearing's direction cannot beat tol: skip its atan2
    screen = tol + SCREEN_MARGIN < 0.5 * math.pi
    sin_screen = math.sin(tol + SCREEN_MARGIN)
    sin2 = sin_screen * sin_screen
    n_frames = frame_start.shape[0] - 1 if miss_weight > 0 else 0
    for h in range(n_h):
        th0 = headings[h]
        c = math.cos(th0)
        s = math.sin(th0)
        for i in range(k):
            cu[i] = math.cos(bearings[i] + th0 + rel[i, 2])
            su[i] = math.sin(bearings[i] + th0 + rel[i, 2])
        for g in range(n_g):
            v = 0
            cs = 0.0
            th = 0.0
            for i in range(k):
                moved = i == 0 or rel[i, 0] != rel[i - 1, 0] or rel[i, 1] != rel[i - 1, 1]
                if moved or rel[i, 2] != rel[i - 1, 2]:
                    px = gx[g] + c * rel[i, 0] - s * rel[i, 1]
                    py = gy[g] + s * rel[i, 0] + c * rel[i, 1]
                    th = th0 + rel[i, 2]
                    for j in range(m):
                        ldx[j] = landmarks[j, 0] - px
                        ldy[j] = landmarks[j, 1] - py
                        near[j] = not (ldx[j] * ldx[j] + ldy[j] * ldy[j] > max_r2)
                best = tol
                for j in range(m):
                    if not near[j]:
                        continue
                    dx, dy = ldx[j], ldy[j]
                    cross = cu[i] * dy - su[i] * dx
                    far = cu[i] * dx + su[i] * dy <= 0.0 or cross * cross > sin2 * (dx * dx + dy * dy)
                    if screen and far:
                        continue
                    e = abs(wrap(bearings[i] - (math.atan2(dy, dx) - th)))
                    if e < best:
                        best = e
                if best < tol:
                    v += 1
                cs += best
            misses = 0
            if n_frames:
                misses = count_misses(
                    gx[g], gy[g], c, s, th0, bearings, rel, landmarks, frame_start, tol, fov, seen_r2
                )
            votes[h, g] = v - round(miss_weight * misses)
            cost[h, g] = cs
    return votes, cost


@jit
def count_misses(
    x0: float,
    y0: float,
    c: float,
    s: float,
    th0: float,
    bearings: FloatArray,
    rel: FloatArray,
    landmarks: FloatArray,
    frame_start: IntArray,
    tol: float,
    fov: float,
    seen_r2: float,
) -> int:  # pragma: no cover - jitted
    """Landmarks predicted in view (``|α| ≤ fov``, squared range ≤ ``seen_r2``) in a frame without a
    bearing within ``tol`` of them, from the window start (x0, y0, th0) (c, s = cos, sin th0)."""
    m = landmarks.shape[0]
    misses = 0
    for f in range(frame_start.shape[0] - 1):
        i0 = frame_start[f]
        px = x0 + c * rel[i0, 0] - s * rel[i0, 1]
        py = y0 + s * rel[i0, 0] + c * rel[i0, 1]
        th = th0 + rel[i0, 2]
        for j in range(m):
            dx = landmarks[j, 0] - px
            dy = landmarks[j, 1] - py
            if dx * dx + dy * dy > seen_r2:
                continue
            a = wrap(math.atan2(dy, dx) - th)
            if abs(a) > fov:
                continue
            seen = False
            for i in range(i0, frame_start[f + 1]):
                if abs(wrap(bearings[i] - a)) < tol:
                    seen = True
                    break
            if not seen:
                misses += 1
    return misses


@jit
def _column_span(
    a: float, ux: float, uy: float, cos_w: float, sin_w: float, r2: float
) -> tuple[float, float]:
    """The offsets dy of the points (a, dy) inside the cone of half-angle w about the unit direction
    (ux, uy) (apex at the origin, w < π/2) and within squared range r2: (lo, hi), lo > hi if none. A
    side that the boundary rays do not close is open (clamped by the range), so rounding never makes
    the span too small."""
    if a * a > r2:
        return 1.0, -1.0
    reach = math.sqrt(r2 - a * a)
    lo, hi = math.inf, -math.inf
    n_end = 0
    for sign in (1.0, -1.0):  # the boundary rays: u rotated by ±w
        rx = ux * cos_w - sign * uy * sin_w
        ry = sign * ux * sin_w + uy * cos_w
        if rx != 0.0 and a / rx > 0.0:
            y = a * ry / rx
            lo, hi = min(lo, y), max(hi, y)
            n_end += 1
    if n_end == 0:
        # the line misses both rays: inside only if it runs along the cone's axis region (a ≈ 0)
        if a != 0.0:
            return 1.0, -1.0
        return (0.0 if uy > 0 else -reach), (reach if uy > 0 else 0.0)
    if n_end == 1 or uy >= cos_w or -uy >= cos_w:  # open towards +dy or −dy
        if uy > 0:
            hi = reach
        else:
            lo = -reach
    return max(lo, -reach), min(hi, reach)


@jit
def vote_wedges(
    xs: FloatArray,
    ys: FloatArray,
    headings: FloatArray,
    bearings: FloatArray,
    rel: FloatArray,
    landmarks: FloatArray,
    frame_start: IntArray,
    params: FloatArray,
) -> tuple[IntArray, FloatArray]:  # pragma: no cover - jitted
    """`vote_kernel` over the grid ``xs × ys`` (position g = ix·len(ys) + iy, evenly spaced axes),
    visiting for each (heading, bearing, landmark) only the grid columns and rows of the wedge the
    screen can pass (the cone of the screen's half-angle about the bearing's direction, back from the
    landmark, within ``max_range``, widened by `SPAN_PAD`), and computing every visited cell's
    screen test, error, vote and cost exactly as `vote_kernel` does (same operations, same order of the
    cost sums): the same votes and costs, bit for bit. Needs ``tolerance + SCREEN_MARGIN < π/2``.
    One loop nest (over 80 lines) for the reason of `vote_kernel`.
    """
    tol = params[VoteParam.TOLERANCE]
    max_r2 = params[VoteParam.MAX_RANGE] * params[VoteParam.MAX_RANGE]
    fov = params[VoteParam.FOV]
    seen_r2 = params[VoteParam.SEEN_RANGE] * params[VoteParam.SEEN_RANGE]
    miss_weight = params[VoteParam.MISS_WEIGHT]
    n_h, nx, ny, k, m = headings.shape[0], xs.shape[0], ys.shape[0], bearings.shape[0], landmarks.shape[0]
    votes = np.zeros((n_h, nx * ny), dtype=np.intp)
    cost = np.zeros((n_h, nx * ny))
    best = np.empty(nx * ny)
    sin_screen = math.sin(tol + SCREEN_MARGIN)
    sin2 = sin_screen * sin_screen
    wide = tol + SCREEN_MARGIN + 1e-7  # the span's cone: wider than the screen's
    cos_w, sin_w = math.cos(wide), math.sin(wide)
    r2_span = max_r2 * (1.0 + 1e-9) + 1e-9
    y0 = ys[0]
    step = ys[1] - ys[0] if ny > 1 else 1.0
    n_frames = frame_start.shape[0] - 1 if miss_weight > 0 else 0
    for h in range(n_h):
        th0 = headings[h]
        c = math.cos(th0)
        s = math.sin(th0)
        for i in range(k):
            cu = math.cos(bearings[i] + th0 + rel[i, 2])
            su = math.sin(bearings[i] + th0 + rel[i, 2])
            th = th0 + rel[i, 2]
            best[:] = tol
            ox = c * rel[i, 0] - s * rel[i, 1]
            oy = s * rel[i, 0] + c * rel[i, 1]
            for j in range(m):
                ax = landmarks[j, 0] - ox  # the landmark seen from the grid pose g is at a − g
                ay = landmarks[j, 1] - oy
                for ix in range(nx):
                    lo, hi = _column_span(ax - xs[ix], cu, su, cos_w, sin_w, r2_span)
                    if lo > hi:
                        continue
                    # y = ay − dy: the rows inside [ay − hi, ay − lo] widened by SPAN_PAD
                    i0 = max(math.ceil((ay - hi - SPAN_PAD - y0) / step), 0) if ny > 1 else 0
                    i1 = min(math.floor((ay - lo + SPAN_PAD - y0) / step), ny - 1) if ny > 1 else 0
                    for iy in range(i0, i1 + 1):
                        px = xs[ix] + c * rel[i, 0] - s * rel[i, 1]
                        py = ys[iy] + s * rel[i, 0] + c * rel[i, 1]
                        dx = landmarks[j, 0] - px
                        dy = landmarks[j, 1] - py
                        if dx * dx + dy * dy > max_r2:
                            continue
                        cross = cu * dy - su * dx
                        if cu * dx + su * dy <= 0.0 or cross * cross > sin2 * (dx * dx + dy * dy):
                            continue
                        e = abs(wrap(bearings[i] - (math.atan2(dy, dx) - th)))
                        g = ix * ny + iy
                        if e < best[g]:
                            best[g] = e
            for g in range(nx * ny):
                if best[g] < tol:
                    votes[h, g] += 1
                cost[h, g] += best[g]
        if n_frames:
            for ix in range(nx):
                for iy in range(ny):
                    misses = count_misses(
                        xs[ix], ys[iy], c, s, th0, bearings, rel, landmarks, frame_start, tol, fov, seen_r2
                    )
                    votes[h, ix * ny + iy] -= round(miss_weight * misses)
    return votes, cost
