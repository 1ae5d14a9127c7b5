"""Global localization on a line map: an interpretation tree over scan-line ↔ map-segment pairings.

Hanebeck & Schmidt §3 (step 2: an interpretation tree, after Drumheller 1987, with the "least bad
data" rule of Grimson & Lozano-Pérez 1985 and a closed-form tentative pose) applied to the line
features of Teslić et al. 2010 (normal-form lines (r, ψ) with covariances, eq. (4) model):

1. The scan's usable lines (fit ok, at least ``min_line_length``) are ordered longest first. Seed
   pairs are formed from the longest of them, non-parallel (``min_pair_angle``).
2. Level 1 pairs the first seed line with every oriented map line (segment, side) that is not
   shorter than it beyond noise (``length_tolerance``); that fixes the heading. Level 2 pairs the
   second seed line with the map lines whose angle to the first agrees within the χ²₁ gate of the
   lines' ψ covariances (a binary search over the sorted oriented angles). The pair's pose is
   solved in closed form (`two_line_pose`); the position of the lines' intersection relative to
   both segments is checked by placing the observed segments on the map (``overlap_min``).
3. Deeper levels: each further line goes to the map segment near it (a grid index) that it lies
   on (``overlap_min``), not longer beyond noise, with the least Mahalanobis distance under the
   pair pose's covariance within the χ²₂ gate; or it is spurious. The gate is the pairwise
   constraints with both seed lines taken jointly (the angle to them, for parallel lines the
   distance between them): tested one pair at a time with the map's stated line uncertainty they
   rejected the right pairing for 2.7 % of the Intel scans' line pairs (a built map's short
   segments are off by several degrees), the joint gate with the pose's covariance does not.
4. Weighted least squares (Gauss–Newton on the line EKF's (r, ψ) model, the same measurement
   function, Jacobian and line covariances as `loc2d.estimation.line_ekf.correct`) over all pairings
   gives the pose and its covariance (Σ HᵀR⁻¹H)⁻¹; lines it leaves outside the gate are dropped.
5. The distinct poses with the best line scores are verified against the whole scan by ray
   casting (`loc2d.sensors.lrf.cast_ranges`): the fraction of returned beams the map explains and
   the fraction that pass through a wall. They are ranked by score = Σ line log-likelihood ratios
   + ``weight_explained`` · explained − ``weight_through`` · through, and the ``top_k`` distinct poses
   are returned.

A node is one tested pairing; the search stops at ``budget`` nodes and reports the nodes used. A
``prior`` (Gaussian robot pose) gates the heading at level 1 and the pose at level 2 (χ²₃). The
search itself is one compiled kernel (`loc2d.estimation._global_lines_kernel`).
"""

from __future__ import annotations

import hashlib
import math
import time
import weakref
from dataclasses import dataclass

import numpy as np

from loc2d._kernels.core import readonly
from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation._global_lines_kernel import (
    G_CELL,
    G_NX,
    G_NY,
    G_X0,
    G_Y0,
    N_PARAMS,
    P_BUDGET,
    P_CLUTTER,
    P_END_TOL,
    P_GATE1,
    P_GATE2,
    P_GATE3,
    P_GN_ITER,
    P_HAS_PRIOR,
    P_LEN_TOL,
    P_MIN_MATCHED,
    P_OVERLAP_MIN,
    SearchStatus,
    merge_kernel,
    search_kernel,
)
from loc2d.estimation._global_lines_terms import (
    cos_sin_into,
    normal_equations,
    robot_of_sensor,
    sensor_of,
    two_line_sensor_pose,
)
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.global_lines_config import (
    FailureReason,
    GlobalConfig,
    GlobalFailure,
    GlobalResult,
    Hypothesis,
    SearchStats,
)
from loc2d.estimation.global_lines_verify import verify_poses
from loc2d.estimation.line_ekf import LineEkfModel
from loc2d.estimation.line_matching import LinesLike, line_arrays
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.linemap import LineMap

__all__ = [
    "FailureReason",
    "GlobalConfig",
    "GlobalFailure",
    "GlobalResult",
    "Hypothesis",
    "global_localize",
    "line_residuals",
    "two_line_pose",
]


