"""Branch-and-bound initialisation from one bearing scan (``initialize_pose(method="bnb")``).

Maximises the number of measured bearings explained by a landmark over the position (square
boxes, best-first) with the heading handled by a binned count (`._bearing_bnb_kernel`: the bound,
its derivation and the leaf evaluation) and, for large scans, a one-to-one matching of bearings
into the landmarks' direction intervals (`._bearing_bnb_match_kernel`). Memory O(M + N + B + boxes),
no per-map index.

Decision (the "least bad data" rule of the tree): the hypotheses are ranked by pairings, then by
fewer landmarks in sight left unseen. A distinct posture (farther than ``distinct_position`` or
``distinct_heading``) with ≥ best − ``ambiguity_margin`` pairings and at most ``unseen_margin`` more
unseen landmarks makes the scan ambiguous: a failure, never a pose. Two hypotheses within
10 × ``distinct_position`` that share all but one of the required pairings are one place (a false
bearing beside a landmark's true one); the pairings both agree on are kept. A spent box budget is a
failure too. Front end: `loc2d.estimation.association.initialize_pose`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from loc2d._kernels.core import TWO_PI
from loc2d._typing import BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation._association_kernel import (
    H_BOUND_ALPHA,
    H_EXTRA_HEADING,
    H_EXTRA_POSITION,
    H_MAX_RANGE,
    H_SLACK,
)
from loc2d.estimation._association_kernel import N_PARAMS as H_N_PARAMS
from loc2d.estimation._bearing_bnb_kernel import BnbStatus, bnb_search
from loc2d.estimation._bearing_bnb_leaf_kernel import (
    C_BOXES,
    C_HYPS,
    C_LEAVES,
    C_STATUS,
    N_COUNTERS,
    N_PARAMS,
    P_BOUND_ALPHA,
    P_DISTINCT_HEAD,
    P_DISTINCT_POS,
    P_EXTRA_HEADING,
    P_EXTRA_POSITION,
    P_K_REQ,
    P_LEAF,
    P_MARGIN,
    P_MATCH_MIN,
    P_MAX_BOXES,
    P_MAX_RANGE,
    P_MAX_RUNS,
    P_SCORE_SLACK,
    P_SIDE,
    P_SLACK,
    P_X0,
    P_Y0,
)
from loc2d.maps.landmarks import LandmarkMap
from loc2d.sets.ellipsoid import Ellipsoid

if TYPE_CHECKING:
    from loc2d.estimation._association_grid import InitConfig

__all__ = ["BnbConfig", "BnbHypothesis", "BnbSearch", "search_bnb"]


@dataclass(frozen=True)
class BnbConfig:
    """Settings of the branch-and-bound initialisation (`InitConfig.bnb`).

    Attributes
    ----------
    leaf_size : float
        Side of a leaf box, m (evaluated by association + closed form instead of split).
    heading_bins : int
        B, bins of the heading axis of the bound.
    max_boxes : int
        Budget of bounded boxes plus leaf evaluations per scan; spending it is a reported failure.
    max_hypotheses : int
        Distinct postures kept.
    max_runs : int
        Heading runs evaluated per leaf box.
    min_explained : float
        Share of the bearings a posture must explain (besides ``InitConfig.min_pairings``).
    ambiguity_margin : int
        A distinct posture with ≥ best − margin pairings makes the scan ambiguous.
    unseen_margin : int
        ... unless it leaves more than this many more landmarks in sight unseen.
    distinct_position, distinct_heading : float
        Postures farther apart than this (m, rad) are distinct.
    score_slack : float
        A bearing counts as explained within ``score_slack`` × its bound e_j (bound and
        association; the leaf check keeps ``InitConfig.residual_slack``).
    match_bearings : int
        From this many bearings on, boxes are bounded by the one-to-one matching of bearings into
        the landmarks' direction intervals (tighter than the counts; below, its sweeps cost more
        than the boxes they prune).
    """

    leaf_size: float = 0.025
    heading_bins: int = 1024
    max_boxes: int = 50_000
    max_hypotheses: int = 64
    max_runs: int = 16
    min_explained: float = 0.6
    ambiguity_margin: int = 0
    unseen_margin: int = 2
    distinct_position: float = 0.05
    distinct_heading: float = math.radians(1.0)
    score_slack: float = 1.0
    match_bearings: int = 32

    def __post_init__(self) -> None:
        if not (self.leaf_size > 0 and math.isfinite(self.leaf_size)):
            raise InputError("init bnb.leaf_size must be positive")
        if not 16 <= self.heading_bins <= 1 << 20:
            raise InputError("init bnb.heading_bins must lie in [16, 2^20]")
        if self.max_boxes < 1 or self.max_hypotheses < 1 or self.max_runs < 1:
            raise InputError("init bnb.max_boxes, max_hypotheses and max_runs must be ≥ 1")
        if not 0.0 <= self.min_explained <= 1.0:
            raise InputError("init bnb.min_explained must lie in [0, 1]")
        if self.ambiguity_margin < 0 or self.unseen_margin < 0:
            raise InputError("init bnb.ambiguity_margin and unseen_margin must be ≥ 0")
        if not (self.distinct_position > 0 and self.distinct_heading > 0):
            raise InputError("init bnb.distinct_position and distinct_heading must be positive")
        if not self.score_slack >= 1.0:
            raise InputError("init bnb.score_slack must be ≥ 1")
        if self.match_bearings < 0:
            raise InputError("init bnb.match_bearings must be ≥ 0")


@dataclass
class BnbHypothesis:
    """One checked posture: pairings (landmark per sorted bearing, −1 none), pairings count, unseen."""

    pose: FloatArray
    assoc: IntArray
    k: int
    unseen: int


@dataclass
class BnbSearch:
    """Outcome of the branch-and-bound search of one scan."""

    hypotheses: list[BnbHypothesis]
    boxes: int
    leaves: int
    budget_spent: bool
    k_req: int
    best: BnbHypothesis | None = None
    rival: BnbHypothesis | None = None
    reason: str = ""


def heading_bins_allowed(prior: Ellipsoid, n_bins: int) -> BoolArray:
    """Bins of [0, 2π) meeting the prior's heading projection [ψ_c − √P₃₃, ψ_c + √P₃₃]."""
    half = math.sqrt(float(prior.shape[2, 2]))
    if half >= math.pi:
        return np.ones(n_bins, dtype=bool)
    b = TWO_PI / n_bins
    mid = (np.arange(n_bins) + 0.5) * b
    off = np.abs(np.angle(np.exp(1j * (mid - float(prior.center[2])))))
    return np.asarray(off <= half + 0.5 * b, dtype=bool)


