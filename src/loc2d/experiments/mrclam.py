"""UTIAS MRCLAM Dataset 7: bearing-only localization of each robot (issue 5, item 5).

Inputs per robot: the commanded-velocity odometry (v, ω) and the camera's bearings — ranges unused,
barcodes unused for association (they only score it afterwards). Bearings to the other robots are fed
too (``use_robot_bearings``): they are false bearings for a landmark map, which the estimators must
reject. The 15 landmarks stand in 6 groups of 2–3 a few decimetres apart, and the map is nearly
point-symmetric (rotating it by 180° about (2.1, 0) maps 5 of the 6 groups onto groups), so a short
stretch of bearings from a ±34° camera is often explained about as well by a wrong pose.

- Dead reckoning: (v, ω) held constant between odometry rows and integrated exactly along arcs,
  applied ``odometry_delay`` (0.2 s) after their stamps (the commands take effect late: the lag that
  best matches the Vicon yaw rate is 0.2 s for all five robots). The increment between two bearing
  frames is ``Δ = o(t_{k−1})⁻¹ ⊕ o(t_k)``; its error covariance grows with the distance travelled,
  the angle turned and the time (``sigma_*``), its box bound likewise (``bound_*``, `increment_bounds`).
- EKF bank (`loc2d.estimation.bearing_mht`): Gaussian-sum tracker over (x, y, ψ, g) with a clutter
  hypothesis per bearing; g, the gain of the commanded turn rate, is estimated (it settles at
  0.88–0.93: the Creates turn less than commanded). Reported as "EKF bank": the best hypothesis.
- Initialisation (``init="bearings"``, the default): the bearings of the first ``init_window``
  seconds are tied together by the odometry (for each turn gain of ``init_gains``) and the poses at
  the window start that explain most of them within ``init_tolerance`` are found by voting over a
  grid (`window_modes`); the ``init_modes`` best distinct modes all enter the bank, which re-reads
  the window's bearings and decides between them. While the bank looks lost (fewer than
  ``reseed_explained`` of its last ``reseed_count`` bearings explained by landmarks, or a position
  spread over ``reseed_spread``) the modes of the last window are added every ``reseed_interval``
  seconds, ``reseed_penalty`` nats below the best (``reinit``). ``init="groundtruth"`` (labelled
  "tracking only") starts at the Vicon pose of the first event.
- Set-membership (`loc2d.estimation.set_membership`: `propagate`, `fuse_bearing`): the ellipsoidal
  bound of §4 propagated with the box bounds and intersected with the strip of each bearing the bank
  associated (δα = ``bound_alpha``, landmark disc ``landmark_radius``); it starts from the bank's
  covariance scaled by ``sm_seed_scale`` and restarts from it when the bank's estimate leaves the set
  by more than ``sm_reseed_distance`` (squared set distance), after ``max_inconsistent`` contradicting
  bearings in a row, or when the set has grown beyond ``sm_max_trace``.
- Smoother (`loc2d.estimation.bearing_smoother`, offline, estimator "smoother"): the whole log
  re-estimated at once from the bank's trajectory — every frame's pose, the turn gain and translation
  scale per minute — by robust (Cauchy) Gauss–Newton, with the bearings re-associated at the smoothed
  poses after each solve. It uses the future, so it is not a tracker; it is reported beside them as
  what offline localization of a log reaches. It has no bounding set ("inside" is not defined).
  With ``estimate_camera_offset`` it also self-calibrates the camera's position in the robot frame
  (robot 4's camera sits ~0.1 m ahead of the point Vicon tracks; bearings locate the camera).
- ``association="barcodes"`` (labelled ``[barcodes]``; not the result): every estimator is given the
  barcode identities (a bearing may only be its own landmark, another robot's bearing only clutter).
  This measures what a bearing tracker reaches when association is solved: the ceiling of the task.
  With ``reinit``, a bank that rejected most of its last identified bearings (or spread out) is
  re-seeded from the N-bearing solve of a frame with ≥ 3 distinct identified landmarks instead of by
  the vote (``reseed_sigma_*`` its covariance, ``reseed_penalty`` below the best).
- Scoring at every bearing event after the initialisation window: the estimate against Vicon
  interpolated at the event time; the association against the barcodes, per landmark and per group
  of landmarks closer than ``cluster_radius``; the fraction of Vicon poses inside the bounding set
  (set-membership) or inside the 99 % ellipsoid (EKF bank).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.bearing_mht import Hypothesis, MhtConfig, MhtTrack, track_mht
from loc2d.estimation.bearing_smoother import SmootherConfig, smooth_bearings
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import compose_poses, relative_pose
from loc2d.io.mrclam import MrclamRobot, load_dataset, load_robot
from loc2d.io.records import interpolate_poses

__all__ = [
    "MrclamConfig",
    "RobotResult",
    "camera_increments",
    "dead_reckoning",
    "format_rows",
    "initialize_window",
    "run_mrclam",
    "run_robot",
]


@dataclass(frozen=True)
class MrclamConfig:
    """Parameters of the MRCLAM runs (SI units, radians).

    Odometry error model of the EKF bank, per increment between two bearing frames (d the distance
    travelled, θ the angle turned, Δt the time, Δt_s the time turning on the spot): σ_xy² = (a·d)² + b²·Δt,
    σ_ψ² = (c·θ)² + e²·Δt + s²·Δt_s (s = ``sigma_rot_spin_per_sqrt_s``, 0 by default; see `spin_time`);
    the set-membership tracker gets the box ``increment_bounds`` (``bound_*``).
    """

    estimators: tuple[str, ...] = ("sm", "ekf", "smoother")
    mht: MhtConfig | None = None
    smoother: SmootherConfig | None = None
    use_robot_bearings: bool = True
    max_range: float = 10.0
    odometry_delay: float = 0.2
    sigma_trans_per_m: float = 0.1
    sigma_trans_per_sqrt_s: float = 0.01
    sigma_rot_per_rad: float = 0.05
    sigma_rot_per_sqrt_s: float = 0.04
    sigma_rot_spin_per_sqrt_s: float = 0.0
    spin_speed: float = 0.02
    sigma_gain: float = 0.1
    sigma_scale: float = 0.1
    bound_alpha: float = 0.08
    landmark_radius: float = 0.03
    bound_trans_per_m: float = 0.3
    bound_trans_floor: float = 0.005
    bound_rot_per_rad: float = 0.3
    bound_rot_per_m: float = 0.3
    bound_rot_floor: float = 0.005
    bound_trans_per_s: float = 0.01
    bound_rot_per_s: float = 0.05
    sm_seed_scale: float = 11.34
    sm_reseed_distance: float = 4.0
    sm_max_trace: float = 100.0
    max_inconsistent: int = 12
    init: str = "bearings"
    association: str = "bearings"
    estimate_camera_offset: bool = False
    camera_offset: tuple[float, float] = (0.0, 0.0)
    init_window: float = 10.0
    init_grid: float = 0.2
    init_heading_step: float = math.radians(4.0)
    init_tolerance: float = 0.1
    init_gains: tuple[float, ...] = (0.85, 0.9, 0.95, 1.0)
    init_modes: int = 12
    init_sigma_xy: float = 0.15
    init_sigma_heading: float = 0.06
    fov: float = math.radians(28.0)
    seen_range: float = 4.0
    miss_weight: float = 0.0
    init_min_bearings: int = 8
    init_min_fraction: float = 0.6
    area_margin: float = 1.5
    reinit: bool = True
    reseed_interval: float = 10.0
    reseed_count: int = 12
    reseed_explained: float = 0.4
    reseed_spread: float = 0.5
    reseed_modes: int = 4
    reseed_penalty: float = 3.0
    reseed_sigma_xy: float = 0.3
    reseed_sigma_heading: float = 0.1
    cluster_radius: float = 0.3
    tracker: Any = None

    def __post_init__(self) -> None:
        for e in self.estimators:
            if e not in ("sm", "ekf", "smoother", "snapshot"):
                raise InputError(f"estimators must be among 'sm', 'ekf', 'smoother', 'snapshot', got {e!r}")
        if "snapshot" in self.estimators and self.association != "barcodes":
            raise InputError("the snapshot estimator needs association='barcodes' (it solves frames alone)")
        if self.init not in ("bearings", "groundtruth"):
            raise InputError(f"init must be 'bearings' or 'groundtruth', got {self.init!r}")
        off = self.camera_offset
        if not (len(off) == 2 and all(isinstance(v, int | float) and math.isfinite(v) for v in off)):
            raise InputError(f"camera_offset must be two finite numbers (x, y) [m], got {off}")
        if self.association not in ("bearings", "barcodes"):
            raise InputError(f"association must be 'bearings' or 'barcodes', got {self.association!r}")
        if not (self.bound_alpha > 0 and self.init_window > 0 and self.init_modes >= 1):
            raise InputError("bound_alpha and init_window must be > 0 and init_modes ≥ 1")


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
    return _accumulate(inc)


def _accumulate(inc: FloatArray, gain: float = 1.0) -> FloatArray:
    """Poses (n + 1, 3) from the origin through the increments (n, 3), each in the previous pose's
    frame, with the heading increments scaled by ``gain`` (heading unwrapped)."""
    poses = np.zeros((inc.shape[0] + 1, 3))
    x = y = th = 0.0
    for i in range(inc.shape[0]):
        c, s = math.cos(th), math.sin(th)
        x += c * inc[i, 0] - s * inc[i, 1]
        y += s * inc[i, 0] + c * inc[i, 1]
        th += gain * inc[i, 2]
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


def spin_time(stamps: FloatArray, velocity: FloatArray, query: FloatArray, speed: float) -> FloatArray:
    """Cumulative time (k,) from the first odometry stamp to each query time during which the robot is
    commanded to turn on the spot (|v| < ``speed``, ω ≠ 0). MRCLAM's commanded turn rates are least
    reliable there: the heading error over 1 s is 0.068–0.094 rad rms against Vicon on the spot and
    0.023–0.030 rad while driving (robots 2–5; robot 1 never turns on the spot)."""
    spin = (np.abs(velocity[:, 0]) < speed) & (velocity[:, 1] != 0.0)
    cum = np.concatenate([[0.0], np.cumsum(spin[:-1] * np.diff(stamps))])
    i = np.clip(np.searchsorted(stamps, query, side="right") - 1, 0, stamps.shape[0] - 1)
    out: FloatArray = cum[i] + spin[i] * np.maximum(query - stamps[i], 0.0)
    return out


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


def _vote_grid(
    bearings: FloatArray, stamps: FloatArray, rel: FloatArray, landmarks: FloatArray, cfg: MrclamConfig,
    area: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, IntArray, FloatArray]:  # fmt: skip
    """`_vote_kernel` over the grid of ``area`` ((2, 2): min, max corner) at ``init_grid`` and
    ``init_heading_step``: grid x (G,), y (G,), headings (H,), votes (H, G) and costs (H, G)."""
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
    return gx, gy, heads, votes, cost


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
    gx, gy, heads, votes, cost = _vote_grid(bearings, stamps, rel, landmarks, cfg, area)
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


def window_modes(
    bearings: FloatArray,
    stamps: FloatArray,
    rel: FloatArray,
    landmarks: FloatArray,
    cfg: MrclamConfig,
    area: FloatArray,
    n_modes: int,
) -> tuple[FloatArray, IntArray]:
    """The ``n_modes`` best distinct poses (≤ n_modes, 3) at the window start and their votes.

    The same vote as `initialize_window` (`_vote_kernel`), but instead of insisting on one winner the
    best poses more than 1 m or 0.5 rad apart (greedy non-maximum suppression) are all returned, best
    first, down to ``init_min_fraction`` of the best vote: bearing windows from a ±34° camera are
    often ambiguous, and the multi-hypothesis tracker decides between the modes with later bearings.
    """
    k = bearings.shape[0]
    if k < cfg.init_min_bearings:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.intp)
    gx, gy, heads, votes, cost = _vote_grid(bearings, stamps, rel, landmarks, cfg, area)
    order = np.lexsort((cost.ravel(), -votes.ravel()))
    best = int(votes.ravel()[order[0]])
    floor = max(math.ceil(cfg.init_min_fraction * best), 3)
    modes: list[tuple[float, float, float]] = []
    mv: list[int] = []
    for flat in order:
        v = int(votes.ravel()[flat])
        if v < floor or len(modes) >= n_modes:
            break
        h, g = np.unravel_index(int(flat), votes.shape)
        p = (float(gx[g]), float(gy[g]), float(heads[h]))
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) > 1.0 or abs(float(wrap_angle(p[2] - q[2]))) > 0.5
               for q in modes):  # fmt: skip
            modes.append(p)
            mv.append(v)
    return np.array(modes).reshape(-1, 3), np.array(mv, dtype=np.intp)


# ---------------------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class EstimatorResult:
    """One estimator's run over one robot's bearing events (after initialisation).

    ``association`` holds the landmark index each bearing was fused with (−1: not used) and ``truth``
    the barcode's landmark (−1: another robot); ``group`` maps landmark indices to the groups of
    landmarks closer than ``MrclamConfig.cluster_radius`` (scored as the coarser agreement).
    """

    name: str
    stamps: FloatArray
    poses: FloatArray
    position_error: FloatArray
    heading_error: FloatArray
    association: IntArray
    truth: IntArray
    group: IntArray
    inside: FloatArray  # 1/0 Vicon pose inside the bounding set / the 99 % ellipsoid
    n_reinit: int
    seconds: float
    camera_offset: tuple[float, float] | None = None  # the smoother's camera position in the robot frame

    def summary(self) -> dict[str, float | int | str | list[float]]:
        used = self.association >= 0
        a, tr = self.association[used], self.truth[used]
        agree = float(np.mean(a == tr)) if a.size else float("nan")
        gt = np.where(tr >= 0, self.group[np.maximum(tr, 0)], -1)
        agree_g = float(np.mean(self.group[a] == gt)) if a.size else float("nan")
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
            "robot_bearings_used": int(np.count_nonzero(tr < 0)),
            "association_agreement": agree,
            "group_agreement": agree_g,
            "inside_fraction": float(np.mean(ins)) if ins.size else float("nan"),
            "n_reinit": self.n_reinit,
            "seconds": self.seconds,
            **({} if self.camera_offset is None else {"camera_offset_m": list(self.camera_offset)}),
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
    odo: FloatArray  # odometry pose at each event (K, 3), unwrapped heading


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


def cluster_landmarks(positions: FloatArray, radius: float) -> tuple[FloatArray, FloatArray, IntArray]:
    """Group landmarks closer than ``radius`` (greedy, map order) into one landmark at the group's
    centroid. Returns centroids (C, 2), each group's radius (C,) (largest member distance) and the group
    of each landmark (M,). ``radius = 0`` keeps every landmark on its own.

    Used to score the association at the group level: at MRCLAM's ranges the landmarks of a group are
    a few hundredths of a radian apart, about the camera's bearing error.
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