@dataclass(frozen=True, eq=False)
class _MapIndex:
    """The map prepared for the search: oriented lines sorted by angle, a grid of nearby segments."""

    orient_phi: FloatArray
    orient_cos: FloatArray
    orient_sin: FloatArray
    orient_seg: IntArray
    orient_side: IntArray
    grid: FloatArray
    cell_start: IntArray
    cell_items: IntArray


_INDEX: weakref.WeakKeyDictionary[LineEkfModel, dict[tuple[float, float], _MapIndex]] = (
    weakref.WeakKeyDictionary()
)
_MODELS: weakref.WeakKeyDictionary[LineMap, LineEkfModel] = weakref.WeakKeyDictionary()
#: Map indices by (digest of the segments and their ψ, cell, margin), the 8 latest maps.
_BY_MAP: dict[tuple[bytes, float, float], _MapIndex] = {}


def _build_index(model: LineEkfModel, cell: float, margin: float) -> _MapIndex:
    m = len(model)
    phi = wrap_angle(np.concatenate([model.psi, model.psi + np.pi]))
    seg = np.concatenate([np.arange(m), np.arange(m)])
    side = np.concatenate([np.zeros(m, dtype=np.int64), np.ones(m, dtype=np.int64)])
    order = np.argsort(phi, kind="stable")
    s = model.segments
    lo = s.min(axis=1) - margin  # (M, 2)
    hi = s.max(axis=1) + margin
    x0, y0 = lo.min(axis=0)
    nx = max(math.ceil((hi[:, 0].max() - x0) / cell), 1)
    ny = max(math.ceil((hi[:, 1].max() - y0) / cell), 1)
    cells: list[list[int]] = [[] for _ in range(nx * ny)]
    ix0 = np.floor((lo - (x0, y0)) / cell).astype(int)
    ix1 = np.minimum(np.floor((hi - (x0, y0)) / cell).astype(int), (nx - 1, ny - 1))
    for j in range(m):
        a = s[j, 0]
        d = s[j, 1] - a
        length = float(np.hypot(*d))
        for cy in range(ix0[j, 1], ix1[j, 1] + 1):
            for cx in range(ix0[j, 0], ix1[j, 0] + 1):
                # keep the cell when the segment passes within margin of the cell's square
                c = np.array([x0 + (cx + 0.5) * cell, y0 + (cy + 0.5) * cell])
                t = min(max(float((c - a) @ d) / (length * length), 0.0), 1.0)
                if np.hypot(*(a + t * d - c)) <= margin + 0.7072 * cell:
                    cells[cy * nx + cx].append(j)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    start[1:] = np.cumsum([len(c) for c in cells])
    items = np.array([j for c in cells for j in c], dtype=np.int64)
    grid = np.zeros(5)
    grid[G_X0], grid[G_Y0], grid[G_CELL], grid[G_NX], grid[G_NY] = x0, y0, cell, nx, ny
    phi_sorted = np.ascontiguousarray(phi[order])
    cos_phi, sin_phi = np.empty_like(phi_sorted), np.empty_like(phi_sorted)
    cos_sin_into(phi_sorted, cos_phi, sin_phi)  # the kernel's own cos and sin, bit for bit
    arrays = [np.ascontiguousarray(a) for a in (phi_sorted, cos_phi, sin_phi, seg[order].astype(np.int64),
                                                side[order], grid, start, items)]  # fmt: skip
    for a in arrays:
        a.setflags(write=False)
    return _MapIndex(*arrays)


def _index(model: LineEkfModel, cfg: GlobalConfig) -> _MapIndex:
    """The map index of ``model`` (built once per map and grid: models of the same segments, e.g. a
    fresh localizer per run on one map, share it)."""
    per_model = _INDEX.setdefault(model, {})
    key = (cfg.grid_cell, cfg.grid_margin)
    if key not in per_model:
        h = hashlib.blake2b(np.ascontiguousarray(model.segments).tobytes(), digest_size=16)
        h.update(np.ascontiguousarray(model.psi).tobytes())
        digest = h.digest()
        shared = (digest, *key)
        if shared not in _BY_MAP:
            if len(_BY_MAP) >= 8:
                _BY_MAP.pop(next(iter(_BY_MAP)))
            _BY_MAP[shared] = _build_index(model, cfg.grid_cell, cfg.grid_margin)
        per_model[key] = _BY_MAP[shared]
    return per_model[key]


