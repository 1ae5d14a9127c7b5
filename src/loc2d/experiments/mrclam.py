"""UTIAS MRCLAM Dataset 7: bearing-only localization of each robot (issue 5, item 5).

Inputs per robot: the commanded-velocity odometry (v, ω) and the camera's bearings — ranges unused,
barcodes unused for association (they only score it afterwards). Bearings to the other robots are fed
too (``use_robot_bearings``): they are false bearings for a landmark map, which the estimators must
reject. Both estimators get the same events, increments and bounds.

- Dead reckoning: (v, ω) held constant between odometry rows and integrated exactly along arcs,
  applied ``odometry_delay`` (0.2 s) after their stamps (the commands take effect late: the lag that
  best matches the Vicon yaw rate is 0.2 s for all five robots). The increment between two bearing
  frames is ``Δ = o(t_{k−1})⁻¹ ⊕ o(t_k)`` with a box bound ``|δxy| ≤ a·d + b + g·Δt``,
  ``|δψ| ≤ c·θ_turned + e·d + f + h·Δt`` (d the distance travelled, θ_turned the angle turned), as the
  ellipsoid ``3 diag(b²)`` (set-membership) or the covariance ``diag((b/2)²)`` (EKF); bearings of the
  same frame get a zero increment.
- Landmarks closer than ``cluster_radius`` (0.3 m) are merged into one landmark at their centroid
  with a disc bound covering the group (`cluster_landmarks`; the 15 MRCLAM landmarks stand in groups
  of 2–3 a few decimetres apart, whose bearings differ by a median 0.044 rad — less than the camera's
  bearing error at p90 on robot 1, so single landmarks of a group cannot be told apart by bearing).
  The association is scored against the barcodes through the same grouping.
- Initialisation (``init="bearings"``, the default): the bearings of a window of ``init_window``
  seconds are tied together by the odometry, and the pose at the window start is found by voting
  over a grid of poses (`initialize_window`), refined by Gauss–Newton and carried to the window end.
  ``init="groundtruth"`` (labelled "tracking only") starts at the Vicon pose of the first event.
  A tracker that is lost (``max_inconsistent`` events in a row without a candidate, or a set/covariance
  beyond the extent cap) is re-initialised by the same window search from the next event
  (``reinit``).
- Tracking: `loc2d.estimation.bearing_tracking` — the same nearest-consistent-landmark association
  with an ambiguity margin (``assoc_margin``) for both the set-membership tracker and the EKF.
- Scoring at every bearing event after the initialisation: the estimate against Vicon interpolated at
  the event time; the association against the barcodes; the fraction of Vicon poses inside the set.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import compose_poses, relative_pose
from loc2d.io.mrclam import MrclamRobot, load_dataset, load_robot
from loc2d.io.records import interpolate_poses

__all__ = [
    "MrclamConfig",
    "RobotResult",
    "dead_reckoning",
    "format_rows",
    "initialize_window",
    "run_mrclam",
    "run_robot",
]


@dataclass(frozen=True)
class MrclamConfig:
    """Parameters of the MRCLAM runs (SI units, radians)."""

    estimators: tuple[str, ...] = ("sm", "ekf")
    bound_alpha: float = 0.08
    sigma_bearing: float = 0.025
    landmark_radius: float = 0.03
    use_robot_bearings: bool = True
    max_range: float = 10.0
    odometry_delay: float = 0.2
    bound_trans_per_m: float = 0.3
    bound_trans_floor: float = 0.005
    bound_rot_per_rad: float = 0.3
    bound_rot_per_m: float = 0.3
    bound_rot_floor: float = 0.005
    bound_trans_per_s: float = 0.01
    bound_rot_per_s: float = 0.05
    assoc_margin: float = 0.01
    ekf_gate: float = 10.828
    camera_fov: float = math.radians(40.0)
    init_window: float = 10.0
    init_grid: float = 0.2
    init_heading_step: float = math.radians(4.0)
    init_tolerance: float = 0.05
    fov: float = math.radians(28.0)
    seen_range: float = 4.0
    miss_weight: float = 0.0
    init: str = "bearings"
    init_min_bearings: int = 8
    init_min_fraction: float = 0.6
    init_bound_xy: float = 0.35
    init_bound_heading: float = 0.12
    max_inconsistent: int = 12
    cluster_radius: float = 0.3
    reinit: bool = True
    tracker: Any = None

    def __post_init__(self) -> None:
        for e in self.estimators:
            if e not in ("sm", "ekf"):
                raise InputError(f"estimators must be 'sm' and/or 'ekf', got {e!r}")
        if self.init not in ("bearings", "groundtruth"):
            raise InputError(f"init must be 'bearings' or 'groundtruth', got {self.init!r}")
        if not (self.bound_alpha > 0 and self.sigma_bearing > 0 and self.init_window > 0):
            raise InputError("bound_alpha, sigma_bearing and init_window must be > 0")


# ---------------------------------------------------------------------------------- dead reckoning
def _arc(v: FloatArray, w: FloatArray, dt: FloatArray) -> FloatArray:
    """Exact increments (…, 3) of constant (v, ω) over dt in the robot frame."""
    dth = w * dt
    small = np.abs(dth) < 1e-9
    safe = np.where(small, 1.0, w)
    dx = np.where(small, v * dt, v / safe * np.sin(dth))
    dy = np.where(small, 0.5 * v * dt * dth, v / safe * (1.0 - np.cos(dth)))
    return np.stack([dx, dy, dth], axis=-1)


def dead_reckoning(stamps: FloatArray, velocity: FloatArray) -> FloatArray:
    """Integrated odometry poses (n, 3) at the odometry stamps (n,), from velocities (n, 2) = (v, ω)
    held constant until the next stamp; the first pose is the origin."""
    n = stamps.shape[0]
    poses = np.zeros((n, 3))
    if n < 2:
        return poses
    inc = _arc(velocity[:-1, 0], velocity[:-1, 1], np.diff(stamps))
    # sequential composition (cheap: ~60k rows)
    x = y = th = 0.0
    for i in range(n - 1):
        c, s = math.cos(th), math.sin(th)
        x += c * inc[i, 0] - s * inc[i, 1]
        y += s * inc[i, 0] + c * inc[i, 1]
        th += inc[i, 2]
        poses[i + 1] = (x, y, th)
    return poses


def odometry_at(stamps: FloatArray, velocity: FloatArray, poses: FloatArray, query: FloatArray) -> FloatArray:
    """Odometry poses (k, 3) at query times: the last row's pose advanced along its arc (unwrapped θ)."""
    i = np.clip(np.searchsorted(stamps, query, side="right") - 1, 0, stamps.shape[0] - 1)
    dt = np.maximum(query - stamps[i], 0.0)
    part = _arc(velocity[i, 0], velocity[i, 1], dt)
    out = compose_poses(poses[i], part)
    out[:, 2] = poses[i, 2] + part[:, 2]
    return out


