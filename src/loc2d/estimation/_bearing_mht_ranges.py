"""Branching a hypothesis of the multi-hypothesis EKF (`loc2d.estimation.bearing_mht`) on a
range–bearing measurement: the counterpart of `loc2d.estimation._bearing_mht_nodes.branch` for a
bearing that comes with a range.

Each landmark child is the joint EKF update on ``z = (β, ρ)`` (the model of
`loc2d.estimation.bearing_mht_model.range_bearing_jacobians`), gated by χ²(2) ``range_gate`` and
weighted ``+ log(1 − p_clutter) + log N(ν; 0, S)`` with the 2 × 2 innovation covariance S; the
clutter child is uniform over the field of view and ``[0, max_range]``:
``+ log(p_clutter / (2·fov·max_range))``. With ``range_outlier`` > 0 a landmark child may instead keep
the bearing's update alone and call the range an outlier (a mixture range likelihood, heavy tails);
each hypothesis also re-sights its unmapped objects (`loc2d.estimation._bearing_mht_unmapped`).
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._kernels.core import wrap
from loc2d._typing import FloatArray
from loc2d.estimation._bearing_mht_nodes import OBJECT_BASE, Node, confirmation
from loc2d.estimation._bearing_mht_unmapped import carried, remember, resighting_children
from loc2d.estimation.bearing_mht_model import Hypothesis, MhtConfig, range_bearing_jacobians
from loc2d.geometry.angles import wrap_angle

__all__ = ["branch_objects_range", "branch_range", "log_clutter_range", "missed_detections", "range_sigma"]


def log_clutter_range(cfg: MhtConfig) -> float:
    """Log-density of a false range–bearing measurement: uniform over the field of view × range."""
    return math.log(cfg.p_clutter / (2.0 * cfg.fov * cfg.max_range))


def range_sigma(predicted: FloatArray | float, cfg: MhtConfig) -> FloatArray:
    """σ_ρ of a range predicted ``predicted`` [m] away: ``sigma_range + sigma_range_relative · ρ̂``."""
    return np.asarray(cfg.sigma_range + cfg.sigma_range_relative * np.asarray(predicted), dtype=np.float64)


def capped(log_lik: float, log_clutter: float, cfg: MhtConfig) -> float:
    """A child's log-likelihood, at most ``range_score_cap`` nats above the clutter child's (0: no cap).

    Every explanation that fits well then counts the same: a pose that explains a teammate (or other
    unmapped object) in view as a landmark, frame after frame, gains no more than the true pose that
    explains it as the object (whose position is known less well) or as clutter plus the cap."""
    if cfg.range_score_cap <= 0.0:
        return log_lik
    return min(log_lik, log_clutter + cfg.range_score_cap)


def branch_range(node: Node, bearing: float, rng: float, stamp: float, landmarks: FloatArray,
                 cfg: MhtConfig, log_clutter: float, log_detect: float,
                 only: int | None = None) -> list[Node]:  # fmt: skip
    """Clutter child, the re-sightings of the node's unmapped objects, and one child per gated landmark
    (``only``: that landmark alone): the joint (β, ρ) update, or with ``range_outlier`` ε > 0 the
    likelier of it (weight ``log(1 − ε) + log N₂``) and the bearing's update alone with the range an
    outlier uniform over ``[0, max_range]`` (weight ``log(ε / max_range) + log N₁``, the bearing gated by
    χ²(1) ``gate``): a bounded-influence range likelihood for heavy-tailed ranges.

    ``log_clutter`` is `log_clutter_range` of ``cfg``; shapes as in `branch` (landmarks (M, 2))."""
    hyp = node.hyp
    h, jac, pred = range_bearing_jacobians(hyp.mean, landmarks)
    nu = np.stack([wrap_angle(bearing - h[:, 0]), rng - h[:, 1]], axis=-1)  # (M, 2)
    ph = np.einsum("mai,ij->maj", jac, hyp.cov)  # (M, 2, 5)
    s = np.einsum("mai,mbi->mab", ph, jac)
    s[:, 0, 0] += cfg.sigma_bearing**2
    s[:, 1, 1] += range_sigma(pred, cfg) ** 2
    det = s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] * s[:, 1, 0]
    inv = np.stack([np.stack([s[:, 1, 1], -s[:, 0, 1]], -1), np.stack([-s[:, 1, 0], s[:, 0, 0]], -1)], -2)
    inv /= det[:, None, None]
    d2 = np.einsum("ma,mab,mb->m", nu, inv, nu)
    d2_b = nu[:, 0] ** 2 / s[:, 0, 0]  # the bearing alone (a range outlier)
    view = (np.abs(h[:, 0]) <= cfg.fov) & (pred <= cfg.max_range)
    eps = cfg.range_outlier
    gated = view & ((d2 < cfg.range_gate) | ((d2_b < cfg.gate) if eps > 0.0 else False))
    if only is not None:
        gated &= np.arange(landmarks.shape[0]) == only
    cand = np.flatnonzero(gated)
    near, confirmed = confirmation(node, cand, stamp, landmarks.shape[0], cfg)
    mem = remember(node, bearing, rng, stamp, cfg, float(range_sigma(rng, cfg)))
    clutter = Hypothesis(hyp.mean, hyp.cov, hyp.log_weight + log_clutter)
    out = [Node(clutter, node.used, -1, near, node.root, mem)]
    out.extend(resighting_children(node, bearing, rng, stamp, cfg, log_detect, lambda r: range_sigma(r, cfg)))
    log_in = math.log1p(-eps) if eps > 0.0 else 0.0
    log_out = math.log(eps / cfg.max_range) if eps > 0.0 else -math.inf
    for j in cand:
        bit = 1 << int(j)
        if node.used & bit or not confirmed[j]:
            continue
        joint = -math.inf
        if d2[j] < cfg.range_gate:
            joint = log_in - 0.5 * d2[j] - 0.5 * math.log((2.0 * math.pi) ** 2 * det[j])
        alone = log_out - 0.5 * d2_b[j] - 0.5 * math.log(2.0 * math.pi * s[j, 0, 0])
        if joint >= alone:  # the range is an inlier: the joint update
            gain = ph[j].T @ inv[j]  # (5, 2)
            mean = hyp.mean + gain @ nu[j]
            cov = hyp.cov - gain @ ph[j]
        else:  # the range is an outlier (density eps / max_range): the bearing's update alone
            g1 = ph[j, 0] / s[j, 0, 0]  # (5,)
            mean = hyp.mean + g1 * nu[j, 0]
            cov = hyp.cov - np.outer(g1, ph[j, 0])
        mean[2] = wrap(float(mean[2]))
        lw = hyp.log_weight + capped(log_detect + max(joint, alone), log_clutter, cfg)
        mem_j = carried(node.unmapped, hyp.mean, mean)
        out.append(Node(Hypothesis(mean, 0.5 * (cov + cov.T), lw), node.used | bit, int(j), near, node.root,
                        mem_j))  # fmt: skip
    return out


def missed_detections(nodes: list[Node], landmarks: FloatArray, cfg: MhtConfig) -> list[Node]:
    """Negative information at the end of a frame: each hypothesis loses ``log(1 − p_detect)`` per map
    landmark it predicts inside the field of view (``|β| ≤ fov``) and ``max_range`` but did not use in
    the frame (a pose that explains a false bearing as a landmark usually also predicts landmarks that
    were not seen). Off (the nodes returned as they are) when ``p_detect`` is 0."""
    if cfg.p_detect <= 0.0:
        return nodes
    log_miss = math.log1p(-cfg.p_detect)
    bits = 1 << np.arange(landmarks.shape[0], dtype=np.int64)
    out = []
    for n in nodes:
        h, _, rng = range_bearing_jacobians(n.hyp.mean, landmarks)
        unused = (np.int64(n.used & ((1 << 62) - 1)) & bits) == 0
        missed = int(np.count_nonzero((np.abs(h[:, 0]) <= cfg.fov) & (rng <= cfg.max_range) & unused))
        out.append(Node(Hypothesis(n.hyp.mean, n.hyp.cov, n.hyp.log_weight + missed * log_miss), n.used,
                        n.landmark, n.near, n.root, n.unmapped))  # fmt: skip
    return out


def branch_objects_range(node: Node, bearing: float, rng: float, objects: tuple[FloatArray, FloatArray],
                         cfg: MhtConfig, log_clutter: float, log_detect: float) -> list[Node]:  # fmt: skip
    """`branch_objects` for a range–bearing measurement: one child per moving object j whose (β, ρ)
    innovation passes ``range_gate``, without a state update, log-weight ``+ log(1 − p_clutter) +
    log N(ν_j; 0, S_j)`` with ``S_j = H P Hᵀ + H_o C_j H_oᵀ + diag(σ_β², σ_ρ²)`` (H_o = −H's position
    columns: the object's position enters with the opposite sign)."""
    hyp = node.hyp
    pos, cov_o = objects
    h, jac, pred = range_bearing_jacobians(hyp.mean, pos)
    nu = np.stack([wrap_angle(bearing - h[:, 0]), rng - h[:, 1]], axis=-1)
    jo = -jac[:, :, :2]
    s = np.einsum("mai,ij,mbj->mab", jac, hyp.cov, jac) + np.einsum("mai,mij,mbj->mab", jo, cov_o, jo)
    s[:, 0, 0] += cfg.sigma_bearing**2
    s[:, 1, 1] += range_sigma(pred, cfg) ** 2
    det = s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] * s[:, 1, 0]
    d2 = (s[:, 1, 1] * nu[:, 0] ** 2 - (s[:, 0, 1] + s[:, 1, 0]) * nu[:, 0] * nu[:, 1]
          + s[:, 0, 0] * nu[:, 1] ** 2) / det  # fmt: skip
    out: list[Node] = []
    for j in np.flatnonzero((d2 < cfg.range_gate) & (np.abs(h[:, 0]) <= cfg.fov) & (pred <= cfg.max_range)):
        bit = 1 << (64 + int(j))
        if node.used & bit:
            continue
        lw = hyp.log_weight + capped(
            log_detect - 0.5 * float(d2[j]) - 0.5 * math.log((2.0 * math.pi) ** 2 * det[j]), log_clutter, cfg
        )
        out.append(Node(Hypothesis(hyp.mean, hyp.cov, lw), node.used | bit, OBJECT_BASE - int(j), node.near,
                        node.root, node.unmapped))  # fmt: skip
    return out
