"""Posture initialisation while moving: each bearing from its own dead-reckoning offset.

A goniometer sweep takes its bearings one after the other; at 2 m/s the robot moves 10 cm during
one 50 ms sweep. `loc2d.estimation.association.initialize_pose` assumes one viewpoint, so its gates
must cover that motion, and among hundreds of identical reflectors on a regular grid the widened
gates admit real rival postures. Here each bearing i comes with the sensor's pose at its instant
relative to the reference instant (``offsets[i] = (d_x, d_y, Δψ)``, reference robot frame, from
dead reckoning: `offsets_from_increments`) and that offset's error bound; for a given heading the
bearing constraint stays linear in the position (the landmark lies on the ray from the offset pose),
and the three-bearing closed form becomes an exact solve with offsets
(`loc2d.estimation._moving_init_kernel`). The gates then hold δα, the landmark bound and the
odometry's error over the sweep only.

Search and decision: the indexed search's anchor sets (two anchor bearings a, b and h voters) over
the map's neighbour lists (`loc2d.estimation._landmark_index`); every posture that explains a, b and
≥ v voters is found, fitted and associated. Anchor sets are added until every posture explaining
≥ k* − margin bearings (k*: the best found) is covered — every set F of t = n − k* + margin
unexplained bearings misses the anchors and at most h − v voters of some set — else the scan is
refused ("uniqueness not established"). A distinct posture within the margin, a best posture that
explains too few bearings or leaves too many visible landmarks unseen: refused. A pose is returned
only when it is the unique one; its bounding set comes from the linearised offset rays
(`loc2d.estimation._interpretation_tree.pose_set` on the offset-shifted landmarks).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation._interpretation_tree import pose_set
from loc2d.estimation._landmark_index import LandmarkIndex, landmark_index
from loc2d.estimation._moving_fit_kernel import (
    K_ABORTED,
    K_HYPOTHESES,
    K_NODES,
    N_KCOUNTERS,
    N_QPARAMS,
    Q_BOUND_ALPHA,
    Q_MARGIN,
    Q_MAX_NODES,
    Q_MIN_PAIRINGS,
    Q_MIN_VOTES,
    Q_PRIOR_R,
    Q_PRIOR_X,
    Q_PRIOR_Y,
    Q_RANGE,
    Q_SAME_HEADING,
    Q_SAME_POSITION,
    Q_SLACK,
    Q_TOL,
    fit,
)
from loc2d.estimation._moving_init_kernel import search_anchor
from loc2d.estimation.association import InitFailure, Initialization
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import compose_poses, relative_pose, rotation_matrix
from loc2d.maps.landmarks import LandmarkMap, line_of_sight
from loc2d.sets.ellipsoid import Ellipsoid

__all__ = ["MovingInitConfig", "initialize_moving", "offsets_from_increments"]

#: Anchor and voter bearings subtend at least this angle with the anchor bearing a, rad.
MIN_SUBTENDED = math.radians(4.0)
#: Heading uncertainty of a found posture assumed when shifting landmarks by the offsets, rad.
HEADING_LEVER = 0.02


@dataclass(frozen=True)
class MovingInitConfig:
    """Settings of `initialize_moving` (JSON keys of the same names).

    Attributes
    ----------
    voters, min_votes : int
        Voter bearings per anchor set (h) and how many must agree on a heading (v).
    heading_tol : float
        Bin width of the heading vote, rad (the offset-aware triples agree to the bounds).
    min_pairings : int
        Pairings a posture needs.
    min_explained : float
        Share of the bearings the best posture must explain.
    ambiguity_margin : int
        A distinct posture with ≥ best − margin pairings makes the scan ambiguous.
    distinct_position, distinct_heading : float
        Postures farther apart than this (m, rad) are distinct.
    residual_slack : float
        A pairing fits when its residual is within slack × its bound.
    max_unseen_share : float
        The best posture may leave at most 2 + share × visible landmarks in view unexplained.
    max_nodes, max_anchor_sets, max_hypotheses : int
        Budgets: triples solved, anchor sets tried, hypotheses kept per set.
    max_subsets : int
        Largest number of unexplained-bearing sets the coverage test enumerates.
    """

    voters: int = 4
    min_votes: int = 3
    heading_tol: float = 0.01
    min_pairings: int = 5
    min_explained: float = 0.6
    ambiguity_margin: int = 1
    distinct_position: float = 0.05
    distinct_heading: float = math.radians(1.0)
    residual_slack: float = 1.2
    max_unseen_share: float = 0.3
    max_nodes: int = 50_000_000
    max_anchor_sets: int = 8
    max_hypotheses: int = 64
    max_subsets: int = 20_000

    def __post_init__(self) -> None:
        if not 1 <= self.min_votes <= self.voters <= 30:
            raise InputError("moving init: need 1 ≤ min_votes ≤ voters ≤ 30")
        if self.min_pairings < 4:
            raise InputError("moving init min_pairings must be ≥ 4")
        if not (0 < self.heading_tol < 0.5 and self.residual_slack >= 1.0):
            raise InputError("moving init: heading_tol in (0, 0.5) rad and residual_slack ≥ 1")
        if not (0 <= self.min_explained <= 1 and 0 <= self.max_unseen_share <= 1):
            raise InputError("moving init min_explained and max_unseen_share must lie in [0, 1]")
        if min(self.max_nodes, self.max_anchor_sets, self.max_hypotheses, self.max_subsets) < 1:
            raise InputError("moving init budgets must be ≥ 1")
        if self.ambiguity_margin < 0 or not (self.distinct_position > 0 and self.distinct_heading > 0):
            raise InputError("moving init: ambiguity_margin ≥ 0, distinct_position/heading > 0")


def offsets_from_increments(
    increments: ArrayLike, shape_bounds: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Offsets of events 0…K−1 relative to the last one, from the dead-reckoning increments.

    Parameters
    ----------
    increments : array_like, shape (K, 3)
        ``increments[k]``: relative posture from event k − 1 to event k (robot frame at k − 1);
        ``increments[0]`` is not used.
    shape_bounds : array_like, shape (K, 3, 3)
        Their bounding ellipsoids' shape matrices.

    Returns
    -------
    offsets : ndarray, shape (K, 3)
        Pose at event i in the robot frame of the last event.
    bounds : ndarray, shape (K, 2)
        Error bound of each offset: position [m] (the increments' position half-axes plus their
        heading half-widths times the distance driven) and heading [rad].
    """
    inc = np.asarray(increments, dtype=np.float64).reshape(-1, 3)
    cd = np.asarray(shape_bounds, dtype=np.float64).reshape(-1, 3, 3)
    k = inc.shape[0]
    if cd.shape[0] != k or k == 0:
        raise InputError("offsets_from_increments: need K ≥ 1 increments and K shape matrices")
    pose = np.zeros((k, 3))
    for q in range(1, k):
        pose[q] = compose_poses(pose[q - 1], inc[q])
    offsets = relative_pose(pose[-1], pose)
    pos_half = np.sqrt(np.maximum(np.linalg.eigvalsh(cd[:, :2, :2])[:, -1], 0.0))
    head_half = np.sqrt(np.maximum(cd[:, 2, 2], 0.0))
    step = np.hypot(inc[:, 0], inc[:, 1])
    head = _tail_sums(head_half)
    pos = _tail_sums(pos_half) + head * _tail_sums(step)
    return offsets, np.stack([pos, head], axis=1)