def turned_and_travelled(
    stamps: FloatArray, velocity: FloatArray, query: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Cumulative ``∫|ω| dt`` and ``∫|v| dt`` (k,) from the first odometry stamp to each query time."""
    dt = np.diff(stamps)
    turn = np.concatenate([[0.0], np.cumsum(np.abs(velocity[:-1, 1]) * dt)])
    dist = np.concatenate([[0.0], np.cumsum(np.abs(velocity[:-1, 0]) * dt)])
    i = np.clip(np.searchsorted(stamps, query, side="right") - 1, 0, stamps.shape[0] - 1)
    rest = np.maximum(query - stamps[i], 0.0)
    return turn[i] + np.abs(velocity[i, 1]) * rest, dist[i] + np.abs(velocity[i, 0]) * rest


def increment_bounds(turn: FloatArray, dist: FloatArray, dt: FloatArray, cfg: MrclamConfig) -> FloatArray:
    """Half-widths (k, 3) of the box bounding each increment's error, from the angle turned (k,),
    the distance travelled (k,) and the time (k,) since the previous event (errors of commanded
    velocities accumulate along the path, not only with the net increment)."""
    bxy = cfg.bound_trans_per_m * dist + cfg.bound_trans_floor + cfg.bound_trans_per_s * dt
    bth = (
        cfg.bound_rot_per_rad * turn
        + cfg.bound_rot_per_m * dist
        + cfg.bound_rot_floor
        + cfg.bound_rot_per_s * dt
    )
    return np.stack([bxy, bxy, bth], axis=-1)


# ---------------------------------------------------------------------------------- initialisation
@dataclass(frozen=True, eq=False)
class WindowInit:
    """A window initialisation: pose at event ``last`` (after it), votes, associations of the window."""

    pose: FloatArray
    last: int
    votes: int
    n_bearings: int
    reason: str = "ok"

    def __bool__(self) -> bool:
        return self.reason == "ok"


def _predicted(start: FloatArray, rel: FloatArray, landmarks: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Bearings (…, K, M) and ranges from poses ``start ⊕ rel_k``; start (…, 3), rel (K, 3)."""
    c = np.cos(start[..., 2])[..., None]
    s = np.sin(start[..., 2])[..., None]
    px = start[..., 0][..., None] + c * rel[:, 0] - s * rel[:, 1]
    py = start[..., 1][..., None] + s * rel[:, 0] + c * rel[:, 1]
    th = start[..., 2][..., None] + rel[:, 2]
    dx = landmarks[:, 0] - px[..., None]
    dy = landmarks[:, 1] - py[..., None]
    return wrap_angle(np.arctan2(dy, dx) - th[..., None]), np.hypot(dx, dy)


@njit(cache=True)
def _vote_kernel(
    gx: FloatArray,
    gy: FloatArray,
    headings: FloatArray,
    bearings: FloatArray,
    rel: FloatArray,
    landmarks: FloatArray,
    tol: float,
    max_range: float,
    frame_start: IntArray,
    fov: float,
    seen_range: float,
    miss_weight: float,
) -> tuple[IntArray, FloatArray]:  # pragma: no cover - jitted
    """Votes (H, G) and residual costs of every grid pose (heading h, position g) for the bearings.

    A vote is a bearing explained by some landmark within ``tol``; a landmark predicted inside the
    field of view ``|α| < fov`` and within ``seen_range`` in a frame without a bearing explaining it is
    a miss and costs ``miss_weight`` votes (negative evidence; 0 disables it: MRCLAM's camera misses
    most landmarks in view, so misses are not evidence there).
    ``frame_start`` (F + 1,) indexes the bearings of each frame (same stamp)."""
    n_h = headings.shape[0]
    n_g = gx.shape[0]
    k = bearings.shape[0]
    m = landmarks.shape[0]
    votes = np.zeros((n_h, n_g), dtype=np.intp)
    cost = np.zeros((n_h, n_g))
    two_pi = 2.0 * math.pi
    for h in range(n_h):
        th0 = headings[h]
        c = math.cos(th0)
        s = math.sin(th0)
        for g in range(n_g):
            v = 0
            cs = 0.0
            for i in range(k):
                px = gx[g] + c * rel[i, 0] - s * rel[i, 1]
                py = gy[g] + s * rel[i, 0] + c * rel[i, 1]
                th = th0 + rel[i, 2]
                best = tol
                for j in range(m):
                    dx = landmarks[j, 0] - px
                    dy = landmarks[j, 1] - py
                    if dx * dx + dy * dy > max_range * max_range:
                        continue
                    e = (bearings[i] - (math.atan2(dy, dx) - th) + math.pi) % two_pi - math.pi
                    e = abs(e)
                    if e < best:
                        best = e
                if best < tol:
                    v += 1
                cs += best
            misses = 0
            n_frames = frame_start.shape[0] - 1 if miss_weight > 0 else 0
            for f in range(n_frames):
                i0 = frame_start[f]
                px = gx[g] + c * rel[i0, 0] - s * rel[i0, 1]
                py = gy[g] + s * rel[i0, 0] + c * rel[i0, 1]
                th = th0 + rel[i0, 2]
                for j in range(m):
                    dx = landmarks[j, 0] - px
                    dy = landmarks[j, 1] - py
                    if dx * dx + dy * dy > seen_range * seen_range:
                        continue
                    a = (math.atan2(dy, dx) - th + math.pi) % two_pi - math.pi
                    if abs(a) > fov:
                        continue
                    seen = False
                    for i in range(i0, frame_start[f + 1]):
                        e = abs((bearings[i] - a + math.pi) % two_pi - math.pi)
                        if e < tol:
                            seen = True
                            break
                    if not seen:
                        misses += 1
            votes[h, g] = v - round(miss_weight * misses)
            cost[h, g] = cs
    return votes, cost


def initialize_window(
    bearings: FloatArray,
    stamps: FloatArray,
    rel: FloatArray,
    landmarks: FloatArray,
    cfg: MrclamConfig,
    area: FloatArray,
) -> tuple[FloatArray, int] | None:
    """Pose at the window start (3,) from K bearings taken at odometry offsets rel (K, 3).

    Voting over a grid of poses (`_vote_kernel`), then Gauss–Newton on the nearest associations.
    Returns ``(pose, votes)`` or None when too few bearings agree, when the refined pose explains
    the bearings with fewer than 3 distinct landmarks (an under-determined, e.g. two-landmark,
    window), or when a distinct pose (> 1 m or > 0.5 rad away) gets nearly as many votes.
    """
    k = bearings.shape[0]
    if k < cfg.init_min_bearings:
        return None
    xs = np.arange(area[0, 0], area[1, 0] + 1e-9, cfg.init_grid)
    ys = np.arange(area[0, 1], area[1, 1] + 1e-9, cfg.init_grid)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    gx, gy = np.ascontiguousarray(gx.ravel()), np.ascontiguousarray(gy.ravel())
    heads = np.arange(-math.pi, math.pi, cfg.init_heading_step)
    frame_start = np.flatnonzero(np.r_[True, np.diff(stamps) > 1e-6, True]).astype(np.intp)
    votes, cost = _vote_kernel(
        gx, gy, heads, np.ascontiguousarray(bearings), np.ascontiguousarray(rel),
        np.ascontiguousarray(landmarks), float(cfg.init_tolerance), float(cfg.max_range),
        frame_start, float(cfg.fov), float(cfg.seen_range), float(cfg.miss_weight),
    )  # fmt: skip
    flat = np.lexsort((cost.ravel(), -votes.ravel()))
    h0, g0 = np.unravel_index(int(flat[0]), votes.shape)
    best_votes = int(votes[h0, g0])
    if best_votes < math.ceil(cfg.init_min_fraction * cfg.init_min_bearings):
        return None
    far = (np.hypot(gx[None, :] - gx[g0], gy[None, :] - gy[g0]) > 1.0) | (
        np.abs(wrap_angle(heads[:, None] - heads[h0])) > 0.5
    )
    second = int(votes[far].max()) if np.any(far) else 0
    if second >= best_votes - max(1, math.floor(0.04 * best_votes)):
        return None
    pose = np.array([gx[g0], gy[g0], heads[h0]])
    j = np.zeros(k, dtype=np.intp)
    use = np.zeros(k, dtype=bool)
    for _ in range(8):  # Gauss–Newton on the nearest associations
        pred, _ = _predicted(pose, rel, landmarks)
        err = wrap_angle(bearings[:, None] - pred)
        j = np.argmin(np.abs(err), axis=1)
        r = err[np.arange(k), j]
        use = np.abs(r) < 2 * cfg.init_tolerance
        if np.count_nonzero(use) < 3:
            return None
        jac = np.zeros((k, 3))
        h = 1e-6
        for a in range(3):
            dp = pose.copy()
            dp[a] += h
            pa, _ = _predicted(dp, rel, landmarks)
            jac[:, a] = (wrap_angle(pa[np.arange(k), j] - pred[np.arange(k), j])) / h
        step, *_ = np.linalg.lstsq(jac[use], r[use], rcond=None)
        pose = pose + step
        if np.max(np.abs(step)) < 1e-6:
            break
    if np.unique(j[use]).size < 3:
        return None
    pose[2] = float(wrap_angle(pose[2]))
    return pose, best_votes


# ---------------------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class EstimatorResult:
    """One estimator's run over one robot's bearing events (after initialisation)."""

    name: str
    stamps: FloatArray
    poses: FloatArray
    position_error: FloatArray
    heading_error: FloatArray
    association: IntArray
    truth: IntArray
    inside: FloatArray  # 1/0 Vicon pose inside the bounding set (NaN: no set, EKF)
    n_reinit: int
    seconds: float

    def summary(self) -> dict[str, float | int | str]:
        used = self.association >= 0
        agree = float(np.mean(self.association[used] == self.truth[used])) if np.any(used) else float("nan")
        pe = self.position_error
        ins = self.inside[np.isfinite(self.inside)]
        return {
            "estimator": self.name,
            "n_events": int(pe.size),
            "position_median_m": float(np.median(pe)) if pe.size else float("nan"),
            "position_p90_m": float(np.percentile(pe, 90)) if pe.size else float("nan"),
            "heading_median_deg": float(np.degrees(np.median(np.abs(self.heading_error))))
            if pe.size
            else float("nan"),
            "bearings_used": int(np.count_nonzero(used)),
            "association_agreement": agree,
            "inside_set_fraction": float(np.mean(ins)) if ins.size else float("nan"),
            "n_reinit": self.n_reinit,
            "seconds": self.seconds,
        }


@dataclass(frozen=True, eq=False)
class RobotResult:
    robot: int
    n_bearings: int
    n_false_bearings: int
    init_time: float
    estimators: tuple[EstimatorResult, ...]

    def summary(self) -> dict[str, Any]:
        return {
            "robot": self.robot,
            "n_bearings": self.n_bearings,
            "n_false_bearings": self.n_false_bearings,
            "init_after_s": self.init_time,
            "estimators": [e.summary() for e in self.estimators],
        }


# -------------------------------------------------------------------------------------------- run
@dataclass(frozen=True, eq=False)
class _Events:
    stamps: FloatArray
    bearings: FloatArray
    truth: IntArray  # landmark index or −1
    odo: FloatArray  # odometry pose at each event (K, 3)


def _events(robot: MrclamRobot, landmark_subjects: IntArray, cfg: MrclamConfig) -> _Events:
    m = robot.measurements
    is_lm = np.isin(m.subjects, landmark_subjects)
    keep = is_lm if not cfg.use_robot_bearings else np.ones(len(m), dtype=bool)
    index = {int(s): i for i, s in enumerate(landmark_subjects)}
    truth = np.array([index.get(int(s), -1) for s in m.subjects[keep]], dtype=np.intp)
    t = m.stamps[keep]
    ts = robot.odometry_stamps + cfg.odometry_delay
    dr = dead_reckoning(ts, robot.odometry)
    odo = odometry_at(ts, robot.odometry, dr, t)
    return _Events(t, m.bearings[keep], truth, odo)


def _score(
    name: str, ev: _Events, start: int, poses: FloatArray, robot: MrclamRobot, assoc: IntArray,
    inside: FloatArray, n_reinit: int, seconds: float,
) -> EstimatorResult:  # fmt: skip
    t = ev.stamps[start:]
    ref = interpolate_poses(robot.groundtruth_stamps, robot.groundtruth, t)
    p = poses[start:]
    e = p - ref
    return EstimatorResult(
        name, t, p, np.hypot(e[:, 0], e[:, 1]), wrap_angle(e[:, 2]), assoc[start:], ev.truth[start:],
        inside[start:], n_reinit, seconds,
    )  # fmt: skip


def _first_init(
    ev: _Events, lm: FloatArray, cfg: MrclamConfig, area: FloatArray, from_event: int
) -> WindowInit:
    """Slide a window from ``from_event`` until it initialises; the pose is after the window's last event."""
    k_all = ev.stamps.shape[0]
    i = from_event
    while i < k_all:
        j = int(np.searchsorted(ev.stamps, ev.stamps[i] + cfg.init_window, side="right")) - 1
        if j <= i:
            i += 1
            continue
        rel = relative_pose(ev.odo[i], ev.odo[i : j + 1])
        rel[:, 2] = ev.odo[i : j + 1, 2] - ev.odo[i, 2]
        got = initialize_window(ev.bearings[i : j + 1], ev.stamps[i : j + 1], rel, lm, cfg, area)
        if got is not None:
            pose0, votes = got
            end = compose_poses(pose0, rel[-1])
            return WindowInit(end, j, votes, j - i + 1)
        # move on by half a window
        i = int(np.searchsorted(ev.stamps, ev.stamps[i] + 0.5 * cfg.init_window, side="right"))
    return WindowInit(np.zeros(3), k_all, 0, 0, "never initialised")


def cluster_landmarks(positions: FloatArray, radius: float) -> tuple[FloatArray, FloatArray, IntArray]:
    """Group landmarks closer than ``radius`` (greedy, map order) into one landmark at the group's
    centroid. Returns centroids (C, 2), each group's radius (C,) (largest member distance) and the group
    of each landmark (M,). ``radius = 0`` keeps every landmark on its own.

    Indistinguishable landmarks a few decimetres apart make every bearing at range ambiguous; as one
    landmark with a bound covering the group they are associated without ambiguity.
    """
    m = positions.shape[0]
    member = np.full(m, -1, dtype=np.intp)
    groups: list[list[int]] = []
    for i in range(m):
        for g, idx in enumerate(groups):
            c = positions[idx].mean(axis=0)
            if math.hypot(*(positions[i] - c)) <= radius:
                idx.append(i)
                member[i] = g
                break
        else:
            member[i] = len(groups)
            groups.append([i])
    cent = np.array([positions[idx].mean(axis=0) for idx in groups])
    rad = np.array([float(np.max(np.hypot(*(positions[idx] - cent[g]).T))) for g, idx in enumerate(groups)])
    return cent, rad, member


def _increments(rob: MrclamRobot, ev: _Events, cfg: MrclamConfig) -> tuple[FloatArray, FloatArray]:
    """Dead-reckoning increments (K, 3) between consecutive events and their box half-widths (K, 3)
    (zero for a bearing of the same frame as the previous one)."""
    inc = relative_pose(np.vstack([ev.odo[:1], ev.odo[:-1]]), ev.odo)
    inc[:, 2] = np.diff(ev.odo[:, 2], prepend=ev.odo[0, 2])
    turn, dist = turned_and_travelled(rob.odometry_stamps + cfg.odometry_delay, rob.odometry, ev.stamps)
    dt = np.diff(ev.stamps, prepend=ev.stamps[0])
    bounds = increment_bounds(np.diff(turn, prepend=turn[0]), np.diff(dist, prepend=dist[0]), dt, cfg)
    same = dt <= 1e-9
    bounds[same] = 0.0
    inc[same] = 0.0
    return inc, bounds


def run_robot(folder: str | Path, robot: int, config: MrclamConfig | None = None) -> RobotResult:
    """Localize one MRCLAM robot with the configured estimators; see the module docstring."""
    from loc2d.estimation.bearing_tracking import AssociationConfig, track_ekf, track_set_membership
    from loc2d.estimation.set_membership import TrackerConfig

    cfg = config or MrclamConfig()
    ds = load_dataset(folder)
    rob = load_robot(folder, robot, ds.barcodes)
    lm_pos, radius, member = cluster_landmarks(ds.landmarks.positions, cfg.cluster_radius)
    ev = _events(rob, ds.landmarks.subjects, cfg)
    ev = _Events(ev.stamps, ev.bearings, np.where(ev.truth >= 0, member[ev.truth], -1), ev.odo)
    k_all = ev.stamps.shape[0]
    if k_all < cfg.init_min_bearings:
        raise InputError(f"robot {robot}: only {k_all} bearings")
    area = np.stack([lm_pos.min(axis=0) - 0.5, lm_pos.max(axis=0) + 0.5])
    inc, bounds = _increments(rob, ev, cfg)
    if cfg.init == "groundtruth":
        # labelled fallback that isolates the trackers: the Vicon pose at the first bearing event
        gt0 = interpolate_poses(rob.groundtruth_stamps, rob.groundtruth, ev.stamps[:1])[0]
        init = WindowInit(gt0, 0, 0, 0)
    else:
        init = _first_init(ev, lm_pos, cfg, area, 0)
    if not init:
        raise InputError(f"robot {robot}: the bearings never initialised the pose")
    s0 = init.last
    sub = slice(s0 + 1, k_all)
    n_sub = k_all - s0 - 1
    shape0 = np.diag([cfg.init_bound_xy**2, cfg.init_bound_xy**2, cfg.init_bound_heading**2])
    acfg = AssociationConfig(
        margin=cfg.assoc_margin,
        fov=cfg.camera_fov,
        max_range=cfg.max_range,
        max_rejected=cfg.max_inconsistent,
        gate=cfg.ekf_gate,
    )

    failed_from = [k_all]  # a window search that failed from event k fails from every later event

    def reinit(scale: float) -> Any:
        def call(k: int) -> tuple[FloatArray, FloatArray, int] | None:
            if not cfg.reinit or s0 + 1 + k + 1 >= failed_from[0]:
                return None
            w = _first_init(ev, lm_pos, cfg, area, s0 + 1 + k + 1)
            if not w or w.last - (s0 + 1) >= n_sub:
                failed_from[0] = min(failed_from[0], s0 + 1 + k + 1)
                return None
            return w.pose, shape0 * scale, int(w.last - (s0 + 1))

        return call

    results: list[EstimatorResult] = []
    ref = interpolate_poses(rob.groundtruth_stamps, rob.groundtruth, ev.stamps[sub])
    if "sm" in cfg.estimators:
        tcfg = cfg.tracker or TrackerConfig(linearization_margin=False)
        t0 = time.perf_counter()
        tr = track_set_membership(
            init.pose, shape0, ev.bearings[sub], inc[sub],
            3.0 * np.einsum("ki,ij->kij", bounds[sub] ** 2, np.eye(3)),
            lm_pos, radius + cfg.landmark_radius, cfg.bound_alpha,
            config=acfg, tracker=tcfg, reinitialize=reinit(1.0),
        )  # fmt: skip
        sec = time.perf_counter() - t0
        poses = np.vstack([np.tile(init.pose, (s0 + 1, 1)), tr.centers])
        assoc = np.concatenate([np.full(s0 + 1, -1, dtype=np.intp), tr.landmarks])
        d = ref - tr.centers
        d[:, 2] = wrap_angle(d[:, 2])
        inside_sub = np.einsum("ki,ki->k", d, np.linalg.solve(tr.shapes, d[..., None])[..., 0]) <= 1.0
        inside = np.concatenate([np.full(s0 + 1, np.nan), inside_sub.astype(np.float64)])
        results.append(
            _score("set-membership", ev, s0 + 1, poses, rob, assoc, inside, len(tr.reinit_events), sec)
        )
    if "ekf" in cfg.estimators:
        t0 = time.perf_counter()
        et = track_ekf(
            init.pose, shape0 / 4.0, ev.bearings[sub], inc[sub],
            np.einsum("ki,ij->kij", (bounds[sub] / 2.0) ** 2, np.eye(3)),
            lm_pos, (radius + cfg.landmark_radius) / 2.0, cfg.sigma_bearing,
            config=acfg, reinitialize=reinit(0.25),
        )  # fmt: skip
        sec = time.perf_counter() - t0
        poses = np.vstack([np.tile(init.pose, (s0 + 1, 1)), et.centers])
        assoc = np.concatenate([np.full(s0 + 1, -1, dtype=np.intp), et.landmarks])
        nan = np.full(k_all, np.nan)
        results.append(_score("EKF", ev, s0 + 1, poses, rob, assoc, nan, len(et.reinit_events), sec))
    return RobotResult(
        robot, k_all, int(np.count_nonzero(ev.truth < 0)), float(ev.stamps[s0] - ev.stamps[0]), tuple(results)
    )


def run_mrclam(
    folder: str | Path,
    robots: list[int] | tuple[int, ...] = (1, 2, 3, 4, 5),
    config: MrclamConfig | None = None,
    *,
    progress: bool = False,
    out_dir: str | Path | None = None,
) -> list[RobotResult]:
    """`run_robot` for each robot; with ``out_dir`` a trajectory figure per robot."""
    cfg = config or MrclamConfig()
    out: list[RobotResult] = []
    it: Any = robots
    if progress:
        try:
            from tqdm import tqdm

            it = tqdm(list(robots), unit="robot", desc="mrclam")
        except ImportError:  # pragma: no cover
            it = robots
    for r in it:
        res = run_robot(folder, int(r), cfg)
        out.append(res)
        if out_dir is not None and res.estimators:
            try:
                from loc2d.plot.logs import plot_trajectories

                ds = load_dataset(folder)
                rob = load_robot(folder, int(r), ds.barcodes)
                est = res.estimators[0]
                plot_trajectories(
                    Path(out_dir) / f"mrclam_robot{r}.png",
                    est.poses,
                    reference=rob.groundtruth[::20],
                    landmarks=ds.landmarks.positions,
                    title=f"MRCLAM 7 robot {r}: {est.name}",
                )
            except ImportError:  # pragma: no cover
                pass
    return out


def format_rows(results: list[RobotResult]) -> tuple[list[str], list[list[Any]]]:
    """Table headers and rows (robot × estimator)."""
    headers = ["robot", "estimator", "events", "pos median [m]", "pos p90 [m]", "head median [deg]",
               "bearings used", "assoc agree", "inside set", "reinit"]  # fmt: skip
    rows: list[list[Any]] = []
    for r in results:
        for e in r.estimators:
            s = e.summary()
            rows.append([
                r.robot, s["estimator"], s["n_events"], s["position_median_m"], s["position_p90_m"],
                s["heading_median_deg"], s["bearings_used"], s["association_agreement"],
                s["inside_set_fraction"], s["n_reinit"],
            ])  # fmt: skip
    return headers, rows
