"""Compiled inner loop of the interpretation tree (Hanebeck & Schmidt §3): one hypothesis.

`hypothesis` fixes a tentative posture from the pairings made so far (closed form + weighted
Gauss-Newton, `loc2d.estimation._bearings_kernel.weighted_solve`), checks the bearing residuals
against their bounds, the prior (outer Minkowski bound) and joint visibility, and gates every
landmark by its predicted bearing. Front end: `loc2d.estimation.association`.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import jit, wrap
from loc2d._kernels.visibility import blocked
from loc2d._typing import FloatArray
from loc2d.estimation._bearings_kernel import weighted_solve

# outcomes of `hypothesis`
HYP_OK = 0
HYP_UNDETERMINED = 1
HYP_REJECTED = 2

# layout of its settings array
H_BOUND_ALPHA = 0
H_EXTRA_POSITION = 1
H_EXTRA_HEADING = 2
H_SLACK = 3
H_MAX_RANGE = 4
H_WANT_GATE = 5
N_PARAMS = 6


@jit
def bound_one(
    dx: float, dy: float, radius: float, bound_alpha: float, extra_p: float, extra_h: float
) -> float:  # pragma: no cover - jitted
    """Angular error bound of one bearing: δα + the landmark bound's angle at distance (dx, dy) + extras."""
    d = math.sqrt(dx * dx + dy * dy)
    ratio = (radius + extra_p) / max(d, 1e-12)
    ang = math.asin(ratio) if ratio < 1.0 else math.pi
    return ang + bound_alpha + extra_h


@jit
def hypothesis(
    lm_sel: FloatArray,
    al_sel: FloatArray,
    rad_sel: FloatArray,
    lm_all: FloatArray,
    rad_all: FloatArray,
    walls: FloatArray,
    prior_c: FloatArray,
    prior_p: FloatArray,
    params: FloatArray,
    out: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
) -> int:  # pragma: no cover - jitted
    """Tentative posture of the pairings, its checks and the gates of all landmarks.

    ``params`` = (bound_alpha, extra_p, extra_h, slack, max_range, want_gate). Returns
    HYP_OK, HYP_UNDETERMINED (degenerate: cannot fix a posture yet) or HYP_REJECTED (residuals,
    prior or joint visibility violated).
    """
    pose, gain, e, pred, width = out
    bound_alpha = params[H_BOUND_ALPHA]
    extra_p = params[H_EXTRA_POSITION]
    extra_h = params[H_EXTRA_HEADING]
    slack = params[H_SLACK]
    max_range = params[H_MAX_RANGE]
    want_gate = params[H_WANT_GATE]
    k = al_sel.shape[0]
    for i in range(k):
        e[i] = 1.0
    if not weighted_solve(lm_sel, al_sel, e, 2, pose, gain):
        return HYP_UNDETERMINED
    for _ in range(2):
        for i in range(k):
            e[i] = bound_one(
                lm_sel[i, 0] - pose[0], lm_sel[i, 1] - pose[1], rad_sel[i], bound_alpha, extra_p, extra_h
            )
        if not weighted_solve(lm_sel, al_sel, e, 3, pose, gain):
            return HYP_UNDETERMINED
    # conditioning guard and spread of the position
    spread2 = 0.0
    emax = 0.0
    dmean2 = 0.0
    for i in range(k):
        spread2 += (gain[0, i] * e[i]) ** 2 + (gain[1, i] * e[i]) ** 2
        emax = max(emax, e[i])
        dmean2 += (lm_sel[i, 0] - pose[0]) ** 2 + (lm_sel[i, 1] - pose[1]) ** 2
    spread = math.sqrt(spread2)
    if not (spread <= 1e3 * math.sqrt(dmean2 / k) * emax):
        return HYP_UNDETERMINED
    # residuals within the bounds
    for i in range(k):
        dx = lm_sel[i, 0] - pose[0]
        dy = lm_sel[i, 1] - pose[1]
        r = al_sel[i] - (math.atan2(dy, dx) - pose[2])
        if abs(wrap(r)) > slack * e[i]:
            return HYP_REJECTED
    # the prior: pose set (3k · G diag(e²) Gᵀ) must meet the prior (outer Minkowski bound)
    s = np.empty((3, 3))
    tr_s = 0.0
    for p in range(3):
        for q in range(3):
            acc = 0.0
            for i in range(k):
                acc += gain[p, i] * gain[q, i] * e[i] * e[i]
            s[p, q] = 3.0 * k * acc
        tr_s += s[p, p]
    tr_p = prior_p[0, 0] + prior_p[1, 1] + prior_p[2, 2]
    kap = math.sqrt(tr_s) / (math.sqrt(tr_p) + math.sqrt(tr_s))
    m = np.empty((3, 3))
    for p in range(3):
        for q in range(3):
            m[p, q] = prior_p[p, q] / (1.0 - kap) + (s[p, q] / kap if kap > 0 else 0.0)
    d = np.empty(3)
    d[0] = pose[0] - prior_c[0]
    d[1] = pose[1] - prior_c[1]
    d[2] = wrap(pose[2] - prior_c[2])
    # dᵀ m⁻¹ d by Cramer's rule (m is SPD)
    c00 = m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]
    c01 = m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]
    c02 = m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]
    det = m[0, 0] * c00 + m[0, 1] * c01 + m[0, 2] * c02
    if det > 0.0:
        c11 = m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]
        c12 = m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]
        c22 = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
        quad = (
            c00 * d[0] * d[0]
            + c11 * d[1] * d[1]
            + c22 * d[2] * d[2]
            + 2.0 * (c01 * d[0] * d[1] + c02 * d[0] * d[2] + c12 * d[1] * d[2])
        ) / det
        if quad > 1.0 + 1e-9:
            return HYP_REJECTED
    # joint visibility (only once the position is known to a few centimetres)
    semi = math.sqrt(max(s[0, 0] + s[1, 1], 0.0))
    if semi < 0.05:
        for i in range(k):
            dx = lm_sel[i, 0] - pose[0]
            dy = lm_sel[i, 1] - pose[1]
            if math.sqrt(dx * dx + dy * dy) > max_range + semi:
                return HYP_REJECTED
            if blocked(pose[0], pose[1], lm_sel[i, 0], lm_sel[i, 1], walls, semi + rad_sel[i] + extra_p):
                return HYP_REJECTED
    if want_gate > 0:
        # |A_j δz| ≤ Σ_m |(A_j G)_m| e_m for the box of bearing errors (exact when linearised)
        for j in range(lm_all.shape[0]):
            dx = lm_all[j, 0] - pose[0]
            dy = lm_all[j, 1] - pose[1]
            d2 = max(dx * dx + dy * dy, 1e-300)
            a0 = dy / d2
            a1 = -dx / d2
            pr = math.atan2(dy, dx) - pose[2]
            pred[j] = wrap(pr)
            sp = 0.0
            for i in range(k):
                sp += abs(a0 * gain[0, i] + a1 * gain[1, i] - gain[2, i]) * e[i]
            width[j] = slack * (bound_one(dx, dy, rad_all[j], bound_alpha, extra_p, extra_h) + sp)
    return HYP_OK