def search_bnb(
    al: FloatArray,
    landmark_map: LandmarkMap,
    prior: Ellipsoid,
    bound_alpha: float,
    max_range: float,
    cfg: InitConfig,
) -> BnbSearch:
    """Search the scan's bearings ``al`` (n,) (any order) over the prior's position box and decide
    (module docstring). ``s.best`` is the posture, or None with ``s.reason``."""
    bcfg = cfg.bnb
    n = al.shape[0]
    k_req = max(cfg.min_pairings, math.ceil(bcfg.min_explained * n))
    half = np.sqrt(np.diag(prior.shape)[:2])
    side = float(2.0 * max(half[0], half[1]))
    p = np.zeros(N_PARAMS)
    p[P_BOUND_ALPHA] = bound_alpha
    p[P_EXTRA_POSITION] = cfg.bound_position_extra
    p[P_EXTRA_HEADING] = cfg.bound_heading_extra
    p[P_SLACK] = cfg.residual_slack
    p[P_MAX_RANGE] = max_range
    p[P_LEAF] = bcfg.leaf_size
    p[P_MAX_BOXES] = bcfg.max_boxes
    p[P_K_REQ] = k_req
    p[P_MARGIN] = bcfg.ambiguity_margin
    p[P_DISTINCT_POS] = bcfg.distinct_position
    p[P_DISTINCT_HEAD] = bcfg.distinct_heading
    p[P_X0] = float(prior.center[0]) - 0.5 * side
    p[P_Y0] = float(prior.center[1]) - 0.5 * side
    p[P_SIDE] = side
    p[P_MAX_RUNS] = bcfg.max_runs
    p[P_SCORE_SLACK] = bcfg.score_slack
    p[P_MATCH_MIN] = bcfg.match_bearings
    hp = np.zeros(H_N_PARAMS)
    hp[H_BOUND_ALPHA] = bound_alpha
    hp[H_EXTRA_POSITION] = cfg.bound_position_extra
    hp[H_EXTRA_HEADING] = cfg.bound_heading_extra
    hp[H_SLACK] = cfg.residual_slack
    hp[H_MAX_RANGE] = max_range
    h = bcfg.max_hypotheses
    out_pose = np.zeros((h, 3))
    out_k = np.zeros(h, dtype=np.int64)
    out_unseen = np.zeros(h, dtype=np.int64)
    out_assoc = np.full((h, n), -1, dtype=np.int64)
    counters = np.zeros(N_COUNTERS, dtype=np.int64)
    al_w = np.angle(np.exp(1j * np.asarray(al, dtype=np.float64)))
    order = np.argsort(al_w, kind="stable")
    bnb_search(
        landmark_map.positions, landmark_map.bound_radii, np.ascontiguousarray(landmark_map.walls),
        np.ascontiguousarray(al_w[order]), heading_bins_allowed(prior, bcfg.heading_bins),
        np.ascontiguousarray(prior.center), np.ascontiguousarray(prior.shape), p, hp, bcfg.heading_bins,
        out_pose, out_k, out_unseen, out_assoc, counters,
    )  # fmt: skip
    back = np.empty_like(out_assoc)
    back[:, order] = out_assoc  # to the input order of the bearings
    hyps = [
        BnbHypothesis(out_pose[q].copy(), back[q].copy(), int(out_k[q]), int(out_unseen[q]))
        for q in range(int(counters[C_HYPS]))
    ]
    s = BnbSearch(
        hyps, int(counters[C_BOXES]), int(counters[C_LEAVES]),
        int(counters[C_STATUS]) == BnbStatus.BUDGET, k_req,
    )  # fmt: skip
    _decide(s, bcfg)
    return s