def as_model(line_map: LineMap | LineEkfModel, mounting_pose: ArrayLike | None = None) -> LineEkfModel:
    """The line EKF model the search uses: ``line_map`` itself, or one built for a `LineMap` (an exact
    map, the default `LineEkfConfig`, the scanner at ``mounting_pose``, default the robot's origin)."""
    if isinstance(line_map, LineEkfModel):
        if mounting_pose is not None:
            raise InputError("mounting_pose: given by the LineEkfModel; pass a LineMap to set it")
        return line_map
    if not isinstance(line_map, LineMap):
        raise InputError(f"line_map must be a LineMap or a LineEkfModel, got {type(line_map).__name__}")
    if mounting_pose is None:
        model = _MODELS.get(line_map)
        if model is None:
            model = _MODELS[line_map] = LineEkfModel.create(line_map)
        return model
    return LineEkfModel.create(line_map, mounting_pose=mounting_pose)


def _params(cfg: GlobalConfig, has_prior: bool) -> FloatArray:
    p = np.zeros(N_PARAMS)
    p[P_BUDGET] = cfg.budget
    p[P_GATE1] = cfg.gate(1)
    p[P_GATE2] = cfg.gate(2)
    p[P_GATE3] = cfg.gate(3)
    p[P_LEN_TOL] = cfg.length_tolerance
    p[P_OVERLAP_MIN] = cfg.overlap_min
    p[P_END_TOL] = cfg.end_tolerance
    p[P_GN_ITER] = cfg.gn_iterations
    p[P_HAS_PRIOR] = 1.0 if has_prior else 0.0
    p[P_CLUTTER] = math.log(2.0 * math.pi * cfg.clutter_range)
    p[P_MIN_MATCHED] = cfg.min_matched
    return p


def _seed_pairs(
    psi: FloatArray, use: IntArray, lengths: FloatArray, priority: FloatArray, cfg: GlobalConfig
) -> IntArray:
    """Non-parallel pairs of lines of at least ``min_seed_length``, (P, 2): ranked by the larger
    ``priority`` of the two, then by the shorter line of the pair (the longer first in each pair),
    each line in at most ``n_seed_lines`` pairs."""
    cand = [int(k) for k in use if lengths[k] >= cfg.min_seed_length]
    pairs = []
    for u in range(len(cand)):
        for v in range(u + 1, len(cand)):
            if abs(math.sin(psi[cand[u]] - psi[cand[v]])) >= math.sin(cfg.min_pair_angle):
                rank = max(float(priority[cand[u]]), float(priority[cand[v]]))
                pairs.append((rank, v, u, cand[u], cand[v]))
    pairs.sort()
    count: dict[int, int] = {}
    out = []
    for *_rank, a, b in pairs:
        if count.get(a, 0) < cfg.n_seed_lines and count.get(b, 0) < cfg.n_seed_lines:
            out.append((a, b))
            count[a] = count.get(a, 0) + 1
            count[b] = count.get(b, 0) + 1
        if len(out) >= cfg.max_seed_pairs:
            break
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def _check_prior(prior: Gaussian | None, model: LineEkfModel, cfg: GlobalConfig) -> str | None:
    """Validate the prior; a sentence when its mean lies outside the map's box (None otherwise)."""
    if prior is None:
        return None
    mean = np.asarray(prior.mean, dtype=np.float64)
    cov = np.asarray(prior.cov, dtype=np.float64)
    finite = bool(np.all(np.isfinite(mean)) and np.all(np.isfinite(cov)))
    if mean.shape != (3,) or cov.shape != (3, 3) or not finite:
        raise InputError("prior must be a finite pose (3,) with covariance (3, 3)")
    if not (np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)):
        raise InputError("prior covariance must be symmetric positive definite")
    if len(model) == 0:
        return None
    lo = model.segments.reshape(-1, 2).min(axis=0) - cfg.bounds_margin
    hi = model.segments.reshape(-1, 2).max(axis=0) + cfg.bounds_margin
    if np.any(mean[:2] < lo) or np.any(mean[:2] > hi):
        return (f"prior position ({mean[0]:.2f}, {mean[1]:.2f}) is outside the map's box "
                f"[{lo[0]:.2f}, {hi[0]:.2f}] x [{lo[1]:.2f}, {hi[1]:.2f}]")  # fmt: skip
    return None


