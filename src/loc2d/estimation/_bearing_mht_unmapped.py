"""Unmapped objects remembered by each hypothesis of the multi-hypothesis EKF
(`loc2d.estimation.bearing_mht`) with range–bearing measurements.

A range–bearing measurement that a hypothesis explains as clutter is a point in that hypothesis' world
frame. Another robot, a person or a parked cart is seen again at (nearly) the same place in the next
frames, and a pose that explains those re-sightings as a map landmark then gains the full landmark
likelihood at every frame over the true pose, which can only call them clutter again (MRCLAM: a
teammate parked in front of the camera for 7 s makes a wrong seeded pose win by ~7 nats a frame).

Each hypothesis therefore keeps its unmapped objects (``Node.unmapped``, (J, `WIDTH`) rows: position
and velocity ``x, y, vx, vy`` [m, m/s], the time of the last sighting [s], the motion mode
`UNDECIDED` / `STATIC` / `MOVING`, and the 4 × 4 covariance of (x, y, vx, vy) row by row). A later
measurement may be explained as a re-sighting of object j (at most once per frame; association −1
like clutter: not a map landmark): without a state update, weighted ``log(1 − p_clutter) +
log N(ν; 0, S)`` — the same prior as a landmark's (an object that exists is detected like a
landmark) — with the object predicted by the constant-velocity model (Bar-Shalom, Li & Kirubarajan,
*Estimation with Applications to Tracking and Navigation*, §6.3.2: white-noise acceleration of
spectral density ``unmapped_speed²`` [m²/s³] per axis; a static object keeps v = 0 and no noise) and
``S = H_o C_pp H_oᵀ + diag(σ_β², σ_ρ²)``, H_o = −H's position columns (no pose term: the point was
placed from this hypothesis' own pose, whose error it shares, and a landmark update that corrects the
pose carries the objects along, `carried`). The child's object is then updated by
the Kalman filter with the measurement's point and covariance ``G diag(σ_β², σ_ρ²) Gᵀ``, G =
∂point/∂(β, ρ). An object's first re-sighting branches into both modes, with the prior `P_MOVING` paid
once (a moving one starts at v = 0 with σ_v = ``unmapped_speed`` per axis); later re-sightings keep
the object's mode. The clutter child adds the point as a new object. Objects not seen for
``unmapped_forget`` seconds are dropped; at most `MAX_UNMAPPED` are kept (the oldest go first).

The object's birth still costs the clutter density once, and the repeated sightings no longer count as
independent evidence for a pose that claims them as a landmark.
"""

from __future__ import annotations

import math

import numpy as np

from loc2d._typing import FloatArray
from loc2d.estimation._bearing_mht_nodes import Node
from loc2d.estimation.bearing_mht_model import Hypothesis, MhtConfig, range_bearing_jacobians
from loc2d.geometry.angles import wrap_angle

__all__ = ["MAX_UNMAPPED", "MOVING", "P_MOVING", "STATIC", "UNDECIDED", "WIDTH", "carried", "measured_point",
           "object_covariance", "remember", "resighting_children"]  # fmt: skip

#: Unmapped objects kept per hypothesis.
MAX_UNMAPPED = 8

#: Motion modes of an unmapped object (column `MODE` of ``Node.unmapped``): not yet re-sighted,
#: static, moving.
UNDECIDED, STATIC, MOVING = 0.0, 1.0, 2.0

#: Prior probability that an unmapped object moves (paid once per object, at its first re-sighting).
P_MOVING = 0.5

#: Columns of a row of ``Node.unmapped``: x, y, vx, vy, the last sighting's time, the mode, then the
#: (4, 4) covariance of (x, y, vx, vy) row by row.
T_LAST, MODE, COV = 4, 5, 6
WIDTH = COV + 16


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


def object_covariance(row: FloatArray) -> FloatArray:
    """The (4, 4) covariance of (x, y, vx, vy) of one row of ``Node.unmapped``."""
    out: FloatArray = row[COV:WIDTH].reshape(4, 4)
    return out


def _predicted(row: FloatArray, mode: float, dt: float, q: float) -> tuple[FloatArray, FloatArray]:
    """State (4,) and covariance (4, 4) of an object ``dt`` after its last sighting in ``mode``: the
    constant-velocity model with white-noise acceleration of spectral density ``q`` per axis (a static
    object: unchanged, v = 0)."""
    x = row[:4].copy()
    c = object_covariance(row).copy()
    if mode != MOVING:
        return x, c
    if row[MODE] == UNDECIDED:  # its first re-sighting as a moving object: v = 0 ± sqrt(q · 1 s)
        c[2, 2] = c[3, 3] = q
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    x = f @ x
    qd = q * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
    c = f @ c @ f.T + np.kron(qd, np.eye(2))  # state order (x, y, vx, vy)
    return x, c


