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

Step 1 lives in `loc2d.estimation._association_grid`, step 2 in `._interpretation_tree` and its
compiled inner loop (one hypothesis) in `._association_kernel`; this module is the typed front end.

The tree's step 1 costs memory ∝ grid points × M² and its search runs in Python, so it serves small
maps. ``method="bnb"`` is a branch-and-bound over the position maximising the bearings explained
(`loc2d.estimation.bearing_bnb`; memory O(M + N), fastest where every landmark is in range).
``method="index"`` (`InitConfig.method`; "auto": see `initialize_pose`) replaces both steps with a
per-map pair index and a compiled search over inscribed-angle arcs
(`loc2d.estimation._association_index`, `._landmark_index`, `._landmark_index_kernel`): memory
O(M²) at most, a node budget, and a pose only when no distinct posture explains as many bearings
(else a failure "ambiguous").
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from loc2d._kernels.core import TWO_PI
from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation._association_grid import (
    InitConfig,
    VisibilityGrid,
    check_prior,
    prepare_grid,
    visibility_matrix,
)
from loc2d.estimation._association_index import IndexConfig, InitMethod, search_index
from loc2d.estimation._association_kernel import (
    H_BOUND_ALPHA,
    H_EXTRA_HEADING,
    H_EXTRA_POSITION,
    H_MAX_RANGE,
    H_SLACK,
    N_PARAMS,
)
from loc2d.estimation._interpretation_tree import Ordering, Search, bearing_bounds, complete, dfs
from loc2d.estimation._interpretation_tree import pose_set as kernel_pose_set
from loc2d.estimation.bearing_bnb import search_bnb
from loc2d.estimation.bearings import solve_bearings
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.landmarks import LandmarkMap
from loc2d.sets.ellipsoid import Ellipsoid

__all__ = [
    "IndexConfig",
    "InitConfig",
    "InitFailure",
    "InitMethod",
    "Initialization",
    "Ordering",
    "VisibilityGrid",
    "initialize_pose",
    "prepare_grid",
    "visibility_matrix",
]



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
        Step 1's visibility matrix (input order of bearings); shape (N, 0) from the indexed search.
    reason : str
        "ok", or how far uniqueness was checked (indexed search).
    method : str
        The search that produced it, "tree" or "index".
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
    method: str = "tree"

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


