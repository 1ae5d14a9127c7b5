"""Reference makers for the global-localization evaluation: a dense reference at every scan from a
sparse corrected trajectory, start times spread over a log, and kidnap splices of a log.

- `dense_reference`: a corrected log (e.g. the Intel Research Lab's 910 corrected poses) gives the
  pose at a few stamps; between them the raw odometry is good over a second or two. The reference at
  scan k is the nearest corrected pose j in time, moved by the odometry from j's scan to k:
  ``ref_k = ref_j ⊕ (odo_j⁻¹ ⊕ odo_k)``, kept only where ``|t_k − t_j| ≤ max_gap``.
- `start_times`: N start stamps, one uniformly in each of N equal strata of the log (seeded), so the
  starts cover the whole log and are reproducible.
- `splice`: a kidnapping made from a log: the scans of ``[t_a − before, t_a)`` followed by those of
  ``[t_b, t_b + after)``, re-stamped to run on without a gap, and with the odometry of the second part
  re-based so that it continues the first part's odometry without a jump — the robot is carried to
  another place and its wheels say it did not move. Each spliced scan keeps its original stamp (for
  the reference).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.metrics import match_stamps
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import compose_poses, inverse_pose
from loc2d.io.records import LaserRecord

__all__ = [
    "DenseReference",
    "Splice",
    "dense_reference",
    "pose_error",
    "same_scans",
    "splice",
    "start_times",
]


@dataclass(frozen=True, eq=False)
class DenseReference:
    """A reference pose at scan stamps: ``stamps`` (N,), ``poses`` (N, 3), ``valid`` (N,) and, for each
    scan, the time to the corrected pose it was moved from, ``gap`` (N,) [s] (inf where invalid)."""

    stamps: FloatArray
    poses: FloatArray
    valid: np.ndarray
    gap: FloatArray

    def at(self, stamps: FloatArray, max_dt: float = 1e-3) -> tuple[FloatArray, np.ndarray]:
        """Reference poses (K, 3) at ``stamps`` (K,) and whether each exists."""
        idx, found = match_stamps(stamps, self.stamps, max_dt)
        ok = found & self.valid[idx]
        return self.poses[idx], np.asarray(ok)


def dense_reference(
    scan_stamps: FloatArray,
    scan_odometry: FloatArray,
    ref_stamps: FloatArray,
    ref_poses: FloatArray,
    *,
    max_dt: float = 0.02,
    max_gap: float = 2.0,
    anchors: IntArray | None = None,
) -> DenseReference:
    """The reference at every scan (see the module docstring). ``scan_*`` (N,), (N, 3); ``ref_*`` (R,),
    (R, 3); a corrected pose belongs to the scan within ``max_dt`` of its stamp, or, given ``anchors``
    (R,), to scan ``anchors[j]`` (−1: none; see `same_scans`)."""
    t = np.asarray(scan_stamps, dtype=np.float64).reshape(-1)
    odo = np.asarray(scan_odometry, dtype=np.float64).reshape(-1, 3)
    if odo.shape[0] != t.shape[0]:
        raise InputError("scan stamps and odometry must have the same length")
    if anchors is None:
        idx, found = match_stamps(ref_stamps, t, max_dt)
    else:
        a = np.asarray(anchors, dtype=np.intp).reshape(-1)
        idx, found = np.maximum(a, 0), a >= 0
    anchors = np.flatnonzero(found)
    n = t.shape[0]
    if anchors.size == 0:
        return DenseReference(t, np.zeros((n, 3)), np.zeros(n, dtype=bool), np.full(n, np.inf))
    a_scan = idx[anchors]
    order = np.argsort(t[a_scan], kind="stable")
    a_scan, a_ref = a_scan[order], np.asarray(ref_poses, dtype=np.float64)[anchors[order]]
    a_t = t[a_scan]
    hi = np.clip(np.searchsorted(a_t, t), 0, a_t.size - 1)
    lo = np.clip(hi - 1, 0, a_t.size - 1)
    near = np.where(np.abs(a_t[lo] - t) <= np.abs(a_t[hi] - t), lo, hi)
    gap = np.abs(a_t[near] - t)
    moved = compose_poses(inverse_pose(odo[a_scan[near]]), odo)
    poses = compose_poses(a_ref[near], moved)
    poses[:, 2] = wrap_angle(poses[:, 2])
    valid = gap <= max_gap
    return DenseReference(t, poses, valid, np.where(valid, gap, np.inf))


def same_scans(
    scan_stamps: FloatArray, scan_ranges: Sequence[np.ndarray], ref_stamps: FloatArray,
    ref_ranges: Sequence[np.ndarray], *, window_s: float = 3.0, tol: float = 1e-3,
) -> IntArray:  # fmt: skip
    """For each reference scan (R,) the index of the log's scan with the same ranges (median absolute
    difference ≤ ``tol``) among those stamped within ``window_s``, −1 where none. A log whose stamps come
    in bursts (the Intel bag: scans 1 ms apart after a gap) pairs some reference poses with the wrong
    scan when matched by stamp alone."""
    t = np.asarray(scan_stamps, dtype=np.float64)
    order = np.argsort(t, kind="stable")
    ts = t[order]
    out = np.full(len(ref_stamps), -1, dtype=np.intp)
    for j, tj in enumerate(np.asarray(ref_stamps, dtype=np.float64)):
        want = np.asarray(ref_ranges[j], dtype=np.float64)
        lo, hi = np.searchsorted(ts, [tj - window_s, tj + window_s])
        best_d = tol
        for k in order[lo:hi]:
            got = np.asarray(scan_ranges[int(k)], dtype=np.float64)
            n = min(got.size, want.size)
            d = float(np.median(np.abs(got[:n] - want[:n]))) if n else np.inf
            if d <= best_d:
                out[j], best_d = int(k), d
    return out


def pose_error(estimate: FloatArray, reference: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Position error [m] and absolute heading error [rad] of poses (..., 3)."""
    e = np.asarray(estimate, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    return (
        np.asarray(np.hypot(e[..., 0] - r[..., 0], e[..., 1] - r[..., 1])),
        np.asarray(np.abs(wrap_angle(e[..., 2] - r[..., 2]))),
    )


def start_times(first: float, last: float, n: int, rng: np.random.Generator) -> FloatArray:
    """``n`` start stamps in ``[first, last)``, one uniformly in each of ``n`` equal strata, sorted."""
    if n < 1:
        raise InputError(f"the number of starts must be ≥ 1, got {n}")
    if not last > first:
        raise InputError(f"the log is too short for the evaluation window ({first:.1f}..{last:.1f} s)")
    width = (last - first) / n
    return np.asarray(first + width * (np.arange(n) + rng.uniform(0.0, 1.0, n)))


@dataclass(frozen=True, eq=False)
class Splice:
    """Spliced scans with, for each, its original stamp (N,) and the index of the first scan after the
    jump."""

    records: tuple[LaserRecord, ...]
    original_stamps: FloatArray
    jump: int


def splice(
    records: Sequence[LaserRecord], stamps: FloatArray, t_a: float, t_b: float, before: float, after: float
) -> Splice:
    """Cut ``[t_a − before, t_a)`` and ``[t_b, t_b + after)`` out of ``records`` (with stamps (N,)) and
    join them as one kidnapping (see the module docstring)."""
    s = np.asarray(stamps, dtype=np.float64)
    part_a: IntArray = np.flatnonzero((s >= t_a - before) & (s < t_a))
    part_b: IntArray = np.flatnonzero((s >= t_b) & (s < t_b + after))
    if part_a.size < 2 or part_b.size < 1:
        raise InputError(f"no scans to splice at {t_a:.1f} s → {t_b:.1f} s")
    last_a = records[int(part_a[-1])]
    first_b = records[int(part_b[0])]
    if last_a.pose_odometry is None or first_b.pose_odometry is None:
        raise InputError("a kidnap splice needs odometry poses in the log")
    dt = float(s[part_a[-1]] - s[part_a[-2]])
    shift = float(s[part_a[-1]]) + dt - float(s[part_b[0]])
    rebase = compose_poses(last_a.pose_odometry, inverse_pose(first_b.pose_odometry))
    out = [records[int(i)] for i in part_a]
    for i in part_b:
        rec = records[int(i)]
        odo = compose_poses(rebase, rec.pose_odometry) if rec.pose_odometry is not None else None
        if odo is not None:
            odo[2] = float(wrap_angle(odo[2]))
        out.append(replace(rec, stamp=rec.stamp + shift, pose_odometry=odo))
    orig = np.concatenate([s[part_a], s[part_b]])
    return Splice(tuple(out), orig, int(part_a.size))
