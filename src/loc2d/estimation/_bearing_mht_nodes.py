"""The hypotheses of the multi-hypothesis bearing EKF (`loc2d.estimation.bearing_mht`) as tree nodes:
branching one hypothesis on a bearing (clutter, landmark and moving-object children), moment-matched
merging, and the merge / cap / prune step of the bank."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._kernels.core import wrap
from loc2d._typing import FloatArray
from loc2d.estimation.bearing_mht_model import Hypothesis, MhtConfig, bearing_jacobians
from loc2d.geometry.angles import wrap_angle

__all__ = ["OBJECT_BASE", "Node", "branch", "branch_objects", "confirmation", "merged", "prune"]


@dataclass(frozen=True, eq=False)
class Node:
    hyp: Hypothesis
    used: int  # bit mask of the landmarks this hypothesis used in the current frame
    landmark: int  # association of the last bearing (−1 clutter)
    near: FloatArray | None = None  # (M,) last time a bearing fell inside each landmark's gate
    root: int = 0  # index of the initial / seeded hypothesis this one descends from
    unmapped: FloatArray | None = None  # (J, 7) unmapped points (`loc2d.estimation._bearing_mht_unmapped`)


OBJECT_BASE = -2
"""Association code of moving object j: ``OBJECT_BASE − j`` (−1 is clutter, ≥ 0 a landmark)."""


def branch_objects(node: Node, bearing: float, objects: tuple[FloatArray, FloatArray], cfg: MhtConfig,
                     log_detect: float) -> list[Node]:  # fmt: skip
    hyp = node.hyp
    pos, cov_o = objects
    h, jac, rng = bearing_jacobians(hyp.mean, pos)
    nu = wrap_angle(bearing - h)
    jo = -jac[:, :2]  # ∂β/∂(object position)
    s = (np.einsum("mi,ij,mj->m", jac, hyp.cov, jac) + np.einsum("mi,mij,mj->m", jo, cov_o, jo)
         + cfg.sigma_bearing**2)  # fmt: skip
    d2 = nu * nu / s
    out: list[Node] = []
    for j in np.flatnonzero((d2 < cfg.gate) & (np.abs(h) <= cfg.fov) & (rng <= cfg.max_range)):
        bit = 1 << (64 + int(j))
        if node.used & bit:
            continue
        lw = hyp.log_weight + log_detect - 0.5 * float(d2[j]) - 0.5 * math.log(2.0 * math.pi * float(s[j]))
        out.append(Node(Hypothesis(hyp.mean, hyp.cov, lw), node.used | bit, OBJECT_BASE - int(j), node.near,
                         node.root))  # fmt: skip
    return out


def confirmation(node: Node, cand: np.ndarray, stamp: float, n_landmarks: int,
                 cfg: MhtConfig) -> tuple[FloatArray | None, np.ndarray]:  # fmt: skip
    """The node's last-seen stamps with the gated landmarks ``cand`` seen now, and which landmarks
    (M,) may be associated: all, or with ``cfg.confirm_window`` those seen within it."""
    near = node.near
    if cfg.confirm_window > 0 and near is not None:
        confirmed = stamp - near <= cfg.confirm_window
        if cand.size:
            near = near.copy()
            near[cand] = stamp
        return near, confirmed
    return near, np.ones(n_landmarks, dtype=bool)


def branch(node: Node, bearing: float, stamp: float, landmarks: FloatArray, cfg: MhtConfig,
              log_clutter: float, log_detect: float, only: int | None = None) -> list[Node]:  # fmt: skip
    """Clutter child plus one updated child per gated landmark (``only``: that landmark alone, −1 none)."""
    hyp = node.hyp
    h, jac, rng = bearing_jacobians(hyp.mean, landmarks)
    nu = wrap_angle(bearing - h)
    ph = jac @ hyp.cov  # (M, 5)
    s = np.einsum("mi,mi->m", ph, jac) + cfg.sigma_bearing**2
    d2 = nu * nu / s
    gated = (d2 < cfg.gate) & (np.abs(h) <= cfg.fov) & (rng <= cfg.max_range)
    if only is not None:  # identified landmark: the association is given, the gate still applies
        gated &= np.arange(landmarks.shape[0]) == only
    cand = np.flatnonzero(gated)
    near, confirmed = confirmation(node, cand, stamp, landmarks.shape[0], cfg)
    out = [Node(Hypothesis(hyp.mean, hyp.cov, hyp.log_weight + log_clutter), node.used, -1, near, node.root)]
    for j in cand:
        bit = 1 << int(j)
        if node.used & bit or not confirmed[j]:
            continue
        k = ph[j] / s[j]
        mean = hyp.mean + k * nu[j]
        mean[2] = wrap(float(mean[2]))
        cov = hyp.cov - np.outer(k, ph[j])
        lw = hyp.log_weight + log_detect - 0.5 * d2[j] - 0.5 * math.log(2.0 * math.pi * s[j])
        out.append(Node(Hypothesis(mean, 0.5 * (cov + cov.T), lw), node.used | bit, int(j), near, node.root))
    return out


def merged(group: list[Node]) -> Node:
    """Moment-matched merge of a best node and the children absorbed by it (weights exp(log-weight))."""
    head = group[0]
    if len(group) == 1:
        return head
    lw = np.array([n.hyp.log_weight for n in group])
    top = float(lw.max())
    w = np.exp(lw - top)
    tot = float(w.sum())
    w /= tot
    d = np.array([n.hyp.mean - head.hyp.mean for n in group])
    d[:, 2] = wrap_angle(d[:, 2])
    dm = w @ d
    e = d - dm
    cov = np.einsum("n,nij->ij", w, np.array([n.hyp.cov for n in group])) + np.einsum("n,ni,nj->ij", w, e, e)
    mean = head.hyp.mean + dm
    mean[2] = wrap(float(mean[2]))
    hyp = Hypothesis(mean, 0.5 * (cov + cov.T), top + math.log(tot))
    used = 0
    for n in group:  # the mixture already holds every member's update: none of their landmarks again
        used |= n.used
    return Node(hyp, used, head.landmark, head.near, head.root, head.unmapped)


def prune(children: list[Node], cfg: MhtConfig) -> list[Node]:
    """Merge, cap and prune the children; log-weights re-normalised to the best."""
    children.sort(key=lambda n: -n.hyp.log_weight)
    kept: list[list[Node]] = []
    inv: list[FloatArray] = []
    per: dict[int, int] = {}
    for c in children:
        dup = -1
        for i, ki in enumerate(inv):
            e = c.hyp.mean[:3] - kept[i][0].hyp.mean[:3]
            e[2] = wrap(float(e[2]))
            if float(e @ ki @ e) < cfg.merge_threshold:
                dup = i
                break
        if dup >= 0:
            if cfg.moment_merge:
                kept[dup].append(c)
            continue
        if per.get(c.root, 0) >= cfg.per_root or len(kept) >= cfg.max_hypotheses:
            continue
        kept.append([c])
        per[c.root] = per.get(c.root, 0) + 1
        inv.append(np.asarray(np.linalg.inv(c.hyp.cov[:3, :3] + 1e-12 * np.eye(3)), dtype=np.float64))
    nodes = [merged(g) for g in kept]
    best = max(n.hyp.log_weight for n in nodes)
    nodes.sort(key=lambda n: -n.hyp.log_weight)
    return [
        Node(Hypothesis(n.hyp.mean, n.hyp.cov, n.hyp.log_weight - best), n.used, n.landmark, n.near, n.root,
             n.unmapped)
        for n in nodes
        if n.hyp.log_weight - best > -cfg.prune_log_ratio
    ]
