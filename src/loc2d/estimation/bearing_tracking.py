"""Bearing association for tracking, and tracker loops that use it (set-membership and EKF).

The trackers of `loc2d.estimation.set_membership` and `loc2d.estimation.bearing_ekf` have a
built-in association; this module keeps the association separate, generic and configurable, and
drives both filters with the *same* rule so they can be compared on identical inputs:

- `associate_nearest`: given, per landmark, the innovation ν_j (measured − predicted bearing) and
  the half-width w_j of the window of bearings consistent with the current belief (set-membership:
  the projection of the set through the linearised bearing model plus the bearing bound δα plus the
  landmark bound; EKF: ``√(gate · S_j)``), the candidates are the landmarks with ``|ν_j| ≤ w_j``.
  The nearest candidate in normalised distance ``|ν_j| / w_j`` is accepted when the runner-up (any
  other landmark, candidate or not) is at least ``margin`` radians further in absolute innovation,
  ``|ν_2| − |ν_1| ≥ margin`` (a bearing between two landmarks is refused, not guessed).
- `track_set_membership`: propagate (eqs. (9)–(14) of Hanebeck & Schmidt) through H3's public
  `propagate`, associate, build the bearing strip (eqs. (18)–(23), H3's `bearing_strip`) and bound the
  intersection with `intersect_strip_projection` (the eq. (24) family, λ chosen on a grid by the
  size of the position projection; H3's `fuse_bearing` with the default linearisation margin picked
  λ = 0 — no reduction — for most single-bearing updates on a synthetic course, so the sets only
  grew). Without ``linearization_margin`` the strip ignores the linearisation error over the set, so
  the set is then not a guaranteed bound.
- `track_ekf`: predict and update through `loc2d.estimation.bearing_ekf`'s `predict_increment` /
  `bearing_update`.

Both loops count consecutive events whose bearing had no candidate at all; after ``max_rejected`` of
them, or when the set / covariance exceeds ``max_extent``, the tracker is declared lost and
``reinitialize`` (if given) is called with the event index; it returns a new belief and the index of
the event from which the tracker resumes, or None.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle

__all__ = [
    "AssociationConfig",
    "BearingTrack",
    "associate_nearest",
    "intersect_strip_projection",
    "predicted_bearings",
    "track_ekf",
    "track_set_membership",
]

#: reason codes of `associate_nearest` (index −1 only)
NO_CANDIDATE = -1
AMBIGUOUS = -2


@dataclass(frozen=True)
class AssociationConfig:
    """Association and visibility parameters (SI units, radians).

    margin : minimum ``|ν_2| − |ν_1|`` [rad] between the runner-up and the accepted landmark (0.05).
    fov : half field of view [rad]; landmarks predicted outside ``fov + w_j`` are not candidates (π: all).
    max_range : landmarks farther than this from the predicted position are not candidates [m] (inf).
    min_range : nor closer than this [m] (0.3).
    gate : χ²(1) gate of the EKF (10.83, 99.9 %).
    max_rejected : consecutive events without a candidate before the tracker is declared lost (12).
    max_extent : set-membership: a set whose position semi-axes exceed this [m] (or heading π) is clipped
        to it and the tracker declared lost (3.0); the clipped set is no longer a guaranteed bound.
    """

    margin: float = 0.05
    fov: float = math.pi
    max_range: float = math.inf
    min_range: float = 0.3
    gate: float = 10.828
    max_rejected: int = 12
    max_extent: float = 3.0

    def __post_init__(self) -> None:
        if not (self.margin >= 0 and self.fov > 0 and self.max_range > self.min_range >= 0 and self.gate > 0):
            raise InputError("AssociationConfig: margin ≥ 0, fov > 0, max_range > min_range ≥ 0, gate > 0")
        if self.max_rejected < 1:
            raise InputError("AssociationConfig: max_rejected must be ≥ 1")


def associate_nearest(
    innovations: ArrayLike, half_widths: ArrayLike, valid: ArrayLike | None = None, *, margin: float = 0.05
) -> tuple[int, int]:
    """Nearest consistent landmark with an ambiguity margin.

    Parameters
    ----------
    innovations : array_like, shape (M,)
        ν_j = measured − predicted bearing [rad] (wrapped here).
    half_widths : array_like, shape (M,)
        w_j > 0: landmark j is a candidate when ``|ν_j| ≤ w_j``.
    valid : array_like of bool, shape (M,), optional
        Landmarks that may be associated at all (visible, in range).
    margin : float
        Required ``|ν_2| − |ν_1|`` [rad] against every other valid landmark.

    Returns
    -------
    (index, n_candidates) : index ≥ 0 the landmark, or `NO_CANDIDATE` (−1) / `AMBIGUOUS` (−2).
    """
    nu = np.abs(wrap_angle(np.asarray(innovations, dtype=np.float64).reshape(-1)))
    w = np.asarray(half_widths, dtype=np.float64).reshape(-1)
    if w.shape != nu.shape:
        raise InputError(f"innovations and half_widths must have the same shape, got {nu.shape}, {w.shape}")
    if not np.all(np.isfinite(nu)) or np.any(~(w > 0)):
        raise InputError("innovations must be finite and half_widths > 0")
    ok = np.ones(nu.shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool).reshape(-1)
    cand = ok & (nu <= w)
    n_cand = int(np.count_nonzero(cand))
    if n_cand == 0:
        return NO_CANDIDATE, 0
    score = np.where(cand, nu / w, np.inf)
    best = int(np.argmin(score))
    others = ok.copy()
    others[best] = False
    if np.any(others) and float(np.min(nu[others])) - nu[best] < margin:
        return AMBIGUOUS, n_cand
    return best, n_cand


def _clip_shape(shape: FloatArray, max_extent: float) -> FloatArray:
    """Shape (3, 3) with its eigenvalues clipped to ``max_extent²`` (position) / ``π²`` (overall)."""
    val, vec = np.linalg.eigh(0.5 * (shape + shape.T))
    cap = max(max_extent**2, math.pi**2)
    val = np.clip(val, 1e-12, cap)
    out = (vec * val) @ vec.T
    out[:2, :2] *= min(1.0, 2 * max_extent**2 / max(float(out[0, 0] + out[1, 1]), 1e-300))
    return np.asarray(0.5 * (out + out.T), dtype=np.float64)


_LAMBDAS = np.concatenate([np.linspace(0.0, 0.9, 46), 1.0 - np.geomspace(0.1, 1e-4, 25)[1:]])


def intersect_strip_projection(
    center: ArrayLike, shape: ArrayLike, normal: ArrayLike, offset: float, axes: tuple[int, ...] = (0, 1)
) -> tuple[FloatArray, FloatArray] | None:
    """Outer ellipsoid of ``{(z−c)ᵀP⁻¹(z−c) ≤ 1} ∩ {|aᵀz − b| ≤ 1}``, smallest projection on ``axes``.

    For λ ∈ [0, 1) every ``{(1−λ)(z−c)ᵀP⁻¹(z−c) + λ(aᵀz − b)² ≤ 1}`` contains the intersection (the
    family of Hanebeck & Schmidt's eq. (24)); with ``M = (1−λ)P⁻¹ + λaaᵀ`` and ``e = b − aᵀc`` it is the
    ellipsoid of centre ``c + λ e M⁻¹a`` and shape ``δ M⁻¹``, ``δ = 1 − λe² + λ²e² aᵀM⁻¹a``. λ is picked on
    a fixed grid by the trace of the shape's ``axes`` block (λ = 0 keeps the input). Returns
    ``(center (n,), shape (n, n))``, or None when the strip misses the ellipsoid (inconsistent).
    """
    c = np.asarray(center, dtype=np.float64).reshape(-1)
    p = np.asarray(shape, dtype=np.float64)
    a = np.asarray(normal, dtype=np.float64).reshape(-1)
    e = float(offset) - float(a @ c)
    sa = math.sqrt(max(float(a @ p @ a), 0.0))
    if abs(e) > 1.0 + sa:
        return None
    w = np.linalg.inv(0.5 * (p + p.T))
    lam = _LAMBDAS[:, None, None]
    m = (1.0 - lam) * w + lam * np.outer(a, a)
    minv = np.linalg.inv(m)
    ma = minv @ a
    delta = 1.0 - _LAMBDAS * e * e + _LAMBDAS**2 * e * e * (ma @ a)
    ix = np.asarray(axes, dtype=np.intp)
    size = delta * np.trace(minv[:, ix][:, :, ix], axis1=1, axis2=2)
    size[delta <= 0] = np.inf
    best = int(np.argmin(size))
    if not np.isfinite(size[best]):
        return None
    out = delta[best] * minv[best]
    return c + _LAMBDAS[best] * e * ma[best], 0.5 * (out + out.T)


def predicted_bearings(pose: ArrayLike, landmarks: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Predicted bearings (M,), ranges (M,) and pose Jacobians (M, 3) of landmarks (M, 2) from a pose (3,)."""
    z = np.asarray(pose, dtype=np.float64).reshape(3)
    lm = np.asarray(landmarks, dtype=np.float64).reshape(-1, 2)
    dx = lm[:, 0] - z[0]
    dy = lm[:, 1] - z[1]
    rho2 = np.maximum(dx * dx + dy * dy, 1e-12)
    h = wrap_angle(np.arctan2(dy, dx) - z[2])
    jac = np.stack([dy / rho2, -dx / rho2, -np.ones_like(rho2)], axis=-1)
    return h, np.sqrt(rho2), jac


@dataclass(frozen=True, eq=False)
class BearingTrack:
    """Output of a tracker loop over K events.

    centers (K, 3) the estimate after event k; shapes (K, 3, 3) the set's shape matrix (set-membership)
    or the covariance (EKF); landmarks (K,) the associated landmark or −1 (no candidate) / −2
    (ambiguous) / −3 (inconsistent with the set, or skipped while lost); reinit_events the events where
    it was re-initialised.
    """

    centers: FloatArray
    shapes: FloatArray
    landmarks: IntArray
    reinit_events: tuple[int, ...]

    @property
    def n_fused(self) -> int:
        return int(np.count_nonzero(self.landmarks >= 0))


#: a re-initialiser: event index where the tracker got lost → (pose (3,), spread (3, 3), resume index) or None
Reinitializer = Callable[[int], "tuple[FloatArray, FloatArray, int] | None"]


def _check_inputs(
    bearings: ArrayLike, increments: ArrayLike, shapes: ArrayLike, landmarks: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    b = np.asarray(bearings, dtype=np.float64).reshape(-1)
    k = b.shape[0]
    dz = np.asarray(increments, dtype=np.float64)
    cd = np.asarray(shapes, dtype=np.float64)
    lm = np.asarray(landmarks, dtype=np.float64)
    if dz.shape != (k, 3) or cd.shape != (k, 3, 3):
        raise InputError(
            f"increments must be ({k}, 3) and their matrices ({k}, 3, 3), got {dz.shape}, {cd.shape}"
        )
    if lm.ndim != 2 or lm.shape[1] != 2 or lm.shape[0] == 0:
        raise InputError(f"landmarks must be (M, 2) with M ≥ 1, got {lm.shape}")
    if not (np.all(np.isfinite(b)) and np.all(np.isfinite(dz)) and np.all(np.isfinite(cd))):
        raise InputError("bearings, increments and their matrices must be finite")
    return b, dz, cd, lm


def track_set_membership(
    center0: ArrayLike,
    shape0: ArrayLike,
    bearings: ArrayLike,
    increments: ArrayLike,
    shape_increments: ArrayLike,
    landmarks: ArrayLike,
    bound_landmark: ArrayLike,
    bound_alpha: float,
    *,
    config: AssociationConfig | None = None,
    tracker: object | None = None,
    reinitialize: Reinitializer | None = None,
) -> BearingTrack:
    """Set-membership tracking with `associate_nearest` (see the module docstring).

    Parameters
    ----------
    center0, shape0 : (3,), (3, 3)
        Ω^E before the first event.
    bearings : (K,) [rad]; increments : (K, 3) from the previous event; shape_increments : (K, 3, 3) C_k^Δ.
    landmarks : (M, 2); bound_landmark : (M,) radius [m] of each landmark's position bound (disc).
    bound_alpha : δα [rad].
    tracker : a `loc2d.estimation.set_membership.TrackerConfig` for the fusion (its default if None).
    """
    from loc2d.estimation.set_membership import TrackerConfig, bearing_strip, propagate
    from loc2d.sets.ellipsoid import Ellipsoid

    cfg = config or AssociationConfig()
    tcfg = tracker if isinstance(tracker, TrackerConfig) else TrackerConfig()
    b, dz, cd, lm = _check_inputs(bearings, increments, shape_increments, landmarks)
    rad = np.broadcast_to(np.asarray(bound_landmark, dtype=np.float64), (lm.shape[0],))
    if not bound_alpha >= 0 or np.any(~(rad >= 0)):
        raise InputError("bound_alpha and bound_landmark must be ≥ 0")
    k_all = b.shape[0]
    centers = np.zeros((k_all, 3))
    shapes = np.zeros((k_all, 3, 3))
    assoc = np.full(k_all, NO_CANDIDATE, dtype=np.intp)
    state = Ellipsoid(np.asarray(center0, dtype=np.float64), np.asarray(shape0, dtype=np.float64))
    reinits: list[int] = []
    rejected = 0
    skip_until = -1
    for k in range(k_all):
        if k <= skip_until:  # re-initialised at event skip_until: the state is already there
            assoc[k] = -3
        else:
            if np.any(dz[k] != 0.0) or np.any(cd[k] != 0.0):
                state = propagate(state, dz[k], cd[k], size=tcfg.size)
            if (
                state.shape[0, 0] + state.shape[1, 1] > 2 * cfg.max_extent**2
                or state.shape[2, 2] > math.pi**2
            ):
                # the set no longer says anything useful (and its linearisation breaks down): clip it to
                # the extent cap and count the event as lost
                state = Ellipsoid(state.center, _clip_shape(state.shape, cfg.max_extent))
                rejected = cfg.max_rejected
            h, rho, jac = predicted_bearings(state.center, lm)
            spread = np.sqrt(np.maximum(np.einsum("mi,ij,mj->m", jac, state.shape, jac), 0.0))
            w = spread + bound_alpha + np.arcsin(np.minimum(rad / np.maximum(rho, 1e-9), 1.0)) + 1e-9
            nu = wrap_angle(b[k] - h)
            valid = (rho <= cfg.max_range) & (rho >= cfg.min_range) & (np.abs(h) <= cfg.fov + w)
            j, n_cand = associate_nearest(nu, w, valid, margin=cfg.margin)
            if j >= 0:
                c_lm = (rad[j] ** 2 + 1e-12) * np.eye(2)
                strip = bearing_strip(
                    state, float(b[k]), lm[j], c_lm, bound_alpha,
                    linearization_margin=tcfg.linearization_margin,
                )
                fused = intersect_strip_projection(state.center, state.shape, strip.normal, strip.offset)
                if fused is not None:
                    cen = fused[0].copy()
                    cen[2] = float(wrap_angle(cen[2]))
                    state = Ellipsoid(cen, fused[1])
                    rejected = 0
                else:
                    j = -3
            assoc[k] = j
            rejected = rejected + 1 if (n_cand == 0 or rejected >= cfg.max_rejected) else 0
            if rejected >= cfg.max_rejected and reinitialize is not None:
                got = reinitialize(k)
                rejected = 0
                if got is not None:
                    pose, spread0, resume = got
                    state = Ellipsoid(
                        np.asarray(pose, dtype=np.float64), np.asarray(spread0, dtype=np.float64)
                    )
                    reinits.append(k)
                    skip_until = max(resume, k)
        centers[k] = state.center
        shapes[k] = state.shape
    return BearingTrack(centers, shapes, assoc, tuple(reinits))


def track_ekf(
    mean0: ArrayLike,
    cov0: ArrayLike,
    bearings: ArrayLike,
    increments: ArrayLike,
    cov_increments: ArrayLike,
    landmarks: ArrayLike,
    sigma_landmark: ArrayLike,
    sigma_bearing: float,
    *,
    config: AssociationConfig | None = None,
    reinitialize: Reinitializer | None = None,
) -> BearingTrack:
    """EKF tracking with `associate_nearest`; half-widths ``√(gate · S_j)``.

    sigma_landmark : (M,) per-axis standard deviation [m] of each landmark position.
    The rest as `track_set_membership`, with covariances instead of shape matrices.
    """
    from loc2d.estimation.bearing_ekf import bearing_update, predict_increment
    from loc2d.estimation.ekf import Gaussian

    cfg = config or AssociationConfig()
    b, dz, cd, lm = _check_inputs(bearings, increments, cov_increments, landmarks)
    sl = np.broadcast_to(np.asarray(sigma_landmark, dtype=np.float64), (lm.shape[0],))
    if not sigma_bearing > 0 or np.any(~(sl >= 0)):
        raise InputError("sigma_bearing must be > 0 and sigma_landmark ≥ 0")
    k_all = b.shape[0]
    centers = np.zeros((k_all, 3))
    covs = np.zeros((k_all, 3, 3))
    assoc = np.full(k_all, NO_CANDIDATE, dtype=np.intp)
    bel = Gaussian(np.asarray(mean0, dtype=np.float64), np.asarray(cov0, dtype=np.float64))
    reinits: list[int] = []
    rejected = 0
    skip_until = -1
    for k in range(k_all):
        if k <= skip_until:  # re-initialised at event skip_until: the state is already there
            assoc[k] = -3
        else:
            if np.any(dz[k] != 0.0) or np.any(cd[k] != 0.0):
                bel = predict_increment(bel, dz[k], cd[k])
            lost = bel.cov[0, 0] + bel.cov[1, 1] > 2 * cfg.max_extent**2
            h, rho, jac = predicted_bearings(bel.mean, lm)
            s = (
                np.einsum("mi,ij,mj->m", jac, bel.cov, jac)
                + sigma_bearing**2
                + (sl / np.maximum(rho, 1e-9)) ** 2
            )
            w = np.sqrt(cfg.gate * s)
            nu = wrap_angle(b[k] - h)
            valid = (rho <= cfg.max_range) & (rho >= cfg.min_range) & (np.abs(h) <= cfg.fov + w)
            j, n_cand = associate_nearest(nu, w, valid, margin=cfg.margin)
            if j >= 0:
                up = bearing_update(bel, float(b[k]), lm[j], sl[j] ** 2 * np.eye(2), sigma_bearing)
                bel = up.belief
            assoc[k] = j
            rejected = cfg.max_rejected if lost else (rejected + 1 if n_cand == 0 else 0)
            if rejected >= cfg.max_rejected and reinitialize is not None:
                got = reinitialize(k)
                rejected = 0
                if got is not None:
                    pose, cov_new, resume = got
                    bel = Gaussian(np.asarray(pose, dtype=np.float64), np.asarray(cov_new, dtype=np.float64))
                    reinits.append(k)
                    skip_until = max(resume, k)
        centers[k] = bel.mean
        covs[k] = bel.cov
    return BearingTrack(centers, covs, assoc, tuple(reinits))
