"""Bearings of moving objects, told from bearings of static landmarks without a map or a pose.

A static point seen from a moving camera leaves rays that all pass through it; a moving object's rays
(another robot of a team) do not meet in one point. The test runs in the dead-reckoning frame of the
camera's own odometry, so it needs neither the map nor the tracker's pose, and it is causal: bearing
k is judged from the frames of the ``window`` seconds before it.

For bearing k (ray from the camera's dead-reckoned position o_k at world angle θ_k = ψ_k + β_k) and a
range r on a grid (``ranges``), the candidate static point is ``p(r) = o_k + r (cos θ_k, sin θ_k)``.
An earlier frame f *sees* p(r) when its predicted bearing ``h_f(r) = ∠(p(r) − o_f) − ψ_f`` lies in
the field of view (|h| ≤ ``fov``) and p(r) within ``max_range``; it *supports* p(r) when one of its
bearings β lies within the gate, ``(β − h_f(r))² ≤ gate · σ_f²`` with

    σ_f² = 2 σ_β² + Var ψ(f, k) + (σ_g · |Δψ(f, k)|)² + Var xy(f, k) / |p − o_f|²,

the two bearings' noise, the dead-reckoned heading's error between frame f and event k (the
increments' heading variances summed, plus the turn-rate gain's prior ``sigma_gain`` times the turn
commanded in between: commanded turn rates overstate the turn) and the position's error seen at the
point's distance.

Bearing k is *static-supported* when some r is supported by at least ``min_support`` earlier frames
and by at least ``min_share`` of the earlier frames that see it; it is *moving* when it is not
supported although, at every r, at least ``min_support`` earlier frames saw p(r) — the ray has been in
view long enough to be confirmed and was not (a ray just come into view, e.g. a landmark entering the
field of view, is *unknown*, not moving). A stationary camera sees a static point at a constant
angle and a moving object at a changing one, so the test needs no parallax; an object moving along
the line of sight, or standing still, is not detected (it is a static point while it stands).

The thresholds are stated rules, not fitted: ``gate`` is the χ²₁ quantile of the trackers'
association gate, ``sigma_gain`` the trackers' prior on the turn-rate gain, ``min_share`` one half
(a static landmark is detected in at least as many of the frames that see it as it is missed — the
majority rule), ``min_support`` two frames (a triangulation needs two rays besides bearing k's own).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._typing import BoolArray, FloatArray
from loc2d.errors import InputError

__all__ = ["MovingBearingConfig", "MovingBearings", "dead_reckoned", "moving_bearings"]


@dataclass(frozen=True)
class MovingBearingConfig:
    """Parameters of the moving-object test (radians, metres, seconds; see the module docstring).

    sigma_bearing : bearing noise σ_β.
    gate : χ²₁ gate on a frame's bearing against the candidate point's prediction.
    fov : half field of view of the camera.
    max_range : the farthest candidate point [m].
    min_range : the nearest candidate point [m].
    n_ranges : candidate ranges, geometrically spaced from ``min_range`` to ``max_range``.
    window : earlier frames of this many seconds judge a bearing.
    sigma_gain : relative error of the commanded turn (the turn-rate gain's prior σ).
    min_support : earlier frames that must support (and, to call it moving, see) a candidate point.
    min_share : share of the frames seeing a candidate point that must support it.
    """

    sigma_bearing: float = 0.02
    gate: float = 11.0
    fov: float = 0.7
    max_range: float = 10.0
    min_range: float = 0.3
    n_ranges: int = 48
    window: float = 10.0
    sigma_gain: float = 0.1
    min_support: int = 2
    min_share: float = 0.5

    def __post_init__(self) -> None:
        pos = {
            "sigma_bearing": self.sigma_bearing,
            "gate": self.gate,
            "fov": self.fov,
            "min_range": self.min_range,
            "window": self.window,
        }
        for name, v in pos.items():
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"moving-bearing {name} must be a finite number > 0, got {v}")
        if not (math.isfinite(self.max_range) and self.max_range > self.min_range):
            raise InputError(f"moving-bearing max_range must exceed min_range, got {self.max_range}")
        if self.n_ranges < 2 or self.min_support < 1:
            raise InputError("moving-bearing n_ranges must be >= 2 and min_support >= 1")
        if not (0.0 <= self.min_share <= 1.0 and self.sigma_gain >= 0 and self.fov <= math.pi):
            raise InputError("moving-bearing min_share must be in [0, 1], sigma_gain >= 0 and fov <= π")


@dataclass(frozen=True, eq=False)
class MovingBearings:
    """The verdict per bearing (K,): ``moving`` (confirmable and not confirmed), ``supported`` (a
    static point explains it), neither: unknown; ``support`` the most earlier frames supporting one
    candidate point."""

    moving: BoolArray
    supported: BoolArray
    support: np.ndarray


def dead_reckoned(increments: FloatArray, gain: float = 1.0) -> FloatArray:
    """Poses (K, 3) through the increments (K, 3) (row k from event k − 1 to k in the frame of k − 1;
    row 0 from the origin), heading unwrapped and scaled by ``gain``."""
    out = np.zeros((increments.shape[0], 3))
    x = y = th = 0.0
    for k, (dx, dy, dth) in enumerate(increments.tolist()):
        c, s = math.cos(th), math.sin(th)
        x, y, th = x + c * dx - s * dy, y + s * dx + c * dy, th + gain * dth
        out[k] = (x, y, th)
    return out


def _wrap(a: FloatArray) -> FloatArray:
    out: FloatArray = np.remainder(a + math.pi, 2.0 * math.pi) - math.pi
    return out


def moving_bearings(
    stamps: FloatArray,
    bearings: FloatArray,
    increments: FloatArray,
    covariances: FloatArray,
    config: MovingBearingConfig | None = None,
) -> MovingBearings:
    """The moving-object test (module docstring) on K bearing events: stamps (K,) non-decreasing
    (equal stamps: one frame), bearings (K,) [rad], the odometry increments (K, 3) and their error
    covariances (K, 3, 3) between events (the layout of `loc2d.estimation.bearing_mht.track_mht`)."""
    cfg = config or MovingBearingConfig()
    t = np.asarray(stamps, dtype=np.float64).reshape(-1)
    b = np.asarray(bearings, dtype=np.float64).reshape(-1)
    inc = np.asarray(increments, dtype=np.float64)
    cov = np.asarray(covariances, dtype=np.float64)
    k_all = t.shape[0]
    if b.shape != (k_all,) or inc.shape != (k_all, 3) or cov.shape != (k_all, 3, 3):
        raise InputError("stamps (K,), bearings (K,), increments (K, 3), covariances (K, 3, 3) must agree")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(b)) and np.all(np.isfinite(inc))):
        raise InputError("stamps, bearings and increments must be finite")
    if k_all > 1 and np.any(np.diff(t) < 0):
        raise InputError("stamps must be non-decreasing")
    pose = dead_reckoned(inc)
    cum_psi = np.cumsum(cov[:, 2, 2])
    cum_xy = np.cumsum(0.5 * (cov[:, 0, 0] + cov[:, 1, 1]))
    cum_turn = np.cumsum(np.abs(inc[:, 2]))
    first = np.flatnonzero(np.r_[True, t[1:] > t[:-1]]) if k_all else np.zeros(0, dtype=np.intp)
    frame = np.cumsum(np.r_[True, t[1:] > t[:-1]]) - 1 if k_all else np.zeros(0, dtype=np.intp)
    radii = np.geomspace(cfg.min_range, cfg.max_range, cfg.n_ranges)
    moving = np.zeros(k_all, dtype=bool)
    supported = np.zeros(k_all, dtype=bool)
    support = np.zeros(k_all, dtype=np.int64)
    for k in range(k_all):
        f0 = int(np.searchsorted(t[first], t[k] - cfg.window, side="left"))
        f1 = int(frame[k])  # earlier frames f0..f1−1
        if f1 <= f0:
            continue
        ev = first[f0:f1]
        n_sup, n_see = _support(k, ev, first, frame, t, b, pose, cum_psi, cum_xy, cum_turn, radii, cfg)
        best = int(n_sup.max())
        support[k] = best
        ok = (n_sup >= cfg.min_support) & (n_sup >= cfg.min_share * n_see)
        supported[k] = bool(ok.any())
        moving[k] = not supported[k] and bool(np.all(n_see >= cfg.min_support))
    return MovingBearings(moving, supported, support)


def _support(
    k: int, ev: np.ndarray, first: np.ndarray, frame: np.ndarray, t: FloatArray, b: FloatArray,
    pose: FloatArray, cum_psi: FloatArray, cum_xy: FloatArray, cum_turn: FloatArray, radii: FloatArray,
    cfg: MovingBearingConfig,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Frames supporting (R,) and seeing (R,) each candidate point of bearing k (frames starting at
    events ``ev``)."""
    xk, yk, pk = pose[k]
    th = pk + b[k]
    px = xk + radii * math.cos(th)  # (R,)
    py = yk + radii * math.sin(th)
    of = pose[ev]  # (F, 3): each earlier frame's pose (all events of a frame share it)
    dx = px[None, :] - of[:, 0:1]
    dy = py[None, :] - of[:, 1:2]
    dist = np.hypot(dx, dy)  # (F, R)
    h = _wrap(np.arctan2(dy, dx) - of[:, 2:3])
    sees = (np.abs(h) <= cfg.fov) & (dist <= cfg.max_range)
    var_psi = np.abs(cum_psi[k] - cum_psi[ev]) + (cfg.sigma_gain * np.abs(cum_turn[k] - cum_turn[ev])) ** 2
    var_xy = np.abs(cum_xy[k] - cum_xy[ev])
    var = 2.0 * cfg.sigma_bearing**2 + var_psi[:, None] + var_xy[:, None] / np.maximum(dist, 1e-3) ** 2
    lim = cfg.gate * var  # (F, R)
    hit = np.zeros_like(sees)
    for i, e in enumerate(ev.tolist()):  # the bearings of frame i
        stop = int(first[frame[e] + 1]) if frame[e] + 1 < first.shape[0] else b.shape[0]
        r = _wrap(b[e:stop, None] - h[i][None, :])  # (n_i, R)
        hit[i] = np.any(r * r <= lim[i][None, :], axis=0)
    hit &= sees
    return hit.sum(axis=0), sees.sum(axis=0)
