"""Posture initialisation from one bearing scan: Hanebeck & Schmidt §3 (interpretation tree).

Step 1 — visibility matrix. The projection of the prior ellipsoid Ω_a-priori onto the xy-plane is
sampled on a polar grid. At every grid point the unoccluded landmarks within range are found, their
hypothetical bearings α_hyp computed, and the heading interval [ψ_LOW, ψ_HIGH] of the prior at that
point. Bearing i may be caused by landmark j (V_ij TRUE) if α_i + ψ_LOW ≤ α_hyp ≤ α_i + ψ_HIGH at some
grid point, up to a tolerance that covers the grid cell, the landmark bound and δα, so the test is
conservative except at occlusion edges. Rows without a TRUE entry are false bearings.

Step 2 — interpretation tree. Bearings sorted counter-clockwise are paired depth-first with landmarks
(or with "false"), generating only candidates that respect V, the ordering assumption (landmarks met in
cyclic map order, ``ordering="map"``), and a pairwise constraint: the angle between two bearings must
be subtended by the two landmarks from some grid point where both are visible (precomputed per landmark
pair). From three pairings on, a tentative posture from the closed form (`estimation.bearings`) gates
the remaining candidates by their predicted bearings and must be compatible with the prior. Leaves are
checked with the refined solve against the error bounds, the prior and joint visibility. The "least bad
data" rule (Grimson & Lozano-Pérez): the interpretation with the most non-false pairings wins, branches
that cannot reach it are pruned; ties are broken by fewer visible-but-unseen landmarks, then by the
residual, and reported as ambiguous.

The result carries the association, the posture, a 3-D ellipsoid bounding the posture (from the
linearised bearing strips) and the number of tree nodes visited.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit

from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.bearings import (
    _solve_small,
    predict_bearings,
    predict_bearings_jacobians,
    solve_bearings,
)
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.landmarks import LandmarkMap, line_of_sight
from loc2d.sets.ellipsoid import Ellipsoid

_TWO_PI = 2.0 * math.pi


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
    """

    grid_spacing: float = 0.25
    max_grid_points: int = 6000
    ordering: Literal["map", "none"] = "map"
    min_pairings: int = 4
    max_nodes: int = 200_000
    bound_position_extra: float = 0.0
    bound_heading_extra: float = 0.0
    residual_slack: float = 2.0
    angle_bin: float = float(np.deg2rad(0.5))

    def __post_init__(self) -> None:
        if not (self.grid_spacing > 0 and np.isfinite(self.grid_spacing)):
            raise InputError("InitConfig: grid_spacing must be positive")
        if self.max_grid_points < 1:
            raise InputError("InitConfig: max_grid_points must be ≥ 1")
        if self.ordering not in ("map", "none"):
            raise InputError(f"InitConfig: ordering must be 'map' or 'none', got {self.ordering!r}")
        if self.min_pairings < 3:
            raise InputError("InitConfig: min_pairings must be ≥ 3")
        if self.max_nodes < 1:
            raise InputError("InitConfig: max_nodes must be ≥ 1")
        if self.bound_position_extra < 0 or self.bound_heading_extra < 0:
            raise InputError("InitConfig: extra bounds must be ≥ 0")
        if not self.residual_slack >= 1.0:
            raise InputError("InitConfig: residual_slack must be ≥ 1")
        if not (0 < self.angle_bin < 0.5):
            raise InputError("InitConfig: angle_bin must lie in (0, 0.5) rad")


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


@dataclass(frozen=True, eq=False)
class Initialization:
    """A successful initialisation (truthy).

    Attributes
    ----------
    association : ndarray of int, shape (N,)
        Landmark index for each input bearing (input order), −1 for a bearing judged false.
    pose : ndarray, shape (3,)
        Posture estimate ``[x, y, heading]``.
    pose_set : Ellipsoid
        3-D ellipsoid bounding the posture (linearised bearing strips; centre = ``pose``).
    cov : ndarray, shape (3, 3)
        First-order covariance with σ from the bounds (δα/√3, C^LM/4).
    nodes_visited : int
        Interpretation-tree nodes entered.
    leaves_checked : int
        Complete interpretations checked with the refined solve.
    ambiguous : bool
        Another interpretation with as many pairings and as few unseen landmarks was consistent.
    visibility : ndarray of bool, shape (N, M)
        Step 1's visibility matrix (input order of bearings).
    """

    association: IntArray
    pose: FloatArray
    pose_set: Ellipsoid
    cov: FloatArray
    nodes_visited: int
    leaves_checked: int
    ambiguous: bool
    visibility: BoolArray
    reason: str = "ok"

    @property
    def n_paired(self) -> int:
        return int(np.count_nonzero(self.association >= 0))

    @property
    def n_false(self) -> int:
        return int(np.count_nonzero(self.association < 0))

    def __bool__(self) -> bool:
        return True