def global_localize(
    lines: LinesLike,
    line_map: LineMap | LineEkfModel,
    *,
    config: GlobalConfig | None = None,
    scan: tuple[ArrayLike, ArrayLike] | None = None,
    prior: Gaussian | None = None,
    mounting_pose: ArrayLike | None = None,
    seed_priority: ArrayLike | None = None,
) -> GlobalResult | GlobalFailure:
    """The robot's pose from one scan's lines and a line map, without an initial pose.

    Parameters
    ----------
    lines : ExtractedLines (or any `LinesLike`)
        The scan's lines in the sensor frame (`loc2d.features.extract_lines`), K of them.
    line_map : LineMap or LineEkfModel
        The map; a `LineEkfModel` also brings the scanner's mounting pose, the map's line
        uncertainty and the line-covariance scale the filter uses (`LineEkfConfig`).
    config : GlobalConfig
    scan : (ranges (n,), angles (n,)), optional
        The scan itself (sensor frame, no-return ``inf``, angles evenly spaced) for verification;
        without it the hypotheses are ranked by their lines alone.
    prior : Gaussian, optional
        A robot pose (3,) with covariance (3, 3) that gates the search.
    mounting_pose : (3,), optional
        The scanner in the robot frame, with a `LineMap` only (default the origin).
    seed_priority : (K,), optional
        Seed pairs come from the lines of the smallest values first (a window passes each line's
        scan age: the newest scan's lines, free of odometry error, seed first); default all equal.

    Returns
    -------
    GlobalResult
        Up to ``top_k`` distinct hypotheses, best first, with the search's node count and time.
    GlobalFailure
        Falsy, with a `FailureReason`: no lines, map empty, no consistent pair, budget exhausted
        with nothing, all fail verification, prior outside the map.
    """
    t0 = time.perf_counter()
    cfg = GlobalConfig() if config is None else config
    if not isinstance(cfg, GlobalConfig):
        raise InputError(f"config must be a GlobalConfig, got {type(cfg).__name__}")
    model = as_model(line_map, mounting_pose)
    outside = _check_prior(prior, model, cfg)
    if outside is not None:
        return GlobalFailure(FailureReason.PRIOR_OUTSIDE_MAP, outside)
    if len(model) == 0:
        return GlobalFailure(FailureReason.MAP_EMPTY, "the map has no segments")
    z_r, z_psi, z_cov, z_ok, z_end = line_arrays(lines)
    k = z_r.shape[0]
    lengths, use = _usable(z_r, z_psi, z_cov, z_ok, z_end, cfg)
    if use.size < 2:
        return GlobalFailure(FailureReason.NO_LINES, f"{use.size} usable line(s) of {k}: a pose needs two")
    prio = np.zeros(k) if seed_priority is None else np.asarray(seed_priority, dtype=np.float64).reshape(-1)
    if prio.shape != (k,):
        raise InputError(f"seed_priority must have one value per line ({k}), got {prio.shape}")
    seeds = _seed_pairs(z_psi, use, lengths, prio, cfg)
    if seeds.shape[0] == 0:
        return GlobalFailure(FailureReason.NO_PAIR, "no two non-parallel lines long enough to seed the "
                             "search (a corridor?): try a window of scans")  # fmt: skip
    idx = _index(model, cfg)
    if prior is None:
        prior_mean, prior_cov = np.zeros(3), np.eye(3)
    else:
        prior_mean = np.asarray(prior.mean, dtype=np.float64)
        prior_cov = np.asarray(prior.cov, dtype=np.float64)
    table = _empty_table(cfg.max_hypotheses, k)
    n_hyp, nodes, status = search_kernel(
        model.map_table, idx.orient_phi, idx.orient_cos, idx.orient_sin, idx.orient_seg, idx.orient_side,
        idx.grid, idx.cell_start, idx.cell_items, model.mounting_pose, z_r, z_psi, z_cov, z_end,
        readonly(lengths), use, seeds,
        readonly(np.ascontiguousarray(prior_mean)), readonly(np.ascontiguousarray(prior_cov)),
        readonly(_params(cfg, prior is not None)), model.params, *table,
    )  # fmt: skip
    exhausted = status == SearchStatus.BUDGET

    def stats(n_verified: int) -> SearchStats:
        return SearchStats(int(nodes), cfg.budget, bool(exhausted), time.perf_counter() - t0,
                           int(seeds.shape[0]), int(n_hyp), n_verified)  # fmt: skip

    if n_hyp == 0:
        if exhausted:
            return GlobalFailure(FailureReason.BUDGET, f"{nodes} nodes searched, no hypothesis", stats(0))
        return GlobalFailure(FailureReason.NO_PAIR, "no map pair is consistent with the seed lines", stats(0))
    hyps = _hypotheses(_distinct(n_hyp, table[0], table[2], cfg), *table, model, cfg, scan)
    passed = [h for h in hyps if not (h.explained < cfg.min_explained or h.through > cfg.max_through)]
    passed.sort(key=lambda h: -h.score)
    if not passed:
        hyps.sort(key=lambda h: -h.score)
        return GlobalFailure(FailureReason.VERIFICATION, f"none of {len(hyps)} distinct poses explains the "
                             f"scan (min_explained {cfg.min_explained}, max_through {cfg.max_through})",
                             stats(len(hyps)), tuple(hyps[: cfg.top_k]))  # fmt: skip
    return GlobalResult(tuple(passed[: cfg.top_k]), stats(len(hyps)))


