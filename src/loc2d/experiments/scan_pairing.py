"""Reference poses re-stamped onto the scans they belong to, found by identical ranges.

A corrected log (the Intel Research Lab's 910 corrected poses) and the raw log it was made from carry
the same scans, but not always the same stamps: the Intel bag's stamps come in bursts (scans 1 ms apart
after a gap of up to 2 s), so pairing a corrected pose with the raw scan nearest in time ties 178 of the
910 to the wrong scan. `paired_reference` ties each corrected pose to the raw scan with the same ranges
(`loc2d.experiments.global_reference.same_scans`) and returns the reference at that scan's stamp, so any
stamp-based comparison (`loc2d.estimation.metrics.pose_errors`) then pairs exactly.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from loc2d._typing import FloatArray
from loc2d.errors import InputError
from loc2d.experiments.global_reference import same_scans
from loc2d.io.records import LaserRecord

__all__ = ["PairedReference", "ScanKeys", "paired_reference"]


@dataclass(frozen=True, eq=False)
class ScanKeys:
    """What identifies a log's scans: ``stamps`` (N,) and each scan's ``ranges`` (N ragged arrays)."""

    stamps: FloatArray
    ranges: tuple[np.ndarray, ...]

    @classmethod
    def of(cls, records: Iterable[LaserRecord]) -> ScanKeys:
        """Keys of ``records`` (float32 ranges: the comparison tolerance is 1 mm)."""
        stamps: list[float] = []
        ranges: list[np.ndarray] = []
        for r in records:
            stamps.append(float(r.stamp))
            ranges.append(np.asarray(r.ranges, dtype=np.float32))
        return cls(np.asarray(stamps, dtype=np.float64), tuple(ranges))


@dataclass(frozen=True, eq=False)
class PairedReference:
    """Reference ``poses`` (M, 3) at the ``stamps`` (M,) of the log's scans they were paired with;
    ``n_reference`` corrected poses in all, ``n_unpaired`` of them without a scan of the same ranges
    (dropped)."""

    stamps: FloatArray
    poses: FloatArray
    n_reference: int
    n_unpaired: int


def paired_reference(
    scans: ScanKeys,
    ref_stamps: FloatArray,
    ref_poses: FloatArray,
    ref_ranges: Sequence[np.ndarray],
    *,
    window_s: float = 3.0,
) -> PairedReference:
    """Tie each reference pose (R,), (R, 3) with its scan's ``ref_ranges`` (R ragged) to the scan of
    ``scans`` with the same ranges stamped within ``window_s`` of it (after any time offset has been
    added to ``ref_stamps``), and re-stamp it with that scan's stamp."""
    t = np.asarray(ref_stamps, dtype=np.float64).reshape(-1)
    p = np.asarray(ref_poses, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] != t.shape[0] or len(ref_ranges) != t.shape[0]:
        raise InputError("reference stamps, poses and ranges must have the same length")
    want = [np.asarray(r, dtype=np.float32) for r in ref_ranges]
    idx = same_scans(scans.stamps, scans.ranges, t, want, window_s=window_s)
    ok = idx >= 0
    return PairedReference(scans.stamps[idx[ok]], p[ok], int(t.shape[0]), int(np.count_nonzero(~ok)))
