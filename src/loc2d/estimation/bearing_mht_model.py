"""The state, motion and measurement model of the multi-hypothesis bearing EKF
(`loc2d.estimation.bearing_mht`) and its configuration.

State ``s = (x, y, ψ, g, k)``: the pose, the gain g of the odometry's heading increment and the scale k
of its translation. Motion model between events (increment ``u = (dx, dy, dψ)`` in the robot frame at
the previous event, covariance ``Q`` of the increment's error)::

    x' = x + k·(cos ψ·dx − sin ψ·dy),   y' = y + k·(sin ψ·dx + cos ψ·dy),   ψ' = ψ + g·dψ,   g' = g,
    k' = k

Measurement: ``β = atan2(l_y − y, l_x − x) − ψ + n``, ``n ~ N(0, σ_β²)`` (the bearing model of
`loc2d.estimation.bearing_ekf`, extended by zero columns for g and k). With a range (range–bearing
sensors: reflector scanners, MRCLAM's camera) also ``ρ = |l − p| + m``, ``m ~ N(0, σ_ρ²)`` with
``σ_ρ = sigma_range + sigma_range_relative · ρ̂`` (ρ̂ the predicted range), independent of n.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

import numpy as np

from loc2d._kernels.core import wrap
from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle

__all__ = [
    "Hypothesis",
    "MhtConfig",
    "bearing_jacobians",
    "check_known",
    "check_ranges",
    "predict_hypothesis",
    "predict_jacobian",
    "range_bearing_jacobians",
]


@dataclass(frozen=True)
class MhtConfig:
    """Parameters of the multi-hypothesis bearing EKF (radians, metres, seconds).

    sigma_bearing : bearing noise σ_β.
    gate : χ²(1) gate on a landmark's squared normalised innovation (11.0: p = 0.999).
    fov : half field of view; landmarks predicted outside ``|β| ≤ fov`` are not candidates.
    max_range : landmarks farther than this are not candidates.
    p_clutter : prior probability that a bearing is not from a map landmark.
    max_hypotheses : hypotheses kept after each bearing.
    per_root : at most this many of them descend from the same initial (or seeded) hypothesis, so that
        distinct initial modes (e.g. the two poses a nearly point-symmetric map allows) are kept until the
        bearings tell them apart by ``prune_log_ratio`` instead of being crowded out by the children of one.
    merge_threshold : squared Mahalanobis distance (x, y, ψ) under which a child merges into a better one.
    moment_merge : merged children are combined by moment matching (the Gaussian-sum reduction: weights
        add, mean and covariance of the mixture; within a group of landmarks closer than the bearing
        noise this is the probabilistic data association of the group's members and the clutter
        hypothesis); else the worse child is dropped.
    prune_log_ratio : hypotheses this many nats below the best are dropped.
    gain_walk : random walk of the turn gain g [1/√s].
    estimate_gain : estimate g (else it keeps its initial value).
    scale_walk : random walk of the translation scale k [1/√s].
    estimate_scale : estimate k (else it keeps its initial value).
    sigma_range, sigma_range_relative : range noise σ_ρ = sigma_range + sigma_range_relative · ρ̂ [m, -]
        (used only when ranges are given).
    p_detect : > 0: probability that a landmark in the field of view and range is detected in a frame;
        each hypothesis loses log(1 − p_detect) per such landmark it did not use in the frame (negative
        information). 0 disables it.
    range_score_cap : > 0: with ranges, a child's log-likelihood counts at most this many nats above the
        clutter child's (`loc2d.estimation._bearing_mht_ranges.capped`); 0 disables it.
    range_gate : χ²(2) gate on the squared normalised (bearing, range) innovation (13.8: p = 0.999).
    range_outlier : with ranges, prior probability ε that a landmark's range is an outlier (uniform over
        ``[0, max_range]``; its bearing still counts); 0: every range is Gaussian. 0.05 is a prior (the
        "random measurement" share of the beam mixture model, Thrun, Burgard & Fox, *Probabilistic
        Robotics* §6.3), not fitted to a log.
    unmapped_speed, unmapped_forget : with ranges, each hypothesis remembers the points it explained as
        clutter and may explain a later measurement as the same unmapped object, which moves at most
        ``unmapped_speed`` [m/s] and is forgotten ``unmapped_forget`` [s] after its last sighting
        (`loc2d.estimation._bearing_mht_unmapped`); ``unmapped_forget`` 0 disables it.
    confirm_window : > 0: a landmark is fused only if the same hypothesis had a bearing inside that
        landmark's gate within this many seconds before (temporal confirmation: a landmark is static
        and seen again, a false bearing that happens to fall inside a gate usually is not; the first
        bearing of each sighting only confirms). 0 disables it.
    """

    sigma_bearing: float = 0.02
    gate: float = 11.0
    fov: float = 0.7
    max_range: float = 10.0
    p_clutter: float = 0.2
    max_hypotheses: int = 12
    per_root: int = 3
    merge_threshold: float = 2.0
    moment_merge: bool = False
    prune_log_ratio: float = 20.0
    gain_walk: float = 0.002
    estimate_gain: bool = True
    scale_walk: float = 0.002
    estimate_scale: bool = False
    confirm_window: float = 0.0
    sigma_range: float = 0.1
    sigma_range_relative: float = 0.05
    range_gate: float = 13.8
    p_detect: float = 0.0
    range_score_cap: float = 0.0
    range_outlier: float = 0.05
    unmapped_speed: float = 0.3
    unmapped_forget: float = 5.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.range_outlier < 1.0:
            raise InputError(f"range_outlier must be in [0, 1), got {self.range_outlier}")
        if not (self.unmapped_speed >= 0 and self.unmapped_forget >= 0):
            raise InputError("unmapped_speed and unmapped_forget must be ≥ 0")
        if not 0.0 <= self.p_detect < 1.0:
            raise InputError(f"p_detect must be in [0, 1), got {self.p_detect}")
        if not (self.sigma_range > 0 and self.sigma_range_relative >= 0 and self.range_gate > 0):
            raise InputError("sigma_range and range_gate must be > 0 and sigma_range_relative ≥ 0")
        if not (self.sigma_bearing > 0 and self.gate > 0 and 0 < self.fov <= math.pi and self.max_range > 0):
            raise InputError("sigma_bearing, gate, fov (≤ π) and max_range must be > 0")
        if not (0.0 < self.p_clutter < 1.0):
            raise InputError(f"p_clutter must be in (0, 1), got {self.p_clutter}")
        if self.per_root < 1 or self.max_hypotheses < 1 or not self.prune_log_ratio > 0:
            raise InputError("max_hypotheses and per_root must be ≥ 1 and prune_log_ratio > 0")
        if not (self.gain_walk >= 0 and self.scale_walk >= 0 and self.confirm_window >= 0
                and self.merge_threshold >= 0):  # fmt: skip
            raise InputError("gain_walk, scale_walk, confirm_window and merge_threshold must be ≥ 0")


@dataclass(frozen=True, eq=False)
class Hypothesis:
    """One EKF of the bank: mean (5,) = (x, y, ψ, g, k), covariance (5, 5), log-weight (relative)."""

    mean: FloatArray
    cov: FloatArray
    log_weight: float = 0.0

    @classmethod
    def from_pose(
        cls, pose: ArrayLike, cov_pose: ArrayLike, *, gain: float = 1.0, sigma_gain: float = 0.1,
        scale: float = 1.0, sigma_scale: float = 0.0, log_weight: float = 0.0,
    ) -> Hypothesis:  # fmt: skip
        """A hypothesis from a pose (3,), its covariance (3, 3) and the priors of the turn gain g and the
        translation scale k."""
        p = np.asarray(pose, dtype=np.float64).reshape(-1)
        c = np.asarray(cov_pose, dtype=np.float64)
        if p.shape != (3,) or c.shape != (3, 3):
            raise InputError(f"pose must be (3,) and cov_pose (3, 3), got {p.shape} and {c.shape}")
        scalars = (gain, scale, sigma_gain, sigma_scale)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(c)) and all(math.isfinite(v) for v in scalars)):
            raise InputError("pose, cov_pose, gain, scale and their sigmas must be finite")
        mean = np.array([p[0], p[1], float(wrap_angle(p[2])), gain, scale])
        cov = np.zeros((5, 5))
        cov[:3, :3] = c
        cov[3, 3] = sigma_gain**2
        cov[4, 4] = sigma_scale**2
        return cls(mean, cov, float(log_weight))


def predict_jacobian(mean: ArrayLike, increment: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """F = ∂s'/∂s (5, 5) and G = ∂s'/∂u (5, 3) of the motion model at ``mean`` (5,) for u (3,)."""
    s = np.asarray(mean, dtype=np.float64)
    u = np.asarray(increment, dtype=np.float64)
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
    return f, g


def predict_hypothesis(
    hyp: Hypothesis, increment: ArrayLike, cov_increment: ArrayLike, dt: float, config: MhtConfig
) -> Hypothesis:
    """Propagate one hypothesis by an odometry increment (3,) with error covariance (3, 3) over dt [s]."""
    s = hyp.mean
    u = np.asarray(increment, dtype=np.float64)
    q = np.asarray(cov_increment, dtype=np.float64)
    f, g = predict_jacobian(s, u)
    p = hyp.cov
    fixed = [i for i, est in ((3, config.estimate_gain), (4, config.estimate_scale)) if not est]
    if fixed:  # a fixed gain or scale has no uncertainty to carry into the pose
        p = p.copy()
        p[fixed, :] = 0.0
        p[:, fixed] = 0.0
    c, si = math.cos(s[2]), math.sin(s[2])
    k = s[4]
    mean = np.array([s[0] + k * (c * u[0] - si * u[1]), s[1] + k * (si * u[0] + c * u[1]), s[2] + s[3] * u[2],
                     s[3], k])  # fmt: skip
    mean[2] = wrap(float(mean[2]))
    # the noise of Q is the increment's error: scaled by g and k like the increment
    cov = f @ p @ f.T + g @ q @ g.T
    ddt = max(dt, 0.0)
    if config.estimate_gain:
        cov[3, 3] += config.gain_walk**2 * ddt
    if config.estimate_scale:
        cov[4, 4] += config.scale_walk**2 * ddt
    if fixed:
        cov[fixed, :] = 0.0
        cov[:, fixed] = 0.0
    return Hypothesis(mean, 0.5 * (cov + cov.T), hyp.log_weight)


def bearing_jacobians(mean: ArrayLike, landmarks: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Predicted bearings (M,), their Jacobians (M, 5) w.r.t. (x, y, ψ, g, k) and ranges (M,)."""
    s = np.asarray(mean, dtype=np.float64)
    lm = np.asarray(landmarks, dtype=np.float64).reshape(-1, 2)
    dx = lm[:, 0] - s[0]
    dy = lm[:, 1] - s[1]
    q = np.maximum(dx * dx + dy * dy, 1e-12)
    h = wrap_angle(np.arctan2(dy, dx) - s[2])
    jac = np.zeros((lm.shape[0], 5))
    jac[:, 0] = dy / q
    jac[:, 1] = -dx / q
    jac[:, 2] = -1.0
    return h, jac, np.sqrt(q)


