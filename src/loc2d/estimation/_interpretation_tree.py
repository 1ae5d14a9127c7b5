"""Step 2 of Hanebeck & Schmidt §3: the interpretation tree over bearing–landmark pairings.

Bearings sorted counter-clockwise are paired depth-first with landmarks (or "false"); candidates
respect the visibility matrix, the cyclic map order and the pairwise subtended-angle table; from
three pairings on the tentative posture (`loc2d.estimation._association_kernel.hypothesis`) gates
the rest. With ranges (range–bearing scans) a pairing must also keep the measured distances between
ranged bearings (`ranges_agree`) and the leaf's posture their ranges (`ranges_fit`). Leaves are
scored by the "least bad data" rule (Grimson & Lozano-Pérez). Also here: the bounding set of the
posture from the linearised bearing strips (eqs. (24), (26)). Front end:
`loc2d.estimation.association.initialize_pose`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Literal

import numpy as np

from loc2d._kernels.core import TWO_PI
from loc2d._typing import FloatArray, IntArray
from loc2d.estimation._association_kernel import (
    H_WANT_GATE,
    HYP_OK,
    HYP_REJECTED,
    HYP_UNDETERMINED,
    hypothesis,
)
from loc2d.estimation.bearings import predict_bearings, predict_bearings_jacobians, solve_bearings
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.landmarks import LandmarkMap, line_of_sight
from loc2d.sets.ellipsoid import Ellipsoid

if TYPE_CHECKING:
    from loc2d.estimation._association_grid import InitConfig


class Ordering(StrEnum):
    """The ordering constraint of the tree (`InitConfig.ordering`)."""

    MAP = "map"  # landmarks are met in cyclic map order when scanning CCW (the paper's assumption)
    NONE = "none"  # no ordering constraint (free-standing landmarks)


def bearing_bounds(
    pose: FloatArray, lm: FloatArray, radii: FloatArray, bound_alpha: float, cfg: InitConfig
) -> FloatArray:
    """Angular error bound e_i of each bearing at ``pose`` (δα + landmark bound + extras), rad."""
    d = np.linalg.norm(lm - pose[:2], axis=-1)
    ratio = (radii + cfg.bound_position_extra) / np.maximum(d, 1e-12)
    angle = np.where(ratio < 1.0, np.arcsin(np.minimum(ratio, 1.0)), np.pi)
    return np.asarray(angle + bound_alpha + cfg.bound_heading_extra)


def strip_intersect(c: FloatArray, p: FloatArray, a: FloatArray, b: float) -> tuple[FloatArray, FloatArray]:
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


def pose_set(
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
            c, shape = strip_intersect(c, shape, a[i] / e[i], float(r[i] / e[i]))
    centre = pose + c
    centre[2] = float(wrap_angle(centre[2]))
    return centre, 0.5 * (shape + shape.T)


@dataclass
class Search:
    """Mutable state of one interpretation-tree search."""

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
    # range–bearing scans: each bearing's point ρ (cos α, sin α) in the robot frame (NaN without a
    # range) and its tolerance (range bound + ρ·δα), for the range-consistency pruning
    q: FloatArray | None = None
    q_tol: FloatArray | None = None


def ranges_agree(s: Search, i: int, j: int, assign: list[int]) -> bool:
    """Range-consistency pruning: pairing bearing i with landmark j keeps, for every earlier ranged
    pairing (ii, jj), the measured distance |q_i − q_ii| within the tolerances of the landmarks'
    distance |L_j − L_jj| (a rigid motion keeps distances, whatever the posture)."""
    if s.q is None or s.q_tol is None or not math.isfinite(s.q[i, 0]):
        return True
    for ii in range(i):
        jj = assign[ii]
        if jj < 0 or not math.isfinite(s.q[ii, 0]):
            continue
        dq = math.hypot(s.q[i, 0] - s.q[ii, 0], s.q[i, 1] - s.q[ii, 1])
        dl = math.hypot(s.lm[j, 0] - s.lm[jj, 0], s.lm[j, 1] - s.lm[jj, 1])
        if abs(dq - dl) > s.q_tol[i] + s.q_tol[ii] + s.radii[j] + s.radii[jj]:
            return False
    return True


def ranges_fit(s: Search, idx: list[int], js: IntArray, pose: FloatArray, margin: float) -> bool:
    """Every ranged pairing's range matches the landmark's distance from ``pose`` within its tolerance
    plus ``margin`` (the posture's spread and the landmark bound)."""
    if s.q is None or s.q_tol is None:
        return True
    for i, j in zip(idx, js, strict=True):
        if math.isfinite(s.q[i, 0]):
            rho = math.hypot(s.q[i, 0], s.q[i, 1])
            if abs(rho - math.hypot(s.lm[j, 0] - pose[0], s.lm[j, 1] - pose[1])) > s.q_tol[i] + margin:
                return False
    return True


def position_spread(gain: FloatArray, e: FloatArray) -> float:
    """Bound on the position error ``|G_xy v|`` for bearing errors ``|v_i| ≤ e_i``, m."""
    return float(np.sum(np.hypot(gain[0], gain[1]) * e))


def leaf(s: Search, assign: list[int]) -> None:
    idx = [i for i, j in enumerate(assign) if j >= 0]
    k = len(idx)
    if k < s.cfg.min_pairings or k < s.best_k:
        return
    s.leaves += 1
    js = np.array([assign[i] for i in idx], dtype=np.intp)
    status, pose, gain, e, _pred, _width = run_hypothesis(s, assign, False)
    if status != HYP_OK:
        return
    lm_sel = s.lm[js]
    al_sel = s.alpha[idx]
    margin = position_spread(gain, e) + float(np.max(s.radii[js])) + s.cfg.bound_position_extra
    d = np.linalg.norm(lm_sel - pose[:2], axis=-1)
    if np.any(d > s.max_range + margin):
        return
    if not np.all(line_of_sight(pose[:2], lm_sel, s.walls, margin=margin)):
        return
    if not ranges_fit(s, idx, js, pose, margin):
        return
    r = np.abs(wrap_angle(al_sel - predict_bearings(pose, lm_sel)))
    vis_all = s.landmark_map.visible(pose[:2], max_range=s.max_range)
    unseen = int(np.count_nonzero(vis_all)) - int(np.count_nonzero(vis_all[js]))
    score = (k, -unseen, -float(np.sqrt(np.mean((r / e) ** 2))))
    if k > s.best_k:
        s.best_k = k
        s.best = []
    s.best.append((score, list(assign), pose))


def dfs(
    s: Search,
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
        leaf(s, assign)
        return
    ordered = s.cfg.ordering == Ordering.MAP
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
            if min(dev, TWO_PI - dev) > width[j]:
                continue
        if s.q is not None and not ranges_agree(s, i, j, assign):
            continue
        assign[i] = j
        used[j] = True
        new_gate = gate
        if k + 1 >= 3 and (gate is None or k + 1 <= 5):
            made = make_gate(s, assign[: i + 1])
            if made is False:
                assign[i] = -1
                used[j] = False
                continue
            if made is not None:
                new_gate = made
        dfs(s, i + 1, k + 1, assign, used, first if k > 0 else j, j, new_wrapped, new_gate, max_nulls)
        assign[i] = -1
        used[j] = False
        if s.aborted:
            return
    if (i + 1 - k) <= max_nulls:
        dfs(s, i + 1, k, assign, used, first, last, wrapped, gate, max_nulls)


def run_hypothesis(
    s: Search, assign: list[int], want_gate: bool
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
    s.params[H_WANT_GATE] = 1.0 if want_gate else 0.0
    status = hypothesis(
        s.lm[js],
        s.alpha[idx],
        s.radii[js],
        s.lm,
        s.radii,
        s.walls,
        s.prior_c,
        s.prior_p,
        s.params,
        (pose, gain, e, pred, width),
    )
    return int(status), pose, gain, e, pred, width


def make_gate(s: Search, assign: list[int]) -> tuple[FloatArray, FloatArray] | Literal[False] | None:
    """Predicted bearings of all landmarks from the tentative posture and their gate half-widths.

    Returns None when the pairings do not fix a posture yet, and False when the tentative posture
    violates the bounds, the prior or joint visibility.
    """
    status, _pose, _gain, _e, pred, width = run_hypothesis(s, assign, True)
    if status == HYP_UNDETERMINED:
        return None
    if status == HYP_REJECTED:
        return False
    return pred, width


def complete(s: Search, assign: IntArray, pose: FloatArray) -> tuple[IntArray, FloatArray]:
    """Pair bearings judged false with unused landmarks visible from the found posture, if they fit.

    Catches landmarks that the grid missed at occlusion edges. Keeps the ordering constraint.
    """
    out = assign.copy()
    for _ in range(2):
        sel = np.flatnonzero(out >= 0)
        js = out[sel]
        e = bearing_bounds(pose, s.lm[js], s.radii[js], s.bound_alpha, s.cfg)
        sol = solve_bearings(s.lm[js], s.alpha[sel], sigma_bearing=e, refine=3, min_conditioning=1e-6)
        if not sol:
            return out, pose
        pose = sol.pose
        gain = sol.jac_bearings
        margin = position_spread(gain, e) + float(np.max(s.radii)) + s.cfg.bound_position_extra
        vis = s.landmark_map.visible(pose[:2], max_range=s.max_range + margin, margin=margin)
        vis[js] = False
        free = np.flatnonzero(vis)
        nulls = np.flatnonzero(out < 0)
        if free.size == 0 or nulls.size == 0:
            return out, pose
        pred = predict_bearings(pose, s.lm[free])
        a_free, _ = predict_bearings_jacobians(pose, s.lm[free])
        e_free = bearing_bounds(pose, s.lm[free], s.radii[free], s.bound_alpha, s.cfg)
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
            if s.cfg.ordering == Ordering.MAP and not cyclic_increasing(trial[trial >= 0]):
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


def cyclic_increasing(seq: IntArray) -> bool:
    """Whether ``seq`` is strictly increasing up to one cyclic wrap."""
    if seq.size < 2:
        return True
    descents = int(np.count_nonzero(np.diff(seq) < 0)) + int(seq[-1] > seq[0] or seq[-1] == seq[0])
    return descents <= 1 and np.unique(seq).size == seq.size
