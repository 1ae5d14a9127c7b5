"""Extension of the indexed initialisation's hypotheses: pair the bearings the search left unpaired
(`extend`), swap a paired bearing's landmark to an unpaired one (`swaps`).

The compiled search associates every bearing once, at the posture of the pairings it started from
(`loc2d.estimation._landmark_index_checks.associate`). Near landmarks (large angular bounds) and
pairs of landmarks seen in nearly the same direction are then left unpaired: at that posture the
right landmark lies just outside its gate, or two landmarks lie inside it. `extend` grows a
hypothesis breadth first: every unpaired bearing i is tried with every free landmark j whose
predicted bearing lies within a wide gate (``WIDE`` × slack × bound + the bearing shift of
``SHIFT`` metres of posture error), and each addition is kept when the full hypothesis passes the
tree's leaf test again (refit, every residual within slack × its bound, prior, visibility).
Every consistent alternative is kept, so a bearing that fits two landmarks yields two hypotheses
at the same posture; `loc2d.estimation._association_index` then keeps only the pairings they
agree on (the posture's bound is solved from those) while counting the bearings both explain.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from loc2d._typing import FloatArray, IntArray

if TYPE_CHECKING:
    from loc2d.estimation._association_index import Hypothesis
    from loc2d.maps.landmarks import LandmarkMap

#: Candidate gate: this many times slack × the landmark's bearing bound ...
WIDE = 3.0
#: ... plus the bearing shift of this much posture error, m.
SHIFT = 0.03
#: Hypotheses kept per breadth-first level (the most pairings, then the fewest unseen).
BEAM = 16
#: Leaf tests per call at most.
MAX_CHECKS = 400

Check = Callable[[FloatArray, IntArray], "Hypothesis | None"]


def candidates(
    h: Hypothesis, al: FloatArray, landmark_map: LandmarkMap, reach: float, bound_alpha: float, slack: float
) -> list[tuple[float, int, int]]:
    """(normalised deviation, bearing i, landmark j) for every unpaired bearing i of ``h`` and free
    landmark j within ``reach`` of its posture whose predicted bearing lies within the wide gate."""
    lm = landmark_map.positions
    d = lm - h.pose[:2]
    dist = np.hypot(d[:, 0], d[:, 1])
    free = np.ones(lm.shape[0], dtype=bool)
    free[h.assoc[h.assoc >= 0]] = False
    near = np.flatnonzero((dist <= reach) & (dist > 0.0) & free)
    if near.size == 0:
        return []
    pred = np.arctan2(d[near, 1], d[near, 0]) - h.pose[2]
    ratio = np.minimum(landmark_map.bound_radii[near] / dist[near], 1.0)
    gate = WIDE * slack * (np.arcsin(ratio) + bound_alpha) + SHIFT / dist[near]
    out: list[tuple[float, int, int]] = []
    for i in np.flatnonzero(h.assoc < 0):
        dev = np.abs(np.angle(np.exp(1j * (al[i] - pred))))
        for q in np.flatnonzero(dev <= gate):
            out.append((float(dev[q] / gate[q]), int(i), int(near[q])))
    out.sort()
    return out


def extend(
    hyps: list[Hypothesis], al: FloatArray, landmark_map: LandmarkMap, reach: float, bound_alpha: float,
    slack: float, check: Check,
) -> list[Hypothesis]:
    """Every consistent extension of ``hyps`` by further pairings (breadth first; see the module
    docstring). ``check(pose, assoc)`` is the leaf test; returns the new hypotheses only."""
    seen = {h.assoc.tobytes() for h in hyps}
    frontier = list(hyps)
    found: list[Hypothesis] = []
    checks = 0
    while frontier and checks < MAX_CHECKS:
        level: list[Hypothesis] = []
        for h in frontier:
            for _, i, j in candidates(h, al, landmark_map, reach, bound_alpha, slack):
                assoc = h.assoc.copy()
                assoc[i] = j
                key = assoc.tobytes()
                if key in seen or checks >= MAX_CHECKS:
                    continue
                seen.add(key)
                checks += 1
                g = check(h.pose, assoc)
                if g is not None and g.k > h.k:
                    level.append(g)
        level.sort(key=lambda o: (-o.k, o.unseen))
        found += level
        frontier = level[:BEAM]
    return found


def swaps(
    hyps: list[Hypothesis], al: FloatArray, landmark_map: LandmarkMap, check: Check
) -> list[Hypothesis]:
    """The consistent one-bearing swaps of the best of ``hyps``: each unpaired bearing takes the
    landmark of the paired bearing predicted nearest to it. A consistent swap explains as many
    bearings at nearly the same posture (a false bearing beside a near landmark's real one), and
    the decision then keeps only the pairings both agree on."""
    best = max(hyps, key=lambda o: (o.k, -o.unseen), default=None)
    if best is None:
        return []
    paired = np.flatnonzero(best.assoc >= 0)
    d = landmark_map.positions[best.assoc[paired]] - best.pose[:2]
    pred = np.arctan2(d[:, 1], d[:, 0]) - best.pose[2]
    out: list[Hypothesis] = []
    for i in np.flatnonzero(best.assoc < 0):
        q = paired[int(np.argmin(np.abs(np.angle(np.exp(1j * (al[i] - pred))))))]
        swapped = best.assoc.copy()
        swapped[i], swapped[q] = best.assoc[q], -1
        hyp = check(best.pose, swapped)
        if hyp is not None:
            out.append(hyp)
    return out