def _increments(
    rob: MrclamRobot, ev: _Events, cfg: MrclamConfig
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Dead-reckoning increments (K, 3) between consecutive events, their box half-widths (K, 3) for
    the set-membership tracker and their error covariances (K, 3, 3) for the EKF bank (all zero for a
    bearing of the same frame as the previous one)."""
    inc = relative_pose(np.vstack([ev.odo[:1], ev.odo[:-1]]), ev.odo)
    inc[:, 2] = np.diff(ev.odo[:, 2], prepend=ev.odo[0, 2])
    turn, dist = turned_and_travelled(rob.odometry_stamps + cfg.odometry_delay, rob.odometry, ev.stamps)
    dt = np.diff(ev.stamps, prepend=ev.stamps[0])
    dturn = np.diff(turn, prepend=turn[0])
    ddist = np.diff(dist, prepend=dist[0])
    bounds = increment_bounds(dturn, ddist, dt, cfg)
    var_xy = (cfg.sigma_trans_per_m * ddist) ** 2 + cfg.sigma_trans_per_sqrt_s**2 * dt
    var_th = (cfg.sigma_rot_per_rad * dturn) ** 2 + cfg.sigma_rot_per_sqrt_s**2 * dt
    if cfg.sigma_rot_spin_per_sqrt_s > 0:  # turning on the spot: extra heading noise (`spin_time`)
        spun = spin_time(rob.odometry_stamps + cfg.odometry_delay, rob.odometry, ev.stamps, cfg.spin_speed)
        dspin = np.diff(spun, prepend=spun[0])
        var_th = var_th + cfg.sigma_rot_spin_per_sqrt_s**2 * dspin
        bounds[:, 2] += 3.0 * cfg.sigma_rot_spin_per_sqrt_s * np.sqrt(dspin)
    cov = np.zeros((ev.stamps.shape[0], 3, 3))
    cov[:, 0, 0] = var_xy
    cov[:, 1, 1] = var_xy
    cov[:, 2, 2] = var_th
    same = dt <= 1e-9
    bounds[same] = 0.0
    inc[same] = 0.0
    cov[same] = 0.0
    return inc, bounds, cov


def camera_increments(
    inc: FloatArray, cov: FloatArray, bounds: FloatArray, offset: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Increments of the camera's pose ``c = p ⊕ o`` (o = (o_x, o_y, 0), the camera in the robot frame)
    from the robot's: ``u_c = o⁻¹ ⊕ u ⊕ o`` (K, 3), their covariances ``J Q Jᵀ`` (K, 3, 3) and box
    half-widths ``|J| b`` (K, 3), J = ∂u_c/∂u. The trackers then estimate the camera's pose, from which
    the bearings are taken; `_from_camera` gives the robot's back."""
    ox, oy = float(offset[0]), float(offset[1])
    c, s = np.cos(inc[:, 2]), np.sin(inc[:, 2])
    out = inc.copy()
    out[:, 0] += c * ox - s * oy - ox
    out[:, 1] += s * ox + c * oy - oy
    jac = np.broadcast_to(np.eye(3), (inc.shape[0], 3, 3)).copy()
    jac[:, 0, 2] = -s * ox - c * oy
    jac[:, 1, 2] = c * ox - s * oy
    cov_c = jac @ cov @ np.swapaxes(jac, 1, 2)
    b_c = np.einsum("kij,kj->ki", np.abs(jac), bounds)
    return out, cov_c, b_c


def _to_camera(poses: FloatArray, offset: FloatArray) -> FloatArray:
    """Camera poses (K, 3) ``p ⊕ (o_x, o_y, 0)`` of robot poses (K, 3)."""
    return compose_poses(poses, np.array([offset[0], offset[1], 0.0]))


def _from_camera(poses: FloatArray, offset: FloatArray) -> FloatArray:
    """Robot poses (K, 3) of camera poses (K, 3) (the inverse of `_to_camera`)."""
    return _to_camera(poses, -np.asarray(offset, dtype=np.float64))


def _window(inc: FloatArray, i: int, j: int, gain: float = 1.0) -> FloatArray:
    """Odometry poses (j − i + 1, 3) of events i..j relative to event i, from the event increments
    (K, 3) with the heading increments scaled by ``gain`` (heading unwrapped)."""
    return _accumulate(inc[i + 1 : j + 1], gain)


def _modes(
    ev: _Events, inc: FloatArray, i: int, j: int, lm: FloatArray, cfg: MrclamConfig, area: FloatArray, n: int,
    gains: tuple[float, ...],
) -> tuple[FloatArray, FloatArray, list[FloatArray]]:  # fmt: skip
    """Distinct vote modes at event i from the bearings of events i..j, over the turn ``gains``:
    poses (≤ n, 3), their gains and the window's relative odometry under each."""
    cands: list[tuple[int, FloatArray, float, FloatArray]] = []
    for g in gains:
        rel = _window(inc, i, j, g)
        poses, votes = window_modes(ev.bearings[i : j + 1], ev.stamps[i : j + 1], rel, lm, cfg, area, n)
        cands.extend((int(v), p, g, rel) for p, v in zip(poses, votes, strict=True))
    cands.sort(key=lambda c: -c[0])
    out: list[tuple[int, FloatArray, float, FloatArray]] = []
    for c in cands:
        if all(math.hypot(*(c[1][:2] - o[1][:2])) > 1.0 or abs(float(wrap_angle(c[1][2] - o[1][2]))) > 0.5
               for o in out):  # fmt: skip
            out.append(c)
        if len(out) >= n:
            break
    poses = np.array([o[1] for o in out]).reshape(-1, 3)
    return poses, np.array([o[2] for o in out]), [o[3] for o in out]


def _hypotheses(
    poses: FloatArray, cfg: MrclamConfig, log_weight: float = 0.0, gains: FloatArray | None = None
) -> list[Hypothesis]:
    cov = np.diag([cfg.init_sigma_xy**2, cfg.init_sigma_xy**2, cfg.init_sigma_heading**2])
    g = np.ones(poses.shape[0]) if gains is None else gains
    return [
        Hypothesis.from_pose(
            p, cov, gain=float(gi), sigma_gain=cfg.sigma_gain, sigma_scale=cfg.sigma_scale,
            log_weight=log_weight,
        )
        for p, gi in zip(poses, g, strict=True)
    ]


def _first_modes(
    ev: _Events, inc: FloatArray, lm: FloatArray, cfg: MrclamConfig, area: FloatArray
) -> tuple[int, int, FloatArray, FloatArray]:
    """First window (events i..j) with modes; returns (i, j, modes at event i, their gains)."""
    k_all = ev.stamps.shape[0]
    i = 0
    while i < k_all:
        j = int(np.searchsorted(ev.stamps, ev.stamps[i] + cfg.init_window, side="right")) - 1
        if j > i:
            modes, gains, _ = _modes(ev, inc, i, j, lm, cfg, area, cfg.init_modes, cfg.init_gains)
            if modes.shape[0]:
                return i, j, modes, gains
        i = int(np.searchsorted(ev.stamps, ev.stamps[i] + 0.5 * cfg.init_window, side="right"))
    raise InputError("the bearings never gave an initial pose (no window with enough bearings)")


def _run_sm(
    ev: _Events, s0: int, inc: FloatArray, bounds: FloatArray, track: MhtTrack, lm: FloatArray,
    cfg: MrclamConfig,
) -> tuple[FloatArray, FloatArray, int]:
    """Set-membership tracker (`loc2d.estimation.set_membership`) over events s0.., fusing the bearings
    the EKF bank associated, seeded (and re-seeded when it contradicts the bank) from the bank's
    covariance. Returns centres (K, 3), shapes (K, 3, 3) and the number of re-seeds."""
    from loc2d.estimation.set_membership import TrackerConfig, fuse_bearing, propagate
    from loc2d.sets.ellipsoid import Ellipsoid

    k_all = ev.stamps.shape[0]
    tcfg = cfg.tracker or TrackerConfig()
    shape_lm = np.eye(2) * cfg.landmark_radius**2
    centers = np.zeros((k_all, 3))
    shapes = np.zeros((k_all, 3, 3))

    def seed(k: int) -> Ellipsoid:
        return Ellipsoid(track.centers[k].copy(), cfg.sm_seed_scale * track.covs[k] + 1e-9 * np.eye(3))

    state = seed(s0)
    n_seed = 0
    bad = 0
    for k in range(s0, k_all):
        if k > s0 and np.any(bounds[k] > 0):
            state = propagate(state, inc[k], 3.0 * np.diag(bounds[k] ** 2), size=tcfg.size,
                              linearization_margin=tcfg.linearization_margin)  # fmt: skip
        j = int(track.landmarks[k])
        if not (np.all(np.isfinite(state.shape)) and np.trace(state.shape) < cfg.sm_max_trace):
            state = seed(k)  # grown beyond use (a long gap without bearings): restart from the bank
            n_seed += 1
        elif j >= 0:
            out = fuse_bearing(state, float(ev.bearings[k]), lm[j], shape_lm, cfg.bound_alpha, tcfg)
            if out:
                state = Ellipsoid(out.center, out.shape)
                bad = 0
            else:
                bad += 1
        # the bank's estimate outside the set (or repeated contradictions): the set lost the robot
        d = track.centers[k] - state.center
        d[2] = float(wrap_angle(d[2]))
        if bad >= cfg.max_inconsistent or float(d @ np.linalg.solve(state.shape, d)) > cfg.sm_reseed_distance:
            state = seed(k)
            n_seed += 1
            bad = 0
        centers[k] = state.center
        shapes[k] = state.shape
    return centers, shapes, n_seed


def _solve_frame(ev: _Events, a: int, b: int, lm: FloatArray, sigma: float) -> tuple[FloatArray, int] | None:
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


def _snapshot(
    ev: _Events, s0: int, lm: FloatArray, member: IntArray, rob: MrclamRobot, cfg: MrclamConfig
) -> EstimatorResult:
    """Per-frame N-bearing solve without tracking (`loc2d.estimation.bearings.solve_bearings`: the
    closed form of Hanebeck & Schmidt, then Gauss–Newton) on every frame after ``s0`` with ≥ 3 distinct
    barcoded landmarks; the result has one row per solved frame. Frames whose geometry is
    degenerate (below the solver's conditioning floor) are skipped. The solve finds the camera; the
    robot's pose is reported (``camera_offset``)."""
    t0 = time.perf_counter()
    frame_start = np.flatnonzero(np.r_[True, np.diff(ev.stamps) > 1e-9, True])
    idx: list[int] = []
    used: list[int] = []
    poses: list[FloatArray] = []
    sigma = (cfg.mht or MhtConfig()).sigma_bearing
    for a, b in itertools.pairwise(frame_start):
        out = _solve_frame(ev, int(a), int(b), lm, sigma) if a >= s0 else None
        if out is not None:
            idx.append(int(a))
            used.append(out[1])
            poses.append(out[0])
    sec = time.perf_counter() - t0
    k = np.array(idx, dtype=np.intp)
    est = _from_camera(np.array(poses).reshape(-1, 3), np.asarray(cfg.camera_offset, dtype=np.float64))
    ref = interpolate_poses(rob.groundtruth_stamps, rob.groundtruth, ev.stamps[k]) if k.size else est
    e = est - ref
    lab = np.array(used, dtype=np.intp)  # one row per solved frame: its first landmark stands for it
    nan = np.full(k.size, np.nan)
    return EstimatorResult("snapshot [barcodes]", ev.stamps[k], est, np.hypot(e[:, 0], e[:, 1]),
                           wrap_angle(e[:, 2]), lab, lab, member, nan, 0, sec)  # fmt: skip


def run_robot(folder: str | Path, robot: int, config: MrclamConfig | None = None) -> RobotResult:
    """Localize one MRCLAM robot with the configured estimators; see the module docstring."""
    cfg = config or MrclamConfig()
    ds = load_dataset(folder)
    rob = load_robot(folder, robot, ds.barcodes)
    lm = ds.landmarks.positions
    _, _, member = cluster_landmarks(lm, cfg.cluster_radius)
    ev = _events(rob, ds.landmarks.subjects, cfg)
    k_all = ev.stamps.shape[0]
    if k_all < cfg.init_min_bearings:
        raise InputError(f"robot {robot}: only {k_all} bearings")
    area = np.stack([lm.min(axis=0) - cfg.area_margin, lm.max(axis=0) + cfg.area_margin])
    inc, bounds, cov_inc = _increments(rob, ev, cfg)
    inc_robot, cov_robot = inc, cov_inc
    off = np.asarray(cfg.camera_offset, dtype=np.float64)
    if np.any(off != 0.0):  # the trackers estimate the camera's pose (the votes find it anyway)
        inc, cov_inc, bounds = camera_increments(inc, cov_inc, bounds, off)
    mcfg = cfg.mht or MhtConfig()
    if cfg.init == "groundtruth":
        # labelled fallback that isolates the trackers: the Vicon pose at the first bearing event
        gt0 = _to_camera(interpolate_poses(rob.groundtruth_stamps, rob.groundtruth, ev.stamps[:1]), off)
        start, s0, hyps = 0, 0, _hypotheses(gt0, cfg)
    else:
        start, s0, modes, gains = _first_modes(ev, inc, lm, cfg, area)
        hyps = _hypotheses(modes, cfg, gains=gains)
    last_seed = [float(ev.stamps[s0])]
    # "barcodes": the association ceiling (identities given, robot bearings known to be clutter)
    known = ev.truth if cfg.association == "barcodes" else None

    def _reseed_identified(k: int, best: Hypothesis, assoc: IntArray) -> list[Hypothesis]:
        # identities given: lost when the bank rejected most of the last identified bearings (e.g. the
        # heading slipped while the robot turned on the spot); then the N-bearing solve of the first
        # frame with ≥ 3 distinct identified landmarks competes with the bank
        lo = max(start, k - 4 * cfg.reseed_count)
        ident = np.flatnonzero(ev.truth[lo:k] >= 0)[-cfg.reseed_count :] + lo
        spread = math.sqrt(max(float(best.cov[0, 0] + best.cov[1, 1]), 0.0))
        rejected = ident.size >= cfg.reseed_count // 2 and np.mean(assoc[ident] >= 0) < cfg.reseed_explained
        if not (rejected or spread >= cfg.reseed_spread):
            return []
        j = int(np.searchsorted(ev.stamps, ev.stamps[k], side="right"))
        out = _solve_frame(ev, k, j, lm, mcfg.sigma_bearing)
        if out is None:
            return []
        last_seed[0] = float(ev.stamps[k])
        cov = np.diag([cfg.reseed_sigma_xy**2, cfg.reseed_sigma_xy**2, cfg.reseed_sigma_heading**2])
        hyp = Hypothesis.from_pose(out[0], cov, gain=float(best.mean[3]), sigma_gain=cfg.sigma_gain,
                                   sigma_scale=cfg.sigma_scale, log_weight=-cfg.reseed_penalty)  # fmt: skip
        return [hyp]

    def reseed(k: int, best: Hypothesis, assoc: IntArray) -> list[Hypothesis]:
        # lost: most recent bearings unexplained, or the pose spread large; then new modes from the
        # bearings of the last window, carried to event k by the odometry, compete with the bank
        if not cfg.reinit or ev.stamps[k] - last_seed[0] < cfg.reseed_interval:
            return []
        if known is not None:
            return _reseed_identified(k, best, assoc)
        recent = assoc[max(start, k - cfg.reseed_count) : k]
        spread = math.sqrt(max(float(best.cov[0, 0] + best.cov[1, 1]), 0.0))
        explained = recent.size >= cfg.reseed_count and np.mean(recent >= 0) >= cfg.reseed_explained
        if explained and spread < cfg.reseed_spread:
            return []
        i = int(np.searchsorted(ev.stamps, ev.stamps[k] - cfg.init_window, side="left"))
        if k - i < cfg.init_min_bearings:
            return []
        last_seed[0] = float(ev.stamps[k])
        modes, gains, rels = _modes(ev, inc, i, k, lm, cfg, area, cfg.reseed_modes, (float(best.mean[3]),))
        if modes.shape[0] == 0:
            return []
        now = np.array([compose_poses(m, r[-1]) for m, r in zip(modes, rels, strict=True)])
        now[:, 2] = modes[:, 2] + np.array([r[-1, 2] for r in rels])
        return _hypotheses(now, cfg, -cfg.reseed_penalty, gains=gains)

    t0 = time.perf_counter()
    tr = track_mht(
        hyps, ev.stamps[start:], ev.bearings[start:], inc[start:], cov_inc[start:], lm, mcfg,
        seed=lambda k, best, a: reseed(k + start, best, a), known=None if known is None else known[start:],
    )  # fmt: skip
    sec_ekf = time.perf_counter() - t0
    # back to full event indexing
    pad = start
    track = MhtTrack(
        np.vstack([np.zeros((pad, 3)), tr.centers]), np.concatenate([np.zeros((pad, 3, 3)), tr.covs]),
        np.concatenate([np.ones(pad), tr.gains]),
        np.concatenate([np.ones(pad), tr.scales]),
        np.concatenate([np.full(pad, -1, dtype=np.intp), tr.landmarks]),
        np.concatenate([np.zeros(pad, dtype=np.intp), tr.n_hypotheses]),
        np.concatenate([np.full(pad, -np.inf), tr.runner_up]),
        tr.seeded_at + pad,
    )  # fmt: skip
    sl = slice(s0, k_all)
    t = ev.stamps[sl]
    ref = interpolate_poses(rob.groundtruth_stamps, rob.groundtruth, t)
    ref_cam = _to_camera(ref, off)  # the trackers' sets and ellipsoids are over the camera's pose

    def score(
        name: str, poses: FloatArray, inside: FloatArray, assoc: IntArray, n_re: int, sec: float
    ) -> EstimatorResult:
        e = poses - ref
        if known is not None:
            name += " [barcodes]"
        return EstimatorResult(name, t, poses, np.hypot(e[:, 0], e[:, 1]), wrap_angle(e[:, 2]), assoc,
                               ev.truth[sl], member, inside, n_re, sec)  # fmt: skip

    results: list[EstimatorResult] = []
    if "sm" in cfg.estimators:
        t1 = time.perf_counter()
        c_sm, s_sm, n_seed = _run_sm(ev, s0, inc, bounds, track, lm, cfg)
        sec_sm = time.perf_counter() - t1
        d = ref_cam - c_sm[sl]
        d[:, 2] = wrap_angle(d[:, 2])
        m2 = np.einsum("ki,ki->k", d, np.linalg.solve(s_sm[sl], d[..., None])[..., 0])
        inside = (m2 <= 1.0).astype(float)
        p_sm = _from_camera(c_sm[sl], off)
        results.append(score("set-membership", p_sm, inside, track.landmarks[sl], n_seed, sec_sm))
    if "ekf" in cfg.estimators:
        d = ref_cam - track.centers[sl]
        d[:, 2] = wrap_angle(d[:, 2])
        cov = track.covs[sl] + 1e-12 * np.eye(3)
        m2 = np.einsum("ki,ki->k", d, np.linalg.solve(cov, d[..., None])[..., 0])
        inside = (m2 <= 11.34).astype(float)  # χ²(3) 99 %
        n_seeds = int(track.seeded_at.size)
        p_ekf = _from_camera(track.centers[sl], off)
        results.append(score("EKF bank", p_ekf, inside, track.landmarks[sl], n_seeds, sec_ekf))
    if "smoother" in cfg.estimators:
        # offline: the whole log re-estimated at once from the bank's trajectory, associations re-decided
        t2 = time.perf_counter()
        scfg = cfg.smoother or SmootherConfig(
            fov=mcfg.fov, max_range=mcfg.max_range, estimate_camera_offset=cfg.estimate_camera_offset,
            camera_offset=(float(off[0]), float(off[1])),
        )  # fmt: skip
        win = slice(start, k_all)
        sm_out = smooth_bearings(
            ev.stamps[win], ev.bearings[win], inc_robot[win], cov_robot[win], lm,
            _from_camera(track.centers[win], off), scfg,
            initial_gain=float(np.median(track.gains[win])), known=None if known is None else known[win],
        )  # fmt: skip
        sec_s = time.perf_counter() - t2
        poses_s = np.vstack([np.zeros((start, 3)), sm_out.poses])[sl]
        # a bearing whose residual is beyond 3 σ_β (down-weighted below 1/(1 + (3/c)²)) counts as not used
        w3 = 1.0 / (1.0 + (3.0 / scfg.robust_scale) ** 2)
        used_s = np.where(sm_out.weights >= w3, sm_out.landmarks, -1)
        assoc_s = np.concatenate([np.full(start, -1, dtype=np.intp), used_s])[sl]
        res_s = score("smoother", poses_s, np.full(poses_s.shape[0], np.nan), assoc_s, 0, sec_s)
        cam_off = (float(sm_out.camera_offset[0]), float(sm_out.camera_offset[1]))
        results.append(replace(res_s, camera_offset=cam_off))
    if "snapshot" in cfg.estimators:
        results.append(_snapshot(ev, s0, lm, member, rob, cfg))
    n_false = int(np.count_nonzero(ev.truth < 0))
    return RobotResult(robot, k_all, n_false, float(ev.stamps[s0] - ev.stamps[0]), tuple(results))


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
                est = res.estimators[-1]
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
               "bearings used", "robot bearings used", "assoc agree", "group agree", "inside",
               "reseeds"]  # fmt: skip
    rows: list[list[Any]] = []
    for r in results:
        for e in r.estimators:
            s = e.summary()
            rows.append([
                r.robot, s["estimator"], s["n_events"], s["position_median_m"], s["position_p90_m"],
                s["heading_median_deg"], s["bearings_used"], s["robot_bearings_used"],
                s["association_agreement"],
                s["group_agreement"], s["inside_fraction"], s["n_reinit"],
            ])  # fmt: skip
    return headers, rows