def carried(mem: FloatArray | None, old: FloatArray, new: FloatArray) -> FloatArray | None:
    """The unmapped objects (J, WIDTH) moved rigidly with a pose correction from ``old`` to ``new``
    (3,): an object was measured relative to this hypothesis' pose, so a landmark update that moves the
    pose moves it too (the correlated part of its error; positions, velocities and covariances
    rotated by the heading change)."""
    if mem is None or mem.shape[0] == 0:
        return mem
    dpsi = float(new[2] - old[2])
    c, s = math.cos(dpsi), math.sin(dpsi)
    rot = np.array([[c, -s], [s, c]])
    out = mem.copy()
    out[:, 0:2] = (mem[:, 0:2] - old[:2]) @ rot.T + new[:2]
    out[:, 2:4] = mem[:, 2:4] @ rot.T
    r4 = np.kron(np.eye(2), rot)  # (x, y, vx, vy): the same rotation on both blocks
    cov = mem[:, COV:WIDTH].reshape(-1, 4, 4)
    out[:, COV:WIDTH] = np.einsum("ij,njk,lk->nil", r4, cov, r4).reshape(-1, 16)
    return out


def _alive(mem: FloatArray | None, stamp: float, cfg: MhtConfig) -> FloatArray:
    """The rows of ``mem`` seen within ``unmapped_forget`` of ``stamp`` ((J, WIDTH), possibly empty)."""
    if mem is None or mem.shape[0] == 0:
        return np.zeros((0, WIDTH))
    out: FloatArray = mem[stamp - mem[:, T_LAST] <= cfg.unmapped_forget]
    return out


def remember(node: Node, bearing: float, rng: float, stamp: float, cfg: MhtConfig,
             sigma_r: float) -> FloatArray | None:  # fmt: skip
    """The unmapped objects of ``node``'s clutter child: the live ones plus this measurement's point."""
    if cfg.unmapped_forget <= 0.0:
        return node.unmapped
    pt, cov = measured_point(node.hyp.mean, bearing, rng, cfg.sigma_bearing, sigma_r)
    c4 = np.zeros((4, 4))
    c4[:2, :2] = cov
    row = np.concatenate([[pt[0], pt[1], 0.0, 0.0, stamp, UNDECIDED], c4.reshape(-1)])
    mem = _alive(node.unmapped, stamp, cfg)
    return np.vstack([mem[-(MAX_UNMAPPED - 1):], row[None]])


def resighting_children(node: Node, bearing: float, rng: float, stamp: float, cfg: MhtConfig,
                        log_detect: float, sigma_of: object) -> list[Node]:  # fmt: skip
    """One child per remembered object of ``node`` and motion mode that explains the measurement (see
    the module docstring): no state update, the object updated with the measurement; ``sigma_of`` maps
    a predicted range to σ_ρ (`loc2d.estimation._bearing_mht_ranges.range_sigma`)."""
    if cfg.unmapped_forget <= 0.0:
        return []
    mem = _alive(node.unmapped, stamp, cfg)
    if mem.shape[0] == 0:
        return []
    out: list[Node] = []
    for mode, prior in ((STATIC, math.log1p(-P_MOVING)), (MOVING, math.log(P_MOVING))):
        if mode == MOVING and cfg.unmapped_speed <= 0.0:
            continue
        fits = (mem[:, MODE] == UNDECIDED) | (mem[:, MODE] == mode)
        rows = np.flatnonzero(fits & (mem[:, T_LAST] < stamp))  # one sighting per frame
        for j in rows:
            cost = prior if mem[j, MODE] == UNDECIDED else 0.0  # the mode's prior, once per object
            kid = _resight(node, mem, int(j), mode, bearing, rng, stamp, cfg, sigma_of)
            if kid is not None:
                lw, upd = kid
                hyp = Hypothesis(node.hyp.mean, node.hyp.cov, node.hyp.log_weight + log_detect + cost + lw)
                out.append(Node(hyp, node.used, -1, node.near, node.root, upd))
    return out


def _resight(node: Node, mem: FloatArray, j: int, mode: float, bearing: float, rng: float, stamp: float,
             cfg: MhtConfig, sigma_of: object) -> tuple[float, FloatArray] | None:  # fmt: skip
    """The log-likelihood of the measurement as a re-sighting of object j in ``mode`` and the memory
    with that object updated, or None outside the gate / field of view."""
    hyp = node.hyp
    x, c = _predicted(mem[j], mode, stamp - float(mem[j, T_LAST]), cfg.unmapped_speed**2)
    h, jac, pred = range_bearing_jacobians(hyp.mean, x[None, :2])
    if abs(float(h[0, 0])) > cfg.fov:
        return None
    nu = np.array([float(wrap_angle(bearing - h[0, 0])), rng - h[0, 1]])
    jo = -jac[0, :, :2]
    sr = float(np.asarray(sigma_of(pred), dtype=np.float64).reshape(-1)[0])  # type: ignore[operator]
    s = jo @ c[:2, :2] @ jo.T + np.diag([cfg.sigma_bearing**2, sr**2])
    d2 = float(nu @ np.linalg.solve(s, nu))
    if d2 >= cfg.range_gate:
        return None
    pt, cov_z = measured_point(hyp.mean, bearing, rng, cfg.sigma_bearing, sr)
    gain = c[:, :2] @ np.linalg.inv(c[:2, :2] + cov_z)  # (4, 2): the point observes the position
    x = x + gain @ (pt - x[:2])
    c = c - gain @ c[:2, :]
    c = 0.5 * (c + c.T)
    upd = mem.copy()
    upd[j] = np.concatenate([x, [stamp, mode], c.reshape(-1)])
    return -0.5 * d2 - 0.5 * math.log((2.0 * math.pi) ** 2 * float(np.linalg.det(s))), upd
