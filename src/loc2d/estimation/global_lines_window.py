"""Global localization from a short window of scans joined by odometry.

In a corridor one scan sees only parallel walls and leaves the pose along the corridor open; a few
scans taken while the robot moves add the cross features they saw. `global_localize_window` moves
every scan's lines into the sensor frame of the last scan with the odometry between them
(`line_to_world` with the relative sensor pose), adds the odometry's covariance to each line's
covariance by first-order propagation (∂(r, ψ)/∂pose · Σ · ∂(r, ψ)/∂poseᵀ), stacks them, and runs
`loc2d.estimation.global_lines.global_localize` on the stack (verification on the last scan). The
lines of one scan share their odometry error; the stack treats them as independent, which is an
approximation that matters only when the odometry's covariance is not small against the lines'.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.global_lines import as_model, global_localize
from loc2d.estimation.global_lines_config import GlobalConfig, GlobalFailure, GlobalResult
from loc2d.estimation.line_ekf import LineEkfModel
from loc2d.estimation.line_matching import LinesLike, ObservedLines, line_arrays
from loc2d.geometry.lines import line_to_world
from loc2d.geometry.poses import compose_poses, compose_poses_jacobians, inverse_pose, transform_points
from loc2d.maps.linemap import LineMap
from loc2d.sensors.odometry import PoseIncrement

__all__ = [
    "WindowScanLike",
    "global_localize_window",
    "hypothesizer",
    "inverse_pose_jacobian",
    "lines_in_frame",
    "stack_window",
]


def inverse_pose_jacobian(pose: ArrayLike) -> FloatArray:
    """∂ inverse_pose(a) / ∂a (3, 3) for a pose a (3,)."""
    x, y, th = np.asarray(pose, dtype=np.float64).reshape(3)
    c, s = np.cos(th), np.sin(th)
    return np.array([[-c, -s, s * x - c * y], [s, -c, c * x + s * y], [0.0, 0.0, -1.0]])


def lines_in_frame(
    r: ArrayLike, psi: ArrayLike, cov: ArrayLike, pose: ArrayLike, cov_pose: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Lines (r, ψ) (K,) with covariances (K, 2, 2) in frame A → frame B, A's pose in B (3,) with
    covariance (3, 3): ``r' = r + x cos ψ' + y sin ψ'``, ``ψ' = ψ + θ`` (normalised to r' ≥ 0), and
    ``cov' = J_l cov J_lᵀ + J_p cov_pose J_pᵀ``."""
    r_ = np.asarray(r, dtype=np.float64).reshape(-1)
    s_ = np.asarray(psi, dtype=np.float64).reshape(-1)
    c_ = np.asarray(cov, dtype=np.float64).reshape(-1, 2, 2)
    p = np.asarray(pose, dtype=np.float64).reshape(3)
    rw, sw = line_to_world(r_, s_, p)
    psi_b = s_ + p[2]
    raw = r_ + p[0] * np.cos(psi_b) + p[1] * np.sin(psi_b)
    sgn = np.where(raw < 0, -1.0, 1.0)
    along = -p[0] * np.sin(psi_b) + p[1] * np.cos(psi_b)  # ∂r'/∂ψ = ∂r'/∂θ
    k = r_.shape[0]
    j_l = np.zeros((k, 2, 2))
    j_l[:, 0, 0] = sgn
    j_l[:, 0, 1] = sgn * along
    j_l[:, 1, 1] = 1.0
    j_p = np.zeros((k, 2, 3))
    j_p[:, 0, 0] = sgn * np.cos(psi_b)
    j_p[:, 0, 1] = sgn * np.sin(psi_b)
    j_p[:, 0, 2] = sgn * along
    j_p[:, 1, 2] = 1.0
    cp = np.asarray(cov_pose, dtype=np.float64).reshape(3, 3)
    cov_b = j_l @ c_ @ np.swapaxes(j_l, 1, 2) + j_p @ cp @ np.swapaxes(j_p, 1, 2)
    return np.asarray(rw), np.asarray(sw), np.asarray(cov_b)