def _tail_sums(x: FloatArray) -> FloatArray:
    """Σ_{q > i} x_q for every i (K,)."""
    return np.concatenate([np.cumsum(x[1:][::-1])[::-1], [0.0]])


@dataclass(eq=False)
class _Hyp:
    pose: FloatArray
    assoc: IntArray
    k: int


@dataclass
class _Problem:
    """One scan's arrays as the kernels take them."""

    al: FloatArray  # β_i = α_i + Δψ_i, (n,)
    off: FloatArray  # (n, 2)
    off_err: FloatArray  # (n,)
    head_err: FloatArray  # (n,)
    sweep: IntArray  # (n,)
    hyps: list[_Hyp] = field(default_factory=list)


def initialize_moving(
    bearings: ArrayLike,
    offsets: ArrayLike,
    landmark_map: LandmarkMap,
    prior: Ellipsoid,
    bound_alpha: float,
    *,
    max_range: float,
    offset_bounds: ArrayLike | None = None,
    sweeps: ArrayLike | None = None,
    config: MovingInitConfig | None = None,
) -> Initialization | InitFailure:
    """Initialise the posture at the reference instant from bearings taken at offset poses.

    Parameters
    ----------
    bearings : array_like, shape (n,)
        α_i, rad, each in the robot frame at its own instant.
    offsets : array_like, shape (n, 3)
        Sensor pose at each bearing's instant in the reference robot frame (`offsets_from_increments`).
    landmark_map : LandmarkMap
    prior : Ellipsoid
        3-D prior over the reference posture (its position disc bounds the search).
    bound_alpha : float
        δα, rad.
    max_range : float
        Detection range, m (finite).
    offset_bounds : array_like, shape (n, 2), optional
        Error bound of each offset: position [m], heading [rad] (default: exact offsets).
    sweeps : array_like of int, shape (n,), optional
        Sweep of each bearing (a landmark is seen at most once per sweep; default: one sweep).

    Returns
    -------
    Initialization or InitFailure
        ``method="moving"``; the posture, its bounding set and the association at the reference
        instant, or a falsy failure saying why (never a pose that is not the unique one found).
    """
    cfg = config or MovingInitConfig()
    pb = _problem(bearings, offsets, offset_bounds, sweeps)
    n = pb.al.shape[0]
    if not isinstance(landmark_map, LandmarkMap) or len(landmark_map) == 0:
        raise InputError("initialize_moving needs a non-empty LandmarkMap")
    if not (math.isfinite(max_range) and max_range > 0 and math.isfinite(bound_alpha) and bound_alpha >= 0):
        raise InputError("initialize_moving: max_range must be finite > 0 and bound_alpha ≥ 0")
    k_req = max(cfg.min_pairings, math.ceil(cfg.min_explained * n))
    if n < k_req:
        return InitFailure(f"need at least {k_req} bearings, got {n}")
    index = landmark_index(landmark_map, max_range)
    params = _params(index.margin, pb, prior, bound_alpha, max_range, cfg, k_req)
    counters = np.zeros(N_KCOUNTERS, dtype=np.int64)
    sets: list[tuple[int, int, tuple[int, ...], int]] = []
    avoid: tuple[int, ...] = ()
    uses = np.zeros(n, dtype=np.int64)
    certified = False
    while len(sets) < cfg.max_anchor_sets:
        chosen = _anchor_set(pb.al, uses, avoid, cfg.voters, max(cfg.min_pairings - 2, 1))
        if chosen is None:
            break
        a, b, voters = chosen
        v_min = min(max(cfg.min_votes, cfg.min_pairings - 2), len(voters))
        sets.append((a, b, voters, v_min))
        uses[[a, b, *voters]] += 1
        params[Q_MIN_VOTES] = v_min
        _run_set(pb, landmark_map, index, a, b, voters, params, counters, cfg.max_hypotheses)
        if counters[K_ABORTED]:
            break
        k_best = max((h.k for h in pb.hyps), default=0)
        t = n - (k_best - cfg.ambiguity_margin if k_best >= k_req else k_req)
        covered, avoid_next = _coverage(sets, n, max(t, 0), cfg.max_subsets)
        if covered:
            certified = True
            break
        if avoid_next is None:
            break
        avoid = avoid_next
    n_sets = len(sets)
    return _decide(pb, landmark_map, prior, bound_alpha, max_range, cfg, k_req, certified, counters, n_sets)


