"""The global-localization evaluation: many starts without a pose, and kidnappings, on one log.

For each method (a `Runner`: a function from a window of scans and an optional prior to a `Trace`):

- **global starts**: ``starts`` start stamps spread over the log (`start_times`, seeded); each run
  sees the scans of ``[t_s, t_s + window_s)`` and no pose;
- **kidnaps**: ``kidnaps`` splices (`splice`): ``before_s`` of log starting from the reference pose
  (a tracking robot), then a jump to a random other time of the log, ``after_s`` more;

and scores each window against the dense reference (`dense_reference`, `score_window`). The log is
read once into memory (a few tens of MB for an hour of a 180-beam scanner).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from loc2d._progress import Progress, track
from loc2d._result import Table
from loc2d._rng import as_generator
from loc2d._typing import FloatArray
from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian
from loc2d.experiments.global_reference import (
    DenseReference,
    dense_reference,
    same_scans,
    splice,
    start_times,
)
from loc2d.experiments.global_reference_fit import RegistrationConfig, register_reference
from loc2d.experiments.global_scoring import STATUSES, LockCriteria, Trace, WindowScore, score_window
from loc2d.io.records import LaserRecord
from loc2d.maps.linemap import LineMap

__all__ = [
    "EvalWindows",
    "GlobalEvalResult",
    "MethodScores",
    "Runner",
    "evaluate_methods",
    "reference_for",
]

#: A method under test: (scans of one window, prior or None) -> its trace over the window.
Runner = Callable[[Sequence[LaserRecord], Gaussian | None], Trace]


@dataclass(frozen=True)
class EvalWindows:
    """How the windows are drawn (log seconds).

    Attributes
    ----------
    starts : number of global starts; window_s : the log time each start sees
    kidnaps : number of kidnap splices; before_s, after_s : log time before and after the jump
    min_jump_m : the place jumped to is at least this far from the place left
    prior_sigma_xy, prior_sigma_deg : the prior given at the start of a kidnap window (the robot was
        tracking there)
    """

    starts: int = 200
    window_s: float = 60.0
    kidnaps: int = 100
    before_s: float = 20.0
    after_s: float = 40.0
    min_jump_m: float = 5.0
    prior_sigma_xy: float = 0.1
    prior_sigma_deg: float = 3.0

    def __post_init__(self) -> None:
        if self.starts < 0 or self.kidnaps < 0:
            raise InputError("--starts and --kidnaps must be ≥ 0")
        for key in ("window_s", "before_s", "after_s", "prior_sigma_xy", "prior_sigma_deg"):
            v = float(getattr(self, key))
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{key} must be positive, got {v}")


def _pct(a: FloatArray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else math.nan


@dataclass(frozen=True, eq=False)
class MethodScores:
    """One method's scores: per start and per kidnap (`WindowScore`), global-attempt CPU times [s] and
    CPU seconds per scan."""

    name: str
    starts: tuple[WindowScore, ...]
    kidnaps: tuple[WindowScore, ...]
    global_cpu: FloatArray
    cpu_per_scan: float
    criteria: LockCriteria = field(default_factory=LockCriteria)

    def summary(self) -> dict[str, Any]:
        s: dict[str, Any] = {"method": self.name, "cpu_per_scan_ms": 1e3 * self.cpu_per_scan}
        if self.starts:
            lock = np.array([w.lock_time for w in self.starts if w.locked])
            err = np.concatenate([w.errors_m for w in self.starts])
            deg = np.concatenate([w.errors_deg for w in self.starts])
            checked = np.array([w.n_tracking_checked for w in self.starts], dtype=float)
            exceed = np.array([w.exceed_share for w in self.starts])
            s.update({
                "starts": len(self.starts),
                "success_rate": float(np.mean([w.locked for w in self.starts])),
                "wrong_lock_rate": float(np.mean([w.wrong_lock for w in self.starts])),
                "wrong_lock_position_rate": float(np.mean([w.wrong_lock_position for w in self.starts])),
                "time_to_lock_median_s": _pct(lock, 50),
                "time_to_lock_p90_s": _pct(lock, 90),
                "global_attempt_cpu_median_ms": 1e3 * _pct(self.global_cpu, 50),
                "global_attempts": int(self.global_cpu.size),
                "tracking_error_median_m": _pct(err, 50),
                "tracking_error_p95_m": _pct(err, 95),
                "tracking_heading_median_deg": _pct(deg, 50),
                "exceed_protection_share": float(np.sum(exceed * checked) / max(checked.sum(), 1.0)),
                "status_share": {
                    st: float(np.mean([w.status_share[st] for w in self.starts])) for st in STATUSES
                },
            })  # fmt: skip
        if self.kidnaps:
            leave = np.array([w.left_tracking_s for w in self.kidnaps])
            s.update({
                "kidnaps": len(self.kidnaps),
                "kidnap_left_tracking_rate": float(np.mean(leave <= self.criteria.leave_s)),
                "kidnap_recovered_rate": float(np.mean([w.locked for w in self.kidnaps])),
                "kidnap_wrong_lock_rate": float(np.mean([w.wrong_lock for w in self.kidnaps])),
                "kidnap_wrong_lock_position_rate": float(
                    np.mean([w.wrong_lock_position for w in self.kidnaps])
                ),
            })  # fmt: skip
        return s


@dataclass(frozen=True, eq=False)
class GlobalEvalResult:
    """Scores per method, with the windows drawn and the seed."""

    methods: tuple[MethodScores, ...]
    windows: EvalWindows
    seed: int
    n_scans: int

    def summary(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "n_scans": self.n_scans,
            "windows": {k: getattr(self.windows, k) for k in self.windows.__dataclass_fields__},
            "methods": {m.name: m.summary() for m in self.methods},
        }

    def tables(self) -> tuple[Table, ...]:
        sums = [m.summary() for m in self.methods]
        keys = [
            ("success_rate", "correct lock within 30 s"),
            ("wrong_lock_rate", "wrong lock (> 1 m or > 10°)"),
            ("wrong_lock_position_rate", "wrong lock (> 1 m)"),
            ("time_to_lock_median_s", "time to lock median [s]"),
            ("time_to_lock_p90_s", "time to lock p90 [s]"),
            ("global_attempt_cpu_median_ms", "CPU per global attempt median [ms]"),
            ("tracking_error_median_m", "tracking error median [m]"),
            ("tracking_error_p95_m", "tracking error p95 [m]"),
            ("tracking_heading_median_deg", "tracking heading error median [deg]"),
            ("exceed_protection_share", "error > protection while tracking"),
            ("kidnap_left_tracking_rate", "kidnap: left tracking within 2 s"),
            ("kidnap_recovered_rate", "kidnap: correct again within 30 s"),
            ("kidnap_wrong_lock_rate", "kidnap: wrong lock after detection"),
            ("kidnap_wrong_lock_position_rate", "kidnap: wrong lock (> 1 m) after detection"),
            ("cpu_per_scan_ms", "CPU per scan [ms]"),
        ]
        rows = [(label, *[s.get(k, "") for s in sums]) for k, label in keys]
        for st in STATUSES:
            rows.append((f"time {st}", *[s.get("status_share", {}).get(st, "") for s in sums]))
        return (Table.of("Global localization", ["figure", *[m.name for m in self.methods]], rows),)


def _window(recs: Sequence[LaserRecord], t: FloatArray, t0: float, t1: float) -> list[LaserRecord]:
    lo, hi = np.searchsorted(t, [t0, t1])
    return list(recs[int(lo) : int(hi)])


def _kidnap_pairs(
    t: FloatArray, ref: DenseReference, w: EvalWindows, rng: np.random.Generator
) -> list[tuple[float, float]]:
    """(t_a, t_b) pairs: leave a referenced place at t_a, arrive at t_b at least min_jump_m away."""
    lo, hi = t[0] + w.before_s, t[-1] - w.after_s
    pairs: list[tuple[float, float]] = []
    for ta in start_times(lo, hi, w.kidnaps, rng) if w.kidnaps else []:
        pa, oka = ref.at(np.array([ta]), max_dt=1.0)
        for _ in range(200):
            tb = float(rng.uniform(lo, hi))
            pb, okb = ref.at(np.array([tb]), max_dt=1.0)
            if oka[0] and okb[0] and float(np.hypot(*(pb[0, :2] - pa[0, :2]))) >= w.min_jump_m:
                pairs.append((float(ta), tb))
                break
    return pairs


def evaluate_methods(
    records: Sequence[LaserRecord],
    reference: DenseReference,
    runners: Mapping[str, Runner],
    windows: EvalWindows,
    *,
    criteria: LockCriteria | None = None,
    seed: int = 0,
    progress: Progress | None = None,
    warm_up: bool = True,
) -> GlobalEvalResult:
    """Run every method on the same windows (drawn once from ``seed``) and score them; with
    ``warm_up``, after one unscored run of each method without a prior on the log's first 60 scans,
    so that no kernel compilation or cache loading is timed."""
    crit = criteria or LockCriteria()
    if not records:
        raise InputError("the log has no laser scans")
    # the records stay in the log's order (a bag's header.seq); a stamp that jumps back is a glitch
    # (the Intel bag has hundreds), so windows are cut on the running maximum, never by re-sorting
    raw = np.array([r.stamp for r in records])
    t = np.maximum.accumulate(raw)
    rng = as_generator(seed)
    starts = (
        start_times(float(t[0]), float(t[-1]) - windows.window_s, windows.starts, rng)
        if windows.starts
        else np.zeros(0)
    )
    pairs = _kidnap_pairs(t, reference, windows, rng)
    sig = np.diag([windows.prior_sigma_xy**2] * 2 + [math.radians(windows.prior_sigma_deg) ** 2])
    jobs: list[tuple[str, Any]] = [("start", float(s)) for s in starts] + [("kidnap", p) for p in pairs]
    scores: dict[str, tuple[list[WindowScore], list[WindowScore], list[FloatArray], list[float]]] = {
        name: ([], [], [], [0.0, 0.0]) for name in runners
    }
    for runner in runners.values() if warm_up else ():  # unscored: kernels compiled or loaded first
        runner(records[: min(len(records), 60)], None)
    for kind, job in track(jobs, progress, total=len(jobs), desc="global evaluation"):
        if kind == "start":
            win = _window(records, t, job, job + windows.window_s)
            stamps_ref = np.array([r.stamp for r in win])
            prior, origin = None, 0
        else:
            sp = splice(records, raw, job[0], job[1], windows.before_s, windows.after_s)
            win, stamps_ref, origin = list(sp.records), sp.original_stamps, sp.jump
            p0, ok0 = reference.at(stamps_ref[:1], max_dt=1e-3)
            if not ok0[0]:
                continue
            prior = Gaussian(p0[0].copy(), sig)
        if len(win) < 2:
            continue
        ref_p, ref_ok = reference.at(stamps_ref, max_dt=1e-3)
        for name, runner in runners.items():
            trace = runner(win, prior)
            sc = score_window(trace, ref_p, ref_ok, crit, origin=origin)
            acc = scores[name]
            (acc[0] if kind == "start" else acc[1]).append(sc)
            acc[2].append(np.asarray(trace.global_cpu, dtype=np.float64))
            acc[3][0] += trace.cpu
            acc[3][1] += len(trace)
    methods = tuple(
        MethodScores(
            name,
            tuple(a[0]),
            tuple(a[1]),
            np.concatenate(a[2]) if a[2] else np.zeros(0),
            a[3][0] / max(a[3][1], 1.0),
            crit,
        )
        for name, a in scores.items()
    )
    return GlobalEvalResult(methods, windows, seed, len(records))


def reference_for(records: Sequence[LaserRecord], ref_stamps: FloatArray, ref_poses: FloatArray,
                  *, max_dt: float = 0.02, max_gap: float = 2.0,
                  ref_ranges: Sequence[np.ndarray] | None = None, line_map: LineMap | None = None,
                  registration: RegistrationConfig | None = None) -> DenseReference:  # fmt: skip
    """The dense reference at ``records``' stamps (records need odometry poses); with the reference's
    own scans ``ref_ranges`` each corrected pose is tied to the record with the same ranges
    (`same_scans`) instead of the nearest stamp; with ``line_map`` every scan is then registered to
    the map (`register_reference`: the odometry between a scan and its corrected pose can be degrees
    off in turns), and scans that do not register have no reference."""
    if any(r.pose_odometry is None for r in records):
        raise InputError("the global evaluation needs odometry poses with the scans")
    t = np.array([r.stamp for r in records])
    odo = np.array([r.pose_odometry for r in records])
    anchors = None
    if ref_ranges is not None:
        anchors = same_scans(t, [r.ranges for r in records], ref_stamps, ref_ranges)
    ref = dense_reference(t, odo, ref_stamps, ref_poses, max_dt=max_dt, max_gap=max_gap, anchors=anchors)
    if line_map is None:
        return ref
    return register_reference(ref, records, line_map, registration).reference