def _empty_table(rows: int, k: int) -> tuple[FloatArray, FloatArray, FloatArray, IntArray, IntArray]:
    """The kernel's hypothesis table: poses (H, 3), covariances (H, 3, 3), line scores (H,), matched
    counts (H,), the map segment of each line (H, K)."""
    counts = np.zeros(rows, dtype=np.int64)
    return (np.zeros((rows, 3)), np.zeros((rows, 3, 3)), np.full(rows, -np.inf), counts,
            np.full((rows, k), -1, dtype=np.int64))  # fmt: skip


def _usable(
    z_r: FloatArray, z_psi: FloatArray, z_cov: FloatArray, z_ok: BoolArray, z_end: FloatArray,
    cfg: GlobalConfig,
) -> tuple[FloatArray, IntArray]:
    """Each line's length (K,) and the usable lines (finite, fit ok, ``min_line_length``), longest first."""
    d = z_end[:, 1] - z_end[:, 0]
    lengths = np.hypot(d[:, 0], d[:, 1])
    good = z_ok & np.isfinite(z_r) & np.isfinite(z_psi) & np.all(np.isfinite(z_cov), axis=(1, 2))
    good &= np.all(np.isfinite(z_end), axis=(1, 2)) & (lengths >= cfg.min_line_length)
    use = np.flatnonzero(good)
    return lengths, use[np.argsort(-lengths[use], kind="stable")].astype(np.int64)


def _distinct(n_hyp: int, hyp_pose: FloatArray, hyp_score: FloatArray, cfg: GlobalConfig) -> IntArray:
    """Rows of the ``max_verify`` best distinct poses by line score (duplicates merged into the best)."""
    order = np.argsort(-hyp_score[:n_hyp], kind="stable").astype(np.int64)
    keep = np.empty(cfg.max_verify, dtype=np.int64)
    n_keep = merge_kernel(order, hyp_pose, cfg.merge_distance, cfg.merge_angle, keep)
    return keep[:n_keep]


def _hypotheses(
    sel: IntArray, hyp_pose: FloatArray, hyp_cov: FloatArray, hyp_score: FloatArray, hyp_nm: IntArray,
    hyp_match: IntArray, model: LineEkfModel, cfg: GlobalConfig, scan: tuple[ArrayLike, ArrayLike] | None,
) -> list[Hypothesis]:
    """The selected table rows as `Hypothesis` values, verified against ``scan`` when given."""
    poses = hyp_pose[sel]
    if scan is None:
        explained = np.full(sel.size, np.nan)
        through = np.full(sel.size, np.nan)
        extra = np.zeros(sel.size)
    else:
        explained, through = verify_poses(scan, model, poses, cfg)
        extra = cfg.weight_explained * explained - cfg.weight_through * through
    out = []
    for u, h in enumerate(sel.tolist()):
        line_score = float(hyp_score[h])
        score = line_score + float(extra[u])
        out.append(Hypothesis(poses[u].copy(), hyp_cov[h].copy(), score, line_score, float(explained[u]),
                              float(through[u]), int(hyp_nm[h]), hyp_match[h].copy()))  # fmt: skip
    return out