def _problem(
    bearings: ArrayLike, offsets: ArrayLike, offset_bounds: ArrayLike | None, sweeps: ArrayLike | None
) -> _Problem:
    al = np.asarray(bearings, dtype=np.float64).reshape(-1)
    n = al.shape[0]
    off = np.asarray(offsets, dtype=np.float64)
    if off.shape != (n, 3) or not (np.all(np.isfinite(al)) and np.all(np.isfinite(off))):
        raise InputError(f"initialize_moving: bearings (n,) and offsets (n, 3) must be finite, got "
                         f"{al.shape} and {off.shape}")  # fmt: skip
    ob = np.zeros((n, 2)) if offset_bounds is None else np.asarray(offset_bounds, dtype=np.float64)
    if ob.shape != (n, 2) or not np.all(np.isfinite(ob)) or np.any(ob < 0):
        raise InputError(f"initialize_moving: offset_bounds must be ({n}, 2) values ≥ 0")
    sw = np.zeros(n, dtype=np.int64) if sweeps is None else np.asarray(sweeps).astype(np.int64).reshape(-1)
    if sw.shape != (n,):
        raise InputError(f"initialize_moving: sweeps must have shape ({n},)")
    beta = np.ascontiguousarray(wrap_angle(al + off[:, 2]))
    return _Problem(beta, np.ascontiguousarray(off[:, :2]), np.ascontiguousarray(ob[:, 0]),
                    np.ascontiguousarray(ob[:, 1]), np.ascontiguousarray(sw))  # fmt: skip