def _decide(s: BnbSearch, bcfg: BnbConfig) -> None:
    """Best by (pairings, −unseen); a distinct rival within the margins → ambiguous."""
    if s.budget_spent:
        s.reason = f"search budget spent ({s.boxes} boxes) before the best posture was established"
        return
    hyps = sorted((o for o in s.hypotheses if o.k >= s.k_req), key=lambda o: (-o.k, o.unseen))
    if not hyps:
        s.reason = f"no posture explains enough bearings (need {s.k_req} pairings)"
        return
    best = hyps[0]
    for o in hyps[1:]:
        if o.k < best.k - bcfg.ambiguity_margin:
            break
        if o.unseen > best.unseen + bcfg.unseen_margin:
            continue  # explains as many bearings but leaves more landmarks unseen: dominated
        dp = float(np.linalg.norm(o.pose[:2] - best.pose[:2]))
        dh = abs(float(np.angle(np.exp(1j * (o.pose[2] - best.pose[2])))))
        common = (best.assoc == o.assoc) & (best.assoc >= 0)
        if int(np.count_nonzero(common)) >= s.k_req - 1 and dp < 10 * bcfg.distinct_position:
            best = BnbHypothesis(best.pose, np.where(common, best.assoc, -1), best.k, best.unseen)
            continue
        s.rival = o
        s.reason = (
            f"ambiguous: distinct postures explain {best.k} and {o.k} bearings "
            f"({dp:.2f} m, {math.degrees(dh):.1f}° apart)"
        )
        return
    s.best = best
    s.reason = "ok"