def two_line_pose(
    observed: ArrayLike, observed_cov_psi: ArrayLike, map_lines: ArrayLike, sides: ArrayLike,
    mounting_pose: ArrayLike = (0.0, 0.0, 0.0),
) -> FloatArray | None:
    """The robot pose (3,) from two non-parallel line correspondences, in closed form.

    ``observed`` (2, 2): (r, ψ) of two lines in the sensor frame; ``observed_cov_psi`` (2,): their ψ
    variances (weights of the heading average); ``map_lines`` (2, 2): (r, ψ) of their map lines in the
    world; ``sides`` (2,) of 0/1: 1 when the sensor lies on the negative side of the map line (then the
    observed normal is the map's turned by π, Teslić eq. (4)). None when the map lines are parallel.
    """
    z = np.asarray(observed, dtype=np.float64).reshape(2, 2)
    var = np.asarray(observed_cov_psi, dtype=np.float64).reshape(2)
    mp = np.asarray(map_lines, dtype=np.float64).reshape(2, 2)
    sd = np.asarray(sides).astype(int).reshape(2)
    mount = np.asarray(mounting_pose, dtype=np.float64).reshape(3)
    sgn = 1.0 - 2.0 * sd
    phi = wrap_angle(mp[:, 1] + np.pi * sd)
    xs, ys, ths, ok = two_line_sensor_pose(
        float(z[0, 0]), float(z[0, 1]), float(var[0]), float(z[1, 0]), float(z[1, 1]), float(var[1]),
        float(sgn[0] * mp[0, 0]), float(phi[0]), float(sgn[1] * mp[1, 0]), float(phi[1]),
    )
    if not ok:
        return None
    out = np.empty(3)
    robot_of_sensor(xs, ys, ths, mount, out)
    return out


def line_residuals(
    pose: ArrayLike, lines: LinesLike, line_map: LineMap | LineEkfModel, matches: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The weighted least squares terms at a robot pose (3,): the stacked innovations ν (2n,),
    the Jacobian ∂h/∂pose (2n, 3) (ν = z − h) and the information Σ HᵀR⁻¹H (3, 3) over the lines with
    ``matches[k] ≥ 0`` (the map segment of line k), as the search's Gauss–Newton sees them."""
    from loc2d.estimation._global_lines_terms import line_terms, psi_sin_cos

    model = as_model(line_map)
    x = np.asarray(pose, dtype=np.float64).reshape(3)
    z_r, z_psi, z_cov, _ok, z_end = line_arrays(lines)
    m = np.asarray(matches, dtype=np.int64).reshape(z_r.shape[0])
    if np.any(m >= len(model)):
        raise InputError("matches: a map segment index is out of range")
    xs, ys, ths, dxs, dys = sensor_of(x, model.mounting_pose)
    z_sc = psi_sin_cos(z_psi)
    nu, jac = [], []
    for k in np.flatnonzero(m >= 0).tolist():
        nr, npsi, h0, h1, h2, _rr, _rp, _pp = line_terms(model.map_table, int(m[k]), k, xs, ys, ths, dxs,
                                                       dys, z_r, z_psi, z_cov, z_end, z_sc,
                                                       model.params)  # fmt: skip
        nu += [nr, npsi]
        jac += [[h0, h1, h2], [0.0, 0.0, -1.0]]
    a = np.empty((3, 3))
    g = np.empty(3)
    normal_equations(model.map_table, model.mounting_pose, x, m, z_r, z_psi, z_cov, z_end, z_sc, model.params,
                     a, g)  # fmt: skip
    return np.array(nu), np.array(jac).reshape(-1, 3), a