def initialize_pose(
    bearings: ArrayLike,
    landmark_map: LandmarkMap,
    prior: Ellipsoid,
    bound_alpha: float,
    *,
    max_range: float = np.inf,
    config: InitConfig | None = None,
    grid: VisibilityGrid | None = None,
    method: InitMethod | str | None = None,
    ranges: ArrayLike | None = None,
    bound_range: float = 0.0,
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
        A grid from `prepare_grid` for this map, prior and config (saves step 1's geometry; implies
        the tree unless ``method`` says otherwise).
    method : {"auto", "tree", "index", "bnb"}, optional
        Overrides ``config.method``. "auto": "tree" when a ``grid`` is given; else "bnb" when no
        ``ranges`` are given and ``max_range`` reaches across the map's bounding box (its diagonal:
        every landmark in range from anywhere in the map, where the branch-and-bound measured
        fastest: the office, all-visible rooms); else "tree" up to ``index.auto_max_landmarks``
        landmarks, "index" above.
    ranges : array_like, shape (N,), optional
        Range–bearing scans: the range of each bearing [m] (NaN: none). The tree prunes pairings whose
        measured point distances disagree with the landmarks' distances and leaves whose ranges do not
        fit the posture (tolerance ``bound_range`` + ρ·δα + the landmark bounds). The indexed search
        uses the bearings only. At least 3 bearings are still needed.
    bound_range : float
        δρ, the range error bound [m].

    Returns
    -------
    Initialization or InitFailure
        Falsy failure (with a reason) when fewer than ``min_pairings`` bearings can be explained,
        when the indexed search finds two distinct postures ("ambiguous") or spends its budget.
    """
    al_in = np.asarray(bearings, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(al_in)):
        raise InputError("bearings must be finite (got NaN or inf)")
    if not isinstance(landmark_map, LandmarkMap) or len(landmark_map) == 0:
        raise InputError("initialize_pose needs a non-empty LandmarkMap")
    check_prior(prior)
    if not (np.isfinite(bound_alpha) and bound_alpha >= 0):
        raise InputError("bound_alpha must be finite and ≥ 0")
    if not max_range > 0:
        raise InputError("max_range must be positive")
    rng_in = None if ranges is None else np.asarray(ranges, dtype=np.float64).reshape(-1)
    if rng_in is not None and (rng_in.shape != al_in.shape or np.any(np.isinf(rng_in)) or np.any(rng_in < 0)):
        raise InputError(f"ranges must be {al_in.shape[0]} values ≥ 0 (NaN: none), got shape {rng_in.shape}")
    if not (np.isfinite(bound_range) and bound_range >= 0):
        raise InputError("bound_range must be finite and ≥ 0")
    cfg = grid.config if grid is not None else (config or InitConfig())
    try:
        how = InitMethod(str(method)) if method is not None else cfg.method
    except ValueError:
        raise InputError(f"method must be 'auto', 'tree', 'index' or 'bnb', got {method!r}") from None
    if how == InitMethod.AUTO:
        lo, hi = landmark_map.bounds
        in_range = rng_in is None and max_range >= float(np.hypot(*(hi - lo)))
        small = len(landmark_map) <= cfg.index.auto_max_landmarks
        if grid is not None:
            how = InitMethod.TREE
        else:
            how = InitMethod.BNB if in_range else (InitMethod.TREE if small else InitMethod.INDEX)
    if (n_in := al_in.shape[0]) < 3:
        return InitFailure(f"need at least 3 bearings to initialise, got {n_in}")
    if how in (InitMethod.INDEX, InitMethod.BNB):
        return _initialize_index(al_in, landmark_map, prior, float(bound_alpha), float(max_range), cfg, how)
    if grid is None:
        grid = prepare_grid(landmark_map, prior, bound_alpha, max_range=max_range, config=cfg)
    elif grid.visible.shape[1] != len(landmark_map):
        raise InputError("grid was prepared for a different landmark map")
    # step 1: which bearings a landmark visible from the prior can explain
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
    # step 2: the interpretation tree over the explainable bearings
    s = _search(grid, al[keep], v_sorted[keep], landmark_map, prior, float(bound_alpha),
                None if rng_in is None else rng_in[order][keep], float(bound_range))  # fmt: skip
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
    assign_k, pose = complete(s, np.array(top_assign, dtype=np.intp), top_pose)
    association = np.full(n_in, -1, dtype=np.intp)
    association[order[keep]] = assign_k  # back to the input order of the bearings
    return _bounded_result(
        cfg, landmark_map, s.bound_alpha, (s.nodes, s.leaves), association, al_w, pose, bool(ambiguous), v_in
    )


def _initialize_index(
    al_in: FloatArray,
    landmark_map: LandmarkMap,
    prior: Ellipsoid,
    bound_alpha: float,
    max_range: float,
    cfg: InitConfig,
    how: InitMethod = InitMethod.INDEX,
) -> Initialization | InitFailure:
    """``method="index"``: the indexed search (`loc2d.estimation._association_index`);
    ``method="bnb"``: the branch-and-bound (`loc2d.estimation.bearing_bnb`)."""
    n_in = al_in.shape[0]
    no_vis = np.zeros((n_in, 0), dtype=bool)
    if n_in < cfg.min_pairings:
        return InitFailure(
            f"need at least {cfg.min_pairings} bearings for a unique posture, got {n_in}", visibility=no_vis
        )
    al_w = wrap_angle(al_in)
    order = np.argsort(al_w, kind="stable")
    al_s = np.ascontiguousarray(al_w[order])
    if how == InitMethod.BNB:
        b = search_bnb(al_s, landmark_map, prior, bound_alpha, max_range, cfg)
        reason, work = b.reason, (b.boxes, b.leaves)
        found = None if b.best is None else (b.best.assoc, b.best.pose)
    else:
        s = search_index(al_s, landmark_map, prior, bound_alpha, max_range, cfg)
        reason, work = s.reason, (s.nodes, s.candidates)
        found = None if s.best is None else (s.best.assoc, s.best.pose)
    if found is None:
        return InitFailure(reason, nodes_visited=work[0], leaves_checked=work[1], visibility=no_vis)
    association = np.full(n_in, -1, dtype=np.intp)
    association[order] = found[0]
    res = _bounded_result(cfg, landmark_map, bound_alpha, work, association, al_w, found[1], False, no_vis)
    if isinstance(res, Initialization):
        res = replace(res, reason=reason, method=how.value)
    return res


def _search(
    grid: VisibilityGrid,
    al_k: FloatArray,
    vk: BoolArray,
    landmark_map: LandmarkMap,
    prior: Ellipsoid,
    bound_alpha: float,
    ranges_k: FloatArray | None = None,
    bound_range: float = 0.0,
) -> Search:
    """Run the tree on the sorted, explainable bearings ``al_k`` with their visibility rows ``vk``
    (and their ranges ``ranges_k``, NaN where none, for the range-consistency pruning).

    The pairwise constraint per bearing pair (i < k in CCW order) is a lookup of the grid's
    subtended-angle table at the measured angle; the search widens the number of "false" pairings
    allowed until an interpretation is found (or the node budget is spent).
    """
    cfg = grid.config
    nk = al_k.shape[0]
    m_lm = len(landmark_map)
    gamma = wrap_angle(al_k[None, :] - al_k[:, None])
    nb = grid.pair_angles.shape[2]
    gbin = np.clip(np.floor((gamma + np.pi) / (TWO_PI / nb)).astype(np.intp), 0, nb - 1)
    pair_ok = np.transpose(grid.pair_angles[:, :, gbin], (2, 3, 0, 1))  # (nk, nk, M, M)
    pair_ok = pair_ok & vk[:, None, :, None] & vk[None, :, None, :]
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
    params = np.zeros(N_PARAMS)
    params[H_BOUND_ALPHA] = bound_alpha
    params[H_EXTRA_POSITION] = cfg.bound_position_extra
    params[H_EXTRA_HEADING] = cfg.bound_heading_extra
    params[H_SLACK] = cfg.residual_slack
    params[H_MAX_RANGE] = grid.max_range
    s = Search(
        n=nk,
        m=m_lm,
        cand=[list(np.flatnonzero(vk[i]).tolist()) for i in range(nk)],
        allow=allow,
        alpha=al_k,
        lm=landmark_map.positions,
        radii=landmark_map.bound_radii,
        bound_alpha=bound_alpha,
        cfg=cfg,
        prior=prior,
        landmark_map=landmark_map,
        max_range=grid.max_range,
        walls=np.ascontiguousarray(landmark_map.walls),
        prior_c=np.ascontiguousarray(prior.center),
        prior_p=np.ascontiguousarray(prior.shape),
        params=params,
        no_gate=np.empty(m_lm),
    )
    if ranges_k is not None:
        s.q = ranges_k[:, None] * np.stack([np.cos(al_k), np.sin(al_k)], axis=-1)
        s.q_tol = bound_range + np.where(np.isfinite(ranges_k), ranges_k, 0.0) * bound_alpha
    for max_nulls in range(nk - cfg.min_pairings + 1):
        dfs(s, 0, 0, [-1] * nk, [False] * s.m, -1, -1, False, None, max_nulls)
        if s.best or s.aborted:
            break
    return s


def _bounded_result(
    cfg: InitConfig,
    landmark_map: LandmarkMap,
    bound_alpha: float,
    work: tuple[int, int],
    association: IntArray,
    al_w: FloatArray,
    pose: FloatArray,
    ambiguous: bool,
    v_in: BoolArray,
) -> Initialization | InitFailure:
    """The refined posture of the association, its bounding set and its first-order covariance."""
    sel = np.flatnonzero(association >= 0)
    js = association[sel]
    lm_sel = landmark_map.positions[js]
    al_sel = al_w[sel]
    e = bearing_bounds(pose, lm_sel, landmark_map.bound_radii[js], bound_alpha, cfg)
    sol = solve_bearings(lm_sel, al_sel, sigma_bearing=e, refine=3, min_conditioning=1e-6)
    if sol:
        pose = sol.pose
    try:
        centre, shape = kernel_pose_set(pose, lm_sel, al_sel, e)
        pose_set = Ellipsoid(centre, shape)
    except (np.linalg.LinAlgError, InputError):
        return InitFailure(
            "degenerate geometry of the associated landmarks: no bounded posture set",
            nodes_visited=work[0],
            leaves_checked=work[1],
            visibility=v_in,
        )
    sig = np.sqrt((bound_alpha + cfg.bound_heading_extra) ** 2 / 3.0)
    cov_lm = landmark_map.shape_bounds[js] / 4.0
    stoch = solve_bearings(lm_sel, al_sel, sigma_bearing=sig, cov_landmarks=cov_lm, refine=3)
    out_assoc = association.copy()
    out_assoc.setflags(write=False)
    return Initialization(
        association=out_assoc,
        pose=centre if sol else pose,
        pose_set=pose_set,
        cov=stoch.cov if stoch else np.zeros((3, 3)),
        nodes_visited=work[0],
        leaves_checked=work[1],
        ambiguous=ambiguous,
        visibility=v_in,
    )