def _params(
    margin: float, pb: _Problem, prior: Ellipsoid, bound_alpha: float, max_range: float,
    cfg: MovingInitConfig, k_req: int,
) -> FloatArray:
    p = np.zeros(N_QPARAMS)
    p[Q_BOUND_ALPHA] = bound_alpha
    p[Q_SLACK] = cfg.residual_slack
    p[Q_RANGE] = max_range
    reach_off = float(np.max(np.hypot(pb.off[:, 0], pb.off[:, 1])))
    p[Q_MARGIN] = margin + float(np.max(pb.off_err)) + 2.0 * reach_off
    p[Q_TOL] = cfg.heading_tol
    p[Q_MIN_PAIRINGS] = max(k_req - cfg.ambiguity_margin, cfg.min_pairings)
    p[Q_PRIOR_X], p[Q_PRIOR_Y] = prior.center[:2]
    p[Q_PRIOR_R] = math.sqrt(float(np.max(np.linalg.eigvalsh(prior.shape[:2, :2]))))
    p[Q_MAX_NODES] = cfg.max_nodes
    p[Q_SAME_POSITION] = 0.2 * cfg.distinct_position
    p[Q_SAME_HEADING] = 0.2 * cfg.distinct_heading
    return p


def _run_set(
    pb: _Problem, landmark_map: LandmarkMap, index: LandmarkIndex, a: int, b: int, voters: tuple[int, ...],
    params: FloatArray, counters: IntArray, cap: int,
) -> None:
    """One anchor set through the kernel; its hypotheses merged into ``pb.hyps``."""
    n = pb.al.shape[0]
    out_pose = np.empty((cap, 3))
    out_k = np.zeros(cap, dtype=np.int64)
    out_assoc = np.empty((cap, n), dtype=np.int64)
    counters[K_HYPOTHESES] = 0
    ix = index
    search_anchor(
        landmark_map.positions, landmark_map.bound_radii, ix.nb_ptr, ix.nb_idx, ix.nb_dist, ix.cell_ptr,
        ix.cell_idx, ix.grid, pb.al, pb.off, pb.off_err, pb.head_err, pb.sweep,
        a, b, np.array(voters, dtype=np.int64), params, out_pose, out_k, out_assoc, counters,
    )  # fmt: skip
    for q in range(int(counters[K_HYPOTHESES])):
        h = _Hyp(out_pose[q].copy(), out_assoc[q].copy(), int(out_k[q]))
        dp, dh = params[Q_SAME_POSITION], params[Q_SAME_HEADING]
        same = [o for o in pb.hyps if _close(o.pose, h.pose, dp, dh)]
        if not same:
            pb.hyps.append(h)
        elif h.k > same[0].k:
            pb.hyps = [h if o is same[0] else o for o in pb.hyps]


