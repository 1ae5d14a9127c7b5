"""Compiled bank step of the multi-hypothesis bearing EKF (`loc2d.estimation.bearing_mht`): the
hypotheses as arrays, predicted, branched on a bearing and merged / capped / pruned without a Python
object per hypothesis. The same operations as the node path of `loc2d.estimation._bearing_mht_nodes`
(``branch``, ``prune``, ``merged``) and `loc2d.estimation.bearing_mht_model.predict_hypothesis`, in
the same order (results equal up to the rounding of small matrix products).

A bank of N hypotheses is ``mean`` (N, 5), ``cov`` (N, 5, 5), ``lw`` (N,) log-weights, ``used`` (N,)
bit masks of the landmarks used in the current frame, ``lmk`` (N,) the last association (−1 clutter),
``near`` (N, M) the last time a bearing fell inside each landmark's gate and ``root`` (N,) the initial
or seeded hypothesis each descends from.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from loc2d._kernels.core import jit, wrap
from loc2d._typing import FloatArray, IntArray

__all__ = ["BankParam", "bank_params", "branch_prune", "predict_bank", "prune_bank"]


class BankParam(IntEnum):
    """Indices into the packed scalar parameters of the bank kernels."""

    SIGMA_BEARING = 0
    GATE = 1
    FOV = 2
    MAX_RANGE = 3
    LOG_CLUTTER = 4
    LOG_DETECT = 5
    CONFIRM_WINDOW = 6
    MERGE_THRESHOLD = 7
    MOMENT_MERGE = 8
    PER_ROOT = 9
    MAX_HYPOTHESES = 10
    PRUNE_LOG_RATIO = 11
    GAIN_WALK = 12
    ESTIMATE_GAIN = 13
    SCALE_WALK = 14
    ESTIMATE_SCALE = 15


def bank_params(
    sigma_bearing: float, gate: float, fov: float, max_range: float, log_clutter: float, log_detect: float,
    confirm_window: float, merge_threshold: float, moment_merge: bool, per_root: int, max_hypotheses: int,
    prune_log_ratio: float, gain_walk: float, estimate_gain: bool, scale_walk: float, estimate_scale: bool,
) -> FloatArray:  # fmt: skip
    """The packed parameters (16,), in `BankParam` order."""
    return np.array(
        [sigma_bearing, gate, fov, max_range, log_clutter, log_detect, confirm_window, merge_threshold,
         float(moment_merge), float(per_root), float(max_hypotheses), prune_log_ratio, gain_walk,
         float(estimate_gain), scale_walk, float(estimate_scale)],
        dtype=np.float64,
    )  # fmt: skip


@jit
def predict_bank(mean: FloatArray, cov: FloatArray, u: FloatArray, q: FloatArray, dt: float,
                 params: FloatArray) -> None:  # fmt: skip  # pragma: no cover - jitted
    """Propagate every hypothesis in place by the increment u (3,) with error covariance q (3, 3) over
    dt [s] (the motion model of `loc2d.estimation.bearing_mht_model`; a fixed gain or scale carries no
    uncertainty)."""
    est_g = params[BankParam.ESTIMATE_GAIN] > 0.5
    est_k = params[BankParam.ESTIMATE_SCALE] > 0.5
    ddt = max(dt, 0.0)
    for n in range(mean.shape[0]):
        s = mean[n]
        c, si = math.cos(s[2]), math.sin(s[2])
        k = s[4]
        rx, ry = c * u[0] - si * u[1], si * u[0] + c * u[1]
        f = np.eye(5)
        f[0, 2] = -k * ry
        f[1, 2] = k * rx
        f[0, 4] = rx
        f[1, 4] = ry
        f[2, 3] = u[2]
        g = np.zeros((5, 3))
        g[0, 0], g[0, 1], g[1, 0], g[1, 1] = k * c, -k * si, k * si, k * c
        g[2, 2] = s[3]
        p = cov[n].copy()
        for i, est in ((3, est_g), (4, est_k)):
            if not est:
                p[i, :] = 0.0
                p[:, i] = 0.0
        x = s[0] + k * (c * u[0] - si * u[1])
        y = s[1] + k * (si * u[0] + c * u[1])
        psi = wrap(s[2] + s[3] * u[2])
        out = f @ p @ f.T + g @ q @ g.T
        if est_g:
            out[3, 3] += params[BankParam.GAIN_WALK] ** 2 * ddt
        if est_k:
            out[4, 4] += params[BankParam.SCALE_WALK] ** 2 * ddt
        for i, est in ((3, est_g), (4, est_k)):
            if not est:
                out[i, :] = 0.0
                out[:, i] = 0.0
        mean[n, 0], mean[n, 1], mean[n, 2] = x, y, psi
        cov[n] = 0.5 * (out + out.T)


@jit
def branch_prune(
    mean: FloatArray, cov: FloatArray, lw: FloatArray, used: IntArray, lmk: IntArray, near: FloatArray,
    root: IntArray, bearing: float, stamp: float, landmarks: FloatArray, only: int, params: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, IntArray, IntArray, FloatArray, IntArray]:  # fmt: skip
    """Branch every hypothesis on one bearing (the clutter child, then one EKF-updated child per gated,
    confirmed landmark not used yet in the frame; ``only`` ≥ −1: that landmark alone, −2: any) and
    `prune_bank` the children. Returns the new bank. One loop (over 80 lines): it is the per-bearing
    inner step, with the update written out."""
    n_nodes, m = mean.shape[0], landmarks.shape[0]
    sb2 = params[BankParam.SIGMA_BEARING] ** 2
    gate, fov, max_range = params[BankParam.GATE], params[BankParam.FOV], params[BankParam.MAX_RANGE]
    log_clutter, log_detect = params[BankParam.LOG_CLUTTER], params[BankParam.LOG_DETECT]
    window = params[BankParam.CONFIRM_WINDOW]
    cap = n_nodes * (m + 1)
    c_mean = np.empty((cap, 5))
    c_cov = np.empty((cap, 5, 5))
    c_lw = np.empty(cap)
    c_used = np.empty(cap, dtype=np.int64)
    c_lmk = np.empty(cap, dtype=np.int64)
    c_near = np.empty((cap, m))
    c_root = np.empty(cap, dtype=np.int64)
    jac = np.zeros((m, 5))
    ph = np.empty((m, 5))
    nu = np.empty(m)
    sv = np.empty(m)
    d2 = np.empty(m)
    gated = np.empty(m, dtype=np.bool_)
    n_out = 0
    for n in range(n_nodes):
        s = mean[n]
        for j in range(m):
            dx = landmarks[j, 0] - s[0]
            dy = landmarks[j, 1] - s[1]
            q = max(dx * dx + dy * dy, 1e-12)
            h = wrap(math.atan2(dy, dx) - s[2])
            jac[j, 0] = dy / q
            jac[j, 1] = -dx / q
            jac[j, 2] = -1.0
            nu[j] = wrap(bearing - h)
            for c in range(5):
                ph[j, c] = jac[j, 0] * cov[n, 0, c] + jac[j, 1] * cov[n, 1, c] + jac[j, 2] * cov[n, 2, c]
            sv[j] = ph[j, 0] * jac[j, 0] + ph[j, 1] * jac[j, 1] + ph[j, 2] * jac[j, 2] + sb2
            d2[j] = nu[j] * nu[j] / sv[j]
            gated[j] = d2[j] < gate and abs(h) <= fov and math.sqrt(q) <= max_range
            if only >= -1 and j != only:
                gated[j] = False
        any_cand = False
        for j in range(m):
            any_cand = any_cand or gated[j]
        # the clutter child carries the updated gate times (so do the landmark children)
        c_near[n_out] = near[n]
        if window > 0 and any_cand:
            for j in range(m):
                if gated[j]:
                    c_near[n_out, j] = stamp
        first = n_out
        c_mean[n_out] = s
        c_cov[n_out] = cov[n]
        c_lw[n_out] = lw[n] + log_clutter
        c_used[n_out] = used[n]
        c_lmk[n_out] = -1
        c_root[n_out] = root[n]
        n_out += 1
        for j in range(m):
            if not gated[j]:
                continue
            bit = np.int64(1) << np.int64(j)
            if used[n] & bit or (window > 0 and not stamp - near[n, j] <= window):
                continue
            for c in range(5):
                kc = ph[j, c] / sv[j]
                c_mean[n_out, c] = s[c] + kc * nu[j]
                for r in range(5):
                    c_cov[n_out, c, r] = cov[n, c, r] - kc * ph[j, r]
            c_mean[n_out, 2] = wrap(c_mean[n_out, 2])
            c_cov[n_out] = 0.5 * (c_cov[n_out] + c_cov[n_out].T)
            c_lw[n_out] = lw[n] + log_detect - 0.5 * d2[j] - 0.5 * math.log(2.0 * math.pi * sv[j])
            c_used[n_out] = used[n] | bit
            c_lmk[n_out] = j
            c_near[n_out] = c_near[first]
            c_root[n_out] = root[n]
            n_out += 1
    return prune_bank(c_mean[:n_out], c_cov[:n_out], c_lw[:n_out], c_used[:n_out], c_lmk[:n_out],
                      c_near[:n_out], c_root[:n_out], params)  # fmt: skip


@jit
def _inv3(a: FloatArray) -> FloatArray:  # pragma: no cover - jitted
    """Inverse of the pose block (3, 3) of a covariance (5, 5), regularised by 1e-12·I."""
    out: FloatArray = np.linalg.inv(a[:3, :3] + 1e-12 * np.eye(3))  # type: ignore[assignment]
    return out


@jit
def prune_bank(
    mean: FloatArray, cov: FloatArray, lw: FloatArray, used: IntArray, lmk: IntArray, near: FloatArray,
    root: IntArray, params: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, IntArray, IntArray, FloatArray, IntArray]:  # fmt: skip
    """Merge, cap and prune (``prune`` of the node path): children sorted by log-weight (stable); a child
    within ``merge_threshold`` of a kept one is dropped or moment-merged into it; at most ``per_root``
    per root and ``max_hypotheses`` kept; those more than ``prune_log_ratio`` below the best dropped;
    log-weights relative to the best."""
    thr = params[BankParam.MERGE_THRESHOLD]
    moment = params[BankParam.MOMENT_MERGE] > 0.5
    per_root, max_h = int(params[BankParam.PER_ROOT]), int(params[BankParam.MAX_HYPOTHESES])
    order = np.argsort(-lw, kind="mergesort")
    n = lw.shape[0]
    kept = np.empty(n, dtype=np.int64)  # child index of each kept hypothesis
    group = np.full(n, -1, dtype=np.int64)  # kept slot each child merges into (moment matching)
    inv = np.empty((n, 3, 3))
    per = np.zeros(int(root.max()) + 1 if n else 1, dtype=np.int64)
    n_kept = 0
    for c in order:
        dup = -1
        for i in range(n_kept):
            e0 = mean[c, 0] - mean[kept[i], 0]
            e1 = mean[c, 1] - mean[kept[i], 1]
            e2 = wrap(mean[c, 2] - mean[kept[i], 2])
            ki = inv[i]
            v0 = e0 * ki[0, 0] + e1 * ki[1, 0] + e2 * ki[2, 0]
            v1 = e0 * ki[0, 1] + e1 * ki[1, 1] + e2 * ki[2, 1]
            v2 = e0 * ki[0, 2] + e1 * ki[1, 2] + e2 * ki[2, 2]
            if v0 * e0 + v1 * e1 + v2 * e2 < thr:
                dup = i
                break
        if dup >= 0:
            if moment:
                group[c] = dup
            continue
        if per[root[c]] >= per_root or n_kept >= max_h:
            continue
        group[c] = n_kept
        kept[n_kept] = c
        per[root[c]] += 1
        inv[n_kept] = _inv3(cov[c])
        n_kept += 1
    o_mean = np.empty((n_kept, 5))
    o_cov = np.empty((n_kept, 5, 5))
    o_lw = np.empty(n_kept)
    o_used = np.empty(n_kept, dtype=np.int64)
    for i in range(n_kept):
        head = kept[i]
        members = np.array([c for c in order if group[c] == i])
        o_mean[i], o_cov[i], o_lw[i], o_used[i] = mean[head], cov[head], lw[head], used[head]
        if members.shape[0] > 1:
            _moment_match(
                mean, cov, lw, used, members, o_mean[i], o_cov[i], o_lw[i : i + 1], o_used[i : i + 1]
            )
    best = o_lw.max() if n_kept else 0.0
    rank = np.argsort(-o_lw, kind="mergesort")
    keep = np.array([i for i in rank if o_lw[i] - best > -params[BankParam.PRUNE_LOG_RATIO]])
    heads = kept[keep]
    return (o_mean[keep], o_cov[keep], o_lw[keep] - best, o_used[keep], lmk[heads], near[heads], root[heads])


@jit
def _moment_match(
    mean: FloatArray, cov: FloatArray, lw: FloatArray, used: IntArray, members: IntArray,
    o_mean: FloatArray, o_cov: FloatArray, o_lw: FloatArray, o_used: IntArray,
) -> None:  # fmt: skip  # pragma: no cover - jitted
    """The moment-matched merge of ``members`` (the kept head first; ``merged`` of the node path)."""
    head = members[0]
    w = lw[members]
    top = w.max()
    w = np.exp(w - top)
    tot = w.sum()
    w = w / tot
    d = mean[members] - mean[head]
    for r in range(d.shape[0]):
        d[r, 2] = wrap(d[r, 2])
    dm = w @ d
    e = d - dm
    acc = np.zeros((5, 5))
    for r in range(d.shape[0]):
        acc += w[r] * cov[members[r]]
    for r in range(d.shape[0]):
        acc += w[r] * np.outer(e[r], e[r])
    o_mean[:] = mean[head] + dm
    o_mean[2] = wrap(o_mean[2])
    o_cov[:] = 0.5 * (acc + acc.T)
    o_lw[0] = top + math.log(tot)
    u = np.int64(0)
    for r in range(members.shape[0]):
        u |= used[members[r]]
    o_used[0] = u