def stack_window(
    scans_lines: Sequence[LinesLike], odometry_increments: Sequence[PoseIncrement], mounting_pose: ArrayLike
) -> ObservedLines:
    """The lines of K scans in the sensor frame of the last one, as one `ObservedLines`.

    ``odometry_increments[i]`` (K − 1 of them) is the robot's motion from scan i to scan i + 1 in
    the robot frame of scan i, with its covariance.
    """
    n = len(scans_lines)
    if n == 0:
        raise InputError("scans_lines: the window needs at least one scan")
    if len(odometry_increments) != n - 1:
        got = len(odometry_increments)
        raise InputError(f"odometry_increments: {n} scans need {n - 1} increments, got {got}")
    mount = np.asarray(mounting_pose, dtype=np.float64).reshape(3)
    inv_mount = inverse_pose(mount)
    parts = []
    # robot pose of scan i in the robot frame of the last scan, and its covariance (from the last back)
    back = np.zeros(3)  # robot i+1 → ... → last, composed: pose of the last in frame i+1
    cov_back = np.zeros((3, 3))
    for i in range(n - 1, -1, -1):
        if i < n - 1:
            inc = odometry_increments[i]
            d = np.asarray(inc.delta, dtype=np.float64).reshape(3)
            cd = np.asarray(inc.cov, dtype=np.float64).reshape(3, 3)
            if not (np.all(np.isfinite(d)) and np.all(np.isfinite(cd))):
                raise InputError(f"odometry_increments[{i}] must be finite")
            ja, jb = compose_poses_jacobians(d, back)
            back, cov_back = compose_poses(d, back), ja @ cd @ ja.T + jb @ cov_back @ jb.T
        j_inv = inverse_pose_jacobian(back)
        robot_i = inverse_pose(back)  # robot i in the last robot frame
        cov_i = j_inv @ cov_back @ j_inv.T
        # sensor i in the last sensor frame: mount⁻¹ ⊕ robot_i ⊕ mount (mount exact)
        sensor_i = compose_poses(compose_poses(inv_mount, robot_i), mount)
        j1, _ = compose_poses_jacobians(robot_i, mount)
        _, j2 = compose_poses_jacobians(inv_mount, compose_poses(robot_i, mount))
        j = j2 @ j1
        z_r, z_psi, z_cov, z_ok, z_end = line_arrays(scans_lines[i])
        r, psi, cov = lines_in_frame(z_r, z_psi, z_cov, sensor_i, j @ cov_i @ j.T)
        end = transform_points(sensor_i, z_end.reshape(-1, 2)).reshape(-1, 2, 2)
        parts.append((r, psi, cov, end, z_ok))
    parts.reverse()
    r, psi, cov = (np.concatenate([p[u] for p in parts]) for u in range(3))
    end = np.concatenate([p[3] for p in parts]).reshape(-1, 2, 2)
    return ObservedLines.from_arrays(r, psi, cov, end, np.concatenate([p[4] for p in parts]))


def global_localize_window(
    scans_lines: Sequence[LinesLike],
    odometry_increments: Sequence[PoseIncrement],
    line_map: LineMap | LineEkfModel,
    *,
    config: GlobalConfig | None = None,
    scan: tuple[ArrayLike, ArrayLike] | None = None,
    prior: Gaussian | None = None,
    mounting_pose: ArrayLike | None = None,
) -> GlobalResult | GlobalFailure:
    """`global_localize` on the lines of K scans joined by K − 1 odometry increments: the robot's pose
    at the last scan. ``scan`` (the last scan's ranges, angles) verifies; ``prior`` is at the last
    scan. The newest scan's lines seed the tree first (``seed_priority``: their scan's age). The
    hypotheses' ``matches`` index the stacked lines (scan by scan, in order)."""
    model = as_model(line_map, mounting_pose)
    stacked = stack_window(scans_lines, odometry_increments, model.mounting_pose)
    n = len(scans_lines)
    sizes = [len(line_arrays(lines)[0]) for lines in scans_lines]
    age = np.concatenate([np.full(size, n - 1 - i) for i, size in enumerate(sizes)])
    return global_localize(stacked, model, config=config, scan=scan, prior=prior, seed_priority=age)


class WindowScanLike(Protocol):
    """One scan of a window: its lines and the odometry increment that led to it (None for the first)."""

    @property
    def lines(self) -> LinesLike: ...
    @property
    def increment(self) -> PoseIncrement | None: ...


def hypothesizer(
    line_map: LineMap | LineEkfModel, config: GlobalConfig | None = None
) -> Callable[[Sequence[WindowScanLike], FloatArray, FloatArray], list[Gaussian]]:
    """A global attempt for a self-starting tracker (`loc2d.estimation.line_tracker.Hypothesize`):
    ``(recent scans oldest first, last scan's ranges, angles) -> candidate poses`` (best first; empty
    when the search fails). One scan runs `global_localize`, several `global_localize_window`."""
    model = as_model(line_map)

    def attempt(window: Sequence[WindowScanLike], ranges: FloatArray, angles: FloatArray) -> list[Gaussian]:
        if not window:
            return []
        scans_lines = [w.lines for w in window]
        incs = [w.increment for w in window[1:]]
        if any(inc is None for inc in incs):
            raise InputError("window: every scan after the first needs its odometry increment")
        res = global_localize_window(scans_lines, [inc for inc in incs if inc is not None], model,
                                     config=config, scan=(ranges, angles))  # fmt: skip
        if not isinstance(res, GlobalResult):
            return []
        return [Gaussian(h.pose, h.cov) for h in res.hypotheses]

    return attempt
