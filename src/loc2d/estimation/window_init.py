"""Pose initialisation from a window of bearings tied together by odometry, by voting over a grid.

A single frame from a narrow camera (MRCLAM Dataset 7, Leung et al. 2011: ±34°, often one or two
landmarks in view) rarely fixes a pose, but the bearings of a few seconds do once the odometry ties
them to one start pose. Every pose of a grid over the area (positions every ``grid`` metres, headings
every ``heading_step``) gets one vote per bearing that some landmark explains within ``tolerance``
when seen from ``start ⊕ rel_k`` (``rel_k`` the odometry from the window start to bearing k);
`initialize_window` refines the winner by Gauss–Newton on the nearest associations and insists on
one clear winner, `window_modes` returns the best distinct poses for a multi-hypothesis tracker to
decide between (the indistinguishable-landmark initialisation problem of Hanebeck & Schmidt §3,
solved here by exhaustive voting instead of an interpretation tree).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation._window_init_kernel import SCREEN_MARGIN, vote_kernel, vote_params, vote_wedges
from loc2d.geometry.angles import wrap_angle

__all__ = [
    "GN_ITERATIONS",
    "MODE_SEPARATION_M",
    "MODE_SEPARATION_RAD",
    "RUNNER_UP_MARGIN",
    "VoteGrid",
    "WindowVoteConfig",
    "distinct_pose",
    "initialize_window",
    "predicted_bearings",
    "refine_window_pose",
    "vote_grid",
    "window_modes",
]

#: Poses farther apart than this in position [m] or heading [rad] count as distinct modes.
MODE_SEPARATION_M = 1.0
MODE_SEPARATION_RAD = 0.5
#: `initialize_window` rejects a window whose best distinct runner-up gets within this fraction of the
#: winner's votes (at least one vote).
RUNNER_UP_MARGIN = 0.04
#: Gauss–Newton steps of `initialize_window`'s refinement (and its finite-difference step).
GN_ITERATIONS = 8
GN_STEP = 1e-6


@dataclass(frozen=True)
class WindowVoteConfig:
    """The vote (metres, radians).

    grid, heading_step : grid spacing of positions and headings.
    tolerance : a bearing within this of a landmark's predicted bearing earns a vote.
    max_range : landmarks farther than this explain nothing.
    fov, seen_range, miss_weight : a landmark predicted within ``|α| < fov`` and ``seen_range`` but not
        seen costs ``miss_weight`` votes (0: off; MRCLAM's camera misses most landmarks in view).
    min_bearings : windows with fewer bearings are not voted on.
    min_fraction : the winner needs this fraction of ``min_bearings`` votes; modes this fraction of the
        best mode's votes.
    """

    grid: float = 0.2
    heading_step: float = math.radians(4.0)
    tolerance: float = 0.1
    max_range: float = 10.0
    fov: float = math.radians(28.0)
    seen_range: float = 4.0
    miss_weight: float = 0.0
    min_bearings: int = 8
    min_fraction: float = 0.6

    def __post_init__(self) -> None:
        pos = {
            "grid": self.grid,
            "heading_step": self.heading_step,
            "tolerance": self.tolerance,
            "max_range": self.max_range,
            "fov": self.fov,
            "seen_range": self.seen_range,
        }
        for name, v in pos.items():
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a finite number > 0, got {v}")
        if not (math.isfinite(self.miss_weight) and self.miss_weight >= 0):
            raise InputError(f"miss_weight must be a finite number >= 0, got {self.miss_weight}")
        if self.min_bearings < 1 or not 0 <= self.min_fraction <= 1:
            raise InputError("min_bearings must be >= 1 and min_fraction in [0, 1]")


def predicted_bearings(
    start: FloatArray, rel: FloatArray, landmarks: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Bearings (…, K, M) and ranges of landmarks (M, 2) from poses ``start ⊕ rel_k``; start (…, 3),
    rel (K, 3)."""
    c = np.cos(start[..., 2])[..., None]
    s = np.sin(start[..., 2])[..., None]
    px = start[..., 0][..., None] + c * rel[:, 0] - s * rel[:, 1]
    py = start[..., 1][..., None] + s * rel[:, 0] + c * rel[:, 1]
    th = start[..., 2][..., None] + rel[:, 2]
    dx = landmarks[:, 0] - px[..., None]
    dy = landmarks[:, 1] - py[..., None]
    return wrap_angle(np.arctan2(dy, dx) - th[..., None]), np.hypot(dx, dy)


@dataclass(frozen=True, eq=False)
class VoteGrid:
    """Grid positions x (G,), y (G,), headings (H,), votes (H, G) and residual costs (H, G)."""

    gx: FloatArray
    gy: FloatArray
    headings: FloatArray
    votes: IntArray
    cost: FloatArray

    def ranked(self) -> IntArray:
        """Flat (heading, position) indices, most votes first, then lowest cost."""
        order: IntArray = np.lexsort((self.cost.ravel(), -self.votes.ravel()))
        return order

    def pose(self, flat: int) -> tuple[float, float, float]:
        """The grid pose of a flat index."""
        h, g = np.unravel_index(int(flat), self.votes.shape)
        return float(self.gx[g]), float(self.gy[g]), float(self.headings[h])


def vote_grid(
    bearings: FloatArray,
    stamps: FloatArray,
    rel: FloatArray,
    landmarks: FloatArray,
    area: FloatArray,
    config: WindowVoteConfig,
) -> VoteGrid:
    """The vote over the grid of ``area`` ((2, 2): min, max corner) for bearings (K,) at ``stamps`` (K,)
    (equal stamps: one frame) and odometry offsets ``rel`` (K, 3) from the window start: `vote_wedges`,
    or `vote_kernel` for a tolerance the wedges cannot screen (the same votes)."""
    cfg = config
    xs = np.arange(area[0, 0], area[1, 0] + 1e-9, cfg.grid)
    ys = np.arange(area[0, 1], area[1, 1] + 1e-9, cfg.grid)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    gx, gy = np.ascontiguousarray(gx.ravel()), np.ascontiguousarray(gy.ravel())
    heads = np.arange(-math.pi, math.pi, cfg.heading_step)
    frame_start = np.flatnonzero(np.r_[True, np.diff(stamps) > 1e-6, True]).astype(np.intp)
    params = vote_params(cfg.tolerance, cfg.max_range, cfg.fov, cfg.seen_range, cfg.miss_weight)
    args = (
        heads,
        np.ascontiguousarray(bearings, dtype=np.float64),
        np.ascontiguousarray(rel, dtype=np.float64),
        np.ascontiguousarray(landmarks, dtype=np.float64),
        frame_start,
        params,
    )
    if cfg.tolerance + SCREEN_MARGIN < 0.5 * math.pi:  # the wedges: the same votes, fewer cells visited
        votes, cost = vote_wedges(xs.astype(np.float64), ys.astype(np.float64), *args)
    else:
        votes, cost = vote_kernel(gx, gy, *args)
    return VoteGrid(gx, gy, heads, votes, cost)


def distinct_pose(
    p: FloatArray | tuple[float, float, float], others: list[FloatArray] | list[tuple[float, float, float]]
) -> bool:
    """Whether pose ``p`` lies more than `MODE_SEPARATION_M` or `MODE_SEPARATION_RAD` from every other."""
    return all(
        math.hypot(p[0] - q[0], p[1] - q[1]) > MODE_SEPARATION_M
        or abs(float(wrap_angle(p[2] - q[2]))) > MODE_SEPARATION_RAD
        for q in others
    )


def _refine(
    pose: FloatArray, bearings: FloatArray, rel: FloatArray, landmarks: FloatArray, tol: float
) -> FloatArray | None:
    """Gauss–Newton on the nearest associations (within 2·tol); None when fewer than 3 distinct
    landmarks explain the bearings."""
    k = bearings.shape[0]
    j = np.zeros(k, dtype=np.intp)
    use = np.zeros(k, dtype=bool)
    rows = np.arange(k)
    for _ in range(GN_ITERATIONS):
        pred, _ = predicted_bearings(pose, rel, landmarks)
        err = wrap_angle(bearings[:, None] - pred)
        j = np.argmin(np.abs(err), axis=1)
        r = err[rows, j]
        use = np.abs(r) < 2 * tol
        if np.count_nonzero(use) < 3:
            return None
        jac = np.zeros((k, 3))
        for a in range(3):
            dp = pose.copy()
            dp[a] += GN_STEP
            pa, _ = predicted_bearings(dp, rel, landmarks)
            jac[:, a] = (wrap_angle(pa[rows, j] - pred[rows, j])) / GN_STEP
        step, *_ = np.linalg.lstsq(jac[use], r[use], rcond=None)
        pose = pose + step
        if np.max(np.abs(step)) < 1e-6:
            break
    if np.unique(j[use]).size < 3:
        return None
    pose[2] = float(wrap_angle(pose[2]))
    return pose


def refine_window_pose(
    pose: FloatArray, bearings: FloatArray, rel: FloatArray, landmarks: FloatArray, tol: float
) -> FloatArray | None:
    """The window-start pose (3,) refined by Gauss–Newton on the nearest associations (within 2·tol)
    of the bearings (K,) taken at odometry offsets rel (K, 3); None when fewer than 3 distinct
    landmarks explain them."""
    return _refine(np.asarray(pose, dtype=np.float64).copy(), bearings, rel, landmarks, tol)


def initialize_window(
    bearings: FloatArray,
    stamps: FloatArray,
    rel: FloatArray,
    landmarks: FloatArray,
    area: FloatArray,
    config: WindowVoteConfig | None = None,
) -> tuple[FloatArray, int] | None:
    """Pose at the window start (3,) and its votes from K bearings taken at odometry offsets rel (K, 3).

    None when too few bearings agree, when the refined pose explains the bearings with fewer than 3
    distinct landmarks (an under-determined, e.g. two-landmark, window), or when a distinct pose
    (`distinct_pose`) gets nearly as many votes (`RUNNER_UP_MARGIN`).
    """
    cfg = config or WindowVoteConfig()
    if bearings.shape[0] < cfg.min_bearings:
        return None
    grid = vote_grid(bearings, stamps, rel, landmarks, area, cfg)
    h0, g0 = np.unravel_index(int(grid.ranked()[0]), grid.votes.shape)
    best_votes = int(grid.votes[h0, g0])
    if best_votes < math.ceil(cfg.min_fraction * cfg.min_bearings):
        return None
    far = (np.hypot(grid.gx[None, :] - grid.gx[g0], grid.gy[None, :] - grid.gy[g0]) > MODE_SEPARATION_M) | (
        np.abs(wrap_angle(grid.headings[:, None] - grid.headings[h0])) > MODE_SEPARATION_RAD
    )
    second = int(grid.votes[far].max()) if np.any(far) else 0
    if second >= best_votes - max(1, math.floor(RUNNER_UP_MARGIN * best_votes)):
        return None
    pose = _refine(
        np.array([grid.gx[g0], grid.gy[g0], grid.headings[h0]]), bearings, rel, landmarks, cfg.tolerance
    )
    return None if pose is None else (pose, best_votes)


def window_modes(
    bearings: FloatArray,
    stamps: FloatArray,
    rel: FloatArray,
    landmarks: FloatArray,
    area: FloatArray,
    n_modes: int,
    config: WindowVoteConfig | None = None,
) -> tuple[FloatArray, IntArray]:
    """The ``n_modes`` best distinct poses (≤ n_modes, 3) at the window start and their votes.

    The vote of `initialize_window`, but instead of insisting on one winner the best poses that are
    pairwise distinct (`distinct_pose`, greedy non-maximum suppression) are all returned, best first,
    down to ``min_fraction`` of the best vote (and at least 3 votes): bearing windows from a narrow
    camera are often ambiguous, and a multi-hypothesis tracker decides between the modes later.
    """
    cfg = config or WindowVoteConfig()
    if bearings.shape[0] < cfg.min_bearings:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.intp)
    grid = vote_grid(bearings, stamps, rel, landmarks, area, cfg)
    order = grid.ranked()
    flat_votes = grid.votes.ravel()
    best = int(flat_votes[order[0]])
    floor = max(math.ceil(cfg.min_fraction * best), 3)
    modes: list[tuple[float, float, float]] = []
    mv: list[int] = []
    for flat in order:
        v = int(flat_votes[flat])
        if v < floor or len(modes) >= n_modes:
            break
        p = grid.pose(int(flat))
        if distinct_pose(p, modes):
            modes.append(p)
            mv.append(v)
    return np.array(modes).reshape(-1, 3), np.array(mv, dtype=np.intp)
