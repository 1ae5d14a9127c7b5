"""The pieces of an MRCLAM robot run (`loc2d.experiments.mrclam`): the robot's events and odometry, the
bank's start and re-seeding (on the integrity monitor's ``lost``), the set-membership tracker and the
bank with their integrity (`loc2d.experiments.mrclam_integrity`), the smoother, the per-frame snapshot
solve and the scoring against Vicon."""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np

from loc2d._progress import Progress
from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.bearing_integrity import BankMonitor, IntegrityTrace
from loc2d.estimation.bearing_mht import Hypothesis, MhtTrack
from loc2d.estimation.bearing_smoother import smooth_bearings
from loc2d.estimation.range_window_init import range_window_modes
from loc2d.estimation.window_init import distinct_pose, window_modes
from loc2d.experiments.mrclam_config import Association, MrclamConfig
from loc2d.experiments.mrclam_integrity import (
    BOX_TO_ELLIPSOID,
    bank_integrity,
    bank_monitor_config,
    candidates,
    track_set,
)
from loc2d.experiments.mrclam_result import EstimatorResult
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import compose_poses
from loc2d.geometry.sensor_offset import from_sensor, sensor_increments, to_sensor
from loc2d.io.mrclam import MrclamRobot
from loc2d.io.records import interpolate_poses
from loc2d.maps.landmark_groups import cluster_landmarks
from loc2d.sensors.velocity_odometry import accumulate, velocity_increments

__all__ = [
    "BOX_TO_ELLIPSOID",
    "Events",
    "Reseeder",
    "RobotData",
    "Scorer",
    "bank_result",
    "first_modes",
    "hypotheses",
    "prepare_robot",
    "set_membership_result",
    "smoother_result",
    "snapshot_result",
    "solve_frame",
]


@dataclass(frozen=True, eq=False)
class Events:
    """The bearing events of one robot: stamps (K,), bearings (K,) and the barcode's landmark (K,)
    (−1: another robot); their ranges (K,) [m] when the run uses them, else None."""

    stamps: FloatArray
    bearings: FloatArray
    truth: IntArray
    ranges: FloatArray | None = None


@dataclass(frozen=True, eq=False)
class RobotData:
    """What every estimator of one robot's run reads: the events, the map, the area voted over, the
    landmark groups, the odometry increments of the camera (K, 3) with their covariances and boxes and
    of the robot (for the smoother), the camera offset (2,), the Vicon track and the identities given
    to the estimators (``known``, with the barcodes) or None."""

    robot: int
    events: Events
    landmarks: FloatArray
    area: FloatArray
    member: IntArray
    increments: FloatArray
    covariances: FloatArray
    bounds: FloatArray
    robot_increments: FloatArray
    robot_covariances: FloatArray
    offset: FloatArray
    groundtruth_stamps: FloatArray
    groundtruth: FloatArray
    known: IntArray | None


def prepare_robot(
    rob: MrclamRobot, robot: int, landmarks: FloatArray, subjects: IntArray, cfg: MrclamConfig
) -> RobotData:
    """The events (bearings to landmarks, and to robots with ``use_robot_bearings``) and odometry."""
    m = rob.measurements
    keep = np.ones(len(m), dtype=bool) if cfg.use_robot_bearings else np.isin(m.subjects, subjects)
    index = {int(s): i for i, s in enumerate(subjects)}
    truth = np.array([index.get(int(s), -1) for s in m.subjects[keep]], dtype=np.intp)
    ev = Events(m.stamps[keep], m.bearings[keep], truth, m.ranges[keep] if cfg.use_ranges else None)
    odo = velocity_increments(rob.odometry_stamps, rob.odometry, ev.stamps, cfg.odometry, cfg.bounds)
    inc, cov, box = odo.increments, odo.covariances, odo.bounds
    off = np.asarray(cfg.camera_offset, dtype=np.float64)
    if np.any(off != 0.0):  # the trackers estimate the camera's pose (the votes find it anyway)
        cam = sensor_increments(inc, cov, box, off)
        inc, cov, box = cam.increments, cam.covariances, cam.bounds
    margin = cfg.init.area_margin
    area = np.stack([landmarks.min(axis=0) - margin, landmarks.max(axis=0) + margin])
    member = cluster_landmarks(landmarks, cfg.cluster_radius).member
    known = ev.truth if cfg.association == Association.BARCODES else None
    return RobotData(
        robot,
        ev,
        landmarks,
        area,
        member,
        inc,
        cov,
        box,
        odo.increments,
        odo.covariances,
        off,
        rob.groundtruth_stamps,
        rob.groundtruth,
        known,
    )


