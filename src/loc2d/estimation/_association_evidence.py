"""Evidence and coverage tests of the indexed initialisation (`loc2d.estimation._association_index`).

`expected_coincidences` / `global_coincidences`: how many wrong postures would explain as many
bearings by chance (within one anchor-set search / anywhere in the map), `global_chance` adds the
negative evidence (few landmarks unseen); `coverage`: whether the anchor sets searched so far
find every posture that leaves at most t bearings unexplained; `anchor_set`: the next anchor set
to search; `posterior_risk`: the posterior probability that a rival posture caused the scan.
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING

import numpy as np

from loc2d._typing import FloatArray, IntArray

if TYPE_CHECKING:
    from loc2d.estimation._association_index import Hypothesis, IndexSearch
    from loc2d.estimation._landmark_index import LandmarkIndex

#: Exhaustive coverage check up to this many subsets of unexplained bearings.
MAX_COVER_SUBSETS = 20000

#: Anchor and voter bearings must subtend at least this angle with the anchor bearing a, rad.
MIN_SUBTENDED = math.radians(4.0)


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


def bearing_odds(best: Hypothesis, rates: tuple[float, float], slack: float) -> float:
    """Likelihood ratio W of one more bearing explained by a landmark versus left to chance.

    A bearing explained inside its gate (half-width slack · ē) has density ≈ (1 − p_miss) /
    (2 slack ē); a false bearing (Poisson, mean λ = false_rate · k, uniform in angle) has density
    λ / 2π; so W = (1 − p_miss) · 2π / (2 slack ē λ). ``rates`` = (p_miss, false_rate).
    """
    lam = max(rates[1] * best.k, 1e-9)
    return float((1.0 - rates[0]) * 2.0 * math.pi / (2.0 * slack * max(best.mean_bound, 1e-12) * lam))


def posterior_risk(
    out: IndexSearch, best: Hypothesis, lower: list[Hypothesis], rates: tuple[float, float], slack: float,
    index: LandmarkIndex,
) -> float:
    """Posterior probability (odds, an upper estimate) that a posture other than ``best`` caused
    the scan, after a search that found every posture with ≥ k − m bearings explained
    (k = ``best.k``, m = ``out.margin``; every level when a full buffer may have dropped such a
    posture, ``out.dropped_k``, or when uniqueness came from the evidence test alone).

    A rival r explaining k_r < k bearings and leaving u_r visible landmarks unseen has likelihood
    ratio W^(k_r − k) · p_miss^(u_r − u) against ``best`` (`bearing_odds`; each visible landmark
    unseen costs p_miss). Found rivals (``lower``) count with their own ratio; at each level
    k − j not enumerated, the chance postures of a position that sees V landmarks (V drawn from
    the map's `LandmarkIndex.visible_counts`) number E(k − j; V) (`global_coincidences`) and
    leave V − (k − j) unseen:

        risk ≈ Σ_r W^(k_r − k) p_miss^(u_r − u) + Σ_j W^(−j) mean_V[E(k − j; V) p_miss^(V − k + j − u)].
    """
    w = bearing_odds(best, rates, slack)
    pm = max(rates[0], 1e-12)
    risk = 0.0
    for o in lower:
        risk += w ** (o.k - best.k) * pm ** (o.unseen - best.unseen)
    n = len(best.assoc)
    counts, freq = np.unique(index.visible_counts, return_counts=True)
    share = freq / max(int(freq.sum()), 1)
    complete = not out.by_evidence and out.dropped_k < best.k - out.margin
    for j in range(out.margin + 1 if complete else 1, best.k - 2):
        k2 = best.k - j
        for v, f in zip(counts.tolist(), share.tolist(), strict=True):
            if v >= k2:
                e = global_coincidences(out.triple_postures, n, k2, v, best.mean_bound, slack)
                risk += f * e * pm ** (v - k2 - best.unseen) * w ** (-j)
    return float(risk)


def anchor_set(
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
