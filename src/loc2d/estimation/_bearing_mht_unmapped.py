"""Unmapped objects remembered by each hypothesis of the multi-hypothesis EKF
(`loc2d.estimation.bearing_mht`) with range–bearing measurements.

A range–bearing measurement that a hypothesis explains as clutter is a point in that hypothesis' world
frame. Another robot, a person or a parked cart is seen again at (nearly) the same place in the next
frames, and a pose that explains those re-sightings as a map landmark then gains the full landmark
likelihood at every frame over the true pose, which can only call them clutter again (MRCLAM: a
teammate parked in front of the camera for 7 s makes a wrong seeded pose win by ~7 nats a frame).

Each hypothesis therefore keeps its unmapped points (``Node.unmapped``, (J, 7) rows
``x, y, C_xx, C_xy, C_yy, t_last, mode``: position [m], its covariance [m²], the time of its last
sighting [s] and its motion mode `UNDECIDED` / `STATIC` / `MOVING`). A later measurement may be
explained as a re-sighting of point j (at most once per frame; association −1 like clutter: not a
map landmark): without a state update, weighted ``log(1 − p_clutter) + log N(ν; 0, S)`` — the same prior as a
landmark's (an object that exists is detected like a landmark), with
``S = H_o C_j' H_oᵀ + diag(σ_β², σ_ρ²)``, H_o = −H's position columns (no pose term: the point was
placed from this hypothesis' own pose, whose error it shares) and
``C_j' = C_j`` for a static object and ``C_j + (unmapped_speed · Δt)² I`` for a moving one (it may have
moved since its last sighting Δt ago). An object's first re-sighting branches into both modes, with
the prior `P_MOVING` paid once; later re-sightings keep the object's mode.
The child's point is then fused with the new measurement's point (Kalman update of the position with
the measurement's covariance ``G diag(σ_β², σ_ρ²) Gᵀ``, G = ∂point/∂(β, ρ)). The clutter child adds
the point as a new object. Points not seen for ``unmapped_forget`` seconds are dropped; at most
`MAX_UNMAPPED` are kept (the oldest go first).

The object's birth still costs the clutter density once, and the repeated sightings no longer count as
independent evidence for a pose that claims them as a landmark.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._typing import FloatArray, IntArray
from loc2d.estimation._bearing_mht_nodes import Node
from loc2d.estimation.bearing_mht_model import Hypothesis, MhtConfig, range_bearing_jacobians
from loc2d.geometry.angles import wrap_angle

__all__ = ["MAX_UNMAPPED", "MOVING", "P_MOVING", "STATIC", "UNDECIDED", "measured_point", "remember",
           "resighting_children"]

#: Unmapped points kept per hypothesis.
MAX_UNMAPPED = 8

#: Motion modes of an unmapped point (``Node.unmapped[:, 6]``): not yet re-sighted, static, moving.
UNDECIDED, STATIC, MOVING = 0.0, 1.0, 2.0

#: Prior probability that an unmapped object moves (paid once per object, at its first re-sighting).
P_MOVING = 0.5


def measured_point(pose: FloatArray, bearing: float, rng: float, sigma_b: float,
                   sigma_r: float) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """The measurement's point (2,) in the world frame of ``pose`` (3,) and its covariance (2, 2) from
    the bearing and range noise alone, ``G diag(σ_β², σ_ρ²) Gᵀ``."""
    th = float(pose[2]) + bearing
    c, s = math.cos(th), math.sin(th)
    pt = np.array([pose[0] + rng * c, pose[1] + rng * s])
    g = np.array([[-rng * s, c], [rng * c, s]])
    cov: FloatArray = g @ np.diag([sigma_b**2, sigma_r**2]) @ g.T
    return pt, cov


def _alive(mem: FloatArray | None, stamp: float, cfg: MhtConfig) -> FloatArray:
    """The rows of ``mem`` seen within ``unmapped_forget`` of ``stamp`` ((J, 7), possibly empty)."""
    if mem is None or mem.shape[0] == 0:
        return np.zeros((0, 7))
    out: FloatArray = mem[stamp - mem[:, 5] <= cfg.unmapped_forget]
    return out


def remember(node: Node, bearing: float, rng: float, stamp: float, cfg: MhtConfig,
             sigma_r: float) -> FloatArray | None:  # fmt: skip
    """The unmapped points of ``node``'s clutter child: the live ones plus this measurement's point."""
    if cfg.unmapped_forget <= 0.0:
        return node.unmapped
    pt, cov = measured_point(node.hyp.mean, bearing, rng, cfg.sigma_bearing, sigma_r)
    row = np.array([pt[0], pt[1], cov[0, 0], cov[0, 1], cov[1, 1], stamp, UNDECIDED])
    mem = _alive(node.unmapped, stamp, cfg)
    return np.vstack([mem[-(MAX_UNMAPPED - 1):], row[None]])


def resighting_children(node: Node, bearing: float, rng: float, stamp: float, cfg: MhtConfig,
                        log_detect: float, sigma_of: object) -> list[Node]:  # fmt: skip
    """One child per remembered point of ``node`` that explains the measurement (see the module
    docstring): no state update, the point fused with the measurement; ``sigma_of`` maps a predicted
    range to σ_ρ (`loc2d.estimation._bearing_mht_ranges.range_sigma`)."""
    if cfg.unmapped_forget <= 0.0:
        return []
    mem = _alive(node.unmapped, stamp, cfg)
    if mem.shape[0] == 0:
        return []
    out: list[Node] = []
    for mode, prior in ((STATIC, math.log1p(-P_MOVING)), (MOVING, math.log(P_MOVING))):
        if mode == MOVING and cfg.unmapped_speed <= 0.0:
            continue
        rows = np.flatnonzero((mem[:, 6] == UNDECIDED) | (mem[:, 6] == mode))
        cost = np.where(mem[rows, 6] == UNDECIDED, prior, 0.0)  # the mode's prior, once per object
        out.extend(_resight(node, mem, rows, cost, mode, bearing, rng, stamp, cfg, log_detect, sigma_of))
    return out


def _resight(node: Node, mem: FloatArray, rows: IntArray, cost: FloatArray, mode: float, bearing: float,
             rng: float, stamp: float, cfg: MhtConfig, log_detect: float,
             sigma_of: object) -> list[Node]:  # fmt: skip
    """The re-sighting children of the points ``rows`` of ``mem`` in motion ``mode`` (see
    `resighting_children`), each log-weighted ``+ cost`` more."""
    if rows.size == 0:
        return []
    hyp = node.hyp
    m = mem[rows]
    h, jac, pred = range_bearing_jacobians(hyp.mean, m[:, :2])
    nu = np.stack([wrap_angle(bearing - h[:, 0]), rng - h[:, 1]], axis=-1)  # (J, 2)
    grow = (cfg.unmapped_speed * (stamp - m[:, 5])) ** 2 if mode == MOVING else np.zeros(rows.size)
    c_o = np.stack([np.stack([m[:, 2] + grow, m[:, 3]], -1), np.stack([m[:, 3], m[:, 4] + grow], -1)], -2)
    jo = -jac[:, :, :2]
    s = np.einsum("mai,mij,mbj->mab", jo, c_o, jo)
    sr = np.asarray(sigma_of(pred), dtype=np.float64)  # type: ignore[operator]
    s[:, 0, 0] += cfg.sigma_bearing**2
    s[:, 1, 1] += sr**2
    det = s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] * s[:, 1, 0]
    d2 = (s[:, 1, 1] * nu[:, 0] ** 2 - (s[:, 0, 1] + s[:, 1, 0]) * nu[:, 0] * nu[:, 1]
          + s[:, 0, 0] * nu[:, 1] ** 2) / det  # fmt: skip
    fresh = m[:, 5] < stamp  # one sighting per frame
    out: list[Node] = []
    for i in np.flatnonzero((d2 < cfg.range_gate) & fresh & (np.abs(h[:, 0]) <= cfg.fov)):
        j = int(rows[i])
        pt, cov_z = measured_point(hyp.mean, bearing, rng, cfg.sigma_bearing, float(sr[i]))
        gain = c_o[i] @ np.linalg.inv(c_o[i] + cov_z)
        pos = mem[j, :2] + gain @ (pt - mem[j, :2])
        cov = c_o[i] - gain @ c_o[i]
        upd = mem.copy()
        upd[j] = (pos[0], pos[1], cov[0, 0], 0.5 * (cov[0, 1] + cov[1, 0]), cov[1, 1], stamp, mode)
        lw = (hyp.log_weight + log_detect + float(cost[i]) - 0.5 * float(d2[i])
              - 0.5 * math.log((2.0 * math.pi) ** 2 * det[i]))  # fmt: skip
        out.append(Node(Hypothesis(hyp.mean, hyp.cov, lw), node.used, -1, node.near, node.root, upd))
    return out