def hypotheses(
    poses: FloatArray, cfg: MrclamConfig, log_weight: float = 0.0, gains: FloatArray | None = None
) -> list[Hypothesis]:
    """One bank hypothesis per pose (N, 3), with the initial covariance and turn gains (N,) (1 if None)."""
    ini, bank = cfg.init, cfg.bank
    cov = np.diag([ini.sigma_xy**2, ini.sigma_xy**2, ini.sigma_heading**2])
    g = np.ones(poses.shape[0]) if gains is None else gains
    return [
        Hypothesis.from_pose(
            p,
            cov,
            gain=float(gi),
            sigma_gain=bank.sigma_gain,
            sigma_scale=bank.sigma_scale,
            log_weight=log_weight,
        )
        for p, gi in zip(poses, g, strict=True)
    ]


def window_modes_over_gains(
    data: RobotData, i: int, j: int, n: int, gains: tuple[float, ...], cfg: MrclamConfig
) -> tuple[FloatArray, FloatArray, list[FloatArray]]:
    """Distinct vote modes at event i from the bearings of events i..j, over the turn ``gains``: poses
    (≤ n, 3), their gains and the window's relative odometry under each (j − i + 1, 3)."""
    ev = data.events
    cands: list[tuple[int, FloatArray, float, FloatArray]] = []
    for g in gains:
        rel = accumulate(data.increments[i + 1 : j + 1], g)
        if ev.ranges is not None:  # range–bearing: pairwise range consistency instead of the bearing vote
            poses, votes = range_window_modes(
                ev.bearings[i : j + 1], ev.ranges[i : j + 1], rel, data.landmarks, n, cfg.init.range_vote
            )
        else:
            poses, votes = window_modes(
                ev.bearings[i : j + 1], ev.stamps[i : j + 1], rel, data.landmarks, data.area, n, cfg.init.vote
            )
        cands.extend((int(v), p, g, rel) for p, v in zip(poses, votes, strict=True))
    cands.sort(key=lambda c: -c[0])
    out: list[tuple[int, FloatArray, float, FloatArray]] = []
    for c in cands:
        if distinct_pose(c[1], [o[1] for o in out]):
            out.append(c)
        if len(out) >= n:
            break
    poses = np.array([o[1] for o in out]).reshape(-1, 3)
    return poses, np.array([o[2] for o in out]), [o[3] for o in out]


def first_modes(data: RobotData, cfg: MrclamConfig) -> tuple[int, int, FloatArray, FloatArray]:
    """First window (events i..j, windows half a window apart) with modes: (i, j, modes at event i,
    their gains)."""
    stamps = data.events.stamps
    ini = cfg.init
    i = 0
    while i < stamps.shape[0]:
        j = int(np.searchsorted(stamps, stamps[i] + ini.window, side="right")) - 1
        if j > i:
            modes, gains, _ = window_modes_over_gains(data, i, j, ini.modes, ini.gains, cfg)
            if modes.shape[0]:
                return i, j, modes, gains
        i = int(np.searchsorted(stamps, stamps[i] + 0.5 * ini.window, side="right"))
    raise InputError("the bearings never gave an initial pose (no window with enough bearings)")


def solve_frame(ev: Events, a: int, b: int, lm: FloatArray, sigma: float) -> tuple[FloatArray, int] | None:
    """N-bearing solve (`loc2d.estimation.bearings.solve_bearings`) of the frame of events a..b−1 from
    its distinct identified landmarks: the camera's pose (3,) and the first landmark, or None (fewer
    than 3, or degenerate geometry)."""
    from loc2d.estimation.bearings import solve_bearings

    ids, first = np.unique(ev.truth[a:b], return_index=True)
    keep = ids >= 0
    if np.count_nonzero(keep) < 3:
        return None
    sol = solve_bearings(lm[ids[keep]], ev.bearings[a:b][first[keep]], sigma_bearing=sigma)
    return (sol.pose, int(ids[keep][0])) if sol else None


