"""Closed-form robot posture from N ≥ 3 bearings to known landmarks (Hanebeck & Schmidt §3).

Bearings ``α_i`` are measured in the robot frame, counter-clockwise from the robot's x-axis; the
landmark ``i`` is at ``(x_i, y_i)`` in the world. With ``γ_i = α_{i+1} − α_i`` (indices modulo N),
eq. (5) multiplied by ``s_i = sin γ_i`` (``c_i = cos γ_i``) reads

    w_i = u_iᵀ p − s_i |p|²,                                                        (eq. 5 · sin γ_i)
    u_i = (c_i (y_i − y_{i+1}) + s_i (x_{i+1} + x_i),  c_i (x_{i+1} − x_i) + s_i (y_{i+1} + y_i)),
    w_i = s_i (y_{i+1} y_i + x_{i+1} x_i) + c_i (x_{i+1} y_i − y_{i+1} x_i),

one circle through landmarks i, i+1 and the robot position p per equation. Eliminating the quadratic
term between two equations leaves N − 1 equations linear in p (eq. (6)):

* ``rows="follower"`` — the paper verbatim: every equation minus its follower, in the cot form of
  eq. (6), solved by least squares.
* ``rows="pivot"`` (default) — every equation minus the one with the largest ``|sin γ|``, each row
  scaled by the size of the terms it cancels. For N = 3 the solution is the same point; the pivot
  form has no singularity at γ_i = π (robot on the line through two landmarks, where cot γ_i = ∞
  and eq. (5) becomes that line), and rows that are mostly cancellation carry little weight.

Once p is known, the heading is the (distance-weighted) circular mean of ``atan2(Δy, Δx) − α_i``.

`solve_bearings` adds what the paper leaves out: optional Gauss-Newton refinement on the bearing
residuals, the first-order covariance of the posture from the bearing and landmark uncertainties,
its Jacobians with respect to the inputs, and a conditioning figure that detects degenerate geometry
(robot on the circle through the landmarks; collinear landmarks with the robot on their line).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

import numpy as np

from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError, Loc2dError
from loc2d.estimation._bearings_kernel import PARALLEL_MIN_BATCH as PARALLEL_MIN_BATCH
from loc2d.estimation._bearings_kernel import cf3_batch, cf3_batch_parallel, cf_batch, closed_form_numpy
from loc2d.geometry.angles import wrap_angle

Rows = Literal["pivot", "follower"]

#: Batches at least this large run on numba's thread pool (thread start-up costs a few µs).

class BearingStatus(IntEnum):
    """Outcome of one solve in `BearingSolution.status`."""

    OK = 0
    CIRCLE = 1  # the robot is on (or near) the circle through the landmarks
    COLLINEAR = 2  # collinear landmarks with the robot on their line
    AT_LANDMARK = 3  # the robot is at a landmark (bearings undefined)


STATUS_OK = BearingStatus.OK
STATUS_CIRCLE = BearingStatus.CIRCLE
STATUS_COLLINEAR = BearingStatus.COLLINEAR
STATUS_AT_LANDMARK = BearingStatus.AT_LANDMARK
#: Why a solve failed, per `BearingStatus`.
STATUS_REASONS = {
    STATUS_OK: "ok",
    STATUS_CIRCLE: "degenerate geometry: the robot is on (or near) the circle through the landmarks",
    STATUS_COLLINEAR: "degenerate geometry: collinear landmarks with the robot on their line",
    STATUS_AT_LANDMARK: "degenerate geometry: the robot is at a landmark",
}

#: Below this closed-form row conditioning the linear system is numerically singular.
_SINGULAR = 1e-12


class DegenerateGeometryError(Loc2dError, ValueError):
    """The bearings do not determine the posture (robot on the landmarks' circle, collinear case)."""


def _check_inputs(
    landmarks_xy: ArrayLike, bearings: ArrayLike, *, check_finite: bool = True
) -> tuple[FloatArray, FloatArray]:
    lm = np.asarray(landmarks_xy, dtype=np.float64)
    al = np.asarray(bearings, dtype=np.float64)
    if lm.ndim < 2 or lm.shape[-1] != 2:
        raise InputError(f"landmarks_xy must have shape (..., N, 2), got {lm.shape}")
    if al.ndim < 1:
        raise InputError(f"bearings must have shape (..., N), got {al.shape}")
    n = al.shape[-1]
    if lm.shape[-2] != n:
        raise InputError(f"landmarks_xy has {lm.shape[-2]} landmarks but bearings has {n} angles")
    if n < 3:
        raise InputError(f"need at least 3 bearings to fix a posture, got {n}")
    if check_finite and not np.all(np.isfinite(al)):
        raise InputError("bearings must be finite (got NaN or inf)")
    if check_finite and not np.all(np.isfinite(lm)):
        raise InputError("landmark positions must be finite (got NaN or inf)")
    batch = np.broadcast_shapes(lm.shape[:-2], al.shape[:-1])
    return (
        np.broadcast_to(lm, (*batch, n, 2)),
        np.broadcast_to(al, (*batch, n)),
    )


def _closed_form_fast(
    lm: FloatArray, al: FloatArray, rows: Rows, *, threads: bool = False
) -> tuple[FloatArray, FloatArray]:
    """`closed_form_numpy` through the numba kernels for ``rows="pivot"`` (numpy otherwise).

    N = 3 batches of at least `PARALLEL_MIN_BATCH` solves run threaded unless ``threads`` is False.
    """
    if rows != "pivot":
        return closed_form_numpy(lm, al, rows)
    batch, n = al.shape[:-1], al.shape[-1]
    lm2 = np.ascontiguousarray(lm, dtype=np.float64).reshape(-1, n, 2)
    al2 = np.ascontiguousarray(al, dtype=np.float64).reshape(-1, n)
    out = np.empty((al2.shape[0], 3))
    cond = np.empty(al2.shape[0])
    if n == 3:
        if threads and al2.shape[0] >= PARALLEL_MIN_BATCH:
            cf3_batch_parallel(lm2, al2, out, cond)
        else:
            cf3_batch(lm2, al2, out, cond)
    else:
        cf_batch(lm2, al2, out, cond)
    if np.any(cond < 0):
        raise InputError("bearings and landmark positions must be finite (got NaN or inf)")
    return out.reshape(*batch, 3), cond.reshape(batch)


def position_from_bearings(
    landmarks_xy: ArrayLike,
    bearings: ArrayLike,
    *,
    rows: Rows = "pivot",
    on_degenerate: Literal["raise", "nan"] = "raise",
    threads: bool = False,
) -> FloatArray:
    """Closed-form posture from N ≥ 3 bearings, Hanebeck & Schmidt eqs. (3)–(6).

    Parameters
    ----------
    landmarks_xy : array_like, shape (..., N, 2)
        World positions of the landmarks that caused the bearings (any order, N ≥ 3).
    bearings : array_like, shape (..., N)
        Bearings in the robot frame, rad, counter-clockwise from the robot's x-axis.
        Leading axes of both inputs broadcast (a batch of independent solves).
    rows : {"pivot", "follower"}
        How the quadratic term is eliminated (see the module docstring); "follower" is eq. (6)
        verbatim.
    on_degenerate : {"raise", "nan"}
        A numerically singular system raises `DegenerateGeometryError`, or (explicitly requested)
        gives NaN for those batch items. Use `solve_bearings` for a conditioning figure.
    threads : bool
        Let large N = 3 batches (≥ `PARALLEL_MIN_BATCH` solves) run on numba's thread pool (default off:
        a win only when the other cores are idle); the result equals the serial loop's, item by item.

    Returns
    -------
    ndarray, shape (..., 3)
        ``[x, y, heading]`` of the robot in the world, heading wrapped to [-π, π).
    """
    # the numba path checks finiteness itself (one pass instead of three)
    lm, al = _check_inputs(landmarks_xy, bearings, check_finite=rows != "pivot")
    pose, cond = _closed_form_fast(lm, al, rows, threads=threads)
    if rows != "pivot":
        cond = np.where(np.all(np.isfinite(pose), axis=-1), cond, 0.0)
    bad = ~(cond > _SINGULAR)
    if np.any(bad):
        if on_degenerate == "raise":
            raise DegenerateGeometryError(
                f"position_from_bearings: {int(np.count_nonzero(bad))} of {bad.size} solve(s) have "
                "degenerate geometry (robot on the circle through the landmarks, or on the line of "
                "collinear landmarks)"
            )
        if on_degenerate != "nan":
            raise InputError(f"on_degenerate must be 'raise' or 'nan', got {on_degenerate!r}")
        pose = np.where(bad[..., None], np.nan, pose)
    return pose


# ---------------------------------------------------------------------------------------------------
# Measurement model and its Jacobians


def predict_bearings(pose: ArrayLike, landmarks_xy: ArrayLike) -> FloatArray:
    """Bearings ``h_i = wrap(atan2(y_i − y, x_i − x) − ψ)`` of landmarks ``(..., N, 2)`` from poses
    ``(..., 3)`` → ``(..., N)``."""
    p = np.asarray(pose, dtype=np.float64)
    lm = np.asarray(landmarks_xy, dtype=np.float64)
    d = lm - p[..., None, :2]
    return wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - p[..., None, 2])


