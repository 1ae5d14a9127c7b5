"""Compiled interpretation-tree search of the global line localization (no Python per node).

Private module; the typed front end is `loc2d.estimation.global_lines` (`global_localize`), which
documents the search. The tree (Hanebeck & Schmidt §3 step 2, after Drumheller 1987 and Grimson &
Lozano-Pérez): level 1 pairs a seed scan line with an oriented map line (segment and side), level 2
a second, non-parallel seed line; the pair's pose is solved in closed form and the rest of the scan's
lines are assigned best-first (least Mahalanobis distance among the gated map segments near the
line, or spurious), then the pose is refined by weighted least squares over all assignments.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from loc2d._kernels.angles import wrap_any
from loc2d._kernels.core import jit
from loc2d._typing import FloatArray, IntArray
from loc2d.estimation._global_lines_terms import (
    end_reach,
    invert3,
    line_terms,
    mahalanobis_line,
    normal_equations,
    oriented_r,
    overlap_below,
    overlap_surely_below,
    psi_sin_cos,
    refine_pose,
    robot_of_sensor,
    sensor_of,
    two_line_sensor_pose_cs,
)
from loc2d.estimation._line_ekf_kernel import LEN, P_COV_SCALE, P_VAR_MAP_PSI


class SearchStatus(IntEnum):
    """How `search_kernel` ended."""

    COMPLETE = 0  # every seed pair was searched
    BUDGET = 1  # the node budget ran out


STATUS_COMPLETE = int(SearchStatus.COMPLETE)
STATUS_BUDGET = int(SearchStatus.BUDGET)

#: Layout of the packed parameters of `search_kernel`.
(P_BUDGET, P_GATE1, P_GATE2, P_GATE3, P_LEN_TOL, P_OVERLAP_MIN, P_END_TOL, P_GN_ITER, P_HAS_PRIOR,
 P_CLUTTER, P_MIN_MATCHED) = range(11)  # fmt: skip
N_PARAMS = 11
#: Layout of the grid description: origin x, y, cell size, columns, rows.
G_X0, G_Y0, G_CELL, G_NX, G_NY = range(5)


@jit
def _cell_range(
    grid: FloatArray, cell_start: IntArray, x: float, y: float
) -> tuple[int, int]:  # pragma: no cover - compiled
    """Index range into the cell items of the grid cell holding (x, y); empty outside the grid."""
    cx = math.floor((x - grid[G_X0]) / grid[G_CELL])
    cy = math.floor((y - grid[G_Y0]) / grid[G_CELL])
    nx = int(grid[G_NX])
    if cx < 0 or cy < 0 or cx >= nx or cy >= int(grid[G_NY]):
        return 0, 0
    c = cy * nx + cx
    return cell_start[c], cell_start[c + 1]


@jit
def _line_score(
    mapd: FloatArray, mount: FloatArray, pose: FloatArray, match: IntArray, z_r: FloatArray,
    z_psi: FloatArray, z_cov: FloatArray, z_end: FloatArray, z_sc: FloatArray, ekf_params: FloatArray,
    gate2: float,
    clutter: float, drop: bool,
) -> tuple[float, int, int]:  # pragma: no cover - compiled
    """Σ over matched lines of ``−½ νᵀR⁻¹ν − ½ ln det(2πR) + ln(clutter)`` (the log-likelihood ratio
    of a line against a clutter line); with ``drop``, lines beyond the χ²₂ gate are unmatched first.
    Returns ``(score, n_matched, n_dropped)``."""
    xs, ys, ths, dxs, dys = sensor_of(pose, mount)
    score = 0.0
    n = 0
    dropped = 0
    for k in range(match.shape[0]):
        j = match[k]
        if j < 0:
            continue
        nr, npsi, _h0, _h1, _h2, rr, rp, pp = line_terms(mapd, j, k, xs, ys, ths, dxs, dys, z_r, z_psi,
                                                         z_cov, z_end, z_sc, ekf_params)  # fmt: skip
        det = rr * pp - rp * rp
        d2 = (pp * nr * nr - 2.0 * rp * nr * npsi + rr * npsi * npsi) / det if det > 0.0 else math.inf
        if drop and not d2 <= gate2:
            match[k] = -1
            dropped += 1
            continue
        score += -0.5 * d2 - 0.5 * math.log(4.0 * math.pi * math.pi * det) + clutter
        n += 1
    return score, n, dropped


@jit
def _store(
    pose: FloatArray, cov: FloatArray, score: float, n_matched: int, match: IntArray, n_hyp: int,
    hyp_pose: FloatArray, hyp_cov: FloatArray, hyp_score: FloatArray, hyp_nm: IntArray, hyp_match: IntArray,
) -> int:  # pragma: no cover - compiled
    """Keep a hypothesis (replacing the lowest-scored one when the table is full); new count."""
    slot = n_hyp
    if n_hyp >= hyp_score.shape[0]:
        slot = int(np.argmin(hyp_score))
        if hyp_score[slot] >= score:
            return n_hyp
    else:
        n_hyp += 1
    hyp_pose[slot] = pose
    hyp_cov[slot] = cov
    hyp_score[slot] = score
    hyp_nm[slot] = n_matched
    hyp_match[slot] = match
    return n_hyp


@jit
def _seen(hyp_match: IntArray, n_hyp: int, a: int, i: int, b: int, j: int) -> bool:  # pragma: no cover
    """Some kept hypothesis already pairs line a with segment i and line b with segment j."""
    for h in range(n_hyp):  # noqa: SIM110 - numba compiles the loop, not a generator
        if hyp_match[h, a] == i and hyp_match[h, b] == j:
            return True
    return False


@jit
def _prior_ok(pose: FloatArray, prior_mean: FloatArray, prior_cov: FloatArray, cov: FloatArray,
              gate3: float) -> bool:  # pragma: no cover - compiled
    """The pose lies within the χ²₃ gate of the prior (covariance prior + pose covariance)."""
    s = prior_cov + cov
    inv = np.empty((3, 3))
    if not invert3(s, inv):
        return False
    e = np.empty(3)
    e[0] = pose[0] - prior_mean[0]
    e[1] = pose[1] - prior_mean[1]
    e[2] = wrap_any(pose[2] - prior_mean[2])
    d2 = 0.0
    for u in range(3):
        for v in range(3):
            d2 += e[u] * inv[u, v] * e[v]
    return d2 <= gate3


@jit
def search_kernel(
    mapd: FloatArray, orient_phi: FloatArray, orient_cos: FloatArray, orient_sin: FloatArray,
    orient_seg: IntArray, orient_side: IntArray, grid: FloatArray, cell_start: IntArray, cell_items: IntArray,
    mount: FloatArray,
    z_r: FloatArray, z_psi: FloatArray, z_cov: FloatArray, z_end: FloatArray, z_len: FloatArray,
    use: IntArray, seeds: IntArray, prior_mean: FloatArray, prior_cov: FloatArray,
    params: FloatArray, ekf_params: FloatArray,
    hyp_pose: FloatArray, hyp_cov: FloatArray, hyp_score: FloatArray, hyp_nm: IntArray, hyp_match: IntArray,
) -> tuple[int, int, int]:  # pragma: no cover - compiled
    """Search the tree; fill the hypothesis table; return ``(n_hyp, nodes, SearchStatus)``.

    ``orient_phi`` (2M,) sorted oriented normal angles of the map lines (each segment once per
    side: `orient_seg`, `orient_side`), ``orient_cos``, ``orient_sin`` (2M,) their cos and sin
    (`cos_sin_into`); the grid (`G_X0` … `G_NY`) lists in ``cell_items``
    ``[cell_start[c], cell_start[c+1])`` the segments near cell c. ``use`` (n,) the scan lines
    to interpret, best first; ``seeds`` (P, 2) the seed line pairs, in order. A node is one
    tested pairing of a scan line with a map segment (level 1: oriented map line; level 2: seed
    pair with its closed-form pose; deeper: a gated candidate of a further line); the search stops
    before node ``budget + 1``. One function on purpose (~170 lines): the levels share the seed
    pose, its covariance and the node count, which numba cannot close over.
    """
    budget = int(params[P_BUDGET])
    gate1 = params[P_GATE1]
    gate2 = params[P_GATE2]
    gate3 = params[P_GATE3]
    len_tol = params[P_LEN_TOL]
    ov_min = params[P_OVERLAP_MIN]
    end_tol = params[P_END_TOL]
    n_iter = int(params[P_GN_ITER])
    has_prior = params[P_HAS_PRIOR] > 0.0
    clutter = params[P_CLUTTER]
    min_matched = int(params[P_MIN_MATCHED])
    scale = ekf_params[P_COV_SCALE]
    var_map_psi = ekf_params[P_VAR_MAP_PSI]
    n_or = orient_phi.shape[0]
    k_lines = z_r.shape[0]
    nodes = 0
    n_hyp = 0
    status = STATUS_COMPLETE
    match = np.full(k_lines, -1, dtype=np.int64)
    z_sc = psi_sin_cos(z_psi)
    pose = np.empty(3)
    p2 = np.empty((3, 3))
    cov = np.empty((3, 3))
    a_mat = np.empty((3, 3))
    g_vec = np.empty(3)
    for p in range(seeds.shape[0]):
        a = seeds[p, 0]
        b = seeds[p, 1]
        var_a = scale * (z_cov[a, 1, 1] + var_map_psi)
        var_b = scale * (z_cov[b, 1, 1] + var_map_psi)
        half = math.sqrt(gate1 * (var_a + var_b))
        cpa = math.cos(z_psi[a])  # for the cheap rotation of the pre-test (any accuracy will do)
        spa = math.sin(z_psi[a])
        reach_a = end_reach(z_end, a)
        reach_b = end_reach(z_end, b)
        for ea in range(n_or):
            if nodes >= budget:
                return n_hyp, nodes, STATUS_BUDGET
            nodes += 1
            i = orient_seg[ea]
            if z_len[a] > mapd[i, LEN] + len_tol:
                continue
            th_a = wrap_any(orient_phi[ea] - z_psi[a])
            if has_prior:
                dth = wrap_any(th_a - mount[2] - prior_mean[2])
                if dth * dth > gate1 * (prior_cov[2, 2] + var_a):
                    continue
            target = wrap_any(z_psi[b] + th_a)
            lo = target - half
            hi = target + half
            for part in range(2):
                if part == 0:
                    q0 = int(np.searchsorted(orient_phi, max(lo, -math.pi)))
                    q1 = int(np.searchsorted(orient_phi, min(hi, math.pi), side="right"))
                elif lo < -math.pi:
                    q0 = int(np.searchsorted(orient_phi, lo + 2.0 * math.pi))
                    q1 = n_or
                elif hi >= math.pi:
                    q0 = 0
                    q1 = int(np.searchsorted(orient_phi, hi - 2.0 * math.pi, side="right"))
                else:
                    break
                for eb in range(q0, q1):
                    j = orient_seg[eb]
                    if j == i:
                        continue
                    if nodes >= budget:
                        return n_hyp, nodes, STATUS_BUDGET
                    nodes += 1
                    if z_len[b] > mapd[j, LEN] + len_tol:
                        continue
                    xs, ys, ths, ok = two_line_sensor_pose_cs(
                        z_r[a], z_psi[a], var_a, z_r[b], z_psi[b], var_b,
                        oriented_r(mapd, i, orient_side[ea]), orient_phi[ea],
                        oriented_r(mapd, j, orient_side[eb]), orient_phi[eb],
                        orient_cos[ea], orient_sin[ea], orient_cos[eb], orient_sin[eb],
                    )  # fmt: skip
                    if not ok:
                        continue
                    # the intersection's position: both observed segments lie on their map segments;
                    # first without cos θs, sin θs (rotated by θa = φi − ψa instead, within the turn)
                    ca = orient_cos[ea] * cpa + orient_sin[ea] * spa
                    sa = orient_sin[ea] * cpa - orient_cos[ea] * spa
                    turn = wrap_any(ths - (orient_phi[ea] - z_psi[a]))
                    if overlap_surely_below(mapd, i, a, xs, ys, ca, sa, turn, z_end, end_tol, ov_min,
                                            z_len[a], reach_a):  # fmt: skip
                        continue
                    if overlap_surely_below(mapd, j, b, xs, ys, ca, sa, turn, z_end, end_tol, ov_min,
                                            z_len[b], reach_b):  # fmt: skip
                        continue
                    ct = math.cos(ths)
                    st = math.sin(ths)
                    if overlap_below(mapd, i, a, xs, ys, ct, st, z_end, end_tol, ov_min, z_len[a]):
                        continue
                    if overlap_below(mapd, j, b, xs, ys, ct, st, z_end, end_tol, ov_min, z_len[b]):
                        continue
                    if p > 0 and _seen(hyp_match, n_hyp, a, i, b, j):
                        continue
                    robot_of_sensor(xs, ys, ths, mount, pose)
                    match[:] = -1
                    match[a] = i
                    match[b] = j
                    normal_equations(mapd, mount, pose, match, z_r, z_psi, z_cov, z_end, z_sc, ekf_params,
                                     a_mat, g_vec)  # fmt: skip
                    if not invert3(a_mat, p2):
                        continue
                    if has_prior and not _prior_ok(pose, prior_mean, prior_cov, p2, gate3):
                        continue
                    # deeper levels: each further line to its best gated segment near it, or spurious
                    xs, ys, ths, dxs, dys = sensor_of(pose, mount)
                    cs = math.cos(ths)
                    ss = math.sin(ths)
                    for u in range(use.shape[0]):
                        c = use[u]
                        if c in (a, b):
                            continue
                        mx = 0.5 * (z_end[c, 0, 0] + z_end[c, 1, 0])
                        my = 0.5 * (z_end[c, 0, 1] + z_end[c, 1, 1])
                        c0, c1 = _cell_range(grid, cell_start, xs + cs * mx - ss * my, ys + ss * mx + cs * my)
                        best = gate2
                        for q in range(c0, c1):
                            if nodes >= budget:
                                status = STATUS_BUDGET
                                break
                            nodes += 1
                            jj = cell_items[q]
                            if z_len[c] > mapd[jj, LEN] + len_tol:
                                continue
                            if overlap_below(mapd, jj, c, xs, ys, cs, ss, z_end, end_tol, ov_min, z_len[c]):
                                continue
                            nr, npsi, h0, h1, h2, rr, rp, pp = line_terms(
                                mapd, jj, c, xs, ys, ths, dxs, dys, z_r, z_psi, z_cov, z_end, z_sc, ekf_params
                            )
                            d2, _det = mahalanobis_line(nr, npsi, h0, h1, h2, rr, rp, pp, p2)
                            if d2 <= best:
                                best = d2
                                match[c] = jj
                    # weighted least squares over all assignments; drop lines it leaves outside the gate
                    for _rep in range(2):
                        refine_pose(mapd, mount, pose, match, z_r, z_psi, z_cov, z_end, z_sc, ekf_params,
                                    n_iter, cov)  # fmt: skip
                        score, n_m, dropped = _line_score(mapd, mount, pose, match, z_r, z_psi, z_cov, z_end,
                                                          z_sc, ekf_params, gate2, clutter, True)  # fmt: skip
                        if dropped == 0:
                            break
                    _c, ok = refine_pose(mapd, mount, pose, match, z_r, z_psi, z_cov, z_end, z_sc, ekf_params,
                                         1, cov)  # fmt: skip
                    if ok and n_m >= min_matched:
                        score, n_m, _d = _line_score(mapd, mount, pose, match, z_r, z_psi, z_cov, z_end,
                                                     z_sc, ekf_params, gate2, clutter, False)  # fmt: skip
                        n_hyp = _store(pose, cov, score, n_m, match, n_hyp,
                                       hyp_pose, hyp_cov, hyp_score, hyp_nm, hyp_match)  # fmt: skip
                    if status != STATUS_COMPLETE:
                        return n_hyp, nodes, status
    return n_hyp, nodes, status


@jit
def merge_kernel(
    order: IntArray, poses: FloatArray, dist: float, angle: float, keep: IntArray
) -> int:  # pragma: no cover - compiled
    """Greedy merge of duplicates: walk ``order`` (best first) and keep a pose unless a kept one lies
    within ``dist`` [m] and ``angle`` [rad] of it; the kept indices go to ``keep``; returns their count."""
    n_keep = 0
    for u in range(order.shape[0]):
        h = order[u]
        dup = False
        for v in range(n_keep):
            g = keep[v]
            if (math.hypot(poses[h, 0] - poses[g, 0], poses[h, 1] - poses[g, 1]) <= dist
                    and abs(wrap_any(poses[h, 2] - poses[g, 2])) <= angle):  # fmt: skip
                dup = True
                break
        if not dup:
            keep[n_keep] = h
            n_keep += 1
            if n_keep >= keep.shape[0]:
                break
    return n_keep