class Reseeder:
    """The bank's ``seed`` callback: while the bank looks lost, new hypotheses compete with it —
    the vote modes of the last window (association by bearings) or the N-bearing solve of the current
    frame (identities given); at most every ``reseed.interval`` seconds, never without ``reseed.enabled``.
    Called with full event indices and the associations (k − start,) of the events fed to the bank so far
    (the bank starts at event ``start``)."""

    def __init__(self, data: RobotData, cfg: MrclamConfig, start: int, last_seed: float) -> None:
        self.data, self.cfg, self.start, self.last_seed = data, cfg, start, last_seed
        self.monitor = BankMonitor(bank_monitor_config(cfg), data.offset)
        self.candidate = candidates(data)
        self.fed = start  # events before this one are in the monitor's window

    def __call__(self, k: int, best: Hypothesis, assoc: IntArray) -> list[Hypothesis]:
        if self.start:  # the bank was fed events start..: its associations back in full event indexing
            assoc = np.concatenate([np.full(self.start, -1, dtype=np.intp), assoc])
        for i in range(self.fed, k):  # the bearings since the last frame enter the monitor's window
            self.monitor.observe(bool(self.candidate[i]), bool(assoc[i] >= 0))
        self.fed = max(self.fed, k)
        rs = self.cfg.reseed
        if not rs.enabled or self.data.events.stamps[k] - self.last_seed < rs.interval:
            return []
        if not self.monitor.lost(best.cov[:3, :3]):  # the status `lost` re-initialises, nothing else
            return []
        if self.data.known is not None:
            return self._identified(k, best)
        return self._voted(k, best)

    def _identified(self, k: int, best: Hypothesis) -> list[Hypothesis]:
        # lost (e.g. the heading slipped while the robot turned on the spot): the N-bearing solve of
        # the frame at k competes with the bank
        ev, rs = self.data.events, self.cfg.reseed
        j = int(np.searchsorted(ev.stamps, ev.stamps[k], side="right"))
        out = solve_frame(ev, k, j, self.data.landmarks, self.cfg.bank.mht.sigma_bearing)
        if out is None:
            return []
        self.last_seed = float(ev.stamps[k])
        cov = np.diag([rs.sigma_xy**2, rs.sigma_xy**2, rs.sigma_heading**2])
        bank = self.cfg.bank
        return [
            Hypothesis.from_pose(
                out[0],
                cov,
                gain=float(best.mean[3]),
                sigma_gain=bank.sigma_gain,
                sigma_scale=bank.sigma_scale,
                log_weight=-rs.penalty,
            )
        ]

    def _voted(self, k: int, best: Hypothesis) -> list[Hypothesis]:
        # lost: new modes from the bearings of the last window, carried to event k by the odometry,
        # compete with the bank
        ev, cfg, rs = self.data.events, self.cfg, self.cfg.reseed
        i = int(np.searchsorted(ev.stamps, ev.stamps[k] - cfg.init.window, side="left"))
        if k - i < cfg.init.vote.min_bearings:
            return []
        self.last_seed = float(ev.stamps[k])
        modes, gains, rels = window_modes_over_gains(self.data, i, k, rs.modes, (float(best.mean[3]),), cfg)
        if modes.shape[0] == 0:
            return []
        now = np.array([compose_poses(m, r[-1]) for m, r in zip(modes, rels, strict=True)])
        now[:, 2] = modes[:, 2] + np.array([r[-1, 2] for r in rels])
        return hypotheses(now, cfg, -rs.penalty, gains=gains)


class Scorer:
    """Scores an estimator's poses at events s0.. against Vicon interpolated at the event times."""

    def __init__(self, data: RobotData, s0: int, label: str) -> None:
        ev = data.events
        self.data, self.label = data, label
        self.sl = slice(s0, ev.stamps.shape[0])
        self.t = ev.stamps[self.sl]
        self.ref = interpolate_poses(data.groundtruth_stamps, data.groundtruth, self.t)
        self.ref_cam = to_sensor(self.ref, data.offset)  # the trackers' sets and ellipsoids: the camera's

    def __call__(
        self,
        name: str,
        poses: FloatArray,
        inside: FloatArray,
        assoc: IntArray,
        n_re: int,
        sec: float,
        *,
        covs: FloatArray | None = None,
        set_shapes: FloatArray | None = None,
        integrity: IntegrityTrace | None = None,
    ) -> EstimatorResult:
        e = poses - self.ref
        truth = self.data.events.truth[self.sl]
        return EstimatorResult(
            name + self.label,
            self.t,
            poses,
            np.hypot(e[:, 0], e[:, 1]),
            wrap_angle(e[:, 2]),
            assoc,
            truth,
            self.data.member,
            inside,
            n_re,
            sec,
            covs=covs,
            set_shapes=set_shapes,
            integrity=integrity,
        )

    def mahalanobis2(self, centers: FloatArray, shapes: FloatArray) -> FloatArray:
        """Squared distances (K,) of the camera's Vicon poses from centres (K, 3) under shapes (K, 3, 3)."""
        d = self.ref_cam - centers
        d[:, 2] = wrap_angle(d[:, 2])
        out: FloatArray = np.einsum("ki,ki->k", d, np.linalg.solve(shapes, d[..., None])[..., 0])
        return out


def set_membership_result(
    data: RobotData, s0: int, track: MhtTrack, scorer: Scorer, cfg: MrclamConfig,
    progress: Progress | None = None,
) -> EstimatorResult:  # fmt: skip
    """The set-membership tracker with its integrity (`loc2d.experiments.mrclam_integrity.track_set`);
    "inside": the Vicon pose (of the camera) in the set."""
    t1 = time.perf_counter()
    bank = bank_integrity(data, track, cfg)
    c_sm, s_sm, n_seed, trace = track_set(data, s0, track, cfg, bank, progress)
    sec = time.perf_counter() - t1
    sl = scorer.sl
    inside = (scorer.mahalanobis2(c_sm[sl], s_sm[sl]) <= 1.0).astype(float)
    poses = from_sensor(c_sm[sl], data.offset)
    return scorer("set-membership", poses, inside, track.landmarks[sl], n_seed, sec, set_shapes=s_sm[sl],
                  integrity=trace)  # fmt: skip


