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

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numba import njit, prange

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError, Loc2dError
from loc2d.geometry.angles import wrap_angle

Rows = Literal["pivot", "follower"]

#: Status codes of `BearingSolution.status`.
STATUS_OK = 0
STATUS_CIRCLE = 1
STATUS_COLLINEAR = 2
STATUS_AT_LANDMARK = 3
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


def _closed_form(lm: FloatArray, al: FloatArray, rows: Rows) -> tuple[FloatArray, FloatArray]:
    """Pose (..., 3) and the closed form's row conditioning (...,) in [0, 1].

    Works in coordinates centred on the landmarks' centroid (translation invariance of the
    conditioning, better rounding); rows are scaled by the size of the terms they cancel plus
    ``|s_i s_k| R`` (R the landmarks' spread), so rows of coinciding circles are ~0.
    """
    centroid = lm.mean(axis=-2)
    lm = lm - centroid[..., None, :]
    spread = np.max(np.linalg.norm(lm, axis=-1), axis=-1)[..., None]
    x, y = lm[..., 0], lm[..., 1]
    x1, y1 = np.roll(x, -1, axis=-1), np.roll(y, -1, axis=-1)
    ca, sa = np.cos(al), np.sin(al)
    ca1, sa1 = np.roll(ca, -1, axis=-1), np.roll(sa, -1, axis=-1)
    s = sa1 * ca - ca1 * sa  # sin γ_i
    c = ca1 * ca + sa1 * sa  # cos γ_i
    ux = c * (y - y1) + s * (x1 + x)
    uy = c * (x1 - x) + s * (y1 + y)
    w = s * (y1 * y + x1 * x) + c * (x1 * y - y1 * x)
    nu = np.hypot(ux, uy)
    if rows == "pivot":
        k = np.argmax(np.abs(s), axis=-1)[..., None]
        sk = np.take_along_axis(s, k, axis=-1)
        uxk = np.take_along_axis(ux, k, axis=-1)
        uyk = np.take_along_axis(uy, k, axis=-1)
        wk = np.take_along_axis(w, k, axis=-1)
        nuk = np.take_along_axis(nu, k, axis=-1)
        hx = sk * ux - s * uxk
        hy = sk * uy - s * uyk
        z = sk * w - s * wk
        scale = np.abs(sk) * nu + np.abs(s) * nuk + np.abs(s * sk) * spread
        inv = np.divide(1.0, scale, out=np.zeros_like(scale), where=scale > 0)
        hx, hy, z = hx * inv, hy * inv, z * inv
    elif rows == "follower":
        with np.errstate(divide="ignore", invalid="ignore"):
            cot = c / s
        # eq. (5) in cot form: fz_i = (fx_i, fy_i)ᵀ p − |p|²; eq. (6): row i = eq. i − eq. i+1
        fx = cot * (y - y1) + x1 + x
        fy = cot * (x1 - x) + y1 + y
        fz = y1 * y + x1 * x + cot * (x1 * y - y1 * x)
        hx = (fx - np.roll(fx, -1, axis=-1))[..., :-1]
        hy = (fy - np.roll(fy, -1, axis=-1))[..., :-1]
        z = (fz - np.roll(fz, -1, axis=-1))[..., :-1]
    else:
        raise InputError(f"rows must be 'pivot' or 'follower', got {rows!r}")
    a11 = np.einsum("...i,...i->...", hx, hx)
    a12 = np.einsum("...i,...i->...", hx, hy)
    a22 = np.einsum("...i,...i->...", hy, hy)
    b1 = np.einsum("...i,...i->...", hx, z)
    b2 = np.einsum("...i,...i->...", hy, z)
    det = a11 * a22 - a12 * a12
    tr = a11 + a22
    with np.errstate(divide="ignore", invalid="ignore"):
        px = (a22 * b1 - a12 * b2) / det
        py = (a11 * b2 - a12 * b1) / det
        # σ_min / σ_max of the row matrix (rows scaled relative to the terms they cancel)
        disc = np.sqrt(np.maximum(tr * tr - 4.0 * det, 0.0))
        cond = np.sqrt(np.maximum(tr - disc, 0.0) / np.maximum(tr + disc, 1e-300))
    if rows == "pivot":
        # relative rows are ≤ 1 in norm; a system of rows that all cancel is singular too
        cond = np.minimum(cond, np.sqrt(np.maximum(tr - disc, 0.0) / 2.0))
    cond = np.where(np.isfinite(cond), cond, 0.0)
    # heading: arg Σ (L_i − p) e^{−iα_i}
    dx = x - px[..., None]
    dy = y - py[..., None]
    hc = np.sum(dx * ca + dy * sa, axis=-1)
    hs = np.sum(dy * ca - dx * sa, axis=-1)
    psi = np.arctan2(hs, hc)
    return np.stack([px + centroid[..., 0], py + centroid[..., 1], psi], axis=-1), cond


