"""Integrity on the MRCLAM trackers (`loc2d.estimation.bearing_integrity`): the set-membership
tracker run with its monitor (a ``lost`` set re-seeds from the bank), the EKF bank's status over its
track, and the scores of a status trace against Vicon.

The bank's monitor runs over the bank's track after the run (the NIS from each event's posterior,
`posterior_nis`; the runner-up's log-weight recorded by the bank); the re-seeding inside the run
(`loc2d.experiments.mrclam_trackers.Reseeder`) asks the same monitor's `BankMonitor.lost` at every
frame. The monitors' window, lost share and spread are the re-seeding's (``ReseedConfig.count``,
``explained``, ``spread``), the set's run of inconsistent bearings is ``max_inconsistent`` of
`SetMembershipConfig`: one setting each, whether it re-seeds or reports.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import replace
from functools import partial
from typing import Protocol

import numpy as np

from loc2d._progress import Progress
from loc2d._progress import track as progress_over
from loc2d._typing import BoolArray, FloatArray, IntArray
from loc2d.estimation.bearing_integrity import (
    STATUS_CODES,
    BankMonitor,
    BearingIntegrityConfig,
    IntegrityStep,
    IntegrityTrace,
    SetMonitor,
    posterior_nis,
)
from loc2d.estimation.bearing_mht import MhtTrack
from loc2d.estimation.bearing_twins import bearing_log_likelihood, map_twins, twin_evidence
from loc2d.estimation.localizer_config import LocalizerStatus
from loc2d.estimation.window_init import distinct_pose, refine_window_pose, window_modes
from loc2d.experiments.mrclam_config import MrclamConfig
from loc2d.geometry.angles import wrap_angle


class _Bearings(Protocol):
    @property
    def stamps(self) -> FloatArray: ...
    @property
    def bearings(self) -> FloatArray: ...
    @property
    def ranges(self) -> FloatArray | None: ...


class RobotData(Protocol):
    """What the monitors read of `loc2d.experiments.mrclam_trackers.RobotData`."""

    @property
    def robot(self) -> int: ...
    @property
    def events(self) -> _Bearings: ...
    @property
    def landmarks(self) -> FloatArray: ...
    @property
    def area(self) -> FloatArray: ...
    @property
    def increments(self) -> FloatArray: ...
    @property
    def bounds(self) -> FloatArray: ...
    @property
    def offset(self) -> FloatArray: ...
    @property
    def known(self) -> IntArray | None: ...


__all__ = [
    "BOX_TO_ELLIPSOID",
    "LOCK_HEADING",
    "LOCK_POSITION",
    "RivalCheck",
    "TwinCheck",
    "bank_integrity",
    "bank_monitor_config",
    "candidates",
    "integrity_scores",
    "rival_flags",
    "set_monitor_config",
    "track_set",
    "twin_flags",
]

#: A box of half-widths b in 3-D lies inside the ellipsoid of shape ``3·diag(b²)`` (its corners on it).
BOX_TO_ELLIPSOID = 3.0

_LOST = STATUS_CODES.index(LocalizerStatus.LOST)
_AMBIGUOUS = STATUS_CODES.index(LocalizerStatus.AMBIGUOUS)
_TRACKING = STATUS_CODES.index(LocalizerStatus.TRACKING)
_INITIALIZING = STATUS_CODES.index(LocalizerStatus.INITIALIZING)


def bank_monitor_config(cfg: MrclamConfig) -> BearingIntegrityConfig:
    """The bank monitor's thresholds: ``cfg.integrity`` with the re-seeding's window and lost tests."""
    rs = cfg.reseed
    return replace(cfg.integrity, window=rs.count, lost_explained=rs.explained, lost_sigma=rs.spread)


def set_monitor_config(cfg: MrclamConfig) -> BearingIntegrityConfig:
    """The set monitor's thresholds: the bank's, with the set's run of inconsistent bearings and no
    relock hold of its own (a lost set restarts from the bank, and the bank's own re-acquiring holds
    the set at ``initializing``)."""
    return replace(
        bank_monitor_config(cfg), lost_inconsistent=cfg.set_membership.max_inconsistent, relock_hold=0.0
    )


def candidates(data: RobotData) -> BoolArray:
    """Bearings (K,) that count in the monitors' windows: all of them, or with identities given, the
    identified ones (a bearing to another robot can never be fused then)."""
    k_all = data.events.stamps.shape[0]
    return np.ones(k_all, dtype=bool) if data.known is None else data.known >= 0


def _first_fed(track: MhtTrack) -> int:
    """The first event the bank was fed (the rows before it are padding: no hypotheses)."""
    fed = np.flatnonzero(track.n_hypotheses > 0)
    return int(fed[0]) if fed.size else track.n_hypotheses.shape[0]


_BANK_TRACES: weakref.WeakKeyDictionary[MhtTrack, tuple[MrclamConfig, IntegrityTrace]] = (
    weakref.WeakKeyDictionary()
)


def bank_integrity(data: RobotData, track: MhtTrack, cfg: MrclamConfig) -> IntegrityTrace:
    """The bank's status after every event (K,) (rows before the first fed event: ``initializing``);
    computed once per track and configuration (the set-membership tracker reads it too)."""
    hit = _BANK_TRACES.get(track)
    if hit is not None and hit[0] is cfg:
        return hit[1]
    trace = _bank_integrity(data, track, cfg)
    _BANK_TRACES[track] = (cfg, trace)
    return trace


def _bank_integrity(data: RobotData, track: MhtTrack, cfg: MrclamConfig) -> IntegrityTrace:
    ev = data.events
    mon = BankMonitor(bank_monitor_config(cfg), data.offset)
    cand = candidates(data)
    sigma = cfg.bank.mht.sigma_bearing
    k_all = ev.stamps.shape[0]
    first = _first_fed(track)
    idle = IntegrityStep(LocalizerStatus.INITIALIZING, np.inf, np.inf, np.inf, 0.0)
    steps = [idle] * min(first, k_all)
    used = np.zeros(k_all, dtype=bool)
    twin, rival = TwinCheck(data, track, cfg, first), RivalCheck(data, track, cfg, first)
    for k in range(first, k_all):
        j = int(track.landmarks[k])
        assoc = j >= 0
        nis = 0.0
        if assoc:
            nis = posterior_nis(
                track.centers[k], track.covs[k], float(ev.bearings[k]), data.landmarks[j], sigma
            )
        jump = 0.0
        if k > first:  # the reported position against the previous one carried by the odometry
            x0, y0, h0 = track.centers[k - 1].tolist()
            u = data.increments[k].tolist()
            c, s_ = math.cos(h0), math.sin(h0)
            px, py = x0 + c * u[0] - s_ * u[1], y0 + s_ * u[0] + c * u[1]
            jump = math.hypot(float(track.centers[k, 0]) - px, float(track.centers[k, 1]) - py)
        used[k] = assoc
        step = mon.update(track.covs[k], candidate=bool(cand[k]), associated=assoc, nis=nis,
                          runner_up=float(track.runner_up[k]), stamp=float(ev.stamps[k]),
                          jump=jump, twin=partial(_either, twin, rival, k))  # fmt: skip
        steps.append(step)
    return IntegrityTrace.collect(steps, used)


class TwinCheck:
    """Whether, after event k, the bearings of the last ``integrity.twin_window`` seconds fail to
    separate the bank's trajectory from one of the map's twin trajectories (`map_twins` with the
    landmark groups' ``cluster_radius`` as the tolerance: landmarks closer than it are one group) by the
    log-likelihood ratio log(1 / ``nis_risk``). With identities given there are no twins."""

    def __init__(self, data: RobotData, track: MhtTrack, cfg: MrclamConfig, first: int = 0) -> None:
        self.data, self.track, self.cfg, self.first = data, track, cfg, first
        icfg, mht = cfg.integrity, cfg.bank.mht
        off = icfg.twin_window <= 0 or data.known is not None
        tol = max(cfg.cluster_radius, 1e-3)
        self.twins = np.zeros((0, 3)) if off else map_twins(data.landmarks, tol, icfg.twin_share)
        self.limit = math.log(1.0 / icfg.nis_risk)
        self.log_clutter = math.log(mht.p_clutter / (2.0 * mht.fov))

    def __call__(self, k: int) -> bool:
        if self.twins.shape[0] == 0:
            return False
        ev, icfg, mht = self.data.events, self.cfg.integrity, self.cfg.bank.mht
        i = max(self.first, int(np.searchsorted(ev.stamps, ev.stamps[k] - icfg.twin_window, side="left")))
        llr = twin_evidence(self.track.centers[i : k + 1], ev.bearings[i : k + 1], self.data.landmarks,
                            self.twins, mht.sigma_bearing, self.log_clutter, mht.fov,
                            mht.max_range)  # fmt: skip
        return bool(np.min(llr) < self.limit)


def twin_flags(data: RobotData, track: MhtTrack, cfg: MrclamConfig, first: int = 0) -> np.ndarray:
    """`TwinCheck` after every event (K,) from ``first`` on."""
    check = TwinCheck(data, track, cfg, first)
    k_all = data.events.stamps.shape[0]
    return np.array([k >= first and check(k) for k in range(k_all)], dtype=bool)


class RivalCheck:
    """Whether a distinct pose explains the last ``integrity.twin_window`` seconds of bearings about as
    well as the bank: evaluated when asked at event k, at most every half window (the verdict holds
    in between; False before the first full window): the window's vote modes
    (`loc2d.estimation.window_init.window_modes`, the initialiser's vote) and the bank's own pose at
    the window start are refined (`refine_window_pose`) and carried by the odometry (at the bank's turn
    gain) through the window; a mode distinct from the bank's (`distinct_pose`) whose bearings'
    log-likelihood (`bearing_log_likelihood`) comes within log(1 / ``nis_risk``) of the bank's is a
    rival. With identities given there are no rivals."""

    def __init__(self, data: RobotData, track: MhtTrack, cfg: MrclamConfig, first: int = 0) -> None:
        self.data, self.track, self.cfg, self.first = data, track, cfg, first
        ev, icfg, mht = data.events, cfg.integrity, cfg.bank.mht
        self.off = icfg.twin_window <= 0 or data.known is not None or first >= ev.stamps.shape[0]
        self.limit = math.log(1.0 / icfg.nis_risk)
        self.args = (data.landmarks, mht.sigma_bearing, math.log(mht.p_clutter / (2.0 * mht.fov)), mht.fov,
                     mht.max_range)  # fmt: skip
        self.flag = False
        self.due = math.inf if self.off else float(ev.stamps[first]) + icfg.twin_window

    def __call__(self, k: int) -> bool:
        ev, icfg = self.data.events, self.cfg.integrity
        if self.off or ev.stamps[k] < self.due:
            return self.flag
        self.due = float(ev.stamps[k]) + 0.5 * icfg.twin_window
        i = max(self.first, int(np.searchsorted(ev.stamps, ev.stamps[k] - icfg.twin_window, side="left")))
        self.flag = self._rivalled(i, k)
        return self.flag

    def _rivalled(self, i: int, k: int) -> bool:
        from loc2d.sensors.velocity_odometry import accumulate

        data, ini, ev = self.data, self.cfg.init, self.data.events
        b = ev.bearings[i : k + 1]
        if b.shape[0] < ini.vote.min_bearings:
            return False
        rel = accumulate(data.increments[i + 1 : k + 1], float(self.track.gains[k]))
        modes, _ = window_modes(b, ev.stamps[i : k + 1], rel, data.landmarks, data.area, ini.modes, ini.vote)
        start = self.track.centers[i]
        own = refine_window_pose(start, b, rel, data.landmarks, ini.vote.tolerance)
        own = start if own is None else own
        ll_own = _path_log_likelihood(own, rel, b, self.args)
        for m in modes:
            r = refine_window_pose(m, b, rel, data.landmarks, ini.vote.tolerance)
            if r is None or not distinct_pose(r, [own]):
                continue
            if ll_own - _path_log_likelihood(r, rel, b, self.args) < self.limit:
                return True
        return False


def rival_flags(data: RobotData, track: MhtTrack, cfg: MrclamConfig, first: int = 0) -> np.ndarray:
    """`RivalCheck` asked after every event (K,) from ``first`` on."""
    check = RivalCheck(data, track, cfg, first)
    k_all = data.events.stamps.shape[0]
    return np.array([k >= first and check(k) for k in range(k_all)], dtype=bool)


def _path_log_likelihood(start: FloatArray, rel: FloatArray, bearings: FloatArray,
                         args: tuple[FloatArray, float, float, float, float]) -> float:  # fmt: skip
    """Sum of `bearing_log_likelihood` over a window seen from ``start`` ⊕ rel (K, 3)."""
    from loc2d.geometry.poses import compose_poses

    poses = compose_poses(np.broadcast_to(start, rel.shape), rel)
    return float(bearing_log_likelihood(poses, bearings, *args).sum())


def track_set(
    data: RobotData, s0: int, track: MhtTrack, cfg: MrclamConfig, bank: IntegrityTrace,
    progress: Progress | None = None,
) -> tuple[FloatArray, FloatArray, int, IntegrityTrace]:  # fmt: skip
    """Set-membership tracker over events s0.., fusing the bearings the bank associated, seeded from
    the bank's covariance and re-seeded from it whenever its monitor says ``lost`` (a run of
    inconsistent intersections, too few bearings fused, the bank's estimate outside the set, or a set
    grown beyond ``max_trace``). ``bank`` is the bank's integrity (K,) (the association source: while
    it is ambiguous the set is too, while it is lost or initialising the set is initialising). Returns
    centres (K, 3), shapes (K, 3, 3), the number of re-seeds and the
    integrity of events s0.. ; ``progress`` reports the events."""
    from loc2d.estimation.set_membership import fuse_bearing, fuse_range, propagate
    from loc2d.sets.ellipsoid import Ellipsoid

    smc = cfg.set_membership
    tcfg = smc.tracker
    ev, lm, inc, bounds = data.events, data.landmarks, data.increments, data.bounds
    k_all = ev.stamps.shape[0]
    shape_lm = np.eye(2) * smc.landmark_radius**2
    centers = np.zeros((k_all, 3))
    shapes = np.zeros((k_all, 3, 3))
    mon = SetMonitor(set_monitor_config(cfg), data.offset)
    cand = candidates(data)
    used = np.zeros(k_all - s0, dtype=bool)
    steps: list[IntegrityStep] = []
    # the bank's verdict, not one reason: its twin and rival tests also make it ambiguous
    ambiguous = bank.status == _AMBIGUOUS
    settling = np.isin(bank.status, [_LOST, _INITIALIZING])

    def seed(k: int) -> Ellipsoid:
        return Ellipsoid(track.centers[k].copy(), smc.seed_scale * track.covs[k] + 1e-9 * np.eye(3))

    state = seed(s0)
    n_seed = 0
    desc = f"robot {data.robot}: set-membership"
    for k in progress_over(range(s0, k_all), progress, total=k_all - s0, desc=desc):
        if k > s0 and np.any(bounds[k] > 0):
            state = propagate(
                state, inc[k], BOX_TO_ELLIPSOID * np.diag(bounds[k] ** 2),
                size=tcfg.size, linearization_margin=tcfg.linearization_margin,
            )  # fmt: skip
        j = int(track.landmarks[k])
        fused = inconsistent = overgrown = False
        cm = 0.0
        if not (np.all(np.isfinite(state.shape)) and np.trace(state.shape) < smc.max_trace):
            overgrown = True  # a long gap without bearings
        elif j >= 0:
            out = fuse_bearing(state, float(ev.bearings[k]), lm[j], shape_lm, smc.bound_alpha, tcfg)
            if out:
                state = Ellipsoid(out.center, out.shape)
                fused, cm = True, float(out.cm)
                rho = math.nan if ev.ranges is None or not smc.fuse_ranges else float(ev.ranges[k])
                if math.isfinite(rho):  # range–bearing: the range's strip too (skipped if inconsistent)
                    bound = smc.bound_range + smc.bound_range_relative * rho
                    fr = fuse_range(state, rho, lm[j], shape_lm, bound, tcfg)
                    state = Ellipsoid(fr.center, fr.shape) if fr else state
            else:
                inconsistent = True
        d = track.centers[k] - state.center
        d[2] = float(wrap_angle(d[2]))
        outside = overgrown or float(d @ np.linalg.solve(state.shape, d)) > smc.reseed_distance
        step = mon.update(state.shape, candidate=bool(cand[k]), fused=fused, inconsistent=inconsistent,
                          cm=cm, contradicted=outside, ambiguous=bool(ambiguous[k]),
                          source_settling=bool(settling[k]), stamp=float(ev.stamps[k]))  # fmt: skip
        if step.status == LocalizerStatus.LOST:  # the monitor's verdict re-seeds the set from the bank
            state = seed(k)
            n_seed += 1
            mon.restart()
        used[k - s0] = fused
        steps.append(step)
        centers[k] = state.center
        shapes[k] = state.shape
    return centers, shapes, n_seed, IntegrityTrace.collect(steps, used)


def _either(twin: TwinCheck, rival: RivalCheck, k: int) -> bool:
    return twin(k) or rival(k)


def _runs_longest(mask: np.ndarray, dt: FloatArray) -> float:
    """The longest total duration of a run of consecutive True rows."""
    best = cur = 0.0
    for m, d in zip(mask, dt, strict=True):
        cur = cur + float(d) if m else 0.0
        best = max(best, cur)
    return best


#: A correct lock: ``tracking`` within this position error [m] and heading error [rad].
LOCK_POSITION, LOCK_HEADING = 0.5, math.radians(10.0)


def _first_lock(t: FloatArray, tracking: np.ndarray, err: FloatArray, head: FloatArray) -> float:
    ok = np.flatnonzero(tracking & (err <= LOCK_POSITION) & (np.abs(head) <= LOCK_HEADING))
    return float(t[ok[0]] - t[0]) if ok.size else math.inf


def integrity_scores(
    stamps: FloatArray, error: FloatArray, trace: IntegrityTrace, rows: IntArray, far: float = 1.0,
    heading_error: FloatArray | None = None,
) -> dict[str, float | dict[str, float]]:  # fmt: skip
    """Time-weighted integrity figures over the trajectory ``rows`` (one per frame; each row holds
    until the next frame): the share of time in each status; while the position ``error`` exceeds
    ``far`` [m], the share not ``tracking``; while ``tracking``, the share with the error inside the
    protection radius; the longest ``tracking`` stretch more than ``far`` off [s] (a wrong lock); with
    the ``heading_error`` (K,) [rad], the first correct lock (``tracking`` within `LOCK_POSITION` and
    `LOCK_HEADING`) in seconds after the first row (inf: never)."""
    nan = float("nan")
    t = stamps[rows]
    dt = np.r_[np.diff(t), 0.0] if t.size else np.zeros(0)
    total = float(dt.sum())
    st = trace.status[rows]
    err = error[rows]
    tracking = st == _TRACKING
    over = err > far
    shares = {
        str(s): float(dt[st == i].sum() / total) if total > 0 else nan for i, s in enumerate(STATUS_CODES)
    }
    t_over = float(dt[over].sum())
    t_trk = float(dt[tracking].sum())
    inside = err <= trace.protection[rows]
    return {
        "status_share": shares,
        "time_far_s": t_over,
        "not_tracking_while_over": float(dt[over & ~tracking].sum() / t_over) if t_over > 0 else nan,
        "inside_protection_while_tracking": float(dt[tracking & inside].sum() / t_trk) if t_trk > 0 else nan,
        "longest_wrong_lock_s": _runs_longest(tracking & over, dt),
        **({} if heading_error is None else {"correct_lock_s": _first_lock(t, tracking, err,
                                                                             heading_error[rows])}),
        "n_lost_rows": int(np.count_nonzero(st == _LOST)),
        "n_ambiguous_rows": int(np.count_nonzero(st == _AMBIGUOUS)),
    }