def bank_result(
    data: RobotData, track: MhtTrack, scorer: Scorer, cfg: MrclamConfig, sec: float
) -> EstimatorResult:
    """The EKF bank's best hypothesis with its integrity (`loc2d.experiments.mrclam_integrity`);
    "inside": the Vicon pose (of the camera) in its ``inside_probability`` ellipsoid."""
    sl = scorer.sl
    m2 = scorer.mahalanobis2(track.centers[sl], track.covs[sl] + 1e-12 * np.eye(3))
    inside = (m2 <= cfg.bank.inside_threshold).astype(float)
    poses = from_sensor(track.centers[sl], data.offset)
    n_seed = int(track.seeded_at.size)
    trace = bank_integrity(data, track, cfg).rows(sl)
    return scorer("EKF bank", poses, inside, track.landmarks[sl], n_seed, sec, covs=track.covs[sl],
                  integrity=trace)  # fmt: skip


def smoother_result(
    data: RobotData, start: int, track: MhtTrack, scorer: Scorer, cfg: MrclamConfig
) -> EstimatorResult:
    """Offline: the whole log re-estimated at once from the bank's trajectory, associations re-decided."""
    from dataclasses import replace

    t2 = time.perf_counter()
    off = data.offset
    scfg = replace(cfg.smoother, camera_offset=(float(off[0]), float(off[1])))
    ev = data.events
    win = slice(start, ev.stamps.shape[0])
    out = smooth_bearings(
        ev.stamps[win],
        ev.bearings[win],
        data.robot_increments[win],
        data.robot_covariances[win],
        data.landmarks,
        from_sensor(track.centers[win], off),
        scfg,
        initial_gain=float(np.median(track.gains[win])),
        known=None if data.known is None else data.known[win],
    )
    sec = time.perf_counter() - t2
    sl = scorer.sl
    poses = np.vstack([np.zeros((start, 3)), out.poses])[sl]
    # a bearing whose residual is beyond 3 σ_β (down-weighted below 1/(1 + (3/c)²)) counts as not used
    w3 = 1.0 / (1.0 + (3.0 / scfg.robust_scale) ** 2)
    used = np.where(out.weights >= w3, out.landmarks, -1)
    assoc = np.concatenate([np.full(start, -1, dtype=np.intp), used])[sl]
    res = scorer("smoother", poses, np.full(poses.shape[0], np.nan), assoc, 0, sec)
    return replace(res, camera_offset=(float(out.camera_offset[0]), float(out.camera_offset[1])))


def snapshot_result(data: RobotData, s0: int, cfg: MrclamConfig) -> EstimatorResult:
    """Per-frame N-bearing solve without tracking (`loc2d.estimation.bearings.solve_bearings`: the
    closed form of Hanebeck & Schmidt, then Gauss–Newton) on every frame after ``s0`` with ≥ 3 distinct
    barcoded landmarks; one row per solved frame. Frames whose geometry is degenerate (below the
    solver's conditioning floor) are skipped. The solve finds the camera; the robot's pose is reported."""
    t0 = time.perf_counter()
    ev = data.events
    frame_start = np.flatnonzero(np.r_[True, np.diff(ev.stamps) > 1e-9, True])
    idx: list[int] = []
    used: list[int] = []
    poses: list[FloatArray] = []
    sigma = cfg.bank.mht.sigma_bearing
    for a, b in itertools.pairwise(frame_start):
        out = solve_frame(ev, int(a), int(b), data.landmarks, sigma) if a >= s0 else None
        if out is not None:
            idx.append(int(a))
            used.append(out[1])
            poses.append(out[0])
    sec = time.perf_counter() - t0
    k = np.array(idx, dtype=np.intp)
    est = from_sensor(np.array(poses).reshape(-1, 3), data.offset)
    ref = interpolate_poses(data.groundtruth_stamps, data.groundtruth, ev.stamps[k]) if k.size else est
    e = est - ref
    lab = np.array(used, dtype=np.intp)  # one row per solved frame: its first landmark stands for it
    nan = np.full(k.size, np.nan)
    return EstimatorResult(
        "snapshot" + cfg.labels,
        ev.stamps[k],
        est,
        np.hypot(e[:, 0], e[:, 1]),
        wrap_angle(e[:, 2]),
        lab,
        lab,
        data.member,
        nan,
        0,
        sec,
    )
