"""The stochastic baseline: an EKF on the same bearings and the same dead reckoning.

The set-membership tracker (`loc2d.estimation.set_membership`) is compared with this filter on
identical runs. Bounds become standard deviations of uniform errors: a bearing bound δα gives
``σ_α = δα/√3``; a landmark disc bound of radius r gives a per-axis variance ``r²/4`` (uniform in
the disc: ``cov = C^LM/4``); a dead-reckoning box of half-widths a (shape ``C^Δ = 3 diag(a²)``) gives
``cov = diag(a²)/3 = C^Δ/9``. Errors are treated as white — which they are not (biased landmarks,
correlated odometry): that is the point of the comparison.

Models (robot pose z = (x, y, ψ), landmark L):
- propagation ``z' = z ⊕ Δ`` with ``A = ∂(z ⊕ Δ)/∂z`` and ``Q = J_Δ cov_Δ J_Δᵀ``;
- bearing ``h(z, L) = atan2(L_y − y, L_x − x) − ψ`` with Jacobians in z and L; the landmark's
  uncertainty enters ``R = σ_α² + J_L cov_L J_Lᵀ``.
Association: the landmark (visible from the mean) with the smallest normalised innovation, accepted
if it passes the χ² gate and no other landmark does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from loc2d._kernels.core import jit, wrap
from loc2d._kernels.linalg import congruence, dot, matvec
from loc2d._kernels.visibility import blocked
from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian, Update, predict, update
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import compose_poses, compose_poses_jacobians
from loc2d.maps.landmarks import LandmarkMap, line_of_sight

#: χ²(1) quantile at 99.9 %
GATE_999 = 10.828


def sigma_from_bound(bound: ArrayLike) -> FloatArray:
    """Standard deviation of a uniform error on [−bound, bound]: ``bound/√3``."""
    return np.asarray(np.asarray(bound, dtype=np.float64) / math.sqrt(3.0))


def cov_from_box_shape(shape_bounds: ArrayLike) -> FloatArray:
    """Covariance of a uniform error in the box inscribed in ``3 diag(a²)``: ``C/9`` (…, 3, 3)."""
    return np.asarray(np.asarray(shape_bounds, dtype=np.float64) / 9.0)


def cov_from_disc_shape(shape_bounds: ArrayLike) -> FloatArray:
    """Covariance of a uniform error in the 2-D ellipse ``C``: ``C/4`` (…, 2, 2)."""
    return np.asarray(np.asarray(shape_bounds, dtype=np.float64) / 4.0)


def bearing_model(pose: ArrayLike, landmark_xy: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Predicted bearing and its Jacobians.

    Parameters
    ----------
    pose : array_like, shape (..., 3)
    landmark_xy : array_like, shape (..., 2)

    Returns
    -------
    h : ndarray (...,)
        ``atan2(L_y − y, L_x − x) − ψ``, wrapped.
    jac_pose : ndarray (..., 3)
        ``[(L_y − y)/ρ², −(L_x − x)/ρ², −1]``.
    jac_landmark : ndarray (..., 2)
        ``[−(L_y − y)/ρ², (L_x − x)/ρ²]``.
    """
    z = np.asarray(pose, dtype=np.float64)
    lm = np.asarray(landmark_xy, dtype=np.float64)
    dx = lm[..., 0] - z[..., 0]
    dy = lm[..., 1] - z[..., 1]
    rho2 = dx * dx + dy * dy
    if np.any(rho2 <= 0):
        raise InputError("bearing_model: the landmark coincides with the robot position")
    h = wrap_angle(np.arctan2(dy, dx) - z[..., 2])
    jz = np.stack(np.broadcast_arrays(dy / rho2, -dx / rho2, -np.ones_like(rho2)), axis=-1)
    jl = np.stack([-dy / rho2, dx / rho2], axis=-1)
    return h, jz, jl


