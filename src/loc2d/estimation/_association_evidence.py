"""Evidence and coverage tests of the indexed initialisation (`loc2d.estimation._association_index`).

`expected_coincidences` / `global_coincidences`: how many wrong postures would explain as many
bearings by chance (within one anchor-set search / anywhere in the map), `global_chance` adds the
negative evidence (few landmarks unseen); `coverage`: whether the anchor sets searched so far
find every posture that leaves at most t bearings unexplained.
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from loc2d.estimation._association_index import Hypothesis, IndexSearch
    from loc2d.estimation._landmark_index import LandmarkIndex

#: Exhaustive coverage check up to this many subsets of unexplained bearings.
MAX_COVER_SUBSETS = 20000


def coverage(
    sets: list[tuple[int, int, tuple[int, ...]]], spares: list[int], n: int, t: int
) -> tuple[bool, tuple[int, ...] | None]:
    """Whether every set F of ≤ t bearings leaves some anchor set intact; else an uncovered F.

    Anchor set q = (a, b, V) survives F when a, b ∉ F and |F ∩ V| ≤ ``spares[q]`` (= h − v).
    """
    if t <= 0:
        return True, None
    if t > n - 2:
        return False, None
    if math.comb(n, t) > MAX_COVER_SUBSETS:
        # sufficient condition: t + 1 pairwise disjoint anchor sets
        seen: set[int] = set()
        disjoint = 0
        for a, b, v in sets:
            members = {a, b, *v}
            if not members & seen:
                disjoint += 1
                seen |= members
        if disjoint > t:
            return True, None
        return False, tuple(sorted(seen))
    survivors = [({a, b}, set(v), sp) for (a, b, v), sp in zip(sets, spares, strict=True)]
    for f in itertools.combinations(range(n), t):
        fs = set(f)
        if not any(not (ab & fs) and len(v & fs) <= sp for ab, v, sp in survivors):
            return False, f
    return True, None


def expected_coincidences(postures: int, k: int, visible: int, mean_bound: float, slack: float) -> float:
    """Expected number of wrong postures that explain ``k`` bearings by chance.

    Each of the ``postures`` three-bearing postures the search tried explains a further bearing
    by chance with probability p ≈ V · 2 slack ē / 2π (V landmarks visible, gates of half-width
    slack · ē), so E ≈ postures · p^(k − 3).
    """
    p = min(1.0, max(visible, 1) * 2.0 * slack * mean_bound / (2.0 * math.pi))
    return float(max(postures, 1) * p ** max(k - 3, 0))


def global_coincidences(
    triple_postures: float, n: int, k: int, visible: int, mean_bound: float, slack: float
) -> float:
    """Expected number of wrong postures anywhere in the map explaining ``k`` of the ``n`` bearings.

    Every bearing triple (C(n, 3)) has ≈ ``triple_postures`` three-landmark postures; each explains
    a given further bearing by chance with p (as in `expected_coincidences`), so k − 3 of the other
    n − 3 with C(n − 3, k − 3) p^(k − 3); a posture is counted once per triple of its k bearings:

        E ≈ T · C(n, 3) · C(n − 3, k − 3) · p^(k − 3) / C(k, 3).
    """
    if k < 3 or n < k:
        return math.inf
    p = min(1.0, max(visible, 1) * 2.0 * slack * mean_bound / (2.0 * math.pi))
    ways = math.comb(n, 3) * math.comb(n - 3, k - 3) / math.comb(k, 3)
    return float(max(triple_postures, 1.0) * ways * p ** (k - 3))


def global_chance(out: IndexSearch, best: Hypothesis, n: int, slack: float, index: LandmarkIndex) -> float:
    """Expected chance postures at least as good as ``best``: explaining ``best.k`` bearings with at
    most ``best.unseen`` landmarks unseen, so seeing at most V = k + unseen landmarks (gates of V
    landmarks; times the map's share of positions that see ≤ V, `LandmarkIndex.visible_share`)."""
    v = best.k + best.unseen
    e_all = global_coincidences(out.triple_postures, n, best.k, v, best.mean_bound, slack)
    return e_all * index.visible_share(v)