def _closed_form_fast(
    lm: FloatArray, al: FloatArray, rows: Rows, *, threads: bool = False
) -> tuple[FloatArray, FloatArray]:
    """`_closed_form` through the numba kernels for ``rows="pivot"`` (numpy otherwise).

    N = 3 batches of at least `PARALLEL_MIN_BATCH` solves run threaded unless ``threads`` is False.
    """
    if rows != "pivot":
        return _closed_form(lm, al, rows)
    batch, n = al.shape[:-1], al.shape[-1]
    lm2 = np.ascontiguousarray(lm, dtype=np.float64).reshape(-1, n, 2)
    al2 = np.ascontiguousarray(al, dtype=np.float64).reshape(-1, n)
    out = np.empty((al2.shape[0], 3))
    cond = np.empty(al2.shape[0])
    if n == 3:
        if threads and al2.shape[0] >= PARALLEL_MIN_BATCH:
            _cf3_batch_parallel(lm2, al2, out, cond)
        else:
            _cf3_batch(lm2, al2, out, cond)
    else:
        _cf_batch(lm2, al2, out, cond)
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
        return STATUS_REASONS[int(np.asarray(self.status).ravel()[bad[0]])]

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

    pose, cf_cond = _closed_form_fast(lm, al, rows)
    singular = ~(cf_cond > _SINGULAR) | ~np.all(np.isfinite(pose), axis=-1)
    pose = np.where(singular[..., None], 0.0, pose)
    # robot at a landmark: bearings undefined
    dist = np.linalg.norm(lm - pose[..., None, :2], axis=-1)
    span = np.max(np.linalg.norm(lm - lm.mean(axis=-2, keepdims=True), axis=-1), axis=-1)
    at_landmark = np.any(dist <= 1e-9 * np.maximum(span, 1.0)[..., None], axis=-1) & ~singular
    pose = np.where(at_landmark[..., None], 0.0, pose)
    ok = ~singular & ~at_landmark
    safe_lm = np.where(ok[..., None, None], lm, lm + np.array([1.0, 0.0]))  # keeps the maths finite

    def normal_matrix(z: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        a, g = predict_bearings_jacobians(z, safe_lm)
        var = var_b + np.einsum("...i,...ij,...j->...", g, cov_l, g)
        var = np.maximum(var, 1e-300)
        wt = 1.0 / var
        ata = np.einsum("...ni,...n,...nj->...ij", a, wt, a)
        return a, g, wt, ata

    iters = refine if n > 3 else 0
    for _ in range(iters):
        a, _g, wt, ata = normal_matrix(pose)
        r = wrap_angle(al - predict_bearings(pose, safe_lm))
        rhs = np.einsum("...ni,...n,...n->...i", a, wt, r)
        try:
            step = np.linalg.solve(ata + 1e-300 * np.eye(3), rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        step = np.where(np.isfinite(step) & ok[..., None], step, 0.0)
        pose = pose + step
        pose[..., 2] = wrap_angle(pose[..., 2])

    a, g, wt, ata = normal_matrix(pose)
    # conditioning from the unweighted geometry: 1 / (position error per rad · mean distance)
    ata_u = np.einsum("...ni,...nj->...ij", a, a)
    det_u = np.linalg.det(ata_u)
    good = ok & (np.abs(det_u) > 0) & np.all(np.isfinite(ata_u), axis=(-1, -2))
    ata_u_safe = np.where(good[..., None, None], ata_u, np.eye(3))
    inv_u = np.linalg.inv(ata_u_safe)
    pos_err = np.sqrt(np.maximum(inv_u[..., 0, 0] + inv_u[..., 1, 1], 0.0))
    dist = np.linalg.norm(safe_lm - pose[..., None, :2], axis=-1)
    mean_d = np.sqrt(np.mean(dist**2, axis=-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(good, mean_d / pos_err, 0.0)
    cond = np.where(np.isfinite(cond), cond, 0.0)

    det_w = np.linalg.det(ata)
    good &= np.isfinite(det_w) & (np.abs(det_w) > 1e-300)
    ata_safe = np.where(good[..., None, None], ata, np.eye(3))
    cov = np.linalg.inv(ata_safe)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    jac_b = np.einsum("...ij,...nj,...n->...in", cov, a, wt)
    jac_l = -jac_b[..., None] * g[..., None, :, :]
    residual = np.max(np.abs(wrap_angle(al - predict_bearings(pose, safe_lm))), axis=-1)

    # classify failures
    status = np.zeros(batch, dtype=np.intp)
    degenerate = ~good | (cond < min_conditioning)
    centred = lm - lm.mean(axis=-2, keepdims=True)
    sv = np.linalg.svd(centred, compute_uv=False)
    collinear = sv[..., -1] <= 1e-6 * np.maximum(sv[..., 0], 1e-300)
    status = np.where(degenerate, np.where(collinear, STATUS_COLLINEAR, STATUS_CIRCLE), status)
    status = np.where(at_landmark, STATUS_AT_LANDMARK, status)
    inval = status != STATUS_OK
    pose = np.where(inval[..., None], 0.0, pose)
    cov = np.where(inval[..., None, None], 0.0, cov)
    jac_b = np.where(inval[..., None, None], 0.0, jac_b)
    jac_l = np.where(inval[..., None, None, None], 0.0, jac_l)
    residual = np.where(inval, 0.0, residual)
    return BearingSolution(pose, cov, cond, residual, jac_b, jac_l, status.astype(np.intp))


# ---------------------------------------------------------------------------------------------------
# numba kernels (the same maths as `_closed_form` with rows="pivot", without temporaries)


@njit(cache=True)
def _coeffs(lm: FloatArray, ca: FloatArray, sa: FloatArray, i: int) -> tuple[float, float, float, float]:
    n = ca.shape[0]
    i1 = i + 1 if i + 1 < n else 0
    x, y = lm[i, 0], lm[i, 1]
    x1, y1 = lm[i1, 0], lm[i1, 1]
    s = sa[i1] * ca[i] - ca[i1] * sa[i]
    c = ca[i1] * ca[i] + sa[i1] * sa[i]
    ux = c * (y - y1) + s * (x1 + x)
    uy = c * (x1 - x) + s * (y1 + y)
    w = s * (y1 * y + x1 * x) + c * (x1 * y - y1 * x)
    return s, ux, uy, w


@njit(cache=True)
def _cf_one(lm: FloatArray, al: FloatArray, out: FloatArray) -> float:
    """Closed-form pose of one problem into ``out`` (3,); returns the row conditioning."""
    n = al.shape[0]
    return _cf_one_scratch(lm, al, out, np.empty(n), np.empty(n), np.empty((n, 2)))


@njit(cache=True)
def _cf_one_scratch(
    lm: FloatArray, al: FloatArray, out: FloatArray, ca: FloatArray, sa: FloatArray, lmc: FloatArray
) -> float:
    n = al.shape[0]
    cx = 0.0
    cy = 0.0
    for i in range(n):
        cx += lm[i, 0]
        cy += lm[i, 1]
    cx /= n
    cy /= n
    spread = 0.0
    for i in range(n):
        lmc[i, 0] = lm[i, 0] - cx
        lmc[i, 1] = lm[i, 1] - cy
        spread = max(spread, math.sqrt(lmc[i, 0] ** 2 + lmc[i, 1] ** 2))
        ca[i] = math.cos(al[i])
        sa[i] = math.sin(al[i])
    lm = lmc
    kbest = 0
    smax = -1.0
    for i in range(n):
        i1 = i + 1 if i + 1 < n else 0
        s = abs(sa[i1] * ca[i] - ca[i1] * sa[i])
        if s > smax:
            smax = s
            kbest = i
    sk, uxk, uyk, wk = _coeffs(lm, ca, sa, kbest)
    nuk = math.sqrt(uxk * uxk + uyk * uyk)
    a11 = 0.0
    a12 = 0.0
    a22 = 0.0
    b1 = 0.0
    b2 = 0.0
    for i in range(n):
        if i == kbest:
            continue
        s, ux, uy, w = _coeffs(lm, ca, sa, i)
        hx = sk * ux - s * uxk
        hy = sk * uy - s * uyk
        z = sk * w - s * wk
        sc = abs(sk) * math.sqrt(ux * ux + uy * uy) + abs(s) * nuk + abs(s * sk) * spread
        if sc > 0.0:
            hx /= sc
            hy /= sc
            z /= sc
        a11 += hx * hx
        a12 += hx * hy
        a22 += hy * hy
        b1 += hx * z
        b2 += hy * z
    det = a11 * a22 - a12 * a12
    tr = a11 + a22
    disc = math.sqrt(max(tr * tr - 4.0 * det, 0.0))
    lam_min = max(tr - disc, 0.0) / 2.0
    lam_max = max(tr + disc, 1e-300) / 2.0
    cond = min(math.sqrt(lam_min / lam_max), math.sqrt(lam_min))
    if det == 0.0 or not math.isfinite(cond):
        out[0] = math.nan
        out[1] = math.nan
        out[2] = math.nan
        return 0.0
    px = (a22 * b1 - a12 * b2) / det
    py = (a11 * b2 - a12 * b1) / det
    hc = 0.0
    hs = 0.0
    for i in range(n):
        dx = lm[i, 0] - px
        dy = lm[i, 1] - py
        hc += dx * ca[i] + dy * sa[i]
        hs += dy * ca[i] - dx * sa[i]
    out[0] = px + cx
    out[1] = py + cy
    out[2] = math.atan2(hs, hc)
    return cond


@njit(cache=True)
def _cf_batch(lm: FloatArray, al: FloatArray, out: FloatArray, cond: FloatArray) -> None:
    """Closed form over a batch: lm (B, N, 2), al (B, N) → out (B, 3), cond (B,)."""
    n = al.shape[1]
    ca = np.empty(n)
    sa = np.empty(n)
    lmc = np.empty((n, 2))
    for b in range(al.shape[0]):
        finite = True
        for i in range(al.shape[1]):
            if not (math.isfinite(al[b, i]) and math.isfinite(lm[b, i, 0]) and math.isfinite(lm[b, i, 1])):
                finite = False
        if not finite:
            out[b, 0] = math.nan
            out[b, 1] = math.nan
            out[b, 2] = math.nan
            cond[b] = -1.0
            continue
        cond[b] = _cf_one_scratch(lm[b], al[b], out[b], ca, sa, lmc)
        out[b, 2] = (out[b, 2] + math.pi) % (2.0 * math.pi) - math.pi


_TWO_PI = 2.0 * math.pi
_THIRD = 1.0 / 3.0
_PIO2_HI = 1.5707963267948966  # π/2 = _PIO2_HI + _PIO2_LO (Cody–Waite)
_PIO2_LO = 6.123233995736766e-17
_TWO_OVER_PI = 2.0 / math.pi
_PIO4 = math.pi / 4.0
_TAN_PIO8 = math.tan(math.pi / 8.0)

#: Batches at least this large run on numba's thread pool (thread start-up costs a few µs).
PARALLEL_MIN_BATCH = 16384


@njit(cache=True, inline="always", error_model="numpy")
def _sincos(x: float) -> tuple[float, float]:
    """(sin x, cos x) without a libm call, |error| ≤ 2 ulp for |x| ≲ 1e5.

    Reduction by the nearest multiple k of π/2 (two-part π/2), then the Taylor series of sin and cos
    on |r| ≤ π/4 to r¹⁷ and r¹⁸ (truncation < 1e-17), then the quadrant k mod 4 by selection.
    """
    k = math.floor(x * _TWO_OVER_PI + 0.5)
    r = (x - k * _PIO2_HI) - k * _PIO2_LO
    r2 = r * r
    s = r + r * r2 * (-1.0 / 6.0 + r2 * (1.0 / 120.0 + r2 * (-1.0 / 5040.0 + r2 * (1.0 / 362880.0 + r2 * (
        -1.0 / 39916800.0 + r2 * (1.0 / 6227020800.0 + r2 * (-1.0 / 1307674368000.0
                                                            + r2 * (1.0 / 355687428096000.0))))))))
    c = 1.0 + r2 * (-0.5 + r2 * (1.0 / 24.0 + r2 * (-1.0 / 720.0 + r2 * (1.0 / 40320.0 + r2 * (
        -1.0 / 3628800.0 + r2 * (1.0 / 479001600.0 + r2 * (-1.0 / 87178291200.0
                                                          + r2 * (1.0 / 20922789888000.0))))))))
    q = int(k) & 3
    odd = (q & 1) == 1
    sn = c if odd else s
    cs = s if odd else c
    sg_s = 1.0 - 2.0 * ((q >> 1) & 1)
    sg_c = 1.0 - 2.0 * (((q + 1) >> 1) & 1)
    return sn * sg_s, cs * sg_c


@njit(cache=True, inline="always", error_model="numpy")
def _atan2(y: float, x: float) -> float:
    """atan2(y, x) without a libm call, |error| ≤ ~4 ulp of π.

    t = min/max(|x|, |y|) ∈ [0, 1]; above tan(π/8) t → (t − 1)/(t + 1) (+π/4); one half-angle step
    atan u = 2 atan(u / (1 + √(1 + u²))) leaves |v| ≤ tan(π/16) ≈ 0.2, where the series to v²³ is
    below 1e-17; the octant by selection. atan2(0, 0) = 0.
    """
    ax = abs(x)
    ay = abs(y)
    mx = max(ax, ay)
    mn = min(ax, ay)
    t = mn / mx if mx > 0.0 else 0.0
    big = t > _TAN_PIO8
    u = (t - 1.0) / (t + 1.0) if big else t
    v = u / (1.0 + math.sqrt(1.0 + u * u))
    v2 = v * v
    p = -1.0 / 23.0  # Horner: Σ (−1)^n v^(2n+1) / (2n+1), n = 0…11
    p = 1.0 / 21.0 + v2 * p
    p = -1.0 / 19.0 + v2 * p
    p = 1.0 / 17.0 + v2 * p
    p = -1.0 / 15.0 + v2 * p
    p = 1.0 / 13.0 + v2 * p
    p = -1.0 / 11.0 + v2 * p
    p = 1.0 / 9.0 + v2 * p
    p = -1.0 / 7.0 + v2 * p
    p = 1.0 / 5.0 + v2 * p
    p = -1.0 / 3.0 + v2 * p
    p = v + v * v2 * p
    a = 2.0 * p + (_PIO4 if big else 0.0)
    a = (_PIO2_HI - a) + _PIO2_LO if ay > ax else a
    a = (math.pi - a) if x < 0.0 else a
    return -a if y < 0.0 else a


@njit(cache=True, inline="always", error_model="numpy")
def _cf3_core(
    lm: FloatArray, al: FloatArray, out: FloatArray, cond: FloatArray, b: int,
    sA: float, cA: float, sB: float, cB: float,
) -> tuple[float, float]:
    """Position and conditioning of N = 3 batch item ``b`` (`_cf_one_scratch`'s maths, pivot rows).

    Given sin/cos of γ_0 = α_1 − α_0 and γ_1 = α_2 − α_1; γ_2 = −(γ_0 + γ_1) and the heading
    rotation e^{−i(α_i − α_0)} by angle addition. Writes x, y (NaN on failure) and cond (0 for a
    singular system, −1 for non-finite input) without an early exit; returns the heading's
    (sin, cos) sums for `_atan2`.
    """
    a0 = al[b, 0]
    a1 = al[b, 1]
    a2 = al[b, 2]
    lx0, ly0 = lm[b, 0, 0], lm[b, 0, 1]
    lx1, ly1 = lm[b, 1, 0], lm[b, 1, 1]
    lx2, ly2 = lm[b, 2, 0], lm[b, 2, 1]
    finite = math.isfinite(a0 + a1 + a2 + lx0 + ly0 + lx1 + ly1 + lx2 + ly2)
    s01 = sA * cB + cA * sB
    c01 = cA * cB - sA * sB
    sC = -s01
    cC = c01
    cx = (lx0 + lx1 + lx2) * _THIRD
    cy = (ly0 + ly1 + ly2) * _THIRD
    x0, y0 = lx0 - cx, ly0 - cy
    x1, y1 = lx1 - cx, ly1 - cy
    x2, y2 = lx2 - cx, ly2 - cy
    spread = math.sqrt(max(x0 * x0 + y0 * y0, x1 * x1 + y1 * y1, x2 * x2 + y2 * y2))
    # the three circle equations (pairs 01, 12, 20), eq. (5) · sin γ
    uxA = cA * (y0 - y1) + sA * (x1 + x0)
    uyA = cA * (x1 - x0) + sA * (y1 + y0)
    wA = sA * (y1 * y0 + x1 * x0) + cA * (x1 * y0 - y1 * x0)
    uxB = cB * (y1 - y2) + sB * (x2 + x1)
    uyB = cB * (x2 - x1) + sB * (y2 + y1)
    wB = sB * (y2 * y1 + x2 * x1) + cB * (x2 * y1 - y2 * x1)
    uxC = cC * (y2 - y0) + sC * (x0 + x2)
    uyC = cC * (x0 - x2) + sC * (y0 + y2)
    wC = sC * (y0 * y2 + x0 * x2) + cC * (x0 * y2 - y0 * x2)
    aA, aB, aC = abs(sA), abs(sB), abs(sC)
    # pivot k: the equation with the largest |sin γ|; rows: the other two (p, q) minus it
    pa = aA >= aB and aA >= aC
    pb = (not pa) and aB >= aC
    sk = sA if pa else (sB if pb else sC)
    uxk = uxA if pa else (uxB if pb else uxC)
    uyk = uyA if pa else (uyB if pb else uyC)
    wk = wA if pa else (wB if pb else wC)
    sp = sB if pa else sA
    uxp = uxB if pa else uxA
    uyp = uyB if pa else uyA
    wp = wB if pa else wA
    sq = sB if (not pa and not pb) else sC
    uxq = uxB if (not pa and not pb) else uxC
    uyq = uyB if (not pa and not pb) else uyC
    wq = wB if (not pa and not pb) else wC
    h1x = sk * uxp - sp * uxk
    h1y = sk * uyp - sp * uyk
    z1 = sk * wp - sp * wk
    h2x = sk * uxq - sq * uxk
    h2y = sk * uyq - sq * uyk
    z2 = sk * wq - sq * wk
    det = h1x * h2y - h1y * h2x
    ak = abs(sk)
    nk = math.sqrt(uxk * uxk + uyk * uyk) + ak * spread
    sc1 = ak * math.sqrt(uxp * uxp + uyp * uyp) + abs(sp) * nk
    sc2 = ak * math.sqrt(uxq * uxq + uyq * uyq) + abs(sq) * nk
    cnd = math.sqrt(abs(det) / max(sc1 * sc2, 1e-300))
    idet = 1.0 / det
    px = (z1 * h2y - z2 * h1y) * idet
    py = (h1x * z2 - h2x * z1) * idet
    dx0, dy0 = x0 - px, y0 - py
    dx1, dy1 = x1 - px, y1 - py
    dx2, dy2 = x2 - px, y2 - py
    hc = dx0 + dx1 * cA + dy1 * sA + dx2 * c01 + dy2 * s01
    hs = dy0 + dy1 * cA - dx1 * sA + dy2 * c01 - dx2 * s01
    ok = finite and det != 0.0
    out[b, 0] = px + cx if ok else math.nan
    out[b, 1] = py + cy if ok else math.nan
    cond[b] = cnd if ok else (0.0 if finite else -1.0)
    return hs, hc


#: Items per chunk of the N = 3 kernel (its scratch is 6 × this many floats).
_CHUNK = 512


@njit(cache=True, inline="always", error_model="numpy")
def _cf3_chunk(
    lm: FloatArray, al: FloatArray, out: FloatArray, cond: FloatArray, lo: int, hi: int, buf: FloatArray
) -> None:
    """N = 3 closed form of items ``lo…hi−1``, in three simple loops over the chunk.

    (1) sin/cos of γ_0, γ_1 by `_sincos`; (2) the linear solve (`_cf3_core`); (3) the heading by
    `_atan2`, wrapped to [−π, π) by floor. No libm call, no fmod; the short transcendental loops
    compile to tight straight-line code (≈ 15 % less CPU time than one fused loop). Inlined at
    numba-IR level into the serial and the threaded driver (``inline="always"``).
    """
    n = hi - lo
    for i in range(n):
        b = lo + i
        s, c = _sincos(al[b, 1] - al[b, 0])
        buf[0, i] = s
        buf[1, i] = c
        s, c = _sincos(al[b, 2] - al[b, 1])
        buf[2, i] = s
        buf[3, i] = c
    for i in range(n):
        hs, hc = _cf3_core(lm, al, out, cond, lo + i, buf[0, i], buf[1, i], buf[2, i], buf[3, i])
        buf[4, i] = hs
        buf[5, i] = hc
    for i in range(n):
        b = lo + i
        psi = _atan2(buf[4, i], buf[5, i]) - al[b, 0]
        psi -= _TWO_PI * math.floor((psi + math.pi) * (1.0 / _TWO_PI))
        psi = psi - _TWO_PI if psi >= math.pi else psi
        out[b, 2] = psi if out[b, 0] == out[b, 0] else math.nan  # NaN position: failed item


@njit(cache=True, error_model="numpy")
def _cf3_batch(lm: FloatArray, al: FloatArray, out: FloatArray, cond: FloatArray) -> None:
    """N = 3 specialisation of `_cf_batch` (serial): lm (B, 3, 2), al (B, 3) → out (B, 3), cond (B,)."""
    nb = al.shape[0]
    buf = np.empty((6, _CHUNK))
    for lo in range(0, nb, _CHUNK):
        _cf3_chunk(lm, al, out, cond, lo, min(lo + _CHUNK, nb), buf)


@njit(cache=True, parallel=True, error_model="numpy")
def _cf3_batch_parallel(lm: FloatArray, al: FloatArray, out: FloatArray, cond: FloatArray) -> None:
    """`_cf3_batch` with the chunks on numba's thread pool (`numba.get_num_threads()` threads)."""
    nb = al.shape[0]
    for j in prange((nb + _CHUNK - 1) // _CHUNK):
        buf = np.empty((6, _CHUNK))
        lo = j * _CHUNK
        _cf3_chunk(lm, al, out, cond, lo, min(lo + _CHUNK, nb), buf)


@njit(cache=True)
def _solve_small(
    lm: FloatArray, al: FloatArray, e: FloatArray, iters: int, pose: FloatArray, gain: FloatArray
) -> bool:
    """Closed form + weighted Gauss-Newton for one problem (weights 1/e²).

    Writes the pose (3,) and the gain G = (AᵀWA)⁻¹AᵀW (3, k); False when degenerate.
    """
    k = al.shape[0]
    cond = _cf_one(lm, al, pose)
    if not (cond > 1e-10) or not math.isfinite(pose[0]):
        return False
    a = np.empty((k, 3))
    r = np.empty(k)
    m = np.empty((3, 3))
    for it in range(iters + 1):
        for i in range(k):
            dx = lm[i, 0] - pose[0]
            dy = lm[i, 1] - pose[1]
            d2 = dx * dx + dy * dy
            if d2 <= 0.0:
                return False
            a[i, 0] = dy / d2
            a[i, 1] = -dx / d2
            a[i, 2] = -1.0
            rr = al[i] - (math.atan2(dy, dx) - pose[2])
            r[i] = (rr + math.pi) % (2.0 * math.pi) - math.pi
        for p in range(3):
            for q in range(3):
                acc = 0.0
                for i in range(k):
                    acc += a[i, p] * a[i, q] / (e[i] * e[i])
                m[p, q] = acc
        det = (
            m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
            - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
            + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])
        )
        if not (abs(det) > 0.0) or not math.isfinite(det):
            return False
        inv = np.empty((3, 3))
        inv[0, 0] = (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]) / det
        inv[0, 1] = (m[0, 2] * m[2, 1] - m[0, 1] * m[2, 2]) / det
        inv[0, 2] = (m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1]) / det
        inv[1, 0] = (m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]) / det
        inv[1, 1] = (m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]) / det
        inv[1, 2] = (m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]) / det
        inv[2, 0] = (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]) / det
        inv[2, 1] = (m[0, 1] * m[2, 0] - m[0, 0] * m[2, 1]) / det
        inv[2, 2] = (m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]) / det
        for p in range(3):
            for i in range(k):
                acc = 0.0
                for q in range(3):
                    acc += inv[p, q] * a[i, q]
                gain[p, i] = acc / (e[i] * e[i])
        if it == iters or k == 3:
            break
        for p in range(3):
            step = 0.0
            for i in range(k):
                step += gain[p, i] * r[i]
            pose[p] += step
    pose[2] = (pose[2] + math.pi) % (2.0 * math.pi) - math.pi
    return True
