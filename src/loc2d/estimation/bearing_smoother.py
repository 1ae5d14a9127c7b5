"""Batch bearing-only smoother with iterated re-association (offline localization of a whole log).

A filter decides each association from the past only; a wrong one biases the pose and the next
ones follow. Offline, with the whole log at hand, the trajectory can be re-estimated from all bearings
and all odometry at once, and the associations re-decided at the smoothed poses, which are better than
any filtered pose. This module solves

    min Σ_f ρ_o(‖r_odo,f‖²) + Σ_e ρ(r_β,e²) + Σ_s (random-walk and prior terms of g, k)

over the poses ``X_f = (x, y, ψ)`` of every frame f (bearings with equal stamps form one frame), the
turn gain g and the translation scale k of the odometry (piecewise constant over ``segment``
seconds), by iteratively reweighted Gauss–Newton (Cauchy weights ``ρ'`` with scale ``robust_scale``
in whitened units: a bearing from an unmapped object or a wrong association is down-weighted instead of
bending the trajectory; the odometry term is Gaussian unless ``odometry_robust_scale`` is finite),
re-associating every bearing with the nearest landmark in bearing after each solve.

Residuals (whitened):

- odometry between frames f−1 and f, increment ``u = (dx, dy, dψ)`` with error covariance ``Q``
  (diagonal used): ``Δ = R(ψ_{f−1})ᵀ (p_f − p_{f−1})``, ``r = W (Δ − k·u_xy, wrap(ψ_f − ψ_{f−1} − g·dψ))``;
- bearing e in frame f to landmark l: ``r = wrap(β_e − atan2(l_y − y_f, l_x − x_f) + ψ_f) / σ_β``
  (the measurement model of `loc2d.estimation.bearing_mht`);
- ``(g_{s+1} − g_s)/σ_gw``, ``(k_{s+1} − k_s)/σ_kw`` between segments and weak priors on g_0, k_0.

The association of bearing e is the visible landmark (``|h| ≤ fov``, range ≤ ``max_range``) with the
smallest ``|β − h|`` if that is below ``assoc_gate``, each landmark at most once per frame (greedy by
residual); else the bearing is unassociated (−1) and carries no residual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation._bearing_smoother_terms import (
    bearing_residuals,
    cauchy_weight,
    linearize,
    n_prior_rows,
    rho,
)
from loc2d.estimation.bearing_mht import check_known
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.sensor_offset import to_sensor

#: Marquardt damping: the start (and floor) and the ceiling.
_LM_START = 1e-6
_LM_MAX = 1e8

__all__ = ["SmootherConfig", "SmootherResult", "associate_bearings", "smooth_bearings"]


@dataclass(frozen=True)
class SmootherConfig:
    """Parameters of the batch smoother (radians, metres, seconds).

    sigma_bearing : bearing noise σ_β.
    robust_scale : Cauchy scale of the bearing residuals in whitened units (residual / σ).
    odometry_robust_scale : Cauchy scale of the odometry residuals (inf: Gaussian). A filter's
        trajectory, the usual start, jumps at every update by many per-frame odometry σ, so a robust
        odometry term starts out with nearly every increment down-weighted and the bearings alone
        bend the trajectory; on MRCLAM Dataset 7 (Vicon-started bank) the Gaussian odometry term
        gave lower median and p90 errors for 4 of 5 robots than a Cauchy scale of 2.
    assoc_gate : largest |β − h| [rad] for an association.
    fov, max_range : visibility of a landmark for the association.
    segment : length [s] of the pieces over which g and k are constant.
    sigma_gain_walk, sigma_scale_walk : change of g and k from one segment to the next (1σ).
    prior_gain, sigma_prior_gain, prior_scale, sigma_prior_scale : weak priors on g and k.
    estimate_gain, estimate_scale : estimate g and k (else they stay at their priors).
    camera_offset : (x, y) [m] of the camera in the robot frame (the bearings are taken there); with
        ``estimate_camera_offset`` it is the prior mean (σ ``sigma_camera_offset`` per axis) of an offset
        estimated from the log (self-calibration: observable when the robot turns), else it is fixed.
    outer_iterations : re-association rounds; inner_iterations : Gauss–Newton steps per round.
    min_variance : floor of the odometry variances (a zero-length increment still ties its frames).
    """

    sigma_bearing: float = 0.02
    robust_scale: float = 1.0
    odometry_robust_scale: float = math.inf
    assoc_gate: float = 0.12
    fov: float = 0.7
    max_range: float = 10.0
    segment: float = 60.0
    sigma_gain_walk: float = 0.03
    sigma_scale_walk: float = 0.03
    prior_gain: float = 1.0
    sigma_prior_gain: float = 0.2
    prior_scale: float = 1.0
    sigma_prior_scale: float = 0.2
    estimate_gain: bool = True
    estimate_scale: bool = True
    outer_iterations: int = 6
    inner_iterations: int = 4
    min_variance: float = 1e-6
    camera_offset: tuple[float, float] = (0.0, 0.0)
    estimate_camera_offset: bool = False
    sigma_camera_offset: float = 0.2

    def __post_init__(self) -> None:
        pos = ("sigma_bearing", "robust_scale", "assoc_gate", "fov", "max_range", "segment",
               "sigma_gain_walk", "sigma_scale_walk", "sigma_prior_gain", "sigma_prior_scale",
               "min_variance", "sigma_camera_offset")  # fmt: skip
        for name in pos:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"smoother {name} must be finite and > 0, got {v}")
        v = self.odometry_robust_scale
        if not (isinstance(v, int | float) and v > 0 and not math.isnan(v)):
            raise InputError(f"smoother odometry_robust_scale must be > 0 (inf: Gaussian), got {v}")
        off = self.camera_offset
        if not (len(off) == 2 and all(isinstance(v, int | float) and math.isfinite(v) for v in off)):
            raise InputError(f"smoother camera_offset must be two finite numbers, got {off}")
        its = (self.outer_iterations, self.inner_iterations)
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in its) or min(its) < 1:
            raise InputError("outer_iterations and inner_iterations must be integers ≥ 1")


@dataclass(frozen=True, eq=False)
class SmootherResult:
    """poses (K, 3) at every event; landmarks (K,) association (−1 none); gains, scales (S,) per segment;
    segment_of (K,) each event's segment; weights (K,) final robust weight of each bearing (0 if
    unassociated); cost (final objective: robust bearing and odometry terms plus the Gaussian gain,
    scale and camera-offset terms); n_changed (association changes in the last round); camera_offset
    (2,) the camera's position in the robot frame (estimated or the configured one)."""

    poses: FloatArray
    landmarks: IntArray
    gains: FloatArray
    scales: FloatArray
    segment_of: IntArray
    weights: FloatArray
    cost: float
    n_changed: int
    camera_offset: FloatArray


