"""Scoring one run of a localizer that starts without a pose (or is kidnapped) against a reference.

A *trace* is what a method produced over a window of scans: per scan its stamp, pose, status (the
integrity vocabulary of DESIGN.md) and protection radius, plus the CPU seconds of each global attempt.
`score_window` turns a trace and the reference poses at its scans into:

- **correct lock**: the first scan that is ``tracking`` within ``correct_m`` / ``correct_deg`` of the
  reference and from which, for ``hold_s`` seconds, every ``tracking`` scan with a reference stays
  within those bounds and at least ``hold_share`` of the scans are ``tracking``. The time to lock is
  counted in log time from the window's first scan (or from the kidnap, for a kidnap window).
- **wrong lock**: any scan ``tracking`` while more than ``wrong_m`` or ``wrong_deg`` off (``wrong_lock``),
  and the same for the position alone (``wrong_lock_position``); in a kidnap window the scans from the
  jump to the first that is not ``tracking`` are the detection delay (``left_tracking_s``), not a lock.
- the errors of the ``tracking`` scans after the lock; the share of scans per status; the share of
  ``tracking`` scans whose position error exceeds their protection radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from loc2d._typing import FloatArray
from loc2d.errors import InputError
from loc2d.experiments.global_reference import pose_error

__all__ = ["STATUSES", "LockCriteria", "Trace", "WindowScore", "score_window"]

#: The integrity vocabulary (DESIGN.md), in this order in every table.
STATUSES = ("initializing", "tracking", "degraded", "lost", "ambiguous")


@dataclass(frozen=True)
class LockCriteria:
    """What counts as a correct lock, a wrong lock and a success (defaults: the Intel goals)."""

    correct_m: float = 0.3
    correct_deg: float = 5.0
    wrong_m: float = 1.0
    wrong_deg: float = 10.0
    hold_s: float = 5.0
    hold_share: float = 0.9
    within_s: float = 30.0
    leave_s: float = 2.0

    def __post_init__(self) -> None:
        for key in ("correct_m", "correct_deg", "wrong_m", "wrong_deg", "hold_s", "within_s", "leave_s"):
            v = float(getattr(self, key))
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"lock criterion {key} must be positive, got {v}")
        if not 0.0 < self.hold_share <= 1.0:
            raise InputError(f"lock criterion hold_share must be in (0, 1], got {self.hold_share}")


@dataclass(frozen=True, eq=False)
class Trace:
    """A method's output over a window: ``stamps`` (N,), ``poses`` (N, 3), ``status`` (N,) strings,
    ``protection`` (N,) [m], the CPU seconds of each global attempt ``global_cpu`` (G,) and of the
    whole window ``cpu`` [s]."""

    stamps: FloatArray
    poses: FloatArray
    status: np.ndarray
    protection: FloatArray
    global_cpu: FloatArray = field(default_factory=lambda: np.zeros(0))
    cpu: float = 0.0

    def __len__(self) -> int:
        return int(self.stamps.shape[0])


@dataclass(frozen=True, eq=False)
class WindowScore:
    """The score of one window (see the module docstring); ``lock_time`` is inf without a lock."""

    locked: bool
    lock_time: float
    wrong_lock: bool
    wrong_lock_position: bool
    left_tracking_s: float
    errors_m: FloatArray
    errors_deg: FloatArray
    status_share: dict[str, float]
    exceed_share: float
    n_tracking_checked: int


def _hold_ok(i: int, t: FloatArray, trk: np.ndarray, good: np.ndarray, has: np.ndarray,
             crit: LockCriteria) -> bool:  # fmt: skip
    sel = slice(i, int(np.searchsorted(t, t[i] + crit.hold_s, side="right")))
    if float(np.mean(trk[sel])) < crit.hold_share:
        return False
    checked = trk[sel] & has[sel]
    return bool(np.all(good[sel][checked]))


def score_window(
    trace: Trace,
    ref_poses: FloatArray,
    ref_ok: np.ndarray,
    criteria: LockCriteria | None = None,
    *,
    origin: int = 0,
) -> WindowScore:
    """Score ``trace`` against the reference poses (N, 3) that exist where ``ref_ok`` (N,).

    ``origin``: the scan the clock starts at (0 for a global start, the first scan after the jump for
    a kidnap); a lock must come at or after it, and ``left_tracking_s`` is the log time from it to the
    first scan that is not ``tracking`` (inf if none).
    """
    crit = criteria or LockCriteria()
    n = len(trace)
    if ref_poses.shape != (n, 3) or ref_ok.shape != (n,):
        raise InputError("the reference must have one pose per scan of the trace")
    t = np.asarray(trace.stamps, dtype=np.float64)
    status = np.asarray(trace.status).astype(str)
    trk = status == "tracking"
    has = np.asarray(ref_ok, dtype=bool)
    d, h = pose_error(trace.poses, ref_poses)
    h_deg = np.degrees(h)
    good = (d <= crit.correct_m) & (h_deg <= crit.correct_deg)
    far = has & (d > crit.wrong_m)
    bad = far | (has & (h_deg > crit.wrong_deg))
    lock = -1
    for i in np.flatnonzero(trk & has & good):
        if i >= origin and _hold_ok(int(i), t, trk, good, has, crit):
            lock = int(i)
            break
    t0 = float(t[origin]) if n else 0.0
    lock_time = float(t[lock]) - t0 if lock >= 0 else math.inf
    after = np.flatnonzero(~trk[origin:])
    left = float(t[origin + after[0]]) - t0 if after.size else math.inf
    judged = np.ones(n, dtype=bool)
    if origin > 0:  # the detection delay after a kidnap is not a lock
        judged[origin : origin + (int(after[0]) if after.size else n)] = False
    post = np.zeros(n, dtype=bool)
    if lock >= 0:
        post[lock:] = True
    sel = post & trk & has
    checked = trk & has
    prot = np.asarray(trace.protection, dtype=np.float64)
    exceed = float(np.mean(d[checked] > prot[checked])) if checked.any() else 0.0
    share = {s: float(np.mean(status == s)) if n else 0.0 for s in STATUSES}
    return WindowScore(
        locked=lock >= 0 and lock_time <= crit.within_s,
        lock_time=lock_time,
        wrong_lock=bool(np.any(trk & bad & judged)),
        wrong_lock_position=bool(np.any(trk & far & judged)),
        left_tracking_s=left,
        errors_m=np.asarray(d[sel]),
        errors_deg=np.asarray(h_deg[sel]),
        status_share=share,
        exceed_share=exceed,
        n_tracking_checked=int(checked.sum()),
    )
