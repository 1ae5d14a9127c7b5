"""Bearing EKF with known landmark identities that self-calibrates the camera online.

A camera bolted to a robot sits at some position ``o = (o_x, o_y)`` in the robot frame and looks along
``β`` from the robot's heading; neither is usually measured to the centimetre or the tenth of a degree,
and commanded-velocity odometry misstates the turn rate (gain ``g``) and the speed (scale ``k``). This
filter estimates all of them with the pose, causally, from the bearings of identified (tagged)
landmarks, and the camera's latency τ (an image shows the scene τ before its stamp). State
``s = (x, y, ψ, g, k, o_x, o_y, β, τ)``, (x, y, ψ) the robot's pose (the point the odometry refers to).

- Propagation with the robot-frame odometry increment Δ = (Δx, Δy, Δψ) and its covariance C_Δ:
  ``u = (k·Δx, k·Δy, g·Δψ)``, ``(x, y, ψ)' = (x, y, ψ) ⊕ u``; ``Q = G C_Δ Gᵀ`` with
  ``G = ∂u'/∂Δ``, plus random walks ``σ_g²·dt`` and ``σ_k²·dt`` on g and k (eqs. P1–P3 of
  `predict_calibrated`). The camera parameters are constant.
- Bearing to landmark L from the camera at ``c = (x_b, y_b) + R(ψ_b) o`` (R the rotation by ψ),
  seen from the pose τ earlier, ``(x_b, y_b, ψ_b) = (x, y, ψ) − τ·ṗ`` with ṗ the pose's rate from the
  odometry (held constant over τ): ``h(s) = atan2(L_y − c_y, L_x − c_x) − ψ_b − β`` (eq. M1 of
  `bearing_model_calibrated`), noise σ_β.
- A bearing whose normalised innovation squared exceeds ``gate`` (χ²(1)) is rejected as an outlier
  (a wrong barcode reading, a partly occluded landmark).

Observability: o, β and τ are observable only through motion — the camera's position relative to the
rotation centre shows when the robot turns, the yaw offset when the direction of travel (odometry)
and the direction of sight (bearings) disagree, the latency as a bearing error proportional to the
turn rate (without τ it biases β whenever a robot turns more one way than the other). Their priors
(``sigma_offset``, ``sigma_yaw``, ``sigma_latency``) are mounting and timing tolerances, not values
fitted to a log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._progress import Progress, track
from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError

__all__ = [
    "CALIBRATION_NAMES",
    "STATE_SIZE",
    "CalibratedTrack",
    "CalibrationConfig",
    "bearing_model_calibrated",
    "initial_state",
    "pose_rate",
    "predict_calibrated",
    "robot_bearing_correction",
    "track_calibrated",
    "update_bearing",
]

#: (x, y, ψ, g, k, o_x, o_y, β, τ)
STATE_SIZE = 9
#: `CalibratedTrack.calibration`'s names of states 3–8 (β in degrees there).
CALIBRATION_NAMES = ("turn_gain", "speed_scale", "camera_x_m", "camera_y_m", "camera_yaw_deg", "latency_s")


@dataclass(frozen=True)
class CalibrationConfig:
    """Settings of `track_calibrated` (SI units, radians).

    sigma_bearing : bearing noise σ_β [rad].
    gate : χ²(1) gate on a bearing's normalised innovation squared (10.83: p = 0.999).
    sigma_gain, sigma_scale : prior σ of the turn gain g and translation scale k (both start at 1).
    gain_walk, scale_walk : their random walks [1/√s].
    sigma_offset : prior σ of each camera coordinate o_x, o_y [m] (start 0: a camera mounted on a
        robot of ~0.35 m diameter lies within a few decimetres of its centre).
    sigma_yaw : prior σ of the camera's yaw offset β [rad] (start 0: ~1° mounting tolerance).
    sigma_latency : prior σ of the camera's latency τ [s] (start 0: a frame or so of a ~15 Hz camera).
    estimate_camera : estimate o and β (else they stay at 0 with zero variance: a plain EKF).
    """

    sigma_bearing: float = 0.02
    gate: float = 10.83
    sigma_gain: float = 0.1
    sigma_scale: float = 0.1
    gain_walk: float = 0.002
    scale_walk: float = 0.002
    sigma_offset: float = 0.1
    sigma_yaw: float = 0.02
    sigma_latency: float = 0.05
    estimate_camera: bool = True

    def __post_init__(self) -> None:
        names = (
            "sigma_bearing",
            "gate",
            "sigma_gain",
            "sigma_scale",
            "sigma_offset",
            "sigma_yaw",
            "sigma_latency",
        )
        for name in names:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"camera calibration {name} must be a finite number > 0, got {v}")
        for name in ("gain_walk", "scale_walk"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InputError(f"camera calibration {name} must be a finite number >= 0, got {v}")


def _mm(a: FloatArray, b: FloatArray) -> FloatArray:
    """Matrix product without BLAS (its threaded kernels may sum in another order from one process to
    the next; the runs must be bit-reproducible)."""
    out: FloatArray = np.einsum("ij,jk->ik", a, b)
    return out


def _conditional(cov: FloatArray) -> FloatArray:
    """Pose block (3, 3) of ``cov`` (9, 9) given the other states with positive variance (Schur
    complement; states held fixed, variance 0, are left out)."""
    free = 3 + np.flatnonzero(np.diag(cov)[3:] > 0.0)
    pc = cov[:3][:, free]
    gain: FloatArray = np.asarray(np.linalg.solve(cov[np.ix_(free, free)], pc.T), dtype=np.float64)
    out: FloatArray = np.asarray(cov[:3, :3] - _mm(pc, gain), dtype=np.float64)
    return out


def initial_state(
    pose: ArrayLike, pose_cov: ArrayLike, config: CalibrationConfig, offset: ArrayLike = (0.0, 0.0)
) -> tuple[FloatArray, FloatArray]:
    """Mean (9,) and covariance (9, 9) at the start: the pose (3,) with its covariance (3, 3), g = k = 1,
    the camera at the prior ``offset`` (2,) [m] with β = 0, with the configured prior σ."""
    mean = np.zeros(STATE_SIZE)
    mean[:3] = np.asarray(pose, dtype=np.float64)
    mean[3] = mean[4] = 1.0
    mean[5:7] = np.asarray(offset, dtype=np.float64)
    cov = np.zeros((STATE_SIZE, STATE_SIZE))
    cov[:3, :3] = np.asarray(pose_cov, dtype=np.float64)
    cov[3, 3] = config.sigma_gain**2
    cov[4, 4] = config.sigma_scale**2
    if config.estimate_camera:
        cov[5, 5] = cov[6, 6] = config.sigma_offset**2
        cov[7, 7] = config.sigma_yaw**2
        cov[8, 8] = config.sigma_latency**2
    return mean, cov


def predict_calibrated(
    mean: FloatArray, cov: FloatArray, increment: ArrayLike, cov_increment: ArrayLike, dt: float,
    config: CalibrationConfig,
) -> tuple[FloatArray, FloatArray, FloatArray]:  # fmt: skip
    """One propagation: the mean (9,), covariance (9, 9) and the Jacobian F = ∂s'/∂s (9, 9).

    (P1) ``u = (k·Δx, k·Δy, g·Δψ)``; (P2) ``x' = x + cos ψ·u_x − sin ψ·u_y``,
    ``y' = y + sin ψ·u_x + cos ψ·u_y``, ``ψ' = ψ + u_ψ``; (P3) ``P' = F P Fᵀ + G C_Δ Gᵀ + W dt``,
    ``G = ∂s'/∂Δ`` (9, 3), W the random walks of g and k.
    """
    d = np.asarray(increment, dtype=np.float64)
    x, y, psi, g, k = mean[:5]
    c, s = math.cos(psi), math.sin(psi)
    ux, uy, uth = k * d[0], k * d[1], g * d[2]
    out = mean.copy()
    out[0] = x + c * ux - s * uy
    out[1] = y + s * ux + c * uy
    out[2] = psi + uth
    f = np.eye(STATE_SIZE)
    f[0, 2] = -s * ux - c * uy
    f[1, 2] = c * ux - s * uy
    f[0, 4] = c * d[0] - s * d[1]
    f[1, 4] = s * d[0] + c * d[1]
    f[2, 3] = d[2]
    gm = np.zeros((STATE_SIZE, 3))
    gm[0, 0], gm[0, 1] = k * c, -k * s
    gm[1, 0], gm[1, 1] = k * s, k * c
    gm[2, 2] = g
    ci = np.asarray(cov_increment, dtype=np.float64)
    p = _mm(_mm(f, cov), f.T) + _mm(_mm(gm, ci), gm.T)
    p[3, 3] += config.gain_walk**2 * dt
    p[4, 4] += config.scale_walk**2 * dt
    return out, 0.5 * (p + p.T), f


def pose_rate(mean: FloatArray, increment: ArrayLike, dt: float) -> FloatArray:
    """World-frame rate (3,) of the pose over an odometry increment (3,) of ``dt`` seconds at the state
    ``mean``: ``(R(ψ)·(k·Δx, k·Δy), g·Δψ) / dt`` (zeros for dt ≤ 0)."""
    if dt <= 0.0:
        return np.zeros(3)
    d = np.asarray(increment, dtype=np.float64)
    psi, g, k = float(mean[2]), float(mean[3]), float(mean[4])
    c, s = math.cos(psi), math.sin(psi)
    return np.array([k * (c * d[0] - s * d[1]), k * (s * d[0] + c * d[1]), g * d[2]]) / dt


def bearing_model_calibrated(
    mean: FloatArray, landmark: ArrayLike, rate: ArrayLike = (0.0, 0.0, 0.0)
) -> tuple[float, FloatArray]:
    """(M1) predicted bearing ``h = atan2(L − c) − ψ_b − β`` (wrapped), ``c = (x_b, y_b) + R(ψ_b)·o``,
    ``(x_b, y_b, ψ_b) = (x, y, ψ) − τ·rate`` (``rate`` (3,): the pose's world-frame rate, an input),
    and its Jacobian H = ∂h/∂s (9,)."""
    lm = np.asarray(landmark, dtype=np.float64)
    r = np.asarray(rate, dtype=np.float64)
    tau = float(mean[8])
    x, y, psi = (np.asarray(mean[:3], dtype=np.float64) - tau * r).tolist()
    ox, oy, beta = mean[5:8]
    c, s = math.cos(psi), math.sin(psi)
    cx = x + c * ox - s * oy
    cy = y + s * ox + c * oy
    dx, dy = lm[0] - cx, lm[1] - cy
    rho2 = dx * dx + dy * dy
    if rho2 <= 0.0:
        raise InputError("the landmark coincides with the camera position")
    h = math.atan2(dy, dx) - psi - beta
    h = (h + math.pi) % (2.0 * math.pi) - math.pi
    hcx, hcy = dy / rho2, -dx / rho2  # ∂h/∂c
    jac = np.zeros(STATE_SIZE)
    jac[0], jac[1] = hcx, hcy
    jac[2] = hcx * (-s * ox - c * oy) + hcy * (c * ox - s * oy) - 1.0
    jac[5] = hcx * c + hcy * s
    jac[6] = -hcx * s + hcy * c
    jac[7] = -1.0
    jac[8] = -float(jac[:3] @ r)
    return h, jac


def update_bearing(
    mean: FloatArray, cov: FloatArray, bearing: float, landmark: ArrayLike, config: CalibrationConfig,
    rate: ArrayLike = (0.0, 0.0, 0.0),
) -> tuple[FloatArray, FloatArray, float] | None:  # fmt: skip
    """EKF update with one identified bearing (Joseph form; ``rate`` as in `bearing_model_calibrated`):
    (mean, covariance, NIS), or None when the NIS exceeds ``config.gate`` (the bearing is rejected;
    the state is unchanged)."""
    h, jac = bearing_model_calibrated(mean, landmark, rate)
    nu = (bearing - h + math.pi) % (2.0 * math.pi) - math.pi
    ph = np.einsum("ij,j->i", cov, jac)
    s = float(np.einsum("i,i->", jac, ph)) + config.sigma_bearing**2
    nis = nu * nu / s
    if not nis <= config.gate:
        return None
    gain = ph / s
    out = mean + gain * nu
    ikh = np.eye(STATE_SIZE) - np.outer(gain, jac)
    p = _mm(_mm(ikh, cov), ikh.T) + config.sigma_bearing**2 * np.outer(gain, gain)
    return out, 0.5 * (p + p.T), nis


@dataclass(frozen=True, eq=False)
class CalibratedTrack:
    """`track_calibrated` over K events: robot poses (K, 3) and their covariances (K, 3, 3) after each
    event, the pose covariances given the other six states (K, 3, 3) (the Schur complement
    ``P_pp − P_pc P_cc⁻¹ P_cp``: the pose's uncertainty for a model that treats the calibration as
    known, as the re-expressed bearings of ``corrections`` do), the full states (K, 9) and their
    standard deviations (K, 9), and the landmark each bearing was fused as (K,) (−1: no identity, or
    rejected by the gate); ``corrections`` (K,) [rad]: what the calibration adds to each
    identified bearing to make it a bearing from the robot's point along its heading
    (`robot_bearing_correction` at the state before the bearing; 0 without an identity);
    ``corrected_increments`` (K, 3): the odometry increments with the turn gain and speed scale of the
    state before each (``(k·Δx, k·Δy, g·Δψ)``, causal)."""

    poses: FloatArray
    covs: FloatArray
    conditional_covs: FloatArray
    states: FloatArray
    sigmas: FloatArray
    landmarks: IntArray
    corrections: FloatArray
    corrected_increments: FloatArray

    def calibration(self, k: int = -1) -> dict[str, float]:
        """The calibration after event ``k`` (default: the last): turn gain, speed scale, the camera's
        position [m] and yaw [deg] in the robot frame and its latency [s], each with its σ
        (``<name>_sigma``)."""
        out: dict[str, float] = {}
        for i, name in enumerate(CALIBRATION_NAMES, start=3):
            f = math.degrees(1.0) if name == "camera_yaw_deg" else 1.0
            out[name] = float(self.states[k, i]) * f
            out[name + "_sigma"] = float(self.sigmas[k, i]) * f
        return out


def robot_bearing_correction(
    mean: FloatArray, landmark: ArrayLike, rate: ArrayLike = (0.0, 0.0, 0.0)
) -> float:
    """(M2) ``δ = [atan2(L − p) − ψ] − h(s)``: the bearing from the robot's point p = (x, y) along ψ at
    the stamp minus the camera's (M1, with ``rate``), both at the state ``mean`` (9,); ``z + δ`` is the
    bearing z re-expressed for a tracker that models the camera at the robot's pose, without latency."""
    lm = np.asarray(landmark, dtype=np.float64)
    h_cam, _ = bearing_model_calibrated(mean, lm, rate)
    h_robot = math.atan2(lm[1] - mean[1], lm[0] - mean[0]) - mean[2]
    return float((h_robot - h_cam + math.pi) % (2.0 * math.pi) - math.pi)


def track_calibrated(
    pose: ArrayLike,
    pose_cov: ArrayLike,
    stamps: ArrayLike,
    bearings: ArrayLike,
    known: ArrayLike,
    increments: ArrayLike,
    cov_increments: ArrayLike,
    landmarks: ArrayLike,
    config: CalibrationConfig | None = None,
    *,
    offset: ArrayLike = (0.0, 0.0),
    progress: Progress | None = None,
    desc: str = "",
) -> CalibratedTrack:
    """Run the filter from ``pose`` (3,) with ``pose_cov`` (3, 3) over K bearing events: ``stamps``
    (K,), ``bearings`` (K,) [rad], their landmark identities ``known`` (K,) (−1: not a landmark), the
    robot-frame odometry increments from the previous event (K, 3) with covariances (K, 3, 3) and the
    landmark positions (N, 2); ``offset`` (2,) the prior mean of the camera's position [m]. Each event
    is propagated, then fused; causal (no future data). ``progress`` reports the events under ``desc``."""
    cfg = config or CalibrationConfig()
    t = np.asarray(stamps, dtype=np.float64)
    z = np.asarray(bearings, dtype=np.float64)
    ids = np.asarray(known, dtype=np.intp)
    inc = np.asarray(increments, dtype=np.float64)
    cinc = np.asarray(cov_increments, dtype=np.float64)
    lm = np.asarray(landmarks, dtype=np.float64)
    k_all = t.shape[0]
    if z.shape != (k_all,) or ids.shape != (k_all,) or inc.shape != (k_all, 3) or cinc.shape != (k_all, 3, 3):
        raise InputError(
            "stamps, bearings, known (K,), increments (K, 3) and covariances (K, 3, 3) must agree"
        )
    if np.any(ids >= lm.shape[0]):
        raise InputError(f"known identities must be < {lm.shape[0]} (the landmarks) or -1")
    mean, cov = initial_state(pose, pose_cov, cfg, offset)
    states = np.zeros((k_all, STATE_SIZE))
    sig = np.zeros((k_all, STATE_SIZE))
    covs = np.zeros((k_all, 3, 3))
    cond = np.zeros((k_all, 3, 3))
    used = np.full(k_all, -1, dtype=np.intp)
    corr = np.zeros(k_all)
    fixed = np.zeros((k_all, 3))
    last_inc, last_dt = np.zeros(3), 0.0  # the last increment with a duration: the pose's rate
    for i in track(range(k_all), progress, total=k_all, desc=desc):
        dt = float(t[i] - t[i - 1]) if i else 0.0
        if i and (dt > 0.0 or np.any(inc[i] != 0.0)):
            fixed[i] = (mean[4] * inc[i, 0], mean[4] * inc[i, 1], mean[3] * inc[i, 2])
            mean, cov, _ = predict_calibrated(mean, cov, inc[i], cinc[i], dt, cfg)
            if dt > 0.0:
                last_inc, last_dt = inc[i], dt
        j = int(ids[i])
        if j >= 0:
            rate = pose_rate(mean, last_inc, last_dt)
            corr[i] = robot_bearing_correction(mean, lm[j], rate)
            out = update_bearing(mean, cov, float(z[i]), lm[j], cfg, rate)
            if out is not None:
                mean, cov, _ = out
                used[i] = j
        states[i], covs[i] = mean, cov[:3, :3]
        cond[i] = _conditional(cov)
        sig[i] = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return CalibratedTrack(states[:, :3].copy(), covs, cond, states, sig, used, corr, fixed)
