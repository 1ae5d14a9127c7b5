"""A simulated MRCLAM-like robot run for the integrity tests: the built-in office (Hanebeck & Schmidt
§5), its course driven by `loc2d.sim.omni` with the bounded, correlated dead reckoning of that module,
and a forward camera (±0.6 rad, 5 frames/s) giving bearings to the visible landmarks plus false
bearings, packed as the `RobotData` the MRCLAM trackers read."""

from __future__ import annotations

import itertools

import numpy as np

from loc2d.estimation.bearing_mht import MhtConfig, MhtTrack, track_mht
from loc2d.experiments.mrclam_config import BankConfig, MrclamConfig, ReseedConfig, SetMembershipConfig
from loc2d.experiments.mrclam_trackers import Events, Reseeder, RobotData, hypotheses
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import relative_pose
from loc2d.io.records import interpolate_poses
from loc2d.maps.landmark_groups import cluster_landmarks
from loc2d.maps.landmarks import builtin_landmark_map, line_of_sight
from loc2d.sim.omni import DeadReckoningModel, office_course, simulate_dead_reckoning

FOV = 0.6
SIGMA = 0.01
BOUND = 0.04  # the set-membership bearing bound: 4 σ


def simulate(
    rng: np.random.Generator,
    *,
    duration: float = 40.0,
    speed: float = 0.6,
    rate: float = 5.0,
    false_share: float = 0.1,
    kidnap_at: float | None = None,
    kidnap_shift: float = 0.3,
) -> RobotData:
    """One run: ``duration`` s at ``speed`` m/s; at ``kidnap_at`` the robot is carried
    ``kidnap_shift`` of a cycle along the course, unseen by the dead reckoning."""
    lmap = builtin_landmark_map("hanebeck_office")
    lm = np.asarray(lmap.positions, dtype=np.float64)
    course = office_course(speed)
    shift = kidnap_shift * course.period

    def pose_at(t: np.ndarray) -> np.ndarray:
        tt = np.asarray(t, dtype=np.float64)
        if kidnap_at is not None:
            tt = tt + np.where(tt >= kidnap_at, shift, 0.0)
        return np.asarray(course.pose_at(tt))

    frames = np.arange(1, int(duration * rate) + 1) / rate
    truth_f = pose_at(frames)
    stamps: list[float] = []
    bearings: list[float] = []
    ids: list[int] = []
    for t, p in zip(frames, truth_f, strict=True):
        b = wrap_angle(np.arctan2(lm[:, 1] - p[1], lm[:, 0] - p[0]) - p[2])
        d = np.hypot(lm[:, 0] - p[0], lm[:, 1] - p[1])
        vis = (np.abs(b) < FOV) & (d < 8.0) & line_of_sight(np.tile(p[:2], (lm.shape[0], 1)), lm, lmap.walls)
        for j in np.flatnonzero(vis):
            stamps.append(float(t))
            bearings.append(float(b[j] + rng.normal(0.0, SIGMA)))
            ids.append(int(j))
        if rng.random() < false_share * max(int(np.count_nonzero(vis)), 1):
            stamps.append(float(t))
            bearings.append(float(rng.uniform(-FOV, FOV)))
            ids.append(-1)
    st = np.array(stamps)
    # the dead reckoning of the course as driven without the carry: the kidnap is not seen
    dr = simulate_dead_reckoning(course.pose_at, np.r_[0.0, frames], DeadReckoningModel(), rng)
    k_all = st.size
    # increments between the frames that have bearings (empty frames chained in), with their boxes
    dr_pose = dr.integrate(np.zeros(3))
    a = np.sqrt(np.diagonal(dr.shape_bounds, axis1=1, axis2=2) / 3.0)
    a_sum = np.cumsum(np.c_[np.maximum(a[:, 0], a[:, 1]), np.maximum(a[:, 0], a[:, 1]), a[:, 2]], axis=0)
    frame_of = np.searchsorted(frames, st) + 1  # index into dr's stamps
    inc = np.zeros((k_all, 3))
    box = np.zeros((k_all, 3))
    firsts = np.flatnonzero(np.r_[True, np.diff(st) > 0])
    for prev, k in itertools.pairwise(firsts):
        f0, f1 = int(frame_of[prev]), int(frame_of[k])
        inc[k] = relative_pose(dr_pose[f0], dr_pose[f1])
        box[k] = a_sum[f1 - 1] - a_sum[f0 - 1]
    cov = np.zeros((k_all, 3, 3))
    cov[:, [0, 1, 2], [0, 1, 2]] = box**2 + 1e-10
    truth = np.array(ids, dtype=np.intp)
    gt_t = np.linspace(0.0, duration, int(duration * 50) + 1)
    area = np.stack([lm.min(axis=0) - 1.0, lm.max(axis=0) + 1.0])
    return RobotData(
        1, Events(st, np.array(bearings), truth), lm, area, cluster_landmarks(lm, 0.3).member,
        inc, cov, box, inc, cov, np.zeros(2), gt_t, pose_at(gt_t), None,
    )  # fmt: skip


def config(reseed: bool = True) -> MrclamConfig:
    """The MRCLAM trackers for the simulated camera."""
    return MrclamConfig(
        bank=BankConfig(mht=MhtConfig(sigma_bearing=SIGMA, fov=FOV + 0.05, max_hypotheses=6)),
        reseed=ReseedConfig(enabled=reseed),
        set_membership=SetMembershipConfig(bound_alpha=BOUND),
    )


def run_bank(data: RobotData, cfg: MrclamConfig, start_pose: np.ndarray | None = None) -> MhtTrack:
    """The bank from ``start_pose`` (default: the true pose at the first event) with the MRCLAM
    re-seeding, as `loc2d.experiments.mrclam` runs it from the Vicon start."""
    ev = data.events
    gt0 = interpolate_poses(data.groundtruth_stamps, data.groundtruth, ev.stamps[:1])
    p0 = gt0 if start_pose is None else np.asarray(start_pose, dtype=np.float64).reshape(1, 3)
    reseed = Reseeder(data, cfg, 0, float(ev.stamps[0]))
    return track_mht(
        hypotheses(p0, cfg), ev.stamps, ev.bearings, data.increments, data.covariances, data.landmarks,
        cfg.bank.mht, seed=lambda k, best, a: reseed(k, best, a), known=data.known,
    )  # fmt: skip