def predict_increment(belief: Gaussian, increment: ArrayLike, cov_increment: ArrayLike) -> Gaussian:
    """EKF prediction with a dead-reckoning increment (robot frame) of covariance ``cov_increment``."""
    dz = np.asarray(increment, dtype=np.float64).reshape(3)
    ja, jb = compose_poses_jacobians(belief.mean, dz)
    q = jb @ np.asarray(cov_increment, dtype=np.float64) @ jb.T
    return predict(compose_poses(belief.mean, dz), belief.cov, ja, q)


def bearing_update(
    belief: Gaussian,
    bearing: float,
    landmark_xy: ArrayLike,
    cov_landmark: ArrayLike,
    sigma_bearing: float,
) -> Update:
    """EKF update with one bearing [rad] associated to the landmark ``landmark_xy`` (2,)."""
    h, jz, jl = bearing_model(belief.mean, landmark_xy)
    r = sigma_bearing**2 + jl @ np.asarray(cov_landmark, dtype=np.float64) @ jl
    nu = float(wrap_angle(bearing - h))
    out = update(belief.mean, belief.cov, [nu], jz.reshape(1, 3), [[r]])
    mean = out.belief.mean.copy()
    mean[2] = float(wrap_angle(mean[2]))
    belief_new = Gaussian(mean, out.belief.cov)
    return Update(belief_new, out.innovation, out.cov_innovation, out.gain, out.mahalanobis2)


def range_bearing_update(
    belief: Gaussian,
    bearing: float,
    rho: float,
    landmark_xy: ArrayLike,
    cov_landmark: ArrayLike,
    sigma_bearing: float,
    sigma_range: float,
) -> Update:
    """EKF update with one range–bearing measurement (bearing [rad], range ``rho`` [m], independent
    noises σ_α, σ_ρ) associated to ``landmark_xy`` (2,): the bearing model above plus
    ``ρ = |L − p|`` with ``∂ρ/∂z = (−(L − p)ᵀ/ρ, 0)``, ``∂ρ/∂L = (L − p)ᵀ/ρ``; the landmark's covariance
    enters the 2 × 2 ``R = diag(σ_α², σ_ρ²) + J_L cov_L J_Lᵀ`` (correlated through the landmark)."""
    h, jz, jl = bearing_model(belief.mean, landmark_xy)
    lm = np.asarray(landmark_xy, dtype=np.float64).reshape(2)
    d = lm - belief.mean[:2]
    dist = float(np.hypot(d[0], d[1]))
    jz2 = np.vstack([jz.reshape(1, 3), np.r_[-d / dist, 0.0]])
    jl2 = np.vstack([jl.reshape(1, 2), d / dist])
    r = np.diag([sigma_bearing**2, sigma_range**2]) + jl2 @ np.asarray(cov_landmark, dtype=np.float64) @ jl2.T
    nu = np.array([float(wrap_angle(bearing - h)), rho - dist])
    out = update(belief.mean, belief.cov, nu, jz2, r)
    mean = out.belief.mean.copy()
    mean[2] = float(wrap_angle(mean[2]))
    belief_new = Gaussian(mean, out.belief.cov)
    return Update(belief_new, out.innovation, out.cov_innovation, out.gain, out.mahalanobis2)


@dataclass(frozen=True)
class BearingEkfConfig:
    """Gate (χ², 1 dof) of the bearing association and the σ conversions of the bounds."""

    gate: float = GATE_999
    visibility_period: float = 0.05

    def __post_init__(self) -> None:
        if not (self.gate > 0 and self.visibility_period > 0):
            raise InputError("BearingEkfConfig: gate and visibility_period must be positive")


@dataclass(frozen=True, eq=False)
class EkfTrack:
    """The EKF's output over K bearing events: means (K, 3), covs (K, 3, 3), landmarks (K,) (−1 none)."""

    means: FloatArray
    covs: FloatArray
    landmarks: IntArray
    n_fused: int
    n_gated: int
    n_ambiguous: int