def predict_bearings_jacobians(pose: ArrayLike, landmarks_xy: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Jacobians of `predict_bearings`.

    Returns
    -------
    jac_pose : ndarray, shape (..., N, 3)
        ∂h_i/∂(x, y, ψ) = ((y_i − y)/d_i², −(x_i − x)/d_i², −1).
    jac_landmarks : ndarray, shape (..., N, 2)
        ∂h_i/∂(x_i, y_i) (each bearing depends on its own landmark only).
    """
    p = np.asarray(pose, dtype=np.float64)
    lm = np.asarray(landmarks_xy, dtype=np.float64)
    d = lm - p[..., None, :2]
    d2 = np.sum(d * d, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        gx = d[..., 1] / d2
        gy = -d[..., 0] / d2
    jac_pose = np.stack([gx, gy, -np.ones_like(gx)], axis=-1)
    jac_lm = np.stack([-gx, -gy], axis=-1)
    return jac_pose, jac_lm


# ---------------------------------------------------------------------------------------------------
# Full solve with covariance


@dataclass(frozen=True, eq=False)
class BearingSolution:
    """Result of `solve_bearings` (one solve or a batch).

    Attributes
    ----------
    pose : ndarray, shape (..., 3)
        Estimated ``[x, y, heading]``; zeros where ``status != 0`` (never NaN).
    cov : ndarray, shape (..., 3, 3)
        First-order covariance of the pose from the bearing and landmark uncertainties; zeros where
        invalid.
    conditioning : ndarray, shape (...,)
        Scale-free conditioning figure in [0, ~1]: mean landmark distance divided by the position
        error per radian of bearing error (1/GDOP). ~0.5–1 for good geometry, → 0 on the degenerate
        circle or line.
    residual : ndarray, shape (...,)
        Largest |measured − predicted| bearing at the returned pose, rad.
    jac_bearings : ndarray, shape (..., 3, N)
        ∂pose/∂α (first order, at the solution).
    jac_landmarks : ndarray, shape (..., 3, N, 2)
        ∂pose/∂(x_i, y_i).
    status : ndarray of int, shape (...,)
        0 for a valid solve, else a key of `STATUS_REASONS`.
    """

    pose: FloatArray
    cov: FloatArray
    conditioning: FloatArray
    residual: FloatArray
    jac_bearings: FloatArray
    jac_landmarks: FloatArray
    status: IntArray

    @property
    def valid(self) -> np.ndarray:
        return np.asarray(self.status == STATUS_OK)

    @property
    def reason(self) -> str:
        """Why the (first) failed item failed, or "ok"."""
        bad = np.flatnonzero(np.asarray(self.status).ravel() != STATUS_OK)
        if bad.size == 0:
            return STATUS_REASONS[STATUS_OK]
        return STATUS_REASONS[BearingStatus(int(np.asarray(self.status).ravel()[bad[0]]))]

    def __bool__(self) -> bool:
        return bool(np.all(self.status == STATUS_OK))


def _as_var_bearings(sigma_bearing: ArrayLike, batch: tuple[int, ...], n: int) -> FloatArray:
    sb = np.asarray(sigma_bearing, dtype=np.float64)
    if not np.all(np.isfinite(sb)) or np.any(sb < 0):
        raise InputError("sigma_bearing must be finite and ≥ 0")
    try:
        return np.broadcast_to(sb**2, (*batch, n))
    except ValueError:
        raise InputError(f"sigma_bearing must broadcast to {(*batch, n)}, got {sb.shape}") from None


def _as_cov_landmarks(cov_landmarks: ArrayLike | None, batch: tuple[int, ...], n: int) -> FloatArray:
    if cov_landmarks is None:
        return np.zeros((*batch, n, 2, 2))
    cl = np.asarray(cov_landmarks, dtype=np.float64)
    if not np.all(np.isfinite(cl)):
        raise InputError("cov_landmarks must be finite")
    try:
        return np.broadcast_to(cl, (*batch, n, 2, 2))
    except ValueError:
        raise InputError(f"cov_landmarks must broadcast to {(*batch, n, 2, 2)}, got {cl.shape}") from None


def solve_bearings(
    landmarks_xy: ArrayLike,
    bearings: ArrayLike,
    *,
    sigma_bearing: ArrayLike = 1e-3,
    cov_landmarks: ArrayLike | None = None,
    refine: int = 3,
    rows: Rows = "pivot",
    min_conditioning: float = 1e-3,
) -> BearingSolution:
    """Posture, first-order covariance and conditioning from N ≥ 3 bearings.

    The closed form (`position_from_bearings`) gives the start; ``refine`` Gauss-Newton steps then
    minimise ``Σ_i wrap(α_i − h_i(z))² / σ_i²`` with ``σ_i² = σ_α,i² + g_iᵀ C_i g_i`` (the bearing
    variance plus the landmark covariance seen across the line of sight). For N = 3 the closed form
    already zeroes the residuals. With ``A = ∂h/∂z`` (N, 3) and ``W = diag(1/σ_i²)``:

        ∂z/∂α = (AᵀWA)⁻¹AᵀW,  ∂z/∂L_i = −(∂z/∂α_i) ∂h_i/∂L_i,  cov = (AᵀWA)⁻¹,

    which is the first-order covariance of the converged estimator (of the closed form itself when
    N = 3). For amplitude bounds use the moments of the uniform law: σ_α = δα/√3 and C_i = C_i^LM/4
    (uniform in the ellipse).

    Parameters
    ----------
    landmarks_xy : array_like, shape (..., N, 2)
    bearings : array_like, shape (..., N)
    sigma_bearing : float or array_like, shape (..., N)
        Standard deviation of each bearing, rad.
    cov_landmarks : array_like, shape (..., N, 2, 2) or (2, 2), optional
        Covariance of each landmark position, m².
    refine : int
        Gauss-Newton iterations after the closed form (0 = closed form only).
    rows : {"pivot", "follower"}
    min_conditioning : float
        Items whose conditioning figure is below this are flagged degenerate.

    Returns
    -------
    BearingSolution
        Falsy when any batch item is degenerate; ``.status`` and ``.reason`` say which and why.
    """
    lm, al = _check_inputs(landmarks_xy, bearings)
    batch, n = al.shape[:-1], al.shape[-1]
    var_b = _as_var_bearings(sigma_bearing, batch, n)
    cov_l = _as_cov_landmarks(cov_landmarks, batch, n)
    if refine < 0:
        raise InputError("refine must be ≥ 0")
    pose, at_landmark, ok = _start(lm, al, rows)
    safe_lm = np.where(ok[..., None, None], lm, lm + np.array([1.0, 0.0]))  # keeps the maths finite
    model = _WeightedModel(safe_lm, var_b, cov_l)
    pose = model.refine(pose, al, ok, refine if n > 3 else 0)
    a, g, wt, ata = model.normal_matrix(pose)
    cond, good = _conditioning(a, safe_lm, pose, ok)
    det_w = np.linalg.det(ata)
    good &= np.isfinite(det_w) & (np.abs(det_w) > 1e-300)
    ata_safe = np.where(good[..., None, None], ata, np.eye(3))
    cov = np.linalg.inv(ata_safe)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    jac_b = np.einsum("...ij,...nj,...n->...in", cov, a, wt)
    jac_l = -jac_b[..., None] * g[..., None, :, :]
    residual = np.max(np.abs(wrap_angle(al - predict_bearings(pose, safe_lm))), axis=-1)

    status = _status(lm, ~good | (cond < min_conditioning), at_landmark)
    inval = status != STATUS_OK

    def zeroed(x: FloatArray, item_dims: int) -> FloatArray:  # zeros for invalid items, never NaN
        return np.where(inval.reshape(inval.shape + (1,) * item_dims), 0.0, x)

    return BearingSolution(
        zeroed(pose, 1), zeroed(cov, 2), cond, zeroed(residual, 0), zeroed(jac_b, 2), zeroed(jac_l, 3), status
    )


def _start(lm: FloatArray, al: FloatArray, rows: Rows) -> tuple[FloatArray, BoolArray, BoolArray]:
    """The closed-form start (zeros where unusable), the robot-at-a-landmark mask, the usable mask."""
    pose, cf_cond = _closed_form_fast(lm, al, rows)
    singular = ~(cf_cond > _SINGULAR) | ~np.all(np.isfinite(pose), axis=-1)
    pose = np.where(singular[..., None], 0.0, pose)
    # robot at a landmark: bearings undefined
    dist = np.linalg.norm(lm - pose[..., None, :2], axis=-1)
    span = np.max(np.linalg.norm(lm - lm.mean(axis=-2, keepdims=True), axis=-1), axis=-1)
    at_landmark = np.any(dist <= 1e-9 * np.maximum(span, 1.0)[..., None], axis=-1) & ~singular
    pose = np.where(at_landmark[..., None], 0.0, pose)
    return pose, at_landmark, ~singular & ~at_landmark


@dataclass(frozen=True, eq=False)
class _WeightedModel:
    """Bearing model with weights ``1/σ_i²``, ``σ_i² = σ_α,i² + g_iᵀ C_i g_i``."""

    lm: FloatArray
    var_b: FloatArray
    cov_l: FloatArray

    def normal_matrix(self, z: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(A = ∂h/∂z, ∂h/∂L, W, AᵀWA) at poses ``z``."""
        a, g = predict_bearings_jacobians(z, self.lm)
        var = self.var_b + np.einsum("...i,...ij,...j->...", g, self.cov_l, g)
        wt = 1.0 / np.maximum(var, 1e-300)
        ata = np.einsum("...ni,...n,...nj->...ij", a, wt, a)
        return a, g, wt, ata

    def refine(self, pose: FloatArray, al: FloatArray, ok: BoolArray, iters: int) -> FloatArray:
        """``iters`` Gauss-Newton steps on the weighted bearing residuals (items where ``ok``)."""
        for _ in range(iters):
            a, _g, wt, ata = self.normal_matrix(pose)
            r = wrap_angle(al - predict_bearings(pose, self.lm))
            rhs = np.einsum("...ni,...n,...n->...i", a, wt, r)
            try:
                step = np.linalg.solve(ata + 1e-300 * np.eye(3), rhs[..., None])[..., 0]
            except np.linalg.LinAlgError:
                break
            step = np.where(np.isfinite(step) & ok[..., None], step, 0.0)
            pose = pose + step
            pose[..., 2] = wrap_angle(pose[..., 2])
        return pose


def _conditioning(
    a: FloatArray, lm: FloatArray, pose: FloatArray, ok: BoolArray
) -> tuple[FloatArray, BoolArray]:
    """1 / (position error per rad · mean distance) from the unweighted geometry, and where it is defined."""
    ata_u = np.einsum("...ni,...nj->...ij", a, a)
    det_u = np.linalg.det(ata_u)
    good = ok & (np.abs(det_u) > 0) & np.all(np.isfinite(ata_u), axis=(-1, -2))
    inv_u = np.linalg.inv(np.where(good[..., None, None], ata_u, np.eye(3)))
    pos_err = np.sqrt(np.maximum(inv_u[..., 0, 0] + inv_u[..., 1, 1], 0.0))
    dist = np.linalg.norm(lm - pose[..., None, :2], axis=-1)
    mean_d = np.sqrt(np.mean(dist**2, axis=-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(good, mean_d / pos_err, 0.0)
    return np.where(np.isfinite(cond), cond, 0.0), good


def _status(lm: FloatArray, degenerate: BoolArray, at_landmark: BoolArray) -> IntArray:
    """`BearingStatus` codes: degenerate items split into collinear landmarks and the circle case."""
    centred = lm - lm.mean(axis=-2, keepdims=True)
    sv = np.linalg.svd(centred, compute_uv=False)
    collinear = sv[..., -1] <= 1e-6 * np.maximum(sv[..., 0], 1e-300)
    status = np.where(degenerate, np.where(collinear, STATUS_COLLINEAR, STATUS_CIRCLE), STATUS_OK)
    return np.asarray(np.where(at_landmark, STATUS_AT_LANDMARK, status), dtype=np.intp)