@dataclass(frozen=True, eq=False)
class InitFailure:
    """A failed initialisation (falsy); ``reason`` says why."""

    reason: str
    nodes_visited: int = 0
    leaves_checked: int = 0
    visibility: BoolArray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))

    def __bool__(self) -> bool:
        return False


# ---------------------------------------------------------------------------------------------------
# Step 1


def _check_prior(prior: Ellipsoid) -> None:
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
    _check_prior(prior)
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
        n_theta = np.maximum(1, np.ceil(_TWO_PI * radii * a_max / spacing)).astype(int)
        n_theta[0] = 1
        if int(n_theta.sum()) <= cfg.max_grid_points:
            break
        spacing *= 1.25
    rs = np.repeat(radii, n_theta)
    th = np.concatenate([(np.arange(k) + 0.5) * _TWO_PI / k for k in n_theta])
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
    nb = math.ceil(_TWO_PI / bin_width)
    bw = _TWO_PI / nb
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


# ---------------------------------------------------------------------------------------------------
# Step 2


def _bearing_bounds(
    pose: FloatArray, lm: FloatArray, radii: FloatArray, bound_alpha: float, cfg: InitConfig
) -> FloatArray:
    """Angular error bound e_i of each bearing at ``pose`` (δα + landmark bound + extras), rad."""
    d = np.linalg.norm(lm - pose[:2], axis=-1)
    ratio = (radii + cfg.bound_position_extra) / np.maximum(d, 1e-12)
    angle = np.where(ratio < 1.0, np.arcsin(np.minimum(ratio, 1.0)), np.pi)
    return np.asarray(angle + bound_alpha + cfg.bound_heading_extra)


def _prior_compatible(prior: Ellipsoid, pose: FloatArray, shape_pose: FloatArray) -> bool:
    """Whether the pose set (pose, shape_pose) can intersect the prior (outer Minkowski bound)."""
    d = pose - prior.center
    d[2] = float(wrap_angle(d[2]))
    tp = math.sqrt(max(float(np.trace(prior.shape)), 1e-300))
    ts = math.sqrt(max(float(np.trace(shape_pose)), 0.0))
    kappa = ts / (tp + ts) if ts > 0 else 0.0
    s = prior.shape if kappa <= 0 else prior.shape / (1.0 - kappa) + shape_pose / kappa
    try:
        m2 = float(d @ np.linalg.solve(s, d))
    except np.linalg.LinAlgError:
        return True
    return m2 <= 1.0 + 1e-9


def _tentative(
    lm_sel: FloatArray, al_sel: FloatArray, radii: FloatArray, bound_alpha: float, cfg: InitConfig
) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """e-weighted LS posture, its gain G (3, k) with δz = G v, and the bounds e; None if degenerate."""
    k = al_sel.shape[0]
    pose = np.empty(3)
    gain = np.empty((3, k))
    lm_c = np.ascontiguousarray(lm_sel)
    al_c = np.ascontiguousarray(al_sel)
    if not _solve_small(lm_c, al_c, np.ones(k), 2, pose, gain):
        return None
    e = _bearing_bounds(pose, lm_sel, radii, bound_alpha, cfg)
    if not _solve_small(lm_c, al_c, e, 3, pose, gain):
        return None
    e = _bearing_bounds(pose, lm_sel, radii, bound_alpha, cfg)
    # conditioning guard: position error per rad of bearing error, relative to the distance
    spread = np.sqrt(np.sum((gain[:2] * e) ** 2))
    d_mean = float(np.sqrt(np.mean(np.sum((lm_sel - pose[:2]) ** 2, axis=-1))))
    if not np.isfinite(spread) or spread > 1e3 * d_mean * float(np.max(e)):
        return None
    return pose, gain, e


