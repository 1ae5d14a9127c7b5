"""Settings and results of the global localization on a line map (`loc2d.estimation.global_lines`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from functools import lru_cache
from typing import Any

import numpy as np
from scipy import stats

from loc2d._result import Table
from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError

__all__ = ["FailureReason", "GlobalConfig", "GlobalFailure", "GlobalResult", "Hypothesis", "chi2_quantile"]


def _check(ok: bool, key: str, what: str, value: object) -> None:
    if not ok:
        raise InputError(f"global localization: {key} must be {what}, got {value!r}")


@dataclass(frozen=True)
class GlobalConfig:
    """How `global_localize` searches, scores and verifies (JSON keys = field names).

    Search: ``budget`` nodes of the interpretation tree at most; at most ``max_seed_pairs`` seed
    pairs of lines of at least ``min_seed_length`` [m], at least ``min_pair_angle`` [rad] apart
    (non-parallel), the pairs of longer lines first, a line in at most ``n_seed_lines`` pairs; lines shorter
    than ``min_line_length`` are not interpreted. Constraints hold with probability ``gate_prob``
    (χ² gates: 1 dof for the angle of a pair, 2 for a line, 3 for the prior); an observed segment may
    be longer than its map segment by ``length_tolerance`` [m]; it must lie on the map segment
    (lengthened by ``end_tolerance`` [m] at each end) for ``overlap_min`` of its length.
    ``gn_iterations`` Gauss–Newton steps refine each pose; a hypothesis needs ``min_matched`` lines;
    the table keeps the ``max_hypotheses`` best by line score.
    Scoring: a matched line scores its log-likelihood ratio against a clutter line uniform over
    ``clutter_range`` [m] × 2π; the scan adds ``weight_explained`` × the explained fraction and
    subtracts ``weight_through`` × the fraction of beams through walls.
    Verification (the ``max_verify`` best distinct poses by line score; the defaults suit a map built
    from a log, where merged walls close some doorways, so a right pose sees ~10 % of its beams, at
    times 30–60 %, pass "through" a wall): a beam is explained when its
    range is within ``verify_tolerance`` [m] + ``verify_range_fraction`` × range of the ray cast;
    it passes through a wall when it is longer than the cast range by ``through_margin`` [m]; a pose
    passes with at least ``min_explained`` explained and at most ``max_through`` through.
    Output: the ``top_k`` best poses, duplicates within ``merge_distance`` [m] and ``merge_angle``
    [rad] merged. Map index: a grid of ``grid_cell`` [m] cells listing the segments within
    ``grid_margin`` [m]; a prior's mean must lie within ``bounds_margin`` [m] of the map's box.
    """

    budget: int = 150_000
    top_k: int = 5
    gate_prob: float = 0.999
    min_line_length: float = 0.3
    min_seed_length: float = 0.3
    n_seed_lines: int = 3
    max_seed_pairs: int = 4
    min_pair_angle: float = math.radians(30.0)
    length_tolerance: float = 0.3
    end_tolerance: float = 0.2
    overlap_min: float = 0.5
    gn_iterations: int = 5
    min_matched: int = 2
    max_hypotheses: int = 4096
    clutter_range: float = 10.0
    weight_explained: float = 30.0
    weight_through: float = 30.0
    max_verify: int = 32
    verify_tolerance: float = 0.1
    verify_range_fraction: float = 0.02
    through_margin: float = 0.3
    min_explained: float = 0.3
    max_through: float = 0.5
    merge_distance: float = 0.3
    merge_angle: float = math.radians(5.0)
    grid_cell: float = 1.0
    grid_margin: float = 1.0
    bounds_margin: float = 1.0

    def __post_init__(self) -> None:
        for key in ("budget", "top_k", "n_seed_lines", "max_seed_pairs", "gn_iterations", "min_matched",
                    "max_hypotheses", "max_verify"):  # fmt: skip
            v = getattr(self, key)
            _check(isinstance(v, int) and not isinstance(v, bool) and v >= 1, key, "an integer >= 1", v)
        _check(self.min_matched >= 2, "min_matched", "at least 2 (a pose needs two lines)", self.min_matched)
        _check(0.0 < self.gate_prob < 1.0, "gate_prob", "in (0, 1)", self.gate_prob)
        for key in ("overlap_min", "min_explained", "max_through"):
            v = getattr(self, key)
            _check(math.isfinite(v) and 0.0 <= v <= 1.0, key, "in [0, 1]", v)
        a = self.min_pair_angle
        _check(0.0 < a <= 0.5 * math.pi, "min_pair_angle", "in (0, π/2]", a)
        for key in ("clutter_range", "grid_cell", "merge_distance", "merge_angle"):
            v = getattr(self, key)
            _check(math.isfinite(v) and v > 0.0, key, "finite and > 0", v)
        for key in ("min_line_length", "min_seed_length", "length_tolerance", "end_tolerance",
                    "weight_explained", "weight_through", "verify_tolerance", "verify_range_fraction",
                    "through_margin", "grid_margin", "bounds_margin"):  # fmt: skip
            v = getattr(self, key)
            _check(math.isfinite(v) and v >= 0.0, key, "finite and >= 0", v)

    def gate(self, dof: int) -> float:
        """The χ² gate with ``dof`` degrees of freedom at ``gate_prob``."""
        return chi2_quantile(self.gate_prob, dof)


@lru_cache(maxsize=64)
def chi2_quantile(prob: float, dof: int) -> float:
    """``χ²_dof(prob)`` (cached: scipy's ppf costs ~0.2 ms, and the tracker asks on every scan)."""
    return float(stats.chi2.ppf(prob, dof))


class FailureReason(StrEnum):
    """Why `global_localize` found no pose."""

    NO_LINES = "no lines"  # the scan has no usable line
    MAP_EMPTY = "map empty"  # the map has no segment
    NO_PAIR = "no consistent pair"  # no two non-parallel lines, or no map pair fits them
    BUDGET = "budget exhausted with nothing"
    VERIFICATION = "all fail verification"
    PRIOR_OUTSIDE_MAP = "prior outside the map"


@dataclass(frozen=True, eq=False)
class Hypothesis:
    """One pose hypothesis.

    ``pose`` (3,) robot in the world, ``cov`` (3, 3) its WLS covariance; ``score`` = ``line_score``
    + the scan's terms; ``explained`` / ``through`` the fractions of returned beams explained by the
    map / passing through a wall (NaN without a scan); ``matches`` (K,) the map segment of each
    input line (−1: spurious or unused).
    """

    pose: FloatArray
    cov: FloatArray
    score: float
    line_score: float
    explained: float
    through: float
    n_matched: int
    matches: IntArray

    def summary(self) -> dict[str, Any]:
        return {
            "pose": [float(v) for v in self.pose],
            "sigma_xy_m": float(math.sqrt(max(np.linalg.eigvalsh(self.cov[:2, :2])[-1], 0.0))),
            "sigma_heading_deg": math.degrees(math.sqrt(max(float(self.cov[2, 2]), 0.0))),
            "score": self.score,
            "line_score": self.line_score,
            "explained": self.explained,
            "through": self.through,
            "n_matched": self.n_matched,
        }


@dataclass(frozen=True, eq=False)
class SearchStats:
    """What the search spent: ``nodes`` of ``budget``, whether it ran out, the wall time."""

    nodes: int
    budget: int
    exhausted: bool
    seconds: float
    n_seed_pairs: int
    n_candidates: int  # hypotheses the tree produced (before merging and verification)
    n_verified: int


@dataclass(frozen=True, eq=False)
class GlobalResult:
    """The distinct pose hypotheses, best first (truthy)."""

    hypotheses: tuple[Hypothesis, ...]
    stats: SearchStats
    reason: str = "ok"

    def __bool__(self) -> bool:
        return True

    def __len__(self) -> int:
        return len(self.hypotheses)

    @property
    def best(self) -> Hypothesis:
        return self.hypotheses[0]

    @property
    def poses(self) -> FloatArray:
        """(n, 3) the hypotheses' poses."""
        return np.array([h.pose for h in self.hypotheses]).reshape(-1, 3)

    @property
    def scores(self) -> FloatArray:
        return np.array([h.score for h in self.hypotheses])

    @property
    def weights(self) -> FloatArray:
        """The hypotheses' scores as relative weights, ``exp(score)`` normalised (sum 1): near-equal
        weights mean the scan cannot tell the poses apart (a symmetric map)."""
        s = self.scores
        w = np.exp(s - s.max()) if s.size else s
        return np.asarray(w / w.sum()) if s.size else w

    def summary(self) -> dict[str, Any]:
        s = self.stats
        return {"reason": self.reason, "nodes": s.nodes, "budget": s.budget, "exhausted": s.exhausted,
                "seconds": s.seconds, "n_candidates": s.n_candidates,
                "hypotheses": [h.summary() for h in self.hypotheses]}  # fmt: skip

    def tables(self) -> list[Table]:
        rows = [[f"{h.pose[0]:.3f}", f"{h.pose[1]:.3f}", f"{math.degrees(h.pose[2]):.2f}", f"{h.score:.1f}",
                 f"{h.explained:.2f}", str(h.n_matched)] for h in self.hypotheses]  # fmt: skip
        head = ["x", "y", "heading_deg", "score", "explained", "lines"]
        return [Table.of("global localization", head, rows)]


@dataclass(frozen=True, eq=False)
class GlobalFailure:
    """No pose (falsy): ``reason`` a `FailureReason`, ``detail`` a sentence, the search's stats."""

    reason: FailureReason
    detail: str
    stats: SearchStats | None = None
    candidates: tuple[Hypothesis, ...] = field(default_factory=tuple)

    def __bool__(self) -> bool:
        return False

    def __len__(self) -> int:
        return 0