def run_bearing_ekf(
    initial: Gaussian,
    bearings: ArrayLike,
    increments: ArrayLike,
    cov_increments: ArrayLike,
    landmark_map: LandmarkMap,
    sigma_bearing: float,
    *,
    stamps: ArrayLike | None = None,
    cov_landmarks: ArrayLike | None = None,
    config: BearingEkfConfig | None = None,
    backend: Literal["numba", "reference"] = "numba",
) -> EkfTrack:
    """Run the EKF over K events (propagate with increment k, then update with bearing k).

    Parameters
    ----------
    initial : Gaussian
        Belief before the first event.
    bearings : array_like, shape (K,)
    increments : array_like, shape (K, 3)
        Dead-reckoning increments from the previous event to event k (robot frame).
    cov_increments : array_like, shape (K, 3, 3)
    landmark_map : LandmarkMap
    sigma_bearing : float
        σ_α [rad].
    stamps : array_like, shape (K,), optional
        Event times (visibility is recomputed every ``visibility_period``; every event without).
    cov_landmarks : array_like, shape (M, 2, 2), optional
        Default ``C^LM/4`` (uniform in the bound ellipse).
    backend : {"numba", "reference"}
        "reference" runs the steps through `loc2d.estimation.ekf.predict` / `update`; "numba" is the
        same filter (scalar Joseph-form update) in one jitted loop, tested equal to the reference.
    """
    cfg = config or BearingEkfConfig()
    al = np.asarray(bearings, dtype=np.float64).reshape(-1)
    k_all = al.shape[0]
    dz = np.asarray(increments, dtype=np.float64)
    cq = np.asarray(cov_increments, dtype=np.float64)
    if dz.shape != (k_all, 3) or cq.shape != (k_all, 3, 3):
        raise InputError(f"increments must be ({k_all}, 3) and cov_increments ({k_all}, 3, 3)")
    if len(landmark_map) == 0:
        raise InputError("the landmark map is empty")
    if not (math.isfinite(sigma_bearing) and sigma_bearing > 0):
        raise InputError(f"sigma_bearing must be positive, got {sigma_bearing}")
    lm = landmark_map.positions
    if cov_landmarks is None:
        cl = cov_from_disc_shape(landmark_map.shape_bounds)
    else:
        cl = np.asarray(cov_landmarks, dtype=np.float64)
    t = np.zeros(k_all) if stamps is None else np.asarray(stamps, dtype=np.float64).reshape(-1)
    if t.shape != (k_all,):
        raise InputError(f"stamps must have shape ({k_all},), got {t.shape}")
    mean0 = np.ascontiguousarray(initial.mean, dtype=np.float64).reshape(3)
    cov0 = np.ascontiguousarray(initial.cov, dtype=np.float64).reshape(3, 3)
    if backend == "reference":
        return _run_reference(
            mean0, cov0, al, dz, cq, landmark_map, cl, t, stamps is not None, sigma_bearing, cfg
        )
    if backend != "numba":
        raise InputError(f"backend must be 'numba' or 'reference', got {backend!r}")
    means = np.zeros((k_all, 3))
    covs = np.zeros((k_all, 3, 3))
    assoc = np.full(k_all, -1, dtype=np.intp)
    walls = np.ascontiguousarray(landmark_map.walls if landmark_map.walls.size else np.zeros((0, 2, 2)))
    params = np.array([float(sigma_bearing) ** 2, float(cfg.gate), float(cfg.visibility_period),
                       float(stamps is not None)])
    counts = _ekf_kernel(
        mean0, cov0, np.ascontiguousarray(al), np.ascontiguousarray(dz), np.ascontiguousarray(cq),
        np.ascontiguousarray(lm, dtype=np.float64), np.ascontiguousarray(cl, dtype=np.float64), walls,
        np.ascontiguousarray(t), params, (means, covs, assoc),
    )
    return EkfTrack(means, covs, assoc, int(counts[0]), int(counts[1]), int(counts[2]))