def associate_bearings(
    poses: ArrayLike, bearings: ArrayLike, frame: ArrayLike, landmarks: ArrayLike, config: SmootherConfig
) -> IntArray:
    """Nearest-in-bearing association (K,) of bearings (K,) seen from poses (K, 3) (−1: none); ``frame``
    (K,) groups bearings of one frame, in which each landmark is used at most once."""
    x = np.asarray(poses, dtype=np.float64)
    b = np.asarray(bearings, dtype=np.float64).reshape(-1)
    fr = np.asarray(frame).reshape(-1)
    lm = np.asarray(landmarks, dtype=np.float64)
    if x.shape != (b.shape[0], 3) or fr.shape != b.shape or lm.ndim != 2 or lm.shape[1] != 2:
        raise InputError(
            f"poses (K, 3), bearings (K,), frame (K,), landmarks (M, 2) expected, got {x.shape}, {b.shape}, "
            f"{fr.shape}, {lm.shape}"
        )
    if lm.shape[0] == 0:
        return np.full(b.shape[0], -1, dtype=np.intp)
    dx = lm[None, :, 0] - x[:, None, 0]
    dy = lm[None, :, 1] - x[:, None, 1]
    h = wrap_angle(np.arctan2(dy, dx) - x[:, None, 2])
    res = np.abs(wrap_angle(b[:, None] - h))
    ok = (np.abs(h) <= config.fov) & (np.hypot(dx, dy) <= config.max_range) & (res <= config.assoc_gate)
    res = np.where(ok, res, np.inf)
    out = np.full(b.shape[0], -1, dtype=np.intp)
    best = np.argmin(res, axis=1)
    has = np.isfinite(res[np.arange(b.shape[0]), best])
    out[has] = best[has]
    # a landmark claimed twice in one frame: the better residual keeps it, the other takes its next best
    m = lm.shape[0]
    claim = out >= 0
    key = fr[claim].astype(np.int64) * m + out[claim]
    uniq, counts = np.unique(key, return_counts=True)
    for f in np.unique(uniq[counts > 1] // m):
        taken: set[int] = set()
        for e in sorted(np.flatnonzero(fr == f), key=lambda e: float(np.min(res[e]))):
            cand = [int(j) for j in np.argsort(res[e]) if np.isfinite(res[e, j]) and int(j) not in taken]
            out[e] = cand[0] if cand else -1
            if cand:
                taken.add(cand[0])
    return out


def smooth_bearings(
    stamps: ArrayLike,
    bearings: ArrayLike,
    increments: ArrayLike,
    cov_increments: ArrayLike,
    landmarks: ArrayLike,
    initial: ArrayLike,
    config: SmootherConfig | None = None,
    *,
    initial_gain: float | None = None,
    initial_scale: float | None = None,
    known: ArrayLike | None = None,
) -> SmootherResult:
    """Smooth a whole bearing log.

    Parameters
    ----------
    stamps : (K,) event times, non-decreasing; equal stamps form one frame.
    bearings : (K,) [rad].
    increments, cov_increments : (K, 3), (K, 3, 3) odometry increment from the previous event to each
        event and its error covariance (the layout of `loc2d.estimation.bearing_mht.track_mht`; zero
        within a frame).
    landmarks : (M, 2).
    initial : (K, 3) initial poses at the events (e.g. a filter's output); the first event's pose
        of each frame is used.
    known : (K,) optional identities (landmark index, −1: not a landmark): the association is then
        fixed to them instead of re-decided after each solve (identified landmarks; the association
        ceiling of a log).
    """
    cfg = config or SmootherConfig()
    t, b, inc, q, lm, x0 = _checked(stamps, bearings, increments, cov_increments, landmarks, initial)
    k_all = t.shape[0]
    pb = _Problem.build(t, b, inc, q, lm, cfg)
    n_f, n_s, n_pose, frame = pb.n_f, pb.n_s, 3 * pb.n_f, pb.frame
    xv = np.zeros(n_pose + 2 * n_s + 2)
    xv[:n_pose] = x0[pb.first].reshape(-1)
    xv[n_pose : n_pose + n_s] = cfg.prior_gain if initial_gain is None else initial_gain
    xv[n_pose + n_s : n_pose + 2 * n_s] = cfg.prior_scale if initial_scale is None else initial_scale
    xv[n_pose + 2 * n_s :] = cfg.camera_offset
    if known is None:
        assoc = associate_bearings(to_sensor(x0, np.asarray(cfg.camera_offset)), b, frame, lm, cfg)
    else:
        assoc = check_known(known, k_all, lm.shape[0])
    n_changed = 0
    lam = _LM_START
    for outer in range(cfg.outer_iterations):
        xv, lam, converged = _gauss_newton(pb, xv, assoc, lam)
        if known is not None:  # fixed association: only more Gauss–Newton steps, until they converge
            if converged:
                break
            continue
        cam = to_sensor(xv[:n_pose].reshape(n_f, 3), xv[n_pose + 2 * n_s :])
        new_assoc = associate_bearings(cam[frame], b, frame, lm, cfg)
        n_changed = int(np.count_nonzero(new_assoc != assoc))
        assoc = new_assoc
        if n_changed == 0 and outer > 0:
            break
    cost = pb.total(pb.linearize(xv, assoc)[0])
    off = xv[n_pose + 2 * n_s :].copy()
    rb = bearing_residuals(to_sensor(xv[:n_pose].reshape(n_f, 3), off), b, frame, assoc, lm, cfg)
    weights = np.zeros(k_all)
    weights[assoc >= 0] = cauchy_weight(rb, cfg.robust_scale)
    poses = xv[:n_pose].reshape(n_f, 3)[frame].copy()
    gains = xv[n_pose : n_pose + n_s].copy()
    scales = xv[n_pose + n_s : n_pose + 2 * n_s].copy()
    return SmootherResult(poses, assoc, gains, scales, pb.seg_f[frame], weights, cost, n_changed, off)


def _checked(
    stamps: ArrayLike, bearings: ArrayLike, increments: ArrayLike, cov_increments: ArrayLike,
    landmarks: ArrayLike, initial: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:  # fmt: skip
    """The inputs of `smooth_bearings` as float arrays, their shapes and values validated."""
    t = np.asarray(stamps, dtype=np.float64).reshape(-1)
    b = np.asarray(bearings, dtype=np.float64).reshape(-1)
    inc = np.asarray(increments, dtype=np.float64)
    q = np.asarray(cov_increments, dtype=np.float64)
    lm = np.asarray(landmarks, dtype=np.float64)
    x0 = np.asarray(initial, dtype=np.float64)
    k_all = t.shape[0]
    if b.shape != (k_all,) or inc.shape != (k_all, 3) or q.shape != (k_all, 3, 3) or x0.shape != (k_all, 3):
        raise InputError(
            f"stamps (K,), bearings (K,), increments (K, 3), covariances (K, 3, 3) and initial (K, 3) must "
            f"agree, got {t.shape}, {b.shape}, {inc.shape}, {q.shape}, {x0.shape}"
        )
    if lm.ndim != 2 or lm.shape[1] != 2 or lm.shape[0] == 0:
        raise InputError(f"landmarks must be (M ≥ 1, 2), got {lm.shape}")
    for name, a in (("stamps", t), ("bearings", b), ("increments", inc), ("covariances", q),
                    ("initial", x0), ("landmarks", lm)):  # fmt: skip
        if not np.all(np.isfinite(a)):
            raise InputError(f"{name} must be finite")
    if k_all < 2:
        raise InputError("smooth_bearings needs at least 2 events")
    if np.any(np.diff(t) < 0):
        raise InputError("stamps must be non-decreasing")
    return t, b, inc, q, lm, x0


@dataclass(frozen=True, eq=False)
class _Problem:
    """The fixed data of one smoothing problem: F frames (``first`` event of each, ``frame`` of each
    event), the increments between frames (F, 3) and their whitening (F, 3), S segments (``seg_f`` of
    each frame), the bearings, the landmarks and the configuration."""

    n_f: int
    n_s: int
    first: IntArray
    frame: IntArray
    u: FloatArray
    wsd: FloatArray
    seg_f: IntArray
    b: FloatArray
    lm: FloatArray
    cfg: SmootherConfig

    @classmethod
    def build(
        cls, t: FloatArray, b: FloatArray, inc: FloatArray, q: FloatArray, lm: FloatArray, cfg: SmootherConfig
    ) -> _Problem:
        new = np.r_[True, np.diff(t) > 0]
        frame = np.cumsum(new) - 1
        first = np.flatnonzero(new)
        # increments between frames: summed over the events of a frame (all but the first are zero)
        u = inc[first]
        var = np.maximum(np.stack([q[first, 0, 0], q[first, 1, 1], q[first, 2, 2]], axis=1), cfg.min_variance)
        wsd = 1.0 / np.sqrt(var)  # (F, 3)
        seg_f = np.floor((t[first] - t[0]) / cfg.segment).astype(np.intp)
        return cls(first.size, int(seg_f[-1]) + 1, first, frame, u, wsd, seg_f, b, lm, cfg)

    @property
    def n_odo(self) -> int:
        return 3 * (self.n_f - 1)

    @property
    def n_prior(self) -> int:
        return n_prior_rows(self.n_s, self.cfg)

    def linearize(self, xv: FloatArray, assoc: IntArray) -> tuple[FloatArray, sp.csr_matrix]:
        return linearize(xv, self.n_f, self.n_s, self.u, self.wsd, self.seg_f, self.b, self.frame, assoc,
                          self.lm, self.cfg)  # fmt: skip

    def total(self, r: FloatArray) -> float:
        """The robust objective of whitened residuals r."""
        n_odo, n_prior = self.n_odo, self.n_prior
        return (rho(r[:n_odo], self.cfg.odometry_robust_scale) + rho(r[n_odo : r.size - n_prior],
                self.cfg.robust_scale) + rho(r[r.size - n_prior :], math.inf))  # fmt: skip


def _gauss_newton(
    pb: _Problem, xv: FloatArray, assoc: IntArray, lam: float
) -> tuple[FloatArray, float, bool]:
    """Up to ``inner_iterations`` IRLS steps at a fixed association: (state, damping, converged)."""
    cfg = pb.cfg
    c = cfg.robust_scale
    n_odo, n_prior, n_pose = pb.n_odo, pb.n_prior, 3 * pb.n_f
    for _ in range(cfg.inner_iterations):
        # one IRLS step, Marquardt-damped and accepted only if the robust cost does not rise (a bearing
        # linearised far from its minimum can ask for a step of metres: a wrong start, few bearings)
        r, jac = pb.linearize(xv, assoc)
        w = cauchy_weight(r, c)
        w[:n_odo] = cauchy_weight(r[:n_odo], cfg.odometry_robust_scale)
        w[r.size - n_prior :] = 1.0  # the gain, scale and camera-offset terms are Gaussian
        jw = sp.diags(w) @ jac
        h = (jac.T @ jw).tocsc()
        g = jac.T @ (w * r)
        d_h = h.diagonal()
        c0 = pb.total(r)
        while True:
            damped = h + sp.diags(lam * d_h + 1e-9)
            dx = _solve_spd(damped.tocsc(), -g)
            if not np.all(np.isfinite(dx)):
                raise InputError("smooth_bearings: the normal equations are singular")
            x_new = xv + dx
            x_new[2:n_pose:3] = wrap_angle(x_new[2:n_pose:3])
            c1 = pb.total(pb.linearize(x_new, assoc)[0])
            if c1 <= c0 or lam >= _LM_MAX:
                break
            lam *= 10.0
        if c1 > c0:  # no step lowers the cost: at a minimum
            return xv, lam, True
        xv = x_new
        lam = max(lam / 10.0, _LM_START)
        if float(np.max(np.abs(dx[:n_pose]))) < 1e-6:
            return xv, lam, True
    return xv, lam, False


def _solve_spd(a: sp.csc_matrix, b: FloatArray) -> FloatArray:
    """Solve the damped normal equations a x = b (a symmetric positive definite): sparse LU with a
    symmetric minimum-degree ordering and diagonal pivots (the chain of poses and the few dense gain,
    scale and offset columns fill in little; several times faster than the default column ordering)."""
    try:
        lu = spla.splu(a, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError:  # exactly singular: not finite, as the default solver reports it
        return np.full(b.shape, np.nan)
    x: FloatArray = lu.solve(b)
    return x
