"""The set-membership tracker fed with self-calibrated dead reckoning.

The events are cut into chunks of ``chunk`` seconds. Before a chunk its increments are corrected by
the heading-bias box (`loc2d.estimation.odometry_calibration.HeadingBiasBox`, valid over the whole
chunk) and their heading bounds replaced by what the box backs (eq. (C3) there). After the chunk, a
set at its last event is an anchor; with the anchors ``baselines`` seconds earlier it gives the
strips (C2) that contract the box. A re-initialisation (or a loss) resets the box and forgets the
anchors: the sets before it may not have contained the truth. Where the sets come from
(`CalibrationSource`):

- ``reference``: a second tracker on the raw dead reckoning (valid sets too, and causal: the box
  before a chunk uses only its sets before the chunk); the output tracker then runs once over the
  calibrated increments. Twice the tracker's work, nothing else changes.
- ``chunked``: the output tracker's own sets, `track` run chunk by chunk carrying the set. Its
  temporal test keeps reference bearings within one `track` call, so the first sweep of a chunk is
  not confirmed by the last of the previous one (a few per cent of the events at ``chunk`` = 1 s).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.odometry_calibration import (
    HeadingBiasBounds,
    HeadingBiasBox,
    IncrementSums,
    bias_strip,
    calibrate_increments,
)
from loc2d.estimation.set_membership import EventStatus, Reinitializer, TrackerConfig, TrackResult, track
from loc2d.maps.landmarks import LandmarkMap
from loc2d.sets.ellipsoid import Ellipsoid

__all__ = ["CalibratedTrack", "CalibrationConfig", "CalibrationSource", "track_calibrated"]


class CalibrationSource(StrEnum):
    """Whose sets calibrate the dead reckoning (`CalibrationConfig.source`)."""

    REFERENCE = "reference"  # a second tracker on the raw dead reckoning
    CHUNKED = "chunked"  # the output tracker's own, run chunk by chunk


@dataclass(frozen=True)
class CalibrationConfig:
    """Settings of the online heading calibration (JSON key ``calibration``).

    Attributes
    ----------
    bounds : HeadingBiasBounds
        Prior bounds of the heading biases and their rates.
    chunk : float
        Tracker chunk between calibration updates [s].
    baselines : tuple of float
        Strips from the anchor at least this long ago, for each value [s].
    max_heading_width : float
        Anchors only from sets whose heading half-width is at most this [rad] (wider ones give
        strips that contract nothing).
    source : {"reference", "chunked"}
        Whose sets calibrate (see the module docstring).
    """

    bounds: HeadingBiasBounds
    chunk: float = 1.0
    baselines: tuple[float, ...] = (1.0, 2.0, 4.0)
    max_heading_width: float = math.radians(1.0)
    source: CalibrationSource = CalibrationSource.REFERENCE

    def __post_init__(self) -> None:
        if self.source not in tuple(CalibrationSource):
            raise InputError(f"calibration.source must be 'reference' or 'chunked', got {self.source!r}")
        if not (math.isfinite(self.chunk) and self.chunk > 0):
            raise InputError(f"calibration.chunk must be positive, got {self.chunk}")
        if not self.baselines or not all(math.isfinite(b) and b > 0 for b in self.baselines):
            raise InputError("calibration.baselines must be positive durations")
        if not (math.isfinite(self.max_heading_width) and self.max_heading_width > 0):
            raise InputError("calibration.max_heading_width must be positive")


@dataclass(frozen=True, eq=False)
class CalibratedTrack:
    """The tracker's output (`TrackResult`) and the calibration's history.

    ``stamps`` (U,) update instants; ``lo``/``hi`` (U, 2) the box of (β, δ) after each update;
    ``resets`` the number of empty intersections; ``strips`` the number of strips used.
    """

    track: TrackResult
    stamps: FloatArray
    lo: FloatArray
    hi: FloatArray
    resets: int
    strips: int


@dataclass
class _Anchors:
    events: list[int] = field(default_factory=list)
    stamps: list[float] = field(default_factory=list)
    headings: list[tuple[float, float]] = field(default_factory=list)

    def clear(self) -> None:
        self.events.clear()
        self.stamps.clear()
        self.headings.clear()


def _chunks(stamps: FloatArray, chunk: float) -> IntArray:
    """Chunk starts (event indices): where the stamps cross multiples of ``chunk`` after the first."""
    k = np.floor((stamps - stamps[0]) / chunk).astype(np.int64)
    return np.concatenate([[0], np.flatnonzero(np.diff(k) > 0) + 1]).astype(np.intp)


def track_calibrated(
    initial: Ellipsoid,
    bearings: ArrayLike,
    increments: ArrayLike,
    shape_increments: ArrayLike,
    landmark_map: LandmarkMap,
    bound_alpha: float,
    *,
    stamps: ArrayLike,
    calibration: CalibrationConfig,
    config: TrackerConfig | None = None,
    reinitialize: Reinitializer | None = None,
) -> CalibratedTrack:
    """`track` (same arguments, ``stamps`` required) with the heading increments self-calibrated.

    ``reinitialize(k)`` gets global event indices and may return a set valid after an event beyond
    the current chunk; the events between are marked skipped as `track` does.
    """
    alphas = np.ascontiguousarray(bearings, dtype=np.float64).reshape(-1)
    t = np.ascontiguousarray(stamps, dtype=np.float64).reshape(-1)
    dz = np.ascontiguousarray(increments, dtype=np.float64)
    cd = np.ascontiguousarray(shape_increments, dtype=np.float64)
    k_all = alphas.size
    if t.shape != (k_all,) or dz.shape != (k_all, 3) or cd.shape != (k_all, 3, 3):
        raise InputError(f"track_calibrated: stamps ({k_all},), increments ({k_all}, 3) and shapes "
                         f"({k_all}, 3, 3) expected, got {t.shape}, {dz.shape}, {cd.shape}")  # fmt: skip
    if k_all == 0 or np.any(np.diff(t) < 0):
        raise InputError("track_calibrated: needs events with non-decreasing stamps")
    sums = IncrementSums.build(dz, cd, t)
    cal = calibration
    if cal.source == CalibrationSource.REFERENCE:
        return _from_reference(initial, alphas, dz, cd, t, sums, landmark_map, bound_alpha, cal, config,
                               reinitialize)  # fmt: skip
    box = HeadingBiasBox(cal.bounds, float(t[0]))
    out_c, out_p = np.zeros((k_all, 3)), np.zeros((k_all, 3, 3))
    out_s, out_l, out_cm = np.zeros(k_all, dtype=np.intp), np.full(k_all, -1, dtype=np.intp), np.zeros(k_all)
    hist_t: list[float] = []
    hist_lo: list[FloatArray] = []
    hist_hi: list[FloatArray] = []
    anchors = _Anchors()
    reinits: list[int] = []
    n_strips = 0
    state = initial
    starts = [*list(_chunks(t, cal.chunk)), k_all]
    ci, a = 0, 0
    while a < k_all:
        while starts[ci + 1] <= a:
            ci += 1
        b = starts[ci + 1]
        est, eps = box.estimate(float(t[b - 1]))
        dz_c, cd_c = calibrate_increments(dz[a:b], cd[a:b], est, eps, cal.bounds.noise_turn)
        pending: list[tuple[int, Ellipsoid, int]] = []

        def local(k: int, a: int = a, b: int = b, pending: list[tuple[int, Ellipsoid, int]] = pending
                  ) -> tuple[Ellipsoid, int] | None:  # fmt: skip
            if reinitialize is None or pending:
                return None
            res = reinitialize(a + k)
            if res is None:
                return None
            if res[1] < b:
                return res[0], res[1] - a
            pending.append((a + k, res[0], res[1]))
            return None

        sub = track(state, alphas[a:b], dz_c, cd_c, landmark_map, bound_alpha, stamps=t[a:b], config=config,
                    reinitialize=local)  # fmt: skip
        for dst, src in ((out_c, sub.centers), (out_p, sub.shapes), (out_s, sub.status),
                         (out_l, sub.landmarks), (out_cm, sub.cm)):  # fmt: skip
            dst[a:b] = src
        reinits += [a + k for k in sub.reinit_events]
        if sub.reinit_events or pending or np.any(sub.status == EventStatus.LOST):
            box.reset(float(t[b - 1]))
            anchors.clear()
        if pending:
            stop, new_set, after = pending[0]
            if not (stop <= after < k_all):
                raise InputError(f"reinitialize returned event index {after}, expected {stop}…{k_all - 1}")
            c_new, p_new = np.asarray(new_set.center), np.asarray(new_set.shape)
            out_c[stop + 1 : after + 1] = c_new
            out_p[stop + 1 : after + 1] = p_new
            out_s[stop + 1 : after] = EventStatus.SKIPPED
            out_l[stop + 1 : after + 1] = -1
            out_s[after] = EventStatus.REINITIALIZED
            reinits.append(after)
            state, a = new_set, after + 1
            continue
        last = b - 1
        state = _set_after(sub, last - a)
        n_strips += _update(box, anchors, sums, last, state, cal)
        hist_t.append(float(t[last]))
        hist_lo.append(box.lo.copy())
        hist_hi.append(box.hi.copy())
        a = b
    res = TrackResult(out_c, out_p, out_s, out_l, out_cm, tuple(reinits))
    shape2 = (len(hist_t), 2)
    return CalibratedTrack(res, np.asarray(hist_t), np.asarray(hist_lo).reshape(shape2),
                           np.asarray(hist_hi).reshape(shape2), box.resets, n_strips)  # fmt: skip


def _from_reference(
    initial: Ellipsoid,
    alphas: FloatArray,
    dz: FloatArray,
    cd: FloatArray,
    t: FloatArray,
    sums: IncrementSums,
    landmark_map: LandmarkMap,
    bound_alpha: float,
    cal: CalibrationConfig,
    config: TrackerConfig | None,
    reinitialize: Reinitializer | None,
) -> CalibratedTrack:
    """``source="reference"``: the box from a tracker on the raw increments, then one output run."""
    ref = track(initial, alphas, dz, cd, landmark_map, bound_alpha, stamps=t, config=config,
                reinitialize=reinitialize)  # fmt: skip
    bad = np.isin(ref.status, (EventStatus.LOST, EventStatus.REINITIALIZED))
    for k in ref.reinit_events:  # the events before a re-initialisation carry its (later) set
        j = k - 1
        while j >= 0 and ref.status[j] == EventStatus.SKIPPED:
            bad[j] = True
            j -= 1
    n_bad = np.concatenate([[0], np.cumsum(bad)])
    box = HeadingBiasBox(cal.bounds, float(t[0]))
    anchors = _Anchors()
    est = np.zeros((t.size, 2))
    eps = np.zeros((t.size, 2))
    starts = [*_chunks(t, cal.chunk), t.size]
    hist_t: list[float] = []
    hist_lo: list[FloatArray] = []
    hist_hi: list[FloatArray] = []
    n_strips = 0
    for a, b in itertools.pairwise(starts):
        est[a:b], eps[a:b] = box.estimate(float(t[b - 1]))
        if n_bad[b] > n_bad[a]:  # the reference was lost here: its sets may not hold the truth
            box.reset(float(t[b - 1]))
            anchors.clear()
        else:
            n_strips += _update(box, anchors, sums, b - 1, _set_after(ref, b - 1), cal)
        hist_t.append(float(t[b - 1]))
        hist_lo.append(box.lo.copy())
        hist_hi.append(box.hi.copy())
    dz_c, cd_c = calibrate_increments(dz, cd, est, eps, cal.bounds.noise_turn)
    out = track(initial, alphas, dz_c, cd_c, landmark_map, bound_alpha, stamps=t, config=config,
                reinitialize=reinitialize)  # fmt: skip
    shape2 = (len(hist_t), 2)
    return CalibratedTrack(out, np.asarray(hist_t), np.asarray(hist_lo).reshape(shape2),
                           np.asarray(hist_hi).reshape(shape2), box.resets, n_strips)  # fmt: skip


def _set_after(sub: TrackResult, k: int) -> Ellipsoid:
    c, p = sub.centers[k], sub.shapes[k]
    try:
        return Ellipsoid(c, p)
    except InputError:  # saturated: the tracker goes on from an unbounded set
        return Ellipsoid.unbounded(c)


def _update(
    box: HeadingBiasBox,
    anchors: _Anchors,
    sums: IncrementSums,
    j: int,
    state: Ellipsoid,
    cal: CalibrationConfig,
) -> int:
    """Advance the box to event j, add the set after j as an anchor, contract with its strips."""
    t_j = float(sums.stamps[j])
    box.advance(t_j)
    p = np.asarray(state.shape)
    h = math.sqrt(p[2, 2]) if np.isfinite(p[2, 2]) else math.inf
    if not h <= cal.max_heading_width:
        return 0
    head_j = (float(state.center[2]), h)
    used = 0
    for base in cal.baselines:
        i = int(np.searchsorted(anchors.stamps, t_j - base, side="right")) - 1
        if i < 0:
            continue
        strip = bias_strip(sums, anchors.events[i], j, anchors.headings[i], head_j, cal.bounds)
        used += 1
        if not box.contract(*strip):
            anchors.clear()
            break
    anchors.events.append(j)
    anchors.stamps.append(t_j)
    anchors.headings.append(head_j)
    return used