@jit
def _ekf_kernel(
    mean0: FloatArray,
    cov0: FloatArray,
    al: FloatArray,
    dz: FloatArray,
    cq: FloatArray,
    lm: FloatArray,
    cl: FloatArray,
    walls: FloatArray,
    t: FloatArray,
    params: FloatArray,
    out: tuple[FloatArray, FloatArray, IntArray],
) -> IntArray:  # pragma: no cover - jitted
    """The EKF loop: predict (z ⊕ Δ), gate all visible landmarks, scalar Joseph-form update.

    ``params`` = (σ_α², χ² gate, visibility period, 1 if stamps are given); ``out`` = (means, covs,
    landmarks) is written; returns the counts (fused, gated out, ambiguous). One loop (~100 lines)
    on purpose: the per-event state (mean, covariance, visibility) stays in registers, and the same
    steps are in `_run_reference` through `loc2d.estimation.ekf`, which the tests compare it to.
    """
    var_b, gate, vis_period = params[0], params[1], params[2]
    has_stamps = params[3] > 0.0
    means, covs, assoc = out
    m = lm.shape[0]
    mean = mean0.copy()
    cov = cov0.copy()
    vis = np.ones(m, dtype=np.bool_)
    t_vis = -np.inf
    ja = np.eye(3)
    jb = np.eye(3)
    counts = np.zeros(3, dtype=np.intp)
    for k in range(al.shape[0]):
        c = math.cos(mean[2])
        s = math.sin(mean[2])
        dx = dz[k, 0]
        dy = dz[k, 1]
        ja[0, 2] = -s * dx - c * dy
        ja[1, 2] = c * dx - s * dy
        jb[0, 0] = c
        jb[0, 1] = -s
        jb[1, 0] = s
        jb[1, 1] = c
        mean[0] += c * dx - s * dy
        mean[1] += s * dx + c * dy
        mean[2] += dz[k, 2]
        cov = congruence(ja, cov) + congruence(jb, cq[k])
        if (not has_stamps) or t[k] - t_vis >= vis_period:
            for j in range(m):
                vis[j] = not blocked(mean[0], mean[1], lm[j, 0], lm[j, 1], walls, 0.0)
            t_vis = t[k]
        a = al[k]
        if math.isfinite(a):
            n_ok = 0
            best = -1
            best_nu = 0.0
            best_ha = 0.0
            best_hb = 0.0
            for j in range(m):
                if not vis[j]:
                    continue
                ddx = lm[j, 0] - mean[0]
                ddy = lm[j, 1] - mean[1]
                rho2 = ddx * ddx + ddy * ddy
                if rho2 <= 0.0:
                    continue
                nu = wrap(a - (math.atan2(ddy, ddx) - mean[2]))
                ha = ddy / rho2
                hb = -ddx / rho2
                sv = (
                    ha * ha * (cov[0, 0] + cl[j, 0, 0])
                    + 2.0 * ha * hb * (cov[0, 1] + cl[j, 0, 1])
                    + hb * hb * (cov[1, 1] + cl[j, 1, 1])
                    - 2.0 * (ha * cov[0, 2] + hb * cov[1, 2])
                    + cov[2, 2]
                    + var_b
                )
                if nu * nu <= gate * sv:
                    n_ok += 1
                    best = j
                    best_nu = nu
                    best_ha = ha
                    best_hb = hb
            if n_ok == 1:
                j = best
                h = np.array([best_ha, best_hb, -1.0])
                r = var_b + (
                    best_ha * best_ha * cl[j, 0, 0] + 2.0 * best_ha * best_hb * cl[j, 0, 1]
                    + best_hb * best_hb * cl[j, 1, 1]
                )
                ph = matvec(cov, h)
                sv = dot(h, ph) + r
                gain = ph / sv
                ikh = np.eye(3)
                for i in range(3):
                    for q in range(3):
                        ikh[i, q] -= gain[i] * h[q]
                cov = congruence(ikh, cov)
                for i in range(3):
                    for q in range(3):
                        cov[i, q] += r * gain[i] * gain[q]
                for i in range(3):
                    mean[i] += gain[i] * best_nu
                assoc[k] = j
                counts[0] += 1
            elif n_ok == 0:
                counts[1] += 1
            else:
                counts[2] += 1
        mean[2] = wrap(mean[2])
        means[k] = mean
        covs[k] = cov
    return counts