def range_bearing_jacobians(
    mean: ArrayLike, landmarks: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Predicted (bearing, range) pairs (M, 2) and their Jacobians (M, 2, 5) w.r.t. (x, y, ψ, g, k), and
    the ranges (M,) (the second column of the first output).

    ∂ρ/∂(x, y) = −(l − p)ᵀ/ρ; the range does not depend on ψ, g or k."""
    h, jb, rng = bearing_jacobians(mean, landmarks)
    s = np.asarray(mean, dtype=np.float64)
    lm = np.asarray(landmarks, dtype=np.float64).reshape(-1, 2)
    jac = np.zeros((lm.shape[0], 2, 5))
    jac[:, 0] = jb
    jac[:, 1, 0] = -(lm[:, 0] - s[0]) / rng
    jac[:, 1, 1] = -(lm[:, 1] - s[1]) / rng
    return np.stack([h, rng], axis=-1), jac, rng


def check_ranges(ranges: ArrayLike | None, k_all: int) -> FloatArray | None:
    """Ranges (K,) of K bearings [m], validated (NaN: that bearing has no range)."""
    if ranges is None:
        return None
    r = np.asarray(ranges, dtype=np.float64)
    if r.shape != (k_all,):
        raise InputError(f"ranges must be K = {k_all} values, got shape {r.shape}")
    if np.any(np.isinf(r)) or np.any(r[np.isfinite(r)] < 0):
        raise InputError("ranges must be ≥ 0 (NaN: no range)")
    return r


@overload
def check_known(known: None, k_all: int, m: int) -> None: ...
@overload
def check_known(known: ArrayLike, k_all: int, m: int) -> IntArray: ...
def check_known(known: ArrayLike | None, k_all: int, m: int) -> IntArray | None:
    """Landmark identities (K,) of K bearings over M landmarks (−1: not a landmark), validated."""
    if known is None:
        return None
    ids = np.asarray(known)
    if ids.shape != (k_all,) or not np.issubdtype(ids.dtype, np.integer):
        raise InputError(f"known must be K = {k_all} integer landmark indices, got {ids.shape} {ids.dtype}")
    if np.any((ids < -1) | (ids >= m)):
        raise InputError(f"known landmark indices must be −1 or in [0, {m}), got {ids.min()}..{ids.max()}")
    return ids.astype(np.intp)
