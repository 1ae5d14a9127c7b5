"""Residuals and sparse Jacobians of the batch bearing smoother (`loc2d.estimation.bearing_smoother`):
odometry between frames, bearings taken at the camera, the gain/scale random walk and priors, and the
camera offset's prior; robust (Cauchy) weights and costs."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from loc2d._typing import FloatArray, IntArray
from loc2d.geometry.angles import wrap_angle

if TYPE_CHECKING:
    from loc2d.estimation.bearing_smoother import SmootherConfig

__all__ = ["Rows", "bearing_residuals", "cauchy_weight", "linearize", "n_prior_rows", "prior_mask", "rho"]


def cauchy_weight(r: FloatArray, c: float) -> FloatArray:
    w: FloatArray = 1.0 / (1.0 + (r / c) ** 2)
    return w




def rho(r: FloatArray, c: float) -> float:
    """Σ ρ(r): Cauchy ``c²/2 · log(1 + (r/c)²)``, or ``r²/2`` for c = inf."""
    if math.isinf(c):
        return float(0.5 * np.sum(r * r))
    return float(np.sum(0.5 * c * c * np.log1p((r / c) ** 2)))


def n_prior_rows(n_s: int, cfg: SmootherConfig) -> int:
    return 2 * n_s + 2 * (n_s - 1) + 2


def bearing_residuals(
    poses_f: FloatArray, b: FloatArray, frame: IntArray, assoc: IntArray, lm: FloatArray, cfg: SmootherConfig
) -> FloatArray:
    e = np.flatnonzero(assoc >= 0)
    p = poses_f[frame[e]]
    l_ = lm[assoc[e]]
    h = np.arctan2(l_[:, 1] - p[:, 1], l_[:, 0] - p[:, 0]) - p[:, 2]
    r: FloatArray = wrap_angle(b[e] - h) / cfg.sigma_bearing
    return r


def linearize(
    xv: FloatArray, n_f: int, n_s: int, u: FloatArray, wsd: FloatArray, seg_f: IntArray, b: FloatArray,
    frame: IntArray, assoc: IntArray, lm: FloatArray, cfg: SmootherConfig,
) -> tuple[FloatArray, sp.csr_matrix]:  # fmt: skip
    """Whitened residuals and their sparse Jacobian w.r.t. (poses (3F), gains (S), scales (S), camera
    offset (2)): odometry rows, then bearing rows, then the gain, scale and offset terms."""
    n_pose = 3 * n_f
    p = xv[:n_pose].reshape(n_f, 3)
    off = xv[n_pose + 2 * n_s :]
    acc = Rows([], [], [], [])
    r0 = odometry_rows(acc, xv, n_f, n_s, u, wsd, seg_f, cfg)
    r0 = bearing_rows(acc, r0, p, off, b, frame, assoc, lm, n_pose + 2 * n_s, cfg)
    r0 = prior_rows(acc, r0, xv, off, n_pose, n_s, cfg)
    r = np.concatenate(acc.res)
    coo = (np.concatenate(acc.vals), (np.concatenate(acc.rows), np.concatenate(acc.cols)))
    jac = sp.csr_matrix(coo, shape=(r0, xv.size))
    return r, jac


@dataclass(frozen=True, eq=False)
class Rows:
    """Residual blocks and the (row, column, value) triplets of their Jacobian, collected in order."""

    rows: list[IntArray]
    cols: list[IntArray]
    vals: list[FloatArray]
    res: list[FloatArray]


def odometry_rows(
    acc: Rows, xv: FloatArray, n_f: int, n_s: int, u: FloatArray, wsd: FloatArray, seg_f: IntArray,
    cfg: SmootherConfig,
) -> int:  # fmt: skip
    """The odometry residuals between frames f−1 and f (rows 0..3(F−1)); returns the next row."""
    n_pose = 3 * n_f
    p = xv[:n_pose].reshape(n_f, 3)
    gains = xv[n_pose : n_pose + n_s]
    scales = xv[n_pose + n_s : n_pose + 2 * n_s]
    rows, cols, vals, res = acc.rows, acc.cols, acc.vals, acc.res
    fa = np.arange(n_f - 1)
    fb = fa + 1
    d = p[fb, :2] - p[fa, :2]
    ca, sa = np.cos(p[fa, 2]), np.sin(p[fa, 2])
    delta = np.stack([ca * d[:, 0] + sa * d[:, 1], -sa * d[:, 0] + ca * d[:, 1]], axis=1)
    s_b = seg_f[fb]
    kk, gg = scales[s_b], gains[s_b]
    uu = u[fb]
    ww = wsd[fb]
    rxy = ww[:, :2] * (delta - kk[:, None] * uu[:, :2])
    rpsi = ww[:, 2] * wrap_angle(p[fb, 2] - p[fa, 2] - gg * uu[:, 2])
    n_o = fa.size
    r0 = 0
    rx_row = r0 + 3 * np.arange(n_o)
    ry_row = rx_row + 1
    rp_row = rx_row + 2
    ia, ib = 3 * fa, 3 * fb
    ddelta = np.stack([-sa * d[:, 0] + ca * d[:, 1], -ca * d[:, 0] - sa * d[:, 1]], axis=1)  # ∂Δ/∂ψa
    ks = n_pose + n_s + s_b
    gs = n_pose + s_b
    entries = [
        (rx_row, ib, ww[:, 0] * ca), (rx_row, ib + 1, ww[:, 0] * sa), (rx_row, ia, -ww[:, 0] * ca),
        (rx_row, ia + 1, -ww[:, 0] * sa), (rx_row, ia + 2, ww[:, 0] * ddelta[:, 0]),
        (ry_row, ib, -ww[:, 1] * sa), (ry_row, ib + 1, ww[:, 1] * ca), (ry_row, ia, ww[:, 1] * sa),
        (ry_row, ia + 1, -ww[:, 1] * ca), (ry_row, ia + 2, ww[:, 1] * ddelta[:, 1]),
        (rp_row, ib + 2, ww[:, 2]), (rp_row, ia + 2, -ww[:, 2]),
    ]  # fmt: skip
    if cfg.estimate_scale:
        entries += [(rx_row, ks, -ww[:, 0] * uu[:, 0]), (ry_row, ks, -ww[:, 1] * uu[:, 1])]
    if cfg.estimate_gain:
        entries += [(rp_row, gs, -ww[:, 2] * uu[:, 2])]
    for rr, cc, vv in entries:
        rows.append(rr)
        cols.append(np.asarray(cc, dtype=np.intp))
        vals.append(vv)
    res.append(np.stack([rxy[:, 0], rxy[:, 1], rpsi], axis=1).reshape(-1))
    r0 = 3 * n_o
    return r0


def bearing_rows(
    acc: Rows, r0: int, p: FloatArray, off: FloatArray, b: FloatArray, frame: IntArray, assoc: IntArray,
    lm: FloatArray, io: int, cfg: SmootherConfig,
) -> int:  # fmt: skip
    """The bearing residuals from row r0, taken at the camera ``c = (x, y) + R(ψ)·o`` (``io`` the column
    of the offset); returns the next row."""
    rows, cols, vals, res = acc.rows, acc.cols, acc.vals, acc.res
    e = np.flatnonzero(assoc >= 0)
    pf = p[frame[e]]
    l_ = lm[assoc[e]]
    cp, sn = np.cos(pf[:, 2]), np.sin(pf[:, 2])
    dx = l_[:, 0] - (pf[:, 0] + cp * off[0] - sn * off[1])
    dy = l_[:, 1] - (pf[:, 1] + sn * off[0] + cp * off[1])
    qd = np.maximum(dx * dx + dy * dy, 1e-12)
    h = np.arctan2(dy, dx) - pf[:, 2]
    sb = cfg.sigma_bearing
    res.append(wrap_angle(b[e] - h) / sb)
    brow = r0 + np.arange(e.size)
    ic = 3 * frame[e]
    hx, hy = dy / qd, -dx / qd  # ∂h/∂c
    dh_dpsi = -1.0 + hx * (-sn * off[0] - cp * off[1]) + hy * (cp * off[0] - sn * off[1])
    b_entries = [(ic, -hx / sb), (ic + 1, -hy / sb), (ic + 2, -dh_dpsi / sb)]
    if cfg.estimate_camera_offset:
        b_entries += [(np.full(e.size, io), -(hx * cp + hy * sn) / sb),
                      (np.full(e.size, io + 1), -(-hx * sn + hy * cp) / sb)]  # fmt: skip
    for cc, vv in b_entries:
        rows.append(brow)
        cols.append(np.asarray(cc, dtype=np.intp))
        vals.append(vv)
    r0 += e.size
    return r0


def prior_rows(
    acc: Rows, r0: int, xv: FloatArray, off: FloatArray, n_pose: int, n_s: int, cfg: SmootherConfig
) -> int:
    """Random walk of the gain and scale between segments, weak priors on the first segment, and the
    camera offset's prior (stiff when it is fixed), from row r0; returns the next row."""
    rows, cols, vals, res = acc.rows, acc.cols, acc.vals, acc.res
    terms = ((n_pose, cfg.sigma_gain_walk, cfg.prior_gain, cfg.sigma_prior_gain),
             (n_pose + n_s, cfg.sigma_scale_walk, cfg.prior_scale, cfg.sigma_prior_scale))  # fmt: skip
    for base, sw, prior, sp_ in terms:
        v = xv[base : base + n_s]
        fixed = not (cfg.estimate_gain if base == n_pose else cfg.estimate_scale)
        if fixed:  # stiff terms keep a fixed gain / scale at its prior
            sw, sp_ = 1e-6, 1e-6
        walk_rows = r0 + np.arange(n_s - 1)
        res.append((v[1:] - v[:-1]) / sw)
        rows += [walk_rows, walk_rows]
        cols += [base + np.arange(1, n_s), base + np.arange(n_s - 1)]
        vals += [np.full(n_s - 1, 1.0 / sw), np.full(n_s - 1, -1.0 / sw)]
        r0 += n_s - 1
        prior_rows = r0 + np.arange(n_s)
        res.append((v - prior) / sp_ * prior_mask(n_s))
        rows.append(prior_rows)
        cols.append(base + np.arange(n_s))
        vals.append(prior_mask(n_s) / sp_)
        r0 += n_s
    # camera offset: prior (stiff when it is fixed)
    so = cfg.sigma_camera_offset if cfg.estimate_camera_offset else 1e-6
    res.append((off - np.asarray(cfg.camera_offset)) / so)
    rows.append(r0 + np.arange(2))
    cols.append(n_pose + 2 * n_s + np.arange(2))
    vals.append(np.full(2, 1.0 / so))
    r0 += 2
    return r0


def prior_mask(n_s: int) -> FloatArray:
    """The prior acts on the first segment only (the random walk ties the others to it)."""
    m = np.zeros(n_s)
    m[0] = 1.0
    return m
