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
pairings makes the scan ambiguous: a reported failure, never a pose. Front end:
`loc2d.estimation.association.initialize_pose` (``method="index"``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation._association_evidence import coverage, global_chance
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

#: Anchor and voter bearings must subtend at least this angle with the anchor bearing a, rad.
MIN_SUBTENDED = math.radians(4.0)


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
    evidence : float
        Largest accepted expected number of chance postures explaining as many bearings as the
        best (`expected_coincidences`); above it the scan is reported ambiguous.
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
        if self.ambiguity_margin < 0 or self.auto_max_landmarks < 0:
            raise InputError("init index.ambiguity_margin and auto_max_landmarks must be ≥ 0")
        if not 0 < self.evidence <= 1:
            raise InputError("init index.evidence must lie in (0, 1]")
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
    h_max = icfg.max_hypotheses
    # early exit: a hypothesis explaining all but a few bearings stops an anchor set's search; it
    # is kept when the evidence test rules out chance rivals anywhere in the map
    # (only in maps large enough to be irregular: a small map may be symmetric, its rival exact)
    by_chance = len(landmark_map) >= icfg.evidence_min_landmarks
    margin = icfg.ambiguity_margin + (0 if by_chance else icfg.small_map_margin)
    out.margin = margin
    stop_k = 0
    if by_chance and n >= icfg.stop_min_bearings:
        stop_k = max(k_req, n - round(icfg.stop_unexplained * n))
    while len(sets) < icfg.max_anchor_sets:
        chosen = _anchor_set(al, uses, avoid, icfg.voters, v_floor)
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
            if hyp is not None and not any(np.array_equal(hyp.assoc, o.assoc) for o in out.hypotheses):
                out.hypotheses.append(hyp)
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
    _add_swaps(out, al, landmark_map, prior, hparams, max_range)
    out.nodes = int(counters[C_NODES])
    out.candidates = int(counters[C_CANDIDATES])
    out.postures = int(counters[C_ITEMS])
    out.stopped_early = out.by_evidence
    out.anchor_sets = len(sets)
    _decide(out, icfg, k_req, cfg.residual_slack, index)
    return out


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


def _anchor_set(
    al: FloatArray, uses: IntArray, avoid: tuple[int, ...], h_max: int, h_min: int
) -> tuple[int, int, tuple[int, ...]] | None:
    """Anchor bearings (a, b) and up to ``h_max`` (≥ ``h_min``) voters outside ``avoid``,
    least-used first, voters spread in angle.

    b is the bearing after a (counter-clockwise) nearest to 30° away; every voter subtends at
    least `MIN_SUBTENDED` with a (and none is a's opposite within it).
    """
    n = al.shape[0]
    free = [i for i in range(n) if i not in avoid]
    h = min(h_max, len(free) - 2)
    if h < h_min:
        return None
    free.sort(key=lambda i: (int(uses[i]), i))
    for a in free:
        gam = np.abs(np.sin(al - al[a]))
        ok = [i for i in free if i != a and gam[i] >= math.sin(MIN_SUBTENDED)]
        h = min(h, len(ok) - 1)
        if h < h_min:
            continue
        sep = np.abs(np.angle(np.exp(1j * (al[ok] - al[a]))))
        b = ok[int(np.argmin(np.abs(sep - math.radians(30.0)) + 10.0 * uses[ok]))]
        rest = [i for i in ok if i != b]
        # least used first; then voters within ±60°, ±90° of a (their landmarks lie nearer to a's)
        sep_a = np.abs(np.angle(np.exp(1j * (al - al[a]))))
        tier = (sep_a > math.pi / 3).astype(int) + (sep_a > 0.5 * math.pi)  # neighbour radius R, √2 R, 2R
        rest.sort(key=lambda i: (int(uses[i]), int(tier[i]), float(np.mod(al[i] - al[a], 2 * np.pi))))
        pool = sorted(rest[:h], key=lambda i: float(np.mod(al[i] - al[a], 2 * np.pi)))
        pick = [pool[int(q)] for q in np.linspace(0, len(pool) - 1, h).round().astype(int)]
        if len(set(pick)) == h:
            return a, b, tuple(pick)
    return None


def _add_swaps(
    out: IndexSearch, al: FloatArray, landmark_map: LandmarkMap, prior: Ellipsoid, hparams: FloatArray,
    max_range: float,
) -> None:
    """Add the consistent one-bearing swaps of the best hypothesis: each unpaired bearing takes the
    landmark of the paired bearing predicted nearest to it. A consistent swap explains as many
    bearings at nearly the same posture (a false bearing beside a near landmark's real one), and
    `_decide` then keeps only the pairings both agree on."""
    best = max(out.hypotheses, key=lambda o: (o.k, -o.unseen), default=None)
    if best is None:
        return
    paired = np.flatnonzero(best.assoc >= 0)
    d = landmark_map.positions[best.assoc[paired]] - best.pose[:2]
    pred = np.arctan2(d[:, 1], d[:, 0]) - best.pose[2]
    for i in np.flatnonzero(best.assoc < 0):
        q = paired[int(np.argmin(np.abs(np.angle(np.exp(1j * (al[i] - pred))))))]
        swapped = best.assoc.copy()
        swapped[i], swapped[q] = best.assoc[q], -1
        hyp = _check(best.pose, swapped, al, landmark_map, prior, hparams, max_range)
        if hyp is not None:
            out.hypotheses.append(hyp)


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
    for o in hyps[1:]:
        if o.k < best.k - out.margin:
            break
        if o.unseen > best.unseen + icfg.unseen_margin:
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
        if dp > icfg.distinct_position or dh > icfg.distinct_heading:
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
    if out.expected_false > icfg.evidence:
        out.reason = (
            f"ambiguous: {best.k} explained bearings are too few for this map "
            f"(≈ {out.expected_false:.2g} chance postures expected among {out.postures} tried)"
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
