"""Step 1 of Hanebeck & Schmidt §3: the visibility matrix over a polar grid of the prior.

The projection of the prior ellipsoid Ω_a-priori onto the xy-plane is sampled on a polar grid. At
every grid point the unoccluded landmarks within range are found, their hypothetical bearings α_hyp
computed, and the heading interval [ψ_LOW, ψ_HIGH] of the prior at that point. Bearing i may be
caused by landmark j (V_ij TRUE) if α_i + ψ_LOW ≤ α_hyp ≤ α_i + ψ_HIGH at some grid point, up to a
tolerance that covers the grid cell, the landmark bound and δα. The grid also tabulates, per
landmark pair, the subtended angles reachable from it (the tree's pairwise constraint). Front end:
`loc2d.estimation.association` (which re-exports these names).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from loc2d._kernels.core import TWO_PI
from loc2d._typing import BoolArray, FloatArray
from loc2d.errors import InputError
from loc2d.estimation._association_index import IndexConfig, InitMethod
from loc2d.estimation._interpretation_tree import Ordering
from loc2d.estimation.bearing_bnb import BnbConfig
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.landmarks import LandmarkMap, line_of_sight
from loc2d.sets.ellipsoid import Ellipsoid


@dataclass(frozen=True)
class InitConfig:
    """Parameters of `initialize_pose`.

    Attributes
    ----------
    grid_spacing : float
        Target spacing of the polar grid over the prior's xy projection, m.
    max_grid_points : int
        The spacing is widened so that the grid has at most this many points.
    ordering : {"map", "none"}
        "map": landmarks are met in cyclic map order when scanning CCW (the paper's assumption; true
        for the built-in office). "none": no ordering constraint (free-standing landmarks); the order
        is then checked per hypothesis through the closed-form posture.
    min_pairings : int
        Least number of bearing–landmark pairings of an accepted interpretation (≥ 3; 4 or more lets
        the residual check reject wrong triples).
    max_nodes : int
        The search stops (and returns the best interpretation so far, if any) after this many nodes.
    bound_position_extra : float
        Added to every landmark bound radius, m — e.g. the distance the robot travels in one scan.
    bound_heading_extra : float
        Added to δα, rad — e.g. the robot's turn during one scan.
    residual_slack : float
        A leaf is consistent when every bearing residual is within ``residual_slack`` × its bound.
    angle_bin : float
        Bin width of the pairwise subtended-angle table, rad.
    method : {"auto", "tree", "index", "bnb"}
        "tree": this module's grid and the interpretation tree (the paper; memory ∝ grid × M²,
        small maps). "index": the per-map pair index and the compiled arc search
        (`loc2d.estimation._association_index`). "bnb": the branch-and-bound over the position
        (`loc2d.estimation.bearing_bnb`). "auto": picks by the inputs (`initialize_pose`).
    index : IndexConfig
        Settings of the indexed search.
    bnb : BnbConfig
        Settings of the branch-and-bound search.
    """

    grid_spacing: float = 0.25
    max_grid_points: int = 6000
    ordering: Ordering = Ordering.MAP
    min_pairings: int = 4
    max_nodes: int = 200_000
    bound_position_extra: float = 0.0
    bound_heading_extra: float = 0.0
    residual_slack: float = 2.0
    angle_bin: float = float(np.deg2rad(0.5))
    method: InitMethod = InitMethod.AUTO
    index: IndexConfig = field(default_factory=IndexConfig)
    bnb: BnbConfig = field(default_factory=BnbConfig)

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "method", InitMethod(str(self.method)))
        except ValueError:
            raise InputError(
                f"init method must be 'auto', 'tree', 'index' or 'bnb', got {self.method!r}"
            ) from None
        if not isinstance(self.index, IndexConfig):
            raise InputError("init index must be an IndexConfig")
        if not isinstance(self.bnb, BnbConfig):
            raise InputError("init bnb must be a BnbConfig")
        if not (self.grid_spacing > 0 and np.isfinite(self.grid_spacing)):
            raise InputError("init grid_spacing must be positive")
        if self.max_grid_points < 1:
            raise InputError("init max_grid_points must be ≥ 1")
        try:
            object.__setattr__(self, "ordering", Ordering(str(self.ordering)))
        except ValueError:
            raise InputError(f"init ordering must be 'map' or 'none', got {self.ordering!r}") from None
        if self.min_pairings < 3:
            raise InputError("init min_pairings must be ≥ 3")
        if self.max_nodes < 1:
            raise InputError("init max_nodes must be ≥ 1")
        if self.bound_position_extra < 0 or self.bound_heading_extra < 0:
            raise InputError("init extra bounds must be ≥ 0")
        if not self.residual_slack >= 1.0:
            raise InputError("init residual_slack must be ≥ 1")
        if not (0 < self.angle_bin < 0.5):
            raise InputError("init angle_bin must lie in (0, 0.5) rad")


@dataclass(frozen=True, eq=False)
class VisibilityGrid:
    """Step 1's geometry for one map, prior and configuration (reusable across scans).

    Attributes
    ----------
    points : ndarray, shape (G, 2)
        Polar grid points over the prior's xy projection.
    cell_radius : ndarray, shape (G,)
        Radius of the grid cell around each point, m.
    visible : ndarray of bool, shape (G, M)
    alpha_hyp : ndarray, shape (G, M)
        World direction from each grid point to each landmark, rad.
    tolerance : ndarray, shape (G, M)
        Angular tolerance of each direction (cell, landmark bound, δα and the extra bounds), rad.
    psi_center, psi_halfwidth : ndarray, shape (G,)
        Heading interval [ψ_LOW, ψ_HIGH] of the prior over each cell (half-width ≥ π: any heading).
    pair_angles : ndarray of bool, shape (M, M, B)
        ``pair_angles[j, l, b]``: the directed angle from landmark j to landmark l, in bin b of
        [-π, π), is subtended from some cell where both are visible.
    """

    points: FloatArray
    cell_radius: FloatArray
    visible: BoolArray
    alpha_hyp: FloatArray
    tolerance: FloatArray
    psi_center: FloatArray
    psi_halfwidth: FloatArray
    pair_angles: BoolArray
    bin_width: float
    bound_alpha: float
    config: InitConfig
    max_range: float

    def __len__(self) -> int:
        return int(self.points.shape[0])


def check_prior(prior: Ellipsoid) -> None:
    if not isinstance(prior, Ellipsoid) or prior.dim != 3:
        raise InputError("prior must be a 3-D Ellipsoid over (x, y, heading)")
    if not prior.is_valid():
        raise InputError("prior: shape matrix is not positive definite")


def prepare_grid(
    landmark_map: LandmarkMap,
    prior: Ellipsoid,
    bound_alpha: float,
    *,
    max_range: float = np.inf,
    config: InitConfig | None = None,
) -> VisibilityGrid:
    """Step 1's geometry: polar grid, visibility, hypothetical directions and pair angles.

    Independent of the bearings, so one grid serves every scan with the same map and prior.
    """
    cfg = config or InitConfig()
    check_prior(prior)
    if not (np.isfinite(bound_alpha) and bound_alpha >= 0):
        raise InputError("bound_alpha must be finite and ≥ 0")
    if not max_range > 0:
        raise InputError("max_range must be positive")
    c3, p3 = prior.center, prior.shape
    pxx = p3[:2, :2]
    chol = np.linalg.cholesky(pxx)
    a_max = float(np.sqrt(np.max(np.linalg.eigvalsh(pxx))))
    spacing = cfg.grid_spacing
    while True:
        n_r = max(1, math.ceil(a_max / spacing))
        radii = np.arange(n_r + 1) / n_r
        n_theta = np.maximum(1, np.ceil(TWO_PI * radii * a_max / spacing)).astype(int)
        n_theta[0] = 1
        if int(n_theta.sum()) <= cfg.max_grid_points:
            break
        spacing *= 1.25
    rs = np.repeat(radii, n_theta)
    th = np.concatenate([(np.arange(k) + 0.5) * TWO_PI / k for k in n_theta])
    dr = 0.5 / n_r
    dth = np.repeat(np.pi / n_theta, n_theta)
    rho_n = np.sqrt(dr**2 + ((rs + dr) * np.where(rs > 0, dth, 0.0)) ** 2)
    rho_n = np.where(rs > 0, rho_n, dr)
    u = np.stack([rs * np.cos(th), rs * np.sin(th)], axis=-1)
    pts = c3[:2] + u @ chol.T
    rho_w = rho_n * a_max

    # heading interval of the prior over each cell: slice of the ellipsoid at the cell's points
    k = np.linalg.solve(pxx, p3[:2, 2])
    schur = float(p3[2, 2] - p3[2, :2] @ k)
    r_min = np.maximum(rs - rho_n, 0.0)
    half = np.sqrt(np.maximum(1.0 - r_min**2, 0.0) * max(schur, 0.0))
    half += float(np.linalg.norm(chol.T @ k)) * rho_n
    psi_c = c3[2] + (pts - c3[:2]) @ k

    lm = landmark_map.positions
    diff = lm[None, :, :] - pts[:, None, :]
    dist = np.linalg.norm(diff, axis=-1)
    alpha_hyp = np.arctan2(diff[..., 1], diff[..., 0])
    vis = (dist - rho_w[:, None] <= max_range) & line_of_sight(pts[:, None, :], lm[None], landmark_map.walls)
    offset = landmark_map.bound_radii[None, :] + rho_w[:, None] + cfg.bound_position_extra
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(dist > 0, offset / dist, np.inf)
    tol = np.where(ratio < 1.0, np.arcsin(np.minimum(ratio, 1.0)), np.pi)
    tol = tol + bound_alpha + cfg.bound_heading_extra

    pair = _pair_angle_table(vis, alpha_hyp, tol, cfg.angle_bin)
    for arr in (pts, rho_w, vis, alpha_hyp, tol, psi_c, half, pair):
        arr.setflags(write=False)
    return VisibilityGrid(
        pts,
        rho_w,
        vis,
        alpha_hyp,
        tol,
        psi_c,
        half,
        pair,
        cfg.angle_bin,
        float(bound_alpha),
        cfg,
        float(max_range),
    )


def _pair_angle_table(vis: BoolArray, alpha_hyp: FloatArray, tol: FloatArray, bin_width: float) -> BoolArray:
    """``(M, M, B)`` table of directed subtended angles reachable from the grid (dilated by tolerance)."""
    m = vis.shape[1]
    nb = math.ceil(TWO_PI / bin_width)
    bw = TWO_PI / nb
    g_idx, j_idx = np.nonzero(vis)
    # all ordered visible pairs per grid point
    counts = np.bincount(g_idx, minlength=vis.shape[0])
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    gg, jj, ll = [], [], []
    for c in np.unique(counts):
        if c < 2:
            continue
        rows = np.flatnonzero(counts == c)
        idx = starts[rows][:, None] + np.arange(c)[None, :]  # (R, c) indices into j_idx
        jl = j_idx[idx]
        a, b = np.meshgrid(np.arange(c), np.arange(c), indexing="ij")
        off = a != b
        gg.append(np.repeat(rows, off.sum()))
        jj.append(jl[:, a[off]].ravel())
        ll.append(jl[:, b[off]].ravel())
    table = np.zeros((m, m, nb), dtype=bool)
    if not gg:
        return table
    g_all = np.concatenate(gg)
    j_all = np.concatenate(jj)
    l_all = np.concatenate(ll)
    delta = wrap_angle(alpha_hyp[g_all, l_all] - alpha_hyp[g_all, j_all])
    width = tol[g_all, j_all] + tol[g_all, l_all]
    centre = np.floor((delta + np.pi) / bw).astype(np.intp)
    w = np.minimum(np.ceil(width / bw).astype(np.intp) + 1, nb // 2)
    lo = centre - w + nb  # shift into [0, 2nb)
    hi = centre + w + 1 + nb
    ext = 3 * nb + 2
    pair_id = j_all * m + l_all
    start_count = np.bincount(pair_id * ext + lo, minlength=m * m * ext)
    stop_count = np.bincount(pair_id * ext + hi, minlength=m * m * ext)
    cover = np.cumsum((start_count - stop_count).reshape(m * m, ext), axis=1)
    folded = cover[:, :nb] + cover[:, nb : 2 * nb] + cover[:, 2 * nb : 3 * nb]
    table = (folded > 0).reshape(m, m, nb)
    return table


def visibility_matrix(grid: VisibilityGrid, bearings: FloatArray) -> BoolArray:
    """Step 1: ``V`` (N, M) — bearing i may be caused by landmark j somewhere in the prior."""
    al = np.asarray(bearings, dtype=np.float64)
    # α_hyp − α_i − ψ_c(g) must lie within the heading half-width (+ tolerance) at a visible cell
    dev = wrap_angle(grid.alpha_hyp[:, :, None] - al[None, None, :] - grid.psi_center[:, None, None])
    ok = np.abs(dev) <= grid.psi_halfwidth[:, None, None] + grid.tolerance[:, :, None]
    ok &= grid.visible[:, :, None]
    return np.asarray(np.any(ok, axis=0).T)