def _close(p: FloatArray, q: FloatArray, dp: float, dh: float) -> bool:
    return bool(np.hypot(*(p[:2] - q[:2])) < dp and abs(float(wrap_angle(p[2] - q[2]))) < dh)


def _anchor_set(
    al: FloatArray, uses: IntArray, avoid: tuple[int, ...], h_max: int, h_min: int
) -> tuple[int, int, tuple[int, ...]] | None:
    """Anchors (a, b) and up to ``h_max`` (≥ ``h_min``) voters outside ``avoid``, least used first:
    b nearest 30° from a, voters spread in angle, each subtending ≥ `MIN_SUBTENDED` with a."""
    free = sorted((i for i in range(al.shape[0]) if i not in avoid), key=lambda i: (int(uses[i]), i))
    for a in free:
        ok = [i for i in free if i != a and abs(math.sin(al[i] - al[a])) >= math.sin(MIN_SUBTENDED)]
        h = min(h_max, len(ok) - 1)
        if h < h_min:
            continue
        sep = np.abs(wrap_angle(al[ok] - al[a]))
        b = ok[int(np.argmin(np.abs(sep - math.radians(30.0)) + 10.0 * uses[ok]))]
        rest = sorted((i for i in ok if i != b), key=lambda i: (int(uses[i]), i))[: max(h, 0) + 2]
        rest.sort(key=lambda i: float(np.mod(al[i] - al[a], 2 * np.pi)))
        pick = [rest[int(q)] for q in np.linspace(0, len(rest) - 1, h).round().astype(int)]
        if len(set(pick)) == h:
            return a, b, tuple(pick)
    return None


def _coverage(
    sets: list[tuple[int, int, tuple[int, ...], int]], n: int, t: int, max_subsets: int
) -> tuple[bool, tuple[int, ...] | None]:
    """Whether every set F of ``t`` unexplained bearings leaves some anchor set able to find the
    posture (a, b ∉ F and |F ∩ voters| ≤ h − v); else an uncovered F to avoid next (None: the
    enumeration is too large or t ≥ n)."""
    if t >= n - 2:
        return False, None
    if math.comb(n, t) > max_subsets:
        return False, None
    for f in itertools.combinations(range(n), t):
        fs = set(f)
        if not any(a not in fs and b not in fs and len(fs.intersection(v)) <= len(v) - vm
                   for a, b, v, vm in sets):  # fmt: skip
            return False, tuple(f)
    return True, None


