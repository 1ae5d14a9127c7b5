"""Initial poses from a window of range–bearing measurements to indistinguishable landmarks, by
pairwise range consistency (the interpretation tree's pruning with ranges: a pairing of two
measurements with two landmarks survives only if the measured distance between the two points
matches the landmarks' distance).

Each measurement k (bearing β_k, range ρ_k, taken at the odometry pose rel_k of the window start's
frame) is a point ``q_k = rel_k ⊕ ρ_k (cos β_k, sin β_k)`` in that frame. For every pair (a, b) of
points at least ``min_separation`` apart and every ordered landmark pair (i, j) with
``| |L_i − L_j| − |q_a − q_b| | ≤ tol_ab`` (3 σ of the two points plus the odometry drift), the rigid
transform taking (q_a, q_b) onto (L_i, L_j) is a candidate window-start pose. A candidate scores the
number of measurements that some landmark explains within the gates (bearing and range); the best
candidates are re-fitted by the weighted 2-D registration of their explained points (closed form,
`loc2d.estimation.range_bearings` without its refinement) and returned as distinct modes, best first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle

__all__ = ["RangeVoteConfig", "range_window_modes"]


@dataclass(frozen=True)
class RangeVoteConfig:
    """Settings of `range_window_modes` (metres, radians).

    sigma_bearing : bearing noise; sigma_range, sigma_range_relative : σ_ρ = sigma_range +
        sigma_range_relative · ρ.
    drift : odometry drift allowed over the window [m] (added to the distance test and the gates).
    min_separation : the two points of a candidate pair are at least this far apart [m].
    cell : measured points within one cell of this pitch [m] stand for one object in the pairs.
    max_pairs : at most this many pairs of such objects (the most separated) make candidates.
    gate_sigmas : a measurement is explained when its bearing and range both lie within this many σ of
        a landmark's prediction (the bearing σ widened by the drift seen at that range).
    min_explained : a mode explains at least this many measurements.
    min_landmarks : ... and at least this many distinct landmarks (repeated sightings of one point —
        a parked robot explained as a landmark — do not make a pose: a range–bearing pose needs two
        distinct points; 3 would also check it, but rejects the true pose of a window that saw only two
        landmark groups).
    min_fraction : modes down to this fraction of the best score are returned.
    separation, separation_heading : modes closer than this in position [m] and heading [rad] are one.
    """

    sigma_bearing: float = 0.02
    sigma_range: float = 0.05
    sigma_range_relative: float = 0.03
    drift: float = 0.05
    min_separation: float = 0.15
    cell: float = 0.2
    max_pairs: int = 400
    gate_sigmas: float = 3.0
    min_explained: int = 4
    min_landmarks: int = 2
    min_fraction: float = 0.6
    separation: float = 0.5
    separation_heading: float = 0.3

    def __post_init__(self) -> None:
        pos = (self.sigma_bearing, self.sigma_range, self.min_separation, self.gate_sigmas,
               self.separation, self.separation_heading)  # fmt: skip
        if not all(math.isfinite(v) and v > 0 for v in (*pos, self.cell)):
            raise InputError("range vote sigmas, min_separation, gate_sigmas and separations must be > 0")
        if not (self.sigma_range_relative >= 0 and self.drift >= 0 and 0 < self.min_fraction <= 1):
            raise InputError("range vote sigma_range_relative and drift must be ≥ 0, min_fraction in (0, 1]")
        if self.max_pairs < 1 or self.min_explained < 2 or self.min_landmarks < 1:
            raise InputError("range vote max_pairs and min_landmarks must be ≥ 1 and min_explained ≥ 2")


def _points(bearings: FloatArray, ranges: FloatArray, rel: FloatArray) -> FloatArray:
    """The measured points (K, 2) in the window start's frame."""
    th = rel[:, 2] + bearings
    out: FloatArray = rel[:, :2] + ranges[:, None] * np.stack([np.cos(th), np.sin(th)], axis=-1)
    return out


def _transforms(qa: FloatArray, qb: FloatArray, la: FloatArray, lb: FloatArray) -> FloatArray:
    """Poses (C, 3) taking the points qa, qb (C, 2) onto la, lb (C, 2) (rotation from the directions,
    translation through the midpoints)."""
    dq = qb - qa
    dl = lb - la
    psi = np.arctan2(dl[:, 1], dl[:, 0]) - np.arctan2(dq[:, 1], dq[:, 0])
    c, s = np.cos(psi), np.sin(psi)
    mq = 0.5 * (qa + qb)
    ml = 0.5 * (la + lb)
    tx = ml[:, 0] - (c * mq[:, 0] - s * mq[:, 1])
    ty = ml[:, 1] - (s * mq[:, 0] + c * mq[:, 1])
    return np.stack([tx, ty, wrap_angle(psi)], axis=-1)