def _strip_intersect(c: FloatArray, p: FloatArray, a: FloatArray, b: float) -> tuple[FloatArray, FloatArray]:
    """Minimum-volume ellipsoid ⊇ {z ∈ E(c, P)} ∩ {|aᵀz − b| ≤ 1} (Hanebeck eqs. (24), (26), n = 3)."""
    n = 3
    g = float(a @ p @ a)
    eps = float(b - a @ c)
    if g <= 0 or abs(eps) > 1.0 + math.sqrt(g):
        return c, p
    qa = (n - 1) * g * g
    qb = (2 * n - 1 + eps * eps - g) * g
    qc = n * (1 - eps * eps) - g
    disc = qb * qb - 4 * qa * qc
    if disc < 0:
        return c, p
    lam = (-qb + math.sqrt(disc)) / (2 * qa)
    if not lam > 0:
        return c, p
    pa = p @ a
    c0 = p - lam * np.outer(pa, pa) / (1 + lam * g)
    c_new = c + lam * (c0 @ a) * eps
    kk = 1 + lam - lam * eps * eps / (1 + lam * g)
    p_new = kk * c0
    p_new = 0.5 * (p_new + p_new.T)
    return c_new, p_new


def _pose_set(
    pose: FloatArray, lm_sel: FloatArray, al_sel: FloatArray, e_sel: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Centre and shape of a 3-D ellipsoid bounding {z : |α_i − h_i(z)| ≤ e_i ∀i} (linearised).

    With the e-weighted LS estimate ẑ (so Gr̂ = 0), any z of the set has z − ẑ = G v with
    |v_i| ≤ e_i, hence lies in the ellipsoid N (Aᵀ W A)⁻¹ (W = diag e⁻²) around ẑ; the set is then
    tightened by intersecting with every strip (eqs. (24), (26)). A curvature margin is added to e.
    """
    a, _ = predict_bearings_jacobians(pose, lm_sel)
    r = wrap_angle(al_sel - predict_bearings(pose, lm_sel))
    n = al_sel.shape[0]
    d = np.linalg.norm(lm_sel - pose[:2], axis=-1)
    e = e_sel.copy()
    for _ in range(2):
        wt = 1.0 / e**2
        shape = n * np.linalg.inv(np.einsum("ni,n,nj->ij", a, wt, a))
        semi_xy = math.sqrt(max(float(np.max(np.linalg.eigvalsh(shape[:2, :2]))), 0.0))
        e = 1.02 * e_sel + semi_xy**2 / np.maximum(d, 1e-9) ** 2
    wt = 1.0 / e**2
    shape = n * np.linalg.inv(np.einsum("ni,n,nj->ij", a, wt, a))
    c = np.zeros(3)
    for _ in range(2):
        for i in range(n):
            c, shape = _strip_intersect(c, shape, a[i] / e[i], float(r[i] / e[i]))
    centre = pose + c
    centre[2] = float(wrap_angle(centre[2]))
    return centre, 0.5 * (shape + shape.T)


@dataclass
class _Search:
    """Mutable state of one interpretation-tree search (internal)."""

    n: int
    m: int
    cand: list[list[int]]
    allow: list[list[list[frozenset[int]]]]
    alpha: FloatArray
    lm: FloatArray
    radii: FloatArray
    bound_alpha: float
    cfg: InitConfig
    prior: Ellipsoid
    landmark_map: LandmarkMap
    max_range: float
    walls: FloatArray
    prior_c: FloatArray
    prior_p: FloatArray
    params: FloatArray
    no_gate: FloatArray
    nodes: int = 0
    leaves: int = 0
    best_k: int = 0
    best: list[tuple[tuple[int, int, float], list[int], FloatArray]] = field(default_factory=list)
    aborted: bool = False


def _position_spread(gain: FloatArray, e: FloatArray) -> float:
    """Bound on the position error ``|G_xy v|`` for bearing errors ``|v_i| ≤ e_i``, m."""
    return float(np.sum(np.hypot(gain[0], gain[1]) * e))


def _leaf(s: _Search, assign: list[int]) -> None:
    idx = [i for i, j in enumerate(assign) if j >= 0]
    k = len(idx)
    if k < s.cfg.min_pairings or k < s.best_k:
        return
    s.leaves += 1
    js = np.array([assign[i] for i in idx], dtype=np.intp)
    status, pose, gain, e, _pred, _width = _run_hypothesis(s, assign, False)
    if status != _HYP_OK:
        return
    lm_sel = s.lm[js]
    al_sel = s.alpha[idx]
    margin = _position_spread(gain, e) + float(np.max(s.radii[js])) + s.cfg.bound_position_extra
    d = np.linalg.norm(lm_sel - pose[:2], axis=-1)
    if np.any(d > s.max_range + margin):
        return
    if not np.all(line_of_sight(pose[:2], lm_sel, s.walls, margin=margin)):
        return
    r = np.abs(wrap_angle(al_sel - predict_bearings(pose, lm_sel)))
    vis_all = s.landmark_map.visible(pose[:2], max_range=s.max_range)
    unseen = int(np.count_nonzero(vis_all)) - int(np.count_nonzero(vis_all[js]))
    score = (k, -unseen, -float(np.sqrt(np.mean((r / e) ** 2))))
    if k > s.best_k:
        s.best_k = k
        s.best = []
    s.best.append((score, list(assign), pose))


def _dfs(
    s: _Search,
    i: int,
    k: int,
    assign: list[int],
    used: list[bool],
    first: int,
    last: int,
    wrapped: bool,
    gate: tuple[FloatArray, FloatArray] | None,
    max_nulls: int,
) -> None:
    s.nodes += 1
    if s.nodes >= s.cfg.max_nodes:
        s.aborted = True
        return
    if i == s.n:
        _leaf(s, assign)
        return
    ordered = s.cfg.ordering == "map"
    allowed: frozenset[int] | set[int] | list[int] = s.cand[i]
    for ii in range(i):
        jj = assign[ii]
        if jj >= 0:
            allowed = s.allow[ii][i][jj].intersection(allowed)
            if not allowed:
                break
    for j in sorted(allowed) if not isinstance(allowed, list) else allowed:
        if used[j]:
            continue
        new_wrapped = wrapped
        if ordered and k > 0:
            if wrapped:
                if not (last < j < first):
                    continue
            elif j < last:
                if not j < first:
                    continue
                new_wrapped = True
        if gate is not None:
            pred, width = gate
            dev = abs(s.alpha[i] - pred[j])
            if min(dev, _TWO_PI - dev) > width[j]:
                continue
        assign[i] = j
        used[j] = True
        new_gate = gate
        if k + 1 >= 3 and (gate is None or k + 1 <= 5):
            made = _make_gate(s, assign[: i + 1])
            if made is False:
                assign[i] = -1
                used[j] = False
                continue
            if made is not None:
                new_gate = made
        _dfs(s, i + 1, k + 1, assign, used, first if k > 0 else j, j, new_wrapped, new_gate, max_nulls)
        assign[i] = -1
        used[j] = False
        if s.aborted:
            return
    if (i + 1 - k) <= max_nulls:
        _dfs(s, i + 1, k, assign, used, first, last, wrapped, gate, max_nulls)


def _run_hypothesis(
    s: _Search, assign: list[int], want_gate: bool
) -> tuple[int, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    idx = [i for i, j in enumerate(assign) if j >= 0]
    js = [assign[i] for i in idx]
    k = len(idx)
    pose = np.empty(3)
    gain = np.empty((3, k))
    e = np.empty(k)
    if want_gate:
        pred = np.empty(s.m)
        width = np.empty(s.m)
    else:
        pred = width = s.no_gate
    s.params[5] = 1.0 if want_gate else 0.0
    status = _hypothesis(
        s.lm[js],
        s.alpha[idx],
        s.radii[js],
        s.lm,
        s.radii,
        s.walls,
        s.prior_c,
        s.prior_p,
        s.params,
        pose,
        gain,
        e,
        pred,
        width,
    )
    return int(status), pose, gain, e, pred, width


def _make_gate(s: _Search, assign: list[int]) -> tuple[FloatArray, FloatArray] | Literal[False] | None:
    """Predicted bearings of all landmarks from the tentative posture and their gate half-widths.

    Returns None when the pairings do not fix a posture yet, and False when the tentative posture
    violates the bounds, the prior or joint visibility.
    """
    status, _pose, _gain, _e, pred, width = _run_hypothesis(s, assign, True)
    if status == _HYP_UNDETERMINED:
        return None
    if status == _HYP_REJECTED:
        return False
    return pred, width


def warm_up() -> None:
    """Load (or compile) the numba kernels of the closed form and the tree search.

    The first call in a process otherwise pays this one-time cost (a few hundred ms); call it
    before timing `initialize_pose`.
    """
    lm = np.array([[4.0, 0.0], [0.0, 4.0], [-4.0, 0.0], [0.0, -4.0], [3.0, 3.0]])
    landmark_map = LandmarkMap.from_arrays(lm, walls=[[[10.0, -10.0], [10.0, 10.0]]], name="warm-up")
    pose = np.array([0.3, -0.2, 0.1])
    al = predict_bearings(pose, lm)
    prior = Ellipsoid(pose, np.diag([0.5, 0.5, 0.1]))
    initialize_pose(al, landmark_map, prior, 1e-4, config=InitConfig(grid_spacing=0.5))
    solve_bearings(lm[:3], al[:3])
    solve_bearings(lm, al)


def initialize_pose(
    bearings: ArrayLike,
    landmark_map: LandmarkMap,
    prior: Ellipsoid,
    bound_alpha: float,
    *,
    max_range: float = np.inf,
    config: InitConfig | None = None,
    grid: VisibilityGrid | None = None,
) -> Initialization | InitFailure:
    """Initialise the posture from one scan's bearings (Hanebeck & Schmidt §3).

    Parameters
    ----------
    bearings : array_like, shape (N,)
        Bearings in the robot frame, rad (any order; e.g. ``BearingScan.bearings``).
    landmark_map : LandmarkMap
        Nominal map (positions, bounds C_i^LM, walls).
    prior : Ellipsoid
        3-D prior Ω_a-priori over (x, y, heading). For global localisation make it cover the whole
        map and give the heading a half-width ≥ π.
    bound_alpha : float
        δα, rad.
    max_range : float
        Detection range of the goniometer, m.
    config : InitConfig, optional
    grid : VisibilityGrid, optional
        A grid from `prepare_grid` for this map, prior and config (saves step 1's geometry).

    Returns
    -------
    Initialization or InitFailure
        Falsy failure (with a reason) when fewer than ``min_pairings`` bearings can be explained.
    """
    cfg = config or InitConfig()
    al_in = np.asarray(bearings, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(al_in)):
        raise InputError("bearings must be finite (got NaN or inf)")
    if not isinstance(landmark_map, LandmarkMap) or len(landmark_map) == 0:
        raise InputError("initialize_pose needs a non-empty LandmarkMap")
    _check_prior(prior)
    n_in = al_in.shape[0]
    if n_in < 3:
        return InitFailure(f"need at least 3 bearings to initialise, got {n_in}")
    if grid is None:
        grid = prepare_grid(landmark_map, prior, bound_alpha, max_range=max_range, config=cfg)
    elif grid.visible.shape[1] != len(landmark_map):
        raise InputError("grid was prepared for a different landmark map")
    cfg = grid.config
    max_range = grid.max_range

    al_w = wrap_angle(al_in)
    order = np.argsort(al_w, kind="stable")
    al = al_w[order]
    v_sorted = visibility_matrix(grid, al)
    v_in = np.zeros_like(v_sorted)
    v_in[order] = v_sorted
    keep = np.flatnonzero(v_sorted.any(axis=1))
    if keep.size < cfg.min_pairings:
        return InitFailure(
            f"only {keep.size} of {n_in} bearings can be caused by a landmark visible from the prior "
            f"(need {cfg.min_pairings})",
            visibility=v_in,
        )
    al_k = al[keep]
    vk = v_sorted[keep]
    nk = keep.size
    # pairwise constraint per bearing pair (i < k in CCW order): table lookup at the measured angle
    gamma = wrap_angle(al_k[None, :] - al_k[:, None])
    nb = grid.pair_angles.shape[2]
    bw = _TWO_PI / nb
    gbin = np.clip(np.floor((gamma + np.pi) / bw).astype(np.intp), 0, nb - 1)
    pair_ok = np.transpose(grid.pair_angles[:, :, gbin], (2, 3, 0, 1))  # (nk, nk, M, M)
    pair_ok = pair_ok & vk[:, None, :, None] & vk[None, :, None, :]
    cand = [list(np.flatnonzero(vk[i]).tolist()) for i in range(nk)]
    m_lm = len(landmark_map)
    empty: frozenset[int] = frozenset()
    allow = [
        [
            [
                frozenset(np.flatnonzero(pair_ok[a, b, jj]).tolist()) if vk[a, jj] else empty
                for jj in range(m_lm)
            ]
            if a < b
            else []
            for b in range(nk)
        ]
        for a in range(nk)
    ]

    s = _Search(
        n=nk,
        m=len(landmark_map),
        cand=cand,
        allow=allow,
        alpha=al_k,
        lm=landmark_map.positions,
        radii=landmark_map.bound_radii,
        bound_alpha=float(bound_alpha),
        cfg=cfg,
        prior=prior,
        landmark_map=landmark_map,
        max_range=float(max_range),
        walls=np.ascontiguousarray(landmark_map.walls),
        prior_c=np.ascontiguousarray(prior.center),
        prior_p=np.ascontiguousarray(prior.shape),
        params=np.array(
            [
                float(bound_alpha),
                cfg.bound_position_extra,
                cfg.bound_heading_extra,
                cfg.residual_slack,
                float(max_range),
                0.0,
            ]
        ),
        no_gate=np.empty(len(landmark_map)),
    )
    for max_nulls in range(nk - cfg.min_pairings + 1):
        _dfs(s, 0, 0, [-1] * nk, [False] * s.m, -1, -1, False, None, max_nulls)
        if s.best or s.aborted:
            break
    if not s.best:
        why = "search aborted at max_nodes" if s.aborted else "no consistent interpretation"
        return InitFailure(
            f"{why}: no association of ≥ {cfg.min_pairings} bearings passes the bounds, the prior "
            "and joint visibility",
            nodes_visited=s.nodes,
            leaves_checked=s.leaves,
            visibility=v_in,
        )
    s.best.sort(key=lambda item: item[0], reverse=True)
    top_score, top_assign, top_pose = s.best[0]
    ambiguous = any(item[0][:2] == top_score[:2] and item[1] != top_assign for item in s.best[1:])
    assign_k = np.array(top_assign, dtype=np.intp)
    assign_k, pose = _complete(s, assign_k, top_pose)

    assoc_sorted = np.full(n_in, -1, dtype=np.intp)
    assoc_sorted[keep] = assign_k
    association = np.full(n_in, -1, dtype=np.intp)
    association[order] = assoc_sorted

    sel = np.flatnonzero(association >= 0)
    js = association[sel]
    lm_sel = landmark_map.positions[js]
    al_sel = al_w[sel]
    e = _bearing_bounds(pose, lm_sel, landmark_map.bound_radii[js], float(bound_alpha), cfg)
    sol = solve_bearings(lm_sel, al_sel, sigma_bearing=e, refine=3, min_conditioning=1e-6)
    if sol:
        pose = sol.pose
    try:
        centre, shape = _pose_set(pose, lm_sel, al_sel, e)
        pose_set = Ellipsoid(centre, shape)
        if not pose_set.is_valid():
            raise np.linalg.LinAlgError("pose set not positive definite")
    except (np.linalg.LinAlgError, InputError):
        return InitFailure(
            "degenerate geometry of the associated landmarks: no bounded posture set",
            nodes_visited=s.nodes,
            leaves_checked=s.leaves,
            visibility=v_in,
        )
    sig = np.sqrt((float(bound_alpha) + cfg.bound_heading_extra) ** 2 / 3.0)
    cov_lm = landmark_map.shape_bounds[js] / 4.0
    stoch = solve_bearings(lm_sel, al_sel, sigma_bearing=sig, cov_landmarks=cov_lm, refine=3)
    cov = stoch.cov if stoch else np.zeros((3, 3))
    out_assoc = association.copy()
    out_assoc.setflags(write=False)
    return Initialization(
        association=out_assoc,
        pose=centre if sol else pose,
        pose_set=pose_set,
        cov=cov,
        nodes_visited=s.nodes,
        leaves_checked=s.leaves,
        ambiguous=bool(ambiguous),
        visibility=v_in,
    )


def _complete(s: _Search, assign: IntArray, pose: FloatArray) -> tuple[IntArray, FloatArray]:
    """Pair bearings judged false with unused landmarks visible from the found posture, if they fit.

    Catches landmarks that the grid missed at occlusion edges. Keeps the ordering constraint.
    """
    out = assign.copy()
    for _ in range(2):
        sel = np.flatnonzero(out >= 0)
        js = out[sel]
        e = _bearing_bounds(pose, s.lm[js], s.radii[js], s.bound_alpha, s.cfg)
        sol = solve_bearings(s.lm[js], s.alpha[sel], sigma_bearing=e, refine=3, min_conditioning=1e-6)
        if not sol:
            return out, pose
        pose = sol.pose
        gain = sol.jac_bearings
        margin = _position_spread(gain, e) + float(np.max(s.radii)) + s.cfg.bound_position_extra
        vis = s.landmark_map.visible(pose[:2], max_range=s.max_range + margin, margin=margin)
        vis[js] = False
        free = np.flatnonzero(vis)
        nulls = np.flatnonzero(out < 0)
        if free.size == 0 or nulls.size == 0:
            return out, pose
        pred = predict_bearings(pose, s.lm[free])
        a_free, _ = predict_bearings_jacobians(pose, s.lm[free])
        e_free = _bearing_bounds(pose, s.lm[free], s.radii[free], s.bound_alpha, s.cfg)
        width = s.cfg.residual_slack * (e_free + np.abs(a_free @ gain) @ e)
        changed = False
        for i in nulls:
            dev = np.abs(wrap_angle(s.alpha[i] - pred))
            hits = np.flatnonzero(dev <= width)
            if hits.size != 1:
                continue
            j = int(free[hits[0]])
            trial = out.copy()
            trial[i] = j
            if s.cfg.ordering == "map" and not _cyclic_increasing(trial[trial >= 0]):
                continue
            out = trial
            changed = True
            free = np.delete(free, hits[0])
            pred = np.delete(pred, hits[0])
            width = np.delete(width, hits[0])
            if free.size == 0:
                break
        if not changed:
            break
    return out, pose


def _cyclic_increasing(seq: IntArray) -> bool:
    """Whether ``seq`` is strictly increasing up to one cyclic wrap."""
    if seq.size < 2:
        return True
    descents = int(np.count_nonzero(np.diff(seq) < 0)) + int(seq[-1] > seq[0] or seq[-1] == seq[0])
    return descents <= 1 and np.unique(seq).size == seq.size


# ---------------------------------------------------------------------------------------------------
# numba kernel for one hypothesis (the tree's inner loop)

_HYP_OK = 0
_HYP_UNDETERMINED = 1
_HYP_REJECTED = 2


@njit(cache=True)
def _bound_one(
    dx: float, dy: float, radius: float, bound_alpha: float, extra_p: float, extra_h: float
) -> float:
    d = math.sqrt(dx * dx + dy * dy)
    ratio = (radius + extra_p) / max(d, 1e-12)
    ang = math.asin(ratio) if ratio < 1.0 else math.pi
    return ang + bound_alpha + extra_h


@njit(cache=True)
def _blocked(px: float, py: float, qx: float, qy: float, walls: FloatArray, margin: float) -> bool:
    dx = qx - px
    dy = qy - py
    for w in range(walls.shape[0]):
        ax = walls[w, 0, 0]
        ay = walls[w, 0, 1]
        ex = walls[w, 1, 0] - ax
        ey = walls[w, 1, 1] - ay
        den = dx * ey - dy * ex
        if den == 0.0:
            continue
        aox = ax - px
        aoy = ay - py
        t = (aox * ey - aoy * ex) / den
        u = (aox * dy - aoy * dx) / den
        lim = margin / max(math.sqrt(ex * ex + ey * ey), 1e-300)
        if t > 1e-12 and t < 1.0 - 1e-9 and u >= lim and u <= 1.0 - lim:
            return True
    return False


@njit(cache=True)
def _hypothesis(
    lm_sel: FloatArray,
    al_sel: FloatArray,
    rad_sel: FloatArray,
    lm_all: FloatArray,
    rad_all: FloatArray,
    walls: FloatArray,
    prior_c: FloatArray,
    prior_p: FloatArray,
    params: FloatArray,
    pose: FloatArray,
    gain: FloatArray,
    e: FloatArray,
    pred: FloatArray,
    width: FloatArray,
) -> int:
    """Tentative posture of the pairings, its checks and the gates of all landmarks.

    ``params`` = (bound_alpha, extra_p, extra_h, slack, max_range, want_gate). Returns
    _HYP_OK, _HYP_UNDETERMINED (degenerate: cannot fix a posture yet) or _HYP_REJECTED (residuals,
    prior or joint visibility violated).
    """
    bound_alpha, extra_p, extra_h, slack, max_range, want_gate = (
        params[0],
        params[1],
        params[2],
        params[3],
        params[4],
        params[5],
    )
    k = al_sel.shape[0]
    for i in range(k):
        e[i] = 1.0
    if not _solve_small(lm_sel, al_sel, e, 2, pose, gain):
        return _HYP_UNDETERMINED
    for _ in range(2):
        for i in range(k):
            e[i] = _bound_one(
                lm_sel[i, 0] - pose[0], lm_sel[i, 1] - pose[1], rad_sel[i], bound_alpha, extra_p, extra_h
            )
        if not _solve_small(lm_sel, al_sel, e, 3, pose, gain):
            return _HYP_UNDETERMINED
    # conditioning guard and spread of the position
    spread2 = 0.0
    emax = 0.0
    dmean2 = 0.0
    for i in range(k):
        spread2 += (gain[0, i] * e[i]) ** 2 + (gain[1, i] * e[i]) ** 2
        emax = max(emax, e[i])
        dmean2 += (lm_sel[i, 0] - pose[0]) ** 2 + (lm_sel[i, 1] - pose[1]) ** 2
    spread = math.sqrt(spread2)
    if not (spread <= 1e3 * math.sqrt(dmean2 / k) * emax):
        return _HYP_UNDETERMINED
    # residuals within the bounds
    for i in range(k):
        dx = lm_sel[i, 0] - pose[0]
        dy = lm_sel[i, 1] - pose[1]
        r = al_sel[i] - (math.atan2(dy, dx) - pose[2])
        r = (r + math.pi) % (2.0 * math.pi) - math.pi
        if abs(r) > slack * e[i]:
            return _HYP_REJECTED
    # the prior: pose set (3k · G diag(e²) Gᵀ) must meet the prior (outer Minkowski bound)
    s = np.empty((3, 3))
    tr_s = 0.0
    for p in range(3):
        for q in range(3):
            acc = 0.0
            for i in range(k):
                acc += gain[p, i] * gain[q, i] * e[i] * e[i]
            s[p, q] = 3.0 * k * acc
        tr_s += s[p, p]
    tr_p = prior_p[0, 0] + prior_p[1, 1] + prior_p[2, 2]
    kap = math.sqrt(tr_s) / (math.sqrt(tr_p) + math.sqrt(tr_s))
    m = np.empty((3, 3))
    for p in range(3):
        for q in range(3):
            m[p, q] = prior_p[p, q] / (1.0 - kap) + (s[p, q] / kap if kap > 0 else 0.0)
    d = np.empty(3)
    d[0] = pose[0] - prior_c[0]
    d[1] = pose[1] - prior_c[1]
    d[2] = (pose[2] - prior_c[2] + math.pi) % (2.0 * math.pi) - math.pi
    # dᵀ m⁻¹ d by Cramer's rule (m is SPD)
    c00 = m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]
    c01 = m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]
    c02 = m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]
    det = m[0, 0] * c00 + m[0, 1] * c01 + m[0, 2] * c02
    if det > 0.0:
        c11 = m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]
        c12 = m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]
        c22 = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
        quad = (
            c00 * d[0] * d[0]
            + c11 * d[1] * d[1]
            + c22 * d[2] * d[2]
            + 2.0 * (c01 * d[0] * d[1] + c02 * d[0] * d[2] + c12 * d[1] * d[2])
        ) / det
        if quad > 1.0 + 1e-9:
            return _HYP_REJECTED
    # joint visibility (only once the position is known to a few centimetres)
    semi = math.sqrt(max(s[0, 0] + s[1, 1], 0.0))
    if semi < 0.05:
        for i in range(k):
            dx = lm_sel[i, 0] - pose[0]
            dy = lm_sel[i, 1] - pose[1]
            if math.sqrt(dx * dx + dy * dy) > max_range + semi:
                return _HYP_REJECTED
            if _blocked(pose[0], pose[1], lm_sel[i, 0], lm_sel[i, 1], walls, semi + rad_sel[i] + extra_p):
                return _HYP_REJECTED
    if want_gate > 0:
        # |A_j δz| ≤ Σ_m |(A_j G)_m| e_m for the box of bearing errors (exact when linearised)
        for j in range(lm_all.shape[0]):
            dx = lm_all[j, 0] - pose[0]
            dy = lm_all[j, 1] - pose[1]
            d2 = max(dx * dx + dy * dy, 1e-300)
            a0 = dy / d2
            a1 = -dx / d2
            pr = math.atan2(dy, dx) - pose[2]
            pred[j] = (pr + math.pi) % (2.0 * math.pi) - math.pi
            sp = 0.0
            for i in range(k):
                sp += abs(a0 * gain[0, i] + a1 * gain[1, i] - gain[2, i]) * e[i]
            width[j] = slack * (_bound_one(dx, dy, rad_all[j], bound_alpha, extra_p, extra_h) + sp)
    return _HYP_OK
