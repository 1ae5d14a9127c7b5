"""The indexed initialisation: anchor sets of bearings, the compiled arc search, checks and uniqueness.

For one scan (bearings sorted counter-clockwise) the search (`._landmark_index_kernel.search_anchor`)
is run for a few *anchor sets* — two anchor bearings (a, b) and h voter bearings — each returning
every posture in which a and b and at least v voters are explained by landmarks, with all bearings
then associated. Every returned hypothesis is checked like a leaf of the interpretation tree
(`._association_kernel.hypothesis`: bearing bounds, the prior, joint visibility through the walls)
and scored by the "least bad data" rule (most pairings; then fewest visible-but-unseen landmarks).

Uniqueness. A posture that explains all but a set F of the bearings is found by an anchor set
(a, b, V) when a, b ∉ F and |F ∩ V| ≤ h − v (up to the vote tolerance). With k* pairings in the
best hypothesis, any rival with ≥ k* − margin pairings leaves |F| ≤ t = n − k* + margin bearings
unexplained, so anchor sets are added until every such F is covered (checked exhaustively when
C(n, t) is small, else by t + 1 disjoint anchor sets). A second distinct posture with ≥ k* − margin
pairings makes the scan ambiguous: a reported failure, never a pose. A distinct posture explaining
fewer bearings is weighed instead by its likelihood ratio under the sensor model (misses, false
bearings: `posterior_risk`). An undecided scan has its hypotheses extended by the bearings the
compiled association left unpaired (`loc2d.estimation._association_extend`), then is searched once
more with a wider vote (and more anchor sets, or the next level of rivals enumerated). In maps with
congruent neighbourhoods (`LandmarkIndex.twin_share`) uniqueness comes from coverage alone. Front
end: `loc2d.estimation.association.initialize_pose` (``method="index"``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation._association_evidence import anchor_set, coverage, global_chance, posterior_risk
from loc2d.estimation._association_extend import extend, swaps
from loc2d.estimation._association_kernel import (
    H_BOUND_ALPHA,
    H_EXTRA_HEADING,
    H_EXTRA_POSITION,
    H_MAX_RANGE,
    H_SLACK,
    HYP_OK,
    hypothesis,
)
from loc2d.estimation._association_kernel import N_PARAMS as H_N_PARAMS
from loc2d.estimation._landmark_index import LandmarkIndex, landmark_index
from loc2d.estimation._landmark_index_checks import (
    C_ABORTED,
    C_ANCHORS_DONE,
    C_CANDIDATES,
    C_HYPOTHESES,
    C_ITEMS,
    C_NODES,
    C_OVERFLOW,
    C_STOPPED,
    N_COUNTERS,
    N_PARAMS,
    P_BOUND_ALPHA,
    P_EXTRA_HEADING,
    P_EXTRA_POSITION,
    P_LOOSE,
    P_MARGIN,
    P_MAX_NODES,
    P_MIN_PAIRINGS,
    P_MIN_VOTES,
    P_PRIOR_R,
    P_PRIOR_X,
    P_PRIOR_Y,
    P_RANGE,
    P_SLACK,
    P_STOP_K,
    P_STOP_UNSEEN,
    P_TOL,
)
from loc2d.estimation._landmark_index_kernel import search_anchor
from loc2d.maps.landmarks import LandmarkMap, line_of_sight
from loc2d.sets.ellipsoid import Ellipsoid

if TYPE_CHECKING:
    from loc2d.estimation._association_grid import InitConfig

class InitMethod(StrEnum):
    """Search of `initialize_pose` (`InitConfig.method`)."""

    TREE = "tree"  # visibility matrix + interpretation tree (Hanebeck & Schmidt §3), small maps
    INDEX = "index"  # per-map pair index + compiled arc search (any size)
    BNB = "bnb"  # branch-and-bound over the position (`loc2d.estimation.bearing_bnb`)
    AUTO = "auto"  # "tree" up to `IndexConfig.auto_max_landmarks` landmarks, else "index"


@dataclass(frozen=True)
class IndexConfig:
    """Settings of the indexed search (`InitConfig.index`).

    Attributes
    ----------
    voters : int
        Voter bearings per anchor set (h; fewer when the scan has fewer bearings).
    min_votes : int
        Voters that must agree on a heading for a candidate (v ≤ h).
    heading_tol : float
        Bin width of the heading vote, rad (covers the three-bearing solutions' scatter).
    max_nodes : int
        Budget of arc intersections per scan; the search reports a failure when it is spent.
    max_anchor_sets : int
        Anchor sets tried per scan at most.
    max_hypotheses : int
        Hypotheses kept per anchor set (the best by pairings when more are found).
    min_explained : float
        Share of the bearings a hypothesis must explain (besides ``min_pairings``).
    ambiguity_margin : int
        A distinct posture with ≥ best − margin pairings makes the scan ambiguous.
    distinct_position, distinct_heading : float
        Two postures farther apart than this (m, rad) are distinct.
    auto_max_landmarks : int
        ``method="auto"`` uses the tree up to this many landmarks.
    max_twin_share : float
        The evidence test and the early stop are used only in maps with at most this share of
        landmarks with a congruent twin (`LandmarkIndex.twin_share`; periodic maps fail it).
    evidence : float
        Largest accepted expected number of chance postures explaining as many bearings as the
        best (`expected_coincidences`); above it the scan is reported ambiguous unless the
        posterior test below accepts it.
    miss_rate, false_rate : float
        The sensor model: probability that a visible landmark gives no bearing, and expected
        false bearings per true one (`loc2d.sensors.goniometer.Goniometer.p_miss`, ``false_rate``).
    risk : float
        Largest accepted posterior probability that a distinct posture caused the scan
        (`posterior_risk`, after an exhaustive search of the rivals within the margin).
    widen : int
        Times a scan that only chance postures explaining fewer bearings leave undecided is
        searched again with the margin one larger (those rivals then enumerated, keeping
        4 × ``max_hypotheses`` per anchor set), or with 3 × ``max_anchor_sets`` when the anchor
        sets did not cover the rivals within the margin; both with 3 × ``heading_tol``.
    """

    voters: int = 4
    min_votes: int = 3
    heading_tol: float = 0.02
    max_nodes: int = 50_000_000
    max_anchor_sets: int = 8
    max_hypotheses: int = 64
    min_explained: float = 0.6
    ambiguity_margin: int = 0
    distinct_position: float = 0.05
    distinct_heading: float = math.radians(1.0)
    auto_max_landmarks: int = 30
    evidence: float = 1e-2
    prefilter_gate: float = 2.0
    unseen_margin: int = 2
    stop_unexplained: float = 0.1
    stop_unseen: int = 1
    evidence_min_landmarks: int = 50
    small_map_margin: int = 1
    stop_min_bearings: int = 8
    miss_rate: float = 0.1
    false_rate: float = 0.05
    risk: float = 1e-3
    widen: int = 1
    max_twin_share: float = 0.02

    def __post_init__(self) -> None:
        if not 1 <= self.voters <= 30:
            raise InputError("init index.voters must lie in [1, 30]")
        if not 1 <= self.min_votes <= self.voters:
            raise InputError("init index.min_votes must lie in [1, index.voters]")
        if not (0 < self.heading_tol < 0.5):
            raise InputError("init index.heading_tol must lie in (0, 0.5) rad")
        if self.max_nodes < 1 or self.max_anchor_sets < 1 or self.max_hypotheses < 1:
            raise InputError("init index.max_nodes, max_anchor_sets and max_hypotheses must be ≥ 1")
        if not 0.0 <= self.min_explained <= 1.0:
            raise InputError("init index.min_explained must lie in [0, 1]")
        if self.ambiguity_margin < 0 or self.auto_max_landmarks < 0 or self.widen < 0:
            raise InputError("init index.ambiguity_margin, auto_max_landmarks and widen must be ≥ 0")
        if not 0 < self.evidence <= 1:
            raise InputError("init index.evidence must lie in (0, 1]")
        rates_ok = 0 <= self.miss_rate < 1 and self.false_rate > 0 and 0 < self.risk < 1
        if not (rates_ok and self.max_twin_share >= 0):
            raise InputError(
                "init index.miss_rate must lie in [0, 1), false_rate > 0, risk in (0, 1), max_twin_share ≥ 0"
            )
        if not (self.distinct_position > 0 and self.distinct_heading > 0):
            raise InputError("init index.distinct_position and distinct_heading must be positive")


@dataclass
class Hypothesis:
    """One checked posture: pairings (sorted bearing order), score terms."""

    pose: FloatArray
    assoc: IntArray
    k: int
    unseen: int
    visible: int  # landmarks visible from the posture
    mean_bound: float  # mean bearing bound of its pairings, rad


@dataclass
class IndexSearch:
    """Outcome of the indexed search of one scan."""

    hypotheses: list[Hypothesis] = field(default_factory=list)
    nodes: int = 0
    candidates: int = 0
    anchor_sets: int = 0
    aborted: bool = False
    certified: bool = False
    best: Hypothesis | None = None
    rival: Hypothesis | None = None
    reason: str = ""
    postures: int = 0  # three-bearing postures the search voted with
    expected_false: float = 0.0
    set_postures: float = 0.0  # three-bearing postures of one full anchor-set search
    triple_postures: float = 0.0  # postures per bearing triple of one full anchor-set search
    margin: int = 0  # ambiguity margin used (pairings)
    by_evidence: bool = False  # uniqueness from `global_coincidences`, not from coverage
    stopped_early: bool = False
    risk: float = math.inf  # `posterior_risk` of the best posture (inf: not certified)
    dropped_k: int = -1  # most pairings a hypothesis dropped from a full buffer may have had (-1: none)


def search_index(
    al: FloatArray,
    landmark_map: LandmarkMap,
    prior: Ellipsoid,
    bound_alpha: float,
    max_range: float,
    cfg: InitConfig,
) -> IndexSearch:
    """Search the scan's sorted bearings ``al`` (n,) against the map's index (see module docstring)."""
    icfg = cfg.index
    n = al.shape[0]
    index = landmark_index(landmark_map, max_range)
    v_floor = max(cfg.min_pairings - 2, 1)  # voters every hypothesis needs
    k_req = max(cfg.min_pairings, math.ceil(icfg.min_explained * n))
    params = _params(index, prior, bound_alpha, cfg, v_floor, k_req)
    hparams = _hypothesis_params(index, bound_alpha, cfg)
    out = IndexSearch()
    sets: list[tuple[int, int, tuple[int, ...]]] = []
    spares: list[int] = []
    uses = np.zeros(n, dtype=np.int64)
    avoid: tuple[int, ...] = ()
    counters = np.zeros(N_COUNTERS, dtype=np.int64)
    kept: set[bytes] = set()  # pairings of the hypotheses kept
    h_max = icfg.max_hypotheses
    # early exit: a hypothesis explaining all but a few bearings stops an anchor set's search; it
    # is kept when the evidence test rules out chance rivals anywhere in the map
    # (only in maps large enough and found irregular: a small map may be symmetric, a periodic one
    # is, its rival exact)
    by_chance = len(landmark_map) >= icfg.evidence_min_landmarks and index.twin_share <= icfg.max_twin_share
    margin = icfg.ambiguity_margin + (0 if by_chance else icfg.small_map_margin)
    out.margin = margin
    stop_k = 0
    if by_chance and n >= icfg.stop_min_bearings:
        stop_k = max(k_req, n - round(icfg.stop_unexplained * n))
    while len(sets) < icfg.max_anchor_sets:
        chosen = anchor_set(al, uses, avoid, icfg.voters, v_floor)
        if chosen is None:
            break
        a, b, voters = chosen
        v_min = min(max(icfg.min_votes, v_floor), len(voters))
        params[P_MIN_VOTES] = v_min
        sets.append(chosen)
        spares.append(len(voters) - v_min)
        uses[[a, b, *voters]] += 1
        out_pose = np.empty((h_max, 3))
        out_k = np.zeros(h_max, dtype=np.int64)
        out_assoc = np.empty((h_max, n), dtype=np.int64)
        counters[C_HYPOTHESES] = 0
        items0 = int(counters[C_ITEMS])
        params[P_STOP_K] = stop_k
        params[P_STOP_UNSEEN] = icfg.stop_unseen
        search_anchor(
            landmark_map.positions, landmark_map.bound_radii, index.nb_ptr, index.nb_idx, index.nb_dist,
            index.cell_ptr, index.cell_idx, index.grid, al, a, b, np.array(voters, dtype=np.int64),
            params, out_pose, out_k, out_assoc, counters,
        )  # fmt: skip
        for q in range(int(counters[C_HYPOTHESES])):
            hyp = _check(out_pose[q], out_assoc[q], al, landmark_map, prior, hparams, max_range)
            if hyp is not None and hyp.assoc.tobytes() not in kept:
                kept.add(hyp.assoc.tobytes())
                out.hypotheses.append(hyp)
        if counters[C_OVERFLOW]:  # the set dropped hypotheses with at most its weakest kept pairings
            out.dropped_k = max(out.dropped_k, int(out_k.min()))
            counters[C_OVERFLOW] = 0
        if counters[C_ABORTED]:
            out.aborted = True
            break
        # three-bearing postures a full search of this anchor set casts (scaled when stopped early)
        done = max(int(counters[C_ANCHORS_DONE]), 1)
        items = (int(counters[C_ITEMS]) - items0) * len(landmark_map) / done
        out.set_postures = max(out.set_postures, items)
        out.triple_postures = max(out.triple_postures, items / max(len(voters), 1))
        stopped = bool(counters[C_STOPPED])
        if stopped:
            counters[C_STOPPED] = 0
            spares[-1] = -1  # a partly searched set certifies nothing by coverage
            stop_k = 0
        best = max(out.hypotheses, key=lambda o: (o.k, -o.unseen), default=None)
        # uniqueness by evidence: after a stop, a second anchor set, or with every bearing explained
        settled = stopped or len(sets) >= 2 or (best is not None and best.k == n)
        if (
            by_chance and best is not None and settled and best.k >= k_req
            and global_chance(out, best, n, cfg.residual_slack, index) <= icfg.evidence
        ):
            out.certified = out.by_evidence = True
            break
        k_best = max((o.k for o in out.hypotheses), default=0)
        t = n - (k_best - margin if k_best else k_req)
        covered, avoid_next = coverage(sets, spares, n, t)
        if covered:
            out.certified = True
            break
        if avoid_next is None:
            break
        avoid = avoid_next
    check = leaf_check(al, landmark_map, prior, bound_alpha, max_range, cfg)
    out.hypotheses += swaps(out.hypotheses, al, landmark_map, check)
    out.nodes = int(counters[C_NODES])
    out.candidates = int(counters[C_CANDIDATES])
    out.postures = int(counters[C_ITEMS])
    out.stopped_early = out.by_evidence
    out.anchor_sets = len(sets)
    _decide(out, icfg, k_req, cfg.residual_slack, index)
    if out.best is None and out.hypotheses and not out.aborted:
        _extend_and_decide(out, al, landmark_map, prior, hparams, index, cfg, k_req, (sets, spares))
    if out.best is None and not out.aborted and icfg.widen > 0:
        # when only chance postures explaining fewer bearings stand against the best: enumerate
        # the next level of them too (`posterior_risk` then weighs them one by one); otherwise
        # more anchor sets; both with a wider heading vote (a near landmark's wide bound scatters
        # the three-bearing postures of the anchor sets that contain it beyond the vote's bin)
        certified = out.certified and out.rival is None
        wider = replace(icfg, ambiguity_margin=icfg.ambiguity_margin + int(certified),
                        max_anchor_sets=icfg.max_anchor_sets * (1 if certified else 3),
                        widen=icfg.widen - 1, max_hypotheses=4 * icfg.max_hypotheses,
                        heading_tol=min(3.0 * icfg.heading_tol, 0.2))
        deeper = search_index(al, landmark_map, prior, bound_alpha, max_range, replace(cfg, index=wider))
        if deeper.best is not None:
            deeper.nodes += out.nodes
            deeper.candidates += out.candidates
            return deeper
    return out


#: Hypotheses extended after an undecided search at most (`_association_extend.extend`).
MAX_EXTENDED = 12


def _extend_and_decide(
    out: IndexSearch, al: FloatArray, landmark_map: LandmarkMap, prior: Ellipsoid, hparams: FloatArray,
    index: LandmarkIndex, cfg: InitConfig, k_req: int,
    cover: tuple[list[tuple[int, int, tuple[int, ...]]], list[int]],
) -> None:
    """Pair the bearings left unpaired by the compiled association (`extend`) in the leading
    hypotheses, re-establish coverage for the larger pairing count and decide again."""
    n = al.shape[0]
    k_old = max(o.k for o in out.hypotheses)
    lead = sorted(
        (o for o in out.hypotheses if o.k >= k_old - out.margin - 2), key=lambda o: (-o.k, o.unseen)
    )[:MAX_EXTENDED]

    check = leaf_check(al, landmark_map, prior, float(hparams[H_BOUND_ALPHA]), index.max_range, cfg)
    more = extend(lead, al, landmark_map, index.max_range + index.margin, float(hparams[H_BOUND_ALPHA]),
                  cfg.residual_slack, check)
    if not more:
        return
    out.hypotheses += more
    k_new = max(o.k for o in out.hypotheses)
    if not out.certified:
        out.certified = coverage(cover[0], cover[1], n, n - (k_new - out.margin))[0]
    out.rival = None
    _decide(out, cfg.index, k_req, cfg.residual_slack, index)


def leaf_check(
    al: FloatArray, landmark_map: LandmarkMap, prior: Ellipsoid, bound_alpha: float, max_range: float,
    cfg: InitConfig,
) -> Callable[[FloatArray, IntArray], Hypothesis | None]:
    """The leaf test of the sorted bearings ``al`` (n,): ``check(pose, assoc (n,))`` → the checked
    `Hypothesis` or None (bounds, prior, joint visibility; see `_check`)."""
    hparams = _hypothesis_params(landmark_index(landmark_map, max_range), bound_alpha, cfg)

    def check(pose: FloatArray, assoc: IntArray) -> Hypothesis | None:
        return _check(pose, assoc, al, landmark_map, prior, hparams, max_range)

    return check


def _params(
    index: LandmarkIndex, prior: Ellipsoid, bound_alpha: float, cfg: InitConfig, v_min: int, k_req: int
) -> FloatArray:
    p = np.zeros(N_PARAMS)
    p[P_BOUND_ALPHA] = bound_alpha
    p[P_EXTRA_POSITION] = cfg.bound_position_extra
    p[P_EXTRA_HEADING] = cfg.bound_heading_extra
    p[P_SLACK] = cfg.residual_slack
    p[P_RANGE] = index.max_range
    p[P_MARGIN] = index.margin + cfg.bound_position_extra
    p[P_TOL] = cfg.index.heading_tol
    p[P_MIN_VOTES] = v_min
    p[P_MIN_PAIRINGS] = k_req
    p[P_PRIOR_X], p[P_PRIOR_Y] = prior.center[:2]
    p[P_PRIOR_R] = math.sqrt(float(np.max(np.linalg.eigvalsh(prior.shape[:2, :2]))))
    p[P_MAX_NODES] = cfg.index.max_nodes
    p[P_LOOSE] = cfg.index.prefilter_gate
    return p


def _hypothesis_params(index: LandmarkIndex, bound_alpha: float, cfg: InitConfig) -> FloatArray:
    p = np.zeros(H_N_PARAMS)
    p[H_BOUND_ALPHA] = bound_alpha
    p[H_EXTRA_POSITION] = cfg.bound_position_extra
    p[H_EXTRA_HEADING] = cfg.bound_heading_extra
    p[H_SLACK] = cfg.residual_slack
    p[H_MAX_RANGE] = index.max_range + index.margin
    return p


def _check(
    pose: FloatArray,
    assoc: IntArray,
    al: FloatArray,
    landmark_map: LandmarkMap,
    prior: Ellipsoid,
    hparams: FloatArray,
    max_range: float,
) -> Hypothesis | None:
    """The tree's leaf test (bounds, prior, joint visibility) on a kernel hypothesis; its score."""
    sel = np.flatnonzero(assoc >= 0)
    js = assoc[sel]
    lm = landmark_map.positions
    k = sel.size
    res = (np.empty(3), np.empty((3, k)), np.empty(k), np.empty(0), np.empty(0))
    status = hypothesis(
        np.ascontiguousarray(lm[js]), np.ascontiguousarray(al[sel]), landmark_map.bound_radii[js], lm,
        landmark_map.bound_radii, np.ascontiguousarray(landmark_map.walls), prior.center, prior.shape,
        hparams, res,
    )  # fmt: skip
    if status != HYP_OK:
        return None
    p = res[0]
    d = np.linalg.norm(lm - p[:2], axis=1)
    near = np.flatnonzero(d <= max_range)
    seen = near[line_of_sight(p[:2], lm[near], landmark_map.walls)]
    unseen = int(np.setdiff1d(seen, js).size)
    return Hypothesis(p.copy(), assoc.copy(), int(k), unseen, int(seen.size), float(np.mean(res[2])))


def _decide(out: IndexSearch, icfg: IndexConfig, k_req: int, slack: float, index: LandmarkIndex) -> None:
    """Best hypothesis by (pairings, −unseen); a distinct rival within the margin, or too little
    evidence for the map's size (`expected_coincidences` > ``evidence``) → ambiguous."""
    hyps = [o for o in out.hypotheses if o.k >= k_req]
    if not hyps:
        why = "search budget spent" if out.aborted else "no posture explains enough bearings"
        out.reason = f"{why} (need {k_req} pairings)"
        return
    hyps.sort(key=lambda o: (-o.k, o.unseen))
    best = hyps[0]
    lower: list[Hypothesis] = []  # distinct postures within the margin explaining fewer bearings
    for o in hyps[1:]:
        if o.k < best.k - out.margin:
            break
        if o.k == best.k and o.unseen > best.unseen + icfg.unseen_margin:
            continue  # explains as many bearings but leaves more landmarks unseen: dominated
        dp = float(np.linalg.norm(o.pose[:2] - best.pose[:2]))
        dh = abs(float(np.angle(np.exp(1j * (o.pose[2] - best.pose[2])))))
        common = (best.assoc == o.assoc) & (best.assoc >= 0)
        shared = int(np.count_nonzero(common))
        if shared >= k_req - out.margin - 1 and dp < 10 * icfg.distinct_position:
            # the same place with one or two bearings paired differently: keep the pairings both
            # agree on (the result's posture and bounds are solved from them)
            best = Hypothesis(best.pose, np.where(common, best.assoc, -1), best.k, best.unseen, best.visible,
                              best.mean_bound)
            continue
        if (dp > icfg.distinct_position or dh > icfg.distinct_heading) and o.k < best.k:
            lower.append(o)  # weighed by the likelihood ratio (`posterior_risk`)
        elif dp > icfg.distinct_position or dh > icfg.distinct_heading:
            out.rival = o
            out.reason = (
                f"ambiguous: distinct postures explain {best.k} and {o.k} bearings "
                f"({dp:.2f} m, {math.degrees(dh):.1f}° apart)"
            )
            return
    if out.aborted:
        out.reason = "search budget spent before uniqueness was established"
        return
    out.expected_false = global_chance(out, best, len(best.assoc), slack, index)
    rates = (icfg.miss_rate, icfg.false_rate)
    out.risk = posterior_risk(out, best, lower, rates, slack, index) if out.certified else math.inf
    if lower and out.risk > icfg.risk:
        o = lower[0]
        out.rival = o
        out.reason = (f"ambiguous: distinct postures explain {best.k} and {o.k} bearings "
                      f"(chance of the wrong one ≈ {out.risk:.2g})")
        return
    if out.expected_false > icfg.evidence and out.risk > icfg.risk:
        out.reason = (
            f"ambiguous: {best.k} explained bearings are too few for this map "
            f"(≈ {out.expected_false:.2g} chance postures expected among {out.postures} tried, "
            f"posterior risk {out.risk:.2g})"
        )
        return
    if not out.certified:
        out.reason = (
            f"uniqueness not established: {out.anchor_sets} anchor sets cannot rule out a posture "
            f"explaining {best.k - out.margin} of the bearings"
        )
        return
    out.best = best
    out.reason = "ok"