def _explained(poses: FloatArray, bearings: FloatArray, ranges: FloatArray, rel: FloatArray,
               landmarks: FloatArray, cfg: RangeVoteConfig) -> tuple[FloatArray, IntArray]:  # fmt: skip
    """Per candidate (C,) the soft count of explained measurements (each counts 1 − d²/g², d² its
    normalised squared distance to the nearest landmark's prediction, g the gate), and per candidate
    and measurement (C, K) the explaining landmark or −1."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    cam_x = poses[:, 0:1] + c * rel[None, :, 0] - s * rel[None, :, 1]  # (C, K)
    cam_y = poses[:, 1:2] + s * rel[None, :, 0] + c * rel[None, :, 1]
    cam_h = poses[:, 2:3] + rel[None, :, 2]
    dx = landmarks[None, None, :, 0] - cam_x[..., None]  # (C, K, M)
    dy = landmarks[None, None, :, 1] - cam_y[..., None]
    rho = np.hypot(dx, dy)
    db = wrap_angle(np.arctan2(dy, dx) - cam_h[..., None] - bearings[None, :, None])
    sb = np.hypot(cfg.sigma_bearing, cfg.drift / np.maximum(rho, 0.3))
    sr = cfg.sigma_range + cfg.sigma_range_relative * rho + cfg.drift
    d2 = (db / sb) ** 2 + ((ranges[None, :, None] - rho) / sr) ** 2
    ok = (np.abs(db) <= cfg.gate_sigmas * sb) & (np.abs(ranges[None, :, None] - rho) <= cfg.gate_sigmas * sr)
    d2 = np.where(ok, d2, np.inf)
    best = np.argmin(d2, axis=-1)
    has = np.isfinite(np.take_along_axis(d2, best[..., None], axis=-1)[..., 0])
    g2 = cfg.gate_sigmas**2
    dmin = np.take_along_axis(d2, best[..., None], -1)[..., 0]
    score = np.where(has, np.maximum(g2 - dmin, 0.0) / g2, 0.0).sum(axis=-1)  # a soft count in [0, K]
    return score, np.where(has, best, -1)


def _refit(q: FloatArray, w: FloatArray, lm: FloatArray) -> FloatArray:
    """Weighted 2-D registration (closed form) of points q (K, 2) onto lm (K, 2): the pose (3,)."""
    ws = float(w.sum())
    qb = w @ q / ws
    lb = w @ lm / ws
    qc, lc = q - qb, lm - lb
    psi = math.atan2(float(w @ (qc[:, 0] * lc[:, 1] - qc[:, 1] * lc[:, 0])),
                     float(w @ (qc[:, 0] * lc[:, 0] + qc[:, 1] * lc[:, 1])))  # fmt: skip
    c, s = math.cos(psi), math.sin(psi)
    tx, ty = lb[0] - (c * qb[0] - s * qb[1]), lb[1] - (s * qb[0] + c * qb[1])
    return np.array([tx, ty, float(wrap_angle(psi))])


def range_window_modes(
    bearings: FloatArray,
    ranges: FloatArray,
    rel: FloatArray,
    landmarks: FloatArray,
    n_modes: int,
    config: RangeVoteConfig | None = None,
) -> tuple[FloatArray, IntArray]:
    """The ``n_modes`` best distinct window-start poses (≤ n_modes, 3) and their explained counts.

    Parameters
    ----------
    bearings, ranges : (K,) the window's measurements [rad, m]; NaN ranges are left out.
    rel : (K, 3) the odometry pose of each measurement in the window start's frame (rel[0] = 0 for a
        measurement at the start).
    landmarks : (M, 2) the map, M ≥ 2.
    """
    cfg = config or RangeVoteConfig()
    b = np.asarray(bearings, dtype=np.float64)
    r = np.asarray(ranges, dtype=np.float64)
    rel = np.asarray(rel, dtype=np.float64)
    lm = np.asarray(landmarks, dtype=np.float64)
    if b.shape != r.shape or rel.shape != (b.shape[0], 3) or lm.ndim != 2 or lm.shape[1] != 2:
        raise InputError(f"bearings, ranges (K,), rel (K, 3) and landmarks (M, 2) must agree, got "
                         f"{b.shape}, {r.shape}, {rel.shape}, {lm.shape}")  # fmt: skip
    keep = np.isfinite(r) & np.isfinite(b)
    b, r, rel = b[keep], r[keep], rel[keep]
    empty = (np.zeros((0, 3)), np.zeros(0, dtype=np.intp))
    if b.shape[0] < cfg.min_explained or lm.shape[0] < 2:
        return empty
    q = _points(b, r, rel)
    # repeated sightings of one object give nearby points: one representative per cell of the grid
    # of pitch ``cell`` (the mean of its points, with their largest range for the tolerance)
    _, inv = np.unique(np.floor(q / cfg.cell), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    n_c = int(inv.max()) + 1
    cnt = np.bincount(inv, minlength=n_c).astype(np.float64)
    rep = np.stack([np.bincount(inv, q[:, 0], n_c), np.bincount(inv, q[:, 1], n_c)], -1) / cnt[:, None]
    r_rep = np.zeros(n_c)
    np.maximum.at(r_rep, inv, r)
    ia, ib = np.triu_indices(n_c, 1)
    sep = np.hypot(*(rep[ib] - rep[ia]).T)
    sel = np.flatnonzero(sep >= cfg.min_separation)
    sel = sel[np.argsort(-sep[sel], kind="stable")[: cfg.max_pairs]]
    if sel.size == 0:
        return empty
    ia, ib, sep = ia[sel], ib[sel], sep[sel]
    sp = np.hypot(cfg.sigma_range + cfg.sigma_range_relative * r_rep, r_rep * cfg.sigma_bearing)
    tol = cfg.gate_sigmas * np.hypot(sp[ia], sp[ib]) + cfg.drift + cfg.cell
    li, lj = np.nonzero(~np.eye(lm.shape[0], dtype=bool))
    dlm = np.hypot(*(lm[lj] - lm[li]).T)
    pa, pl = np.nonzero(np.abs(dlm[None, :] - sep[:, None]) <= tol[:, None])
    if pa.size == 0:
        return empty
    cand = _transforms(rep[ia[pa]], rep[ib[pa]], lm[li[pl]], lm[lj[pl]])
    # one candidate per cell of half the mode separation (the votes of one pose agree)
    cell = np.floor(np.column_stack([cand[:, :2] / (0.5 * cfg.separation),
                                     (cand[:, 2] + math.pi) / (0.5 * cfg.separation_heading)]))  # fmt: skip
    _, first = np.unique(cell, axis=0, return_index=True)
    cand = cand[np.sort(first)]
    score, assoc = _explained(cand, b, r, rel, lm, cfg)
    w = 1.0 / (cfg.sigma_range + cfg.sigma_range_relative * r) ** 2
    alive = score >= cfg.min_explained - 0.5
    best = float(score.max())
    modes: list[FloatArray] = []
    votes: list[int] = []
    while len(modes) < n_modes and np.any(alive):
        i = int(np.flatnonzero(alive)[np.argmax(score[alive])])
        if score[i] < cfg.min_fraction * best:
            break
        a = assoc[i]
        alive[i] = False
        if np.unique(a[a >= 0]).size < cfg.min_landmarks:
            continue
        p = _refit(q[a >= 0], w[a >= 0], lm[a[a >= 0]]) if np.count_nonzero(a >= 0) >= 2 else cand[i]
        sc, _ = _explained(p[None], b, r, rel, lm, cfg)
        if sc[0] < score[i]:  # the re-fit followed a wrong association: keep the candidate
            p, sc = cand[i], score[i : i + 1]
        near = (np.hypot(cand[:, 0] - p[0], cand[:, 1] - p[1]) <= cfg.separation) & (
            np.abs(wrap_angle(cand[:, 2] - p[2])) <= cfg.separation_heading)  # fmt: skip
        alive &= ~near
        alive[i] = False
        if all(math.hypot(p[0] - m[0], p[1] - m[1]) > cfg.separation
               or abs(float(wrap_angle(p[2] - m[2]))) > cfg.separation_heading for m in modes):  # fmt: skip
            modes.append(p)
            votes.append(round(max(float(sc[0]), float(score[i]))))
    if not modes:
        return empty
    return np.array(modes), np.array(votes, dtype=np.intp)