def _run_reference(
    mean0: FloatArray,
    cov0: FloatArray,
    al: FloatArray,
    dz: FloatArray,
    cq: FloatArray,
    landmark_map: LandmarkMap,
    cl: FloatArray,
    t: FloatArray,
    has_stamps: bool,
    sigma_bearing: float,
    cfg: BearingEkfConfig,
) -> EkfTrack:
    """The EKF through `loc2d.estimation.ekf.predict` / `update` (the reference implementation)."""
    k_all = al.shape[0]
    lm = landmark_map.positions
    var_b = sigma_bearing**2
    means = np.zeros((k_all, 3))
    covs = np.zeros((k_all, 3, 3))
    assoc = np.full(k_all, -1, dtype=np.intp)
    n_fused = n_gated = n_amb = 0
    mean = mean0.copy()
    cov = cov0.copy()
    idx = np.arange(lm.shape[0])
    lm_x, lm_y = lm[:, 0].copy(), lm[:, 1].copy()
    cl00, cl01, cl11 = cl[:, 0, 0].copy(), cl[:, 0, 1].copy(), cl[:, 1, 1].copy()
    t_vis = -math.inf
    ja, jb = np.eye(3), np.eye(3)
    for k in range(k_all):
        mean, cov = _predict_reference(mean, cov, dz[k], cq[k], ja, jb)
        if not has_stamps or t[k] - t_vis >= cfg.visibility_period:
            idx = np.flatnonzero(line_of_sight(mean[:2], lm, landmark_map.walls))
            t_vis = float(t[k])
        if math.isfinite(al[k]) and idx.size:
            ddx = lm_x[idx] - mean[0]
            ddy = lm_y[idx] - mean[1]
            rho2 = ddx * ddx + ddy * ddy
            nu = wrap_angle(al[k] - (np.arctan2(ddy, ddx) - mean[2]))
            # H_z = (a, b, −1), H_L = (−a, −b) with a = Δy/ρ², b = −Δx/ρ²: S = H_z P H_zᵀ + σ² + H_L C_L H_Lᵀ
            ha = ddy / rho2
            hb = -ddx / rho2
            s_all = (
                ha * ha * (cov[0, 0] + cl00[idx])
                + 2.0 * ha * hb * (cov[0, 1] + cl01[idx])
                + hb * hb * (cov[1, 1] + cl11[idx])
                - 2.0 * (ha * cov[0, 2] + hb * cov[1, 2])
                + cov[2, 2]
                + var_b
            )
            ok = nu * nu <= cfg.gate * s_all
            n_ok = int(np.count_nonzero(ok))
            if n_ok == 1:
                i = int(np.argmax(ok))
                j = int(idx[i])
                hl = np.array([-ha[i], -hb[i]])
                r = var_b + float(hl @ cl[j] @ hl)
                hz = np.array([[ha[i], hb[i], -1.0]])
                upd = update(mean, cov, nu[i : i + 1], hz, np.array([[r]]))
                mean, cov = upd.belief.mean.copy(), upd.belief.cov
                assoc[k] = j
                n_fused += 1
            elif n_ok == 0:
                n_gated += 1
            else:
                n_amb += 1
        mean[2] = float(wrap_angle(mean[2]))
        means[k] = mean
        covs[k] = cov
    return EkfTrack(means, covs, assoc, n_fused, n_gated, n_amb)


def _predict_reference(
    mean: FloatArray, cov: FloatArray, dz: FloatArray, cq: FloatArray, ja: FloatArray, jb: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """z ⊕ Δ through `loc2d.estimation.ekf.predict` (the Jacobians of `compose_poses_jacobians`,
    written out for speed into the work matrices ``ja``, ``jb``)."""
    c, s_ = math.cos(mean[2]), math.sin(mean[2])
    dx, dy, dpsi = dz
    ja[0, 2] = -s_ * dx - c * dy
    ja[1, 2] = c * dx - s_ * dy
    jb[0, 0] = c
    jb[0, 1] = -s_
    jb[1, 0] = s_
    jb[1, 1] = c
    mean_pred = np.array([mean[0] + c * dx - s_ * dy, mean[1] + s_ * dx + c * dy, mean[2] + dpsi])
    pred = predict(mean_pred, cov, ja, jb @ cq @ jb.T)
    return pred.mean, pred.cov
