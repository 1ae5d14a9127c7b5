"""Robot posture from range–bearing measurements to known landmarks (reflector scanners, cameras that
give a range with each bearing), with its first-order covariance and Jacobians.

A range ``ρ_i`` with the bearing ``α_i`` puts landmark i at ``q_i = ρ_i (cos α_i, sin α_i)`` in the robot
frame, so ``L_i = p + R(ψ) q_i``: with two or more ranged landmarks the posture is the closed-form 2-D
rigid registration of the points q_i onto the landmarks L_i (Procrustes: ψ = arg Σ (q_i − q̄)* (L_i − L̄)
in complex notation, p = L̄ − R(ψ) q̄). Measurements without a range (NaN) still count as bearings;
with fewer than two ranges the start is the bearing closed form (Hanebeck & Schmidt eqs. (3)–(6),
`loc2d.estimation.bearings`), which needs N ≥ 3. One landmark with a range fixes the position only
given the heading (``p = L − R(ψ) q``), which is not a posture solve and is not offered here.

``refine`` Gauss-Newton steps then minimise ``Σ r_b,i²/σ_b,i² + Σ r_ρ,i²/σ_ρ,i²`` with ``r_b = wrap(α − h)``,
``r_ρ = ρ − |L − p|`` and the variances ``σ_α² + g_iᵀC_ig_i``, ``σ_ρ² + u_iᵀC_iu_i`` (bearing and range
noise plus the landmark covariance seen through each model's gradient). With A the 2N × 3 Jacobian of
the stacked predictions and W their weights, ``cov = (AᵀWA)⁻¹`` and ``∂z/∂(α, ρ) = cov AᵀW`` (the
first-order covariance of the converged estimator; exact for the closed form when it zeroes the
residuals).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.estimation.bearings import (
    STATUS_COLLINEAR,
    STATUS_OK,
    BearingSolution,
    position_from_bearings,
    predict_bearings,
    predict_bearings_jacobians,
)
from loc2d.geometry.angles import wrap_angle

__all__ = ["RangeBearingSolution", "predict_ranges", "predict_ranges_jacobians", "solve_range_bearings"]


def predict_ranges(pose: ArrayLike, landmarks_xy: ArrayLike) -> FloatArray:
    """Ranges ``|L_i − p|`` of landmarks ``(..., N, 2)`` from poses ``(..., 3)`` → ``(..., N)``."""
    p = np.asarray(pose, dtype=np.float64)
    d = np.asarray(landmarks_xy, dtype=np.float64) - p[..., None, :2]
    return np.asarray(np.hypot(d[..., 0], d[..., 1]))


def predict_ranges_jacobians(pose: ArrayLike, landmarks_xy: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """∂ρ_i/∂(x, y, ψ) (..., N, 3) = (−(L_i − p)ᵀ/ρ_i, 0) and ∂ρ_i/∂L_i (..., N, 2) = (L_i − p)ᵀ/ρ_i."""
    p = np.asarray(pose, dtype=np.float64)
    d = np.asarray(landmarks_xy, dtype=np.float64) - p[..., None, :2]
    rho = np.hypot(d[..., 0], d[..., 1])[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = d / rho
    return np.concatenate([-u, np.zeros_like(u[..., :1])], axis=-1), u


@dataclass(frozen=True, eq=False)
class RangeBearingSolution(BearingSolution):
    """`BearingSolution` of a range–bearing solve, plus ``jac_ranges`` (..., 3, N) = ∂pose/∂ρ (zero
    columns for measurements without a range). ``residual`` is the largest bearing residual [rad]."""

    jac_ranges: FloatArray = field(default_factory=lambda: np.zeros((3, 0)))


def _broadcast(x: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    try:
        return np.broadcast_to(a, shape)
    except ValueError:
        raise InputError(f"{name} must broadcast to {shape}, got {a.shape}") from None


def _procrustes(lm: FloatArray, al: FloatArray, rho: FloatArray) -> FloatArray:
    """Closed-form posture (..., 3) from the ranged measurements (weights 1 where ρ is finite)."""
    m = np.isfinite(rho).astype(np.float64)
    r0 = np.where(m > 0, rho, 0.0)
    q = r0[..., None] * np.stack([np.cos(al), np.sin(al)], axis=-1)
    cnt = np.maximum(m.sum(axis=-1), 1.0)[..., None]
    lbar = np.einsum("...n,...ni->...i", m, lm) / cnt
    qbar = np.einsum("...n,...ni->...i", m, q) / cnt
    lc = lm - lbar[..., None, :]
    qc = q - qbar[..., None, :]
    dot = np.einsum("...n,...n->...", m, qc[..., 0] * lc[..., 0] + qc[..., 1] * lc[..., 1])
    crs = np.einsum("...n,...n->...", m, qc[..., 0] * lc[..., 1] - qc[..., 1] * lc[..., 0])
    psi = np.arctan2(crs, dot)
    c, s = np.cos(psi), np.sin(psi)
    px = lbar[..., 0] - (c * qbar[..., 0] - s * qbar[..., 1])
    py = lbar[..., 1] - (s * qbar[..., 0] + c * qbar[..., 1])
    return np.stack([px, py, wrap_angle(psi)], axis=-1)


def _model(z: FloatArray, lm: FloatArray, var_b: FloatArray, var_r: FloatArray, cov_l: FloatArray,
           has_r: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:  # fmt: skip
    """Stacked Jacobians A (..., 2N, 3), ∂h/∂L (..., 2N, 2) and weights (..., 2N) at poses z."""
    ab, gb = predict_bearings_jacobians(z, lm)
    ar, gr = predict_ranges_jacobians(z, lm)
    vb = var_b + np.einsum("...i,...ij,...j->...", gb, cov_l, gb)
    vr = var_r + np.einsum("...i,...ij,...j->...", gr, cov_l, gr)
    wb = 1.0 / np.maximum(vb, 1e-300)
    wr = np.where(has_r > 0, 1.0 / np.maximum(vr, 1e-300), 0.0)
    a = np.concatenate([ab, np.where(has_r[..., None] > 0, ar, 0.0)], axis=-2)
    g = np.concatenate([gb, np.where(has_r[..., None] > 0, gr, 0.0)], axis=-2)
    return a, g, np.concatenate([wb, wr], axis=-1)


def solve_range_bearings(
    landmarks_xy: ArrayLike,
    bearings: ArrayLike,
    ranges: ArrayLike,
    *,
    sigma_bearing: ArrayLike = 1e-3,
    sigma_range: ArrayLike = 1e-2,
    cov_landmarks: ArrayLike | None = None,
    refine: int = 3,
    min_conditioning: float = 1e-6,
) -> RangeBearingSolution:
    """Posture, covariance and Jacobians from N range–bearing measurements (see the module docstring).

    Parameters
    ----------
    landmarks_xy : array_like, shape (..., N, 2)
    bearings : array_like, shape (..., N) [rad, CCW from the robot's x-axis]
    ranges : array_like, shape (..., N) [m]; NaN where a measurement has no range. Each item needs
        ≥ 2 ranges, or N ≥ 3 bearings.
    sigma_bearing, sigma_range : σ of each bearing [rad] and range [m] (broadcast to (..., N)).
    cov_landmarks : array_like, shape (..., N, 2, 2) or (2, 2), optional.
    refine : Gauss-Newton iterations after the closed form.
    min_conditioning : items whose normal matrix (x, y and ψ·mean distance, unit weights) has
        σ_min/σ_max below this are flagged degenerate (`BearingStatus.COLLINEAR`: e.g. two ranges to
        coincident landmarks).

    Returns
    -------
    RangeBearingSolution
        Falsy when any batch item is degenerate.
    """
    lm = np.asarray(landmarks_xy, dtype=np.float64)
    al = np.asarray(bearings, dtype=np.float64)
    rho = np.asarray(ranges, dtype=np.float64)
    if lm.ndim < 2 or lm.shape[-1] != 2 or al.ndim < 1 or lm.shape[-2] != al.shape[-1]:
        raise InputError(
            f"landmarks_xy must be (..., N, 2) and bearings (..., N), got {lm.shape}, {al.shape}"
        )
    n = al.shape[-1]
    batch = np.broadcast_shapes(lm.shape[:-2], al.shape[:-1], rho.shape[:-1] if rho.ndim else ())
    lm = np.broadcast_to(lm, (*batch, n, 2))
    al = np.broadcast_to(al, (*batch, n))
    rho = _broadcast(rho, (*batch, n), "ranges")
    if not (np.all(np.isfinite(lm)) and np.all(np.isfinite(al))) or np.any(np.isinf(rho)) or np.any(rho < 0):
        raise InputError("landmarks and bearings must be finite and ranges ≥ 0 (NaN: no range)")
    if refine < 0:
        raise InputError("refine must be ≥ 0")
    has_r = np.isfinite(rho).astype(np.float64)
    n_r = has_r.sum(axis=-1)
    if np.any((n_r < 2) & (n < 3)):
        raise InputError("each solve needs at least 2 ranges or 3 bearings")
    var_b = _broadcast(np.asarray(sigma_bearing, dtype=np.float64) ** 2, (*batch, n), "sigma_bearing")
    var_r = _broadcast(np.asarray(sigma_range, dtype=np.float64) ** 2, (*batch, n), "sigma_range")
    cov_l = np.zeros((*batch, n, 2, 2)) if cov_landmarks is None else _broadcast(
        cov_landmarks, (*batch, n, 2, 2), "cov_landmarks")  # fmt: skip
    pose = _procrustes(lm, al, rho)
    if n >= 3 and np.any(n_r < 2):
        cf = position_from_bearings(lm, al, on_degenerate="nan")
        pose = np.where((n_r < 2)[..., None], np.nan_to_num(cf), pose)
    r_obs = np.where(has_r > 0, rho, 0.0)
    for _ in range(refine):
        a, _g, w = _model(pose, lm, var_b, var_r, cov_l, has_r)
        res = np.concatenate([wrap_angle(al - predict_bearings(pose, lm)),
                              has_r * (r_obs - predict_ranges(pose, lm))], axis=-1)  # fmt: skip
        ata = np.einsum("...ki,...k,...kj->...ij", a, w, a)
        # pseudo-inverse: a singular item (degenerate geometry) takes its minimum-norm step
        rhs = np.einsum("...ki,...k,...k->...i", a, w, res)
        step = np.einsum("...ij,...j->...i", np.linalg.pinv(ata), rhs)
        pose = pose + np.where(np.isfinite(step), step, 0.0)
        pose[..., 2] = wrap_angle(pose[..., 2])
    a, g, w = _model(pose, lm, var_b, var_r, cov_l, has_r)
    dist = np.sqrt(np.mean(np.sum((lm - pose[..., None, :2]) ** 2, axis=-1), axis=-1))
    col = np.stack([np.ones_like(dist), np.ones_like(dist), 1.0 / np.maximum(dist, 1e-300)], -1)
    scaled = a * col[..., None, :]
    sv = np.linalg.svd(scaled * np.sqrt(np.where(w > 0, 1.0, 0.0))[..., None], compute_uv=False)
    cond = np.where(sv[..., 0] > 0, sv[..., -1] / np.maximum(sv[..., 0], 1e-300), 0.0)
    good = (cond >= min_conditioning) & np.all(np.isfinite(pose), axis=-1)
    ata = np.einsum("...ki,...k,...kj->...ij", a, w, a)
    cov = np.linalg.inv(np.where(good[..., None, None], ata, np.eye(3)))
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    jac = np.einsum("...ij,...kj,...k->...ik", cov, a, w)  # (..., 3, 2N)
    jac_l = -(jac[..., :n, None] * g[..., None, :n, :] + jac[..., n:, None] * g[..., None, n:, :])
    residual = np.max(np.abs(wrap_angle(al - predict_bearings(pose, lm))), axis=-1)
    status = np.where(good, STATUS_OK, STATUS_COLLINEAR).astype(np.intp)
    bad = ~good

    def zeroed(x: FloatArray, item_dims: int) -> FloatArray:
        return np.where(bad.reshape(bad.shape + (1,) * item_dims), 0.0, x)

    return RangeBearingSolution(
        zeroed(pose, 1), zeroed(cov, 2), cond, zeroed(residual, 0), zeroed(jac[..., :n], 2), zeroed(jac_l, 3),
        status, jac_ranges=zeroed(jac[..., n:], 2),
    )