def _decide(
    pb: _Problem, landmark_map: LandmarkMap, prior: Ellipsoid, bound_alpha: float, max_range: float,
    cfg: MovingInitConfig, k_req: int, certified: bool, counters: IntArray, n_sets: int,
) -> Initialization | InitFailure:
    """The unique best posture, or a failure saying why (see the module docstring)."""
    nodes = int(counters[K_NODES])
    hyps = sorted((h for h in pb.hyps if h.k >= k_req - cfg.ambiguity_margin), key=lambda h: -h.k)
    if not hyps or hyps[0].k < k_req:
        why = "search budget spent" if counters[K_ABORTED] else "no posture explains enough bearings"
        return InitFailure(f"{why} (need {k_req} of {pb.al.shape[0]})", nodes_visited=nodes)
    best = hyps[0]
    assoc = best.assoc.copy()
    for o in hyps[1:]:
        if o.k < best.k - cfg.ambiguity_margin:
            break
        dp = float(np.hypot(*(o.pose[:2] - best.pose[:2])))
        dh = abs(float(wrap_angle(o.pose[2] - best.pose[2])))
        if dp > cfg.distinct_position or dh > cfg.distinct_heading:
            return InitFailure(
                f"ambiguous: distinct postures explain {best.k} and {o.k} bearings "
                f"({dp:.2f} m, {math.degrees(dh):.1f}° apart)", nodes_visited=nodes,
            )  # fmt: skip
        assoc = np.where(assoc == o.assoc, assoc, -1)  # the same place: keep the pairings both agree on
    if counters[K_ABORTED]:
        return InitFailure("search budget spent before uniqueness was established", nodes_visited=nodes)
    if not certified:
        return InitFailure(
            f"uniqueness not established: {n_sets} anchor sets cannot rule out a posture explaining "
            f"{best.k - cfg.ambiguity_margin} bearings", nodes_visited=nodes,
        )  # fmt: skip
    pose = best.pose.copy()
    return _result(pb, landmark_map, prior, bound_alpha, max_range, cfg, pose, assoc, k_req, nodes)


def _result(
    pb: _Problem, landmark_map: LandmarkMap, prior: Ellipsoid, bound_alpha: float, max_range: float,
    cfg: MovingInitConfig, pose: FloatArray, assoc: IntArray, k_req: int, nodes: int,
) -> Initialization | InitFailure:
    """Refit the pairings, check the unseen landmarks and the prior, bound the posture."""
    lm = landmark_map.positions
    n = pb.al.shape[0]
    cov = np.zeros((3, 3))
    e = np.zeros(n)
    radii = landmark_map.bound_radii
    if np.count_nonzero(assoc >= 0) < k_req or not fit(
        lm, radii, pb.al, pb.off, pb.off_err, pb.head_err, assoc, bound_alpha, pose, cov, e, 4
    ):
        return InitFailure("the agreed pairings are too few or degenerate", nodes_visited=nodes)
    sel = np.flatnonzero(assoc >= 0)
    js = assoc[sel]
    # landmarks in view from the reference pose (range shortened by the sweep's motion) left unexplained
    reach = max_range - float(np.max(np.hypot(pb.off[:, 0], pb.off[:, 1]))) - 0.05
    d = np.hypot(*(lm - pose[:2]).T)
    near = np.flatnonzero(d <= reach)
    seen = near[line_of_sight(pose[:2], lm[near], landmark_map.walls)] if near.size else near
    unseen = int(np.setdiff1d(seen, js).size)
    if unseen > 2 + cfg.max_unseen_share * seen.size:
        return InitFailure(f"the best posture leaves {unseen} of {seen.size} landmarks in view unseen",
                           nodes_visited=nodes)  # fmt: skip
    shift = np.einsum("ij,nj->ni", rotation_matrix(pose[2]), pb.off[sel])
    virtual = lm[js] - shift  # landmark seen from the reference position along β_i
    rho = np.maximum(np.hypot(*(virtual - pose[:2]).T), 1e-9)
    lever = np.hypot(pb.off[sel, 0], pb.off[sel, 1]) * HEADING_LEVER / rho
    try:
        centre, shape = pose_set(pose, virtual, pb.al[sel], e[sel] + lever)
        bound = Ellipsoid(centre, shape)
    except (np.linalg.LinAlgError, InputError):
        return InitFailure("degenerate geometry of the associated landmarks: no bounded posture set",
                           nodes_visited=nodes)  # fmt: skip
    if not prior.contains(centre):
        return InitFailure("the unique posture lies outside the prior", nodes_visited=nodes)
    out = assoc.copy()
    out.setflags(write=False)
    return Initialization(
        association=out, pose=centre, pose_set=bound, cov=cov / 3.0, nodes_visited=nodes,
        leaves_checked=int(sel.size), ambiguous=False, visibility=np.zeros((n, 0), dtype=bool),
        reason="ok", method="moving",
    )  # fmt: skip
