"""Odometry: the differential-drive model (Teslić eq. (1)–(2)) and a pose-increment model, with Jacobians.

Differential drive
------------------
The input ``u = [ω_L, ω_R]`` is the pair of wheel angular velocities [rad/s] averaged over the sample
time T. With wheel radii ``r_L, r_R`` and axle length L (distance between the wheels' contact points)
the wheels roll ``Δs_L = r_L ω_L T`` and ``Δs_R = r_R ω_R T``; the robot advances ``Δs = (Δs_L + Δs_R)/2``
and turns ``Δθ = (Δs_R − Δs_L)/L``. Teslić eq. (1) with the second-order (mid-point) odometry model::

    x(k+1) = x + Δs cos(θ + Δθ/2),  y(k+1) = y + Δs sin(θ + Δθ/2),  θ(k+1) = θ + Δθ.

Noise: each wheel's rotation over a sample, ``Δφ = ω T``, has variance
``σ_density² T + var_slip_per_rad |Δφ|`` — white rate noise (a random walk of the wheel angle)
plus slip proportional to the angle turned. Both terms add up consistently when a sample is split
or merged, so a time gap in the odometry (a long T) gets the right, larger covariance. The
process covariance is ``Q = B diag(var(ω_L), var(ω_R)) Bᵀ`` with ``B = ∂f/∂u`` (Teslić eq. (2)).

Pose increments
---------------
For logs that only give odometry poses: ``Δ = (⊖ odom_a) ⊕ odom_b`` in the robot frame,
``x(k+1) = x ⊕ Δ`` with ``A = ∂(x ⊕ Δ)/∂x`` and ``Q = J_Δ cov_Δ J_Δᵀ``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from loc2d._rng import RngLike, as_generator
from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import as_poses, compose_poses, compose_poses_jacobians, relative_pose


def _pos(value: float, name: str, *, allow_zero: bool = False) -> float:
    v = float(value)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise InputError(
            f"{name} must be a finite {'non-negative' if allow_zero else 'positive'} number, got {value!r}"
        )
    return v


@dataclass(frozen=True)
class DiffDrive:
    """A differential-drive robot's odometry geometry and wheel-noise model.

    Attributes
    ----------
    radius_left, radius_right : float
        Wheel radii [m].
    axle_length : float
        Distance between the wheels [m].
    sigma_rate_density : float
        White noise density of a wheel's angular rate [rad/√s]: a rate averaged over T has
        standard deviation ``sigma_rate_density / √T``.
    var_slip_per_rad : float
        Slip variance of a wheel's rotation per radian turned [rad²/rad].
    """

    radius_left: float
    radius_right: float
    axle_length: float
    sigma_rate_density: float = 0.0
    var_slip_per_rad: float = 0.0

    def __post_init__(self) -> None:
        _pos(self.radius_left, "radius_left")
        _pos(self.radius_right, "radius_right")
        _pos(self.axle_length, "axle_length")
        _pos(self.sigma_rate_density, "sigma_rate_density", allow_zero=True)
        _pos(self.var_slip_per_rad, "var_slip_per_rad", allow_zero=True)

    @classmethod
    def create(
        cls,
        *,
        wheel_radius: float = 0.1,
        axle_length: float = 0.5,
        sigma_rate_density: float = 0.02,
        var_slip_per_rad: float = 2e-4,
    ) -> DiffDrive:
        """A symmetric robot; the defaults are a realistic small indoor robot (drifts metres in minutes)."""
        return cls(wheel_radius, wheel_radius, axle_length, sigma_rate_density, var_slip_per_rad)

    def biased(
        self, *, radius_left_scale: float = 1.0, radius_right_scale: float = 1.0, axle_scale: float = 1.0
    ) -> DiffDrive:
        """The same robot with systematic errors: scaled wheel radii and axle length (the "true" robot)."""
        return replace(
            self,
            radius_left=self.radius_left * _pos(radius_left_scale, "radius_left_scale"),
            radius_right=self.radius_right * _pos(radius_right_scale, "radius_right_scale"),
            axle_length=self.axle_length * _pos(axle_scale, "axle_scale"),
        )


def _rates(wheel_rates: ArrayLike) -> FloatArray:
    u = np.asarray(wheel_rates, dtype=np.float64)
    if u.ndim == 0 or u.shape[-1] != 2:
        raise InputError(f"wheel_rates must have shape (..., 2) [ω_L, ω_R], got {u.shape}")
    return u


def _dt(dt: ArrayLike) -> FloatArray:
    t = np.asarray(dt, dtype=np.float64)
    if not np.all(np.isfinite(t)) or np.any(t < 0):
        raise InputError("dt must be finite and non-negative")
    return t


def body_velocity(wheel_rates: ArrayLike, drive: DiffDrive) -> FloatArray:
    """Wheel rates ``[..., 2]`` → body velocity ``[..., 2]`` = ``[v, ω]`` (m/s, rad/s)."""
    u = _rates(wheel_rates)
    sl = drive.radius_left * u[..., 0]
    sr = drive.radius_right * u[..., 1]
    return np.stack([0.5 * (sl + sr), (sr - sl) / drive.axle_length], axis=-1)


def wheel_rates_from_velocity(velocity: ArrayLike, drive: DiffDrive) -> FloatArray:
    """Inverse of `body_velocity`: ``[v, ω]`` ``[..., 2]`` → wheel rates ``[ω_L, ω_R]`` ``[..., 2]``."""
    vel = np.asarray(velocity, dtype=np.float64)
    if vel.ndim == 0 or vel.shape[-1] != 2:
        raise InputError(f"velocity must have shape (..., 2) [v, ω], got {vel.shape}")
    half = 0.5 * drive.axle_length * vel[..., 1]
    return np.stack(
        [(vel[..., 0] - half) / drive.radius_left, (vel[..., 0] + half) / drive.radius_right], axis=-1
    )


def diff_drive_motion(pose: ArrayLike, wheel_rates: ArrayLike, dt: ArrayLike, drive: DiffDrive) -> FloatArray:
    """Teslić eq. (1): the pose after one sample, ``f(x, u)``. Shapes: pose ``[..., 3]``, rates ``[..., 2]``,
    dt ``[...]`` (broadcast) → ``[..., 3]``."""
    p = as_poses(pose)
    u = _rates(wheel_rates)
    t = _dt(dt)
    sl = drive.radius_left * u[..., 0] * t
    sr = drive.radius_right * u[..., 1] * t
    ds = 0.5 * (sl + sr)
    dth = (sr - sl) / drive.axle_length
    mid = p[..., 2] + 0.5 * dth
    x = p[..., 0] + ds * np.cos(mid)
    y = p[..., 1] + ds * np.sin(mid)
    th = wrap_angle(p[..., 2] + dth)
    return np.stack(np.broadcast_arrays(x, y, th), axis=-1)


def _arc(
    pose: ArrayLike, wheel_rates: ArrayLike, dt: ArrayLike, drive: DiffDrive
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, tuple[int, ...]]:
    """The terms both odometry Jacobians share: rates ``u``, ``T``, the arc ``Δs``, cos and sin of
    the mid-arc heading θ + Δθ/2 (Teslić eq. (1)), and the broadcast batch shape."""
    p = as_poses(pose)
    u = _rates(wheel_rates)
    t = _dt(dt)
    sl = drive.radius_left * u[..., 0] * t
    sr = drive.radius_right * u[..., 1] * t
    ds = 0.5 * (sl + sr)
    mid = p[..., 2] + 0.5 * (sr - sl) / drive.axle_length
    shape = np.broadcast_shapes(p.shape[:-1], u.shape[:-1], t.shape)
    return u, t, ds, np.cos(mid), np.sin(mid), shape


def diff_drive_jacobians(
    pose: ArrayLike, wheel_rates: ArrayLike, dt: ArrayLike, drive: DiffDrive
) -> tuple[FloatArray, FloatArray]:
    """Jacobians of `diff_drive_motion`: ``A = ∂f/∂x`` ``[..., 3, 3]`` (Teslić eq. (2)) and
    ``B = ∂f/∂u`` ``[..., 3, 2]`` with respect to ``u = [ω_L, ω_R]``."""
    _, t, ds, c, s, shape = _arc(pose, wheel_rates, dt, drive)
    rl, rr, ax = drive.radius_left, drive.radius_right, drive.axle_length
    a = np.zeros((*shape, 3, 3))
    a[..., 0, 0] = 1.0
    a[..., 1, 1] = 1.0
    a[..., 2, 2] = 1.0
    a[..., 0, 2] = -ds * s
    a[..., 1, 2] = ds * c
    b = np.zeros((*shape, 3, 2))
    # ∂Δs/∂ω_L = r_L T/2, ∂Δθ/∂ω_L = −r_L T/L; ∂Δs/∂ω_R = r_R T/2, ∂Δθ/∂ω_R = r_R T/L
    for col, dds, ddth in ((0, 0.5 * rl * t, -rl * t / ax), (1, 0.5 * rr * t, rr * t / ax)):
        b[..., 0, col] = dds * c - ds * s * 0.5 * ddth
        b[..., 1, col] = dds * s + ds * c * 0.5 * ddth
        b[..., 2, col] = ddth
    return a, b


def wheel_rate_variance(wheel_rates: ArrayLike, dt: ArrayLike, drive: DiffDrive) -> FloatArray:
    """Variance ``[..., 2]`` of each wheel's rate averaged over ``dt``: ``(σ² T + k |ω| T) / T²``.

    A zero ``dt`` gives zero (no motion, no uncertainty).
    """
    u = _rates(wheel_rates)
    t = _dt(dt)[..., None]
    var_angle = drive.sigma_rate_density**2 * t + drive.var_slip_per_rad * np.abs(u) * t
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(t > 0, var_angle / np.where(t > 0, t, 1.0) ** 2, 0.0)
    return np.asarray(out)


def _angle_jacobian_and_variance(
    pose: ArrayLike, wheel_rates: ArrayLike, dt: ArrayLike, drive: DiffDrive
) -> tuple[FloatArray, FloatArray]:
    """``∂f/∂Δφ`` ``[..., 3, 2]`` (Δφ = ω T, each wheel's rotation) and ``var(Δφ)`` ``[..., 2]``.

    ``B diag(var ω) Bᵀ = B_φ diag(var Δφ) B_φᵀ``; the angle form has no division by T.
    """
    u, t, ds, c, s, shape = _arc(pose, wheel_rates, dt, drive)
    rl, rr, ax = drive.radius_left, drive.radius_right, drive.axle_length
    b = np.zeros((*shape, 3, 2))
    for col, dds, ddth in ((0, 0.5 * rl, -rl / ax), (1, 0.5 * rr, rr / ax)):
        b[..., 0, col] = dds * c - ds * s * 0.5 * ddth
        b[..., 1, col] = dds * s + ds * c * 0.5 * ddth
        b[..., 2, col] = ddth
    var = drive.sigma_rate_density**2 * t[..., None] + drive.var_slip_per_rad * np.abs(u * t[..., None])
    return b, np.asarray(np.broadcast_to(var, (*shape, 2)))


def diff_drive_cov_process(
    pose: ArrayLike, wheel_rates: ArrayLike, dt: ArrayLike, drive: DiffDrive
) -> FloatArray:
    """Process covariance ``Q = B diag(var ω_L, var ω_R) Bᵀ`` ``[..., 3, 3]`` (Teslić eq. (2)).

    Computed as ``B_φ diag(var Δφ) B_φᵀ`` with the wheels' rotation angles (equal, and defined for
    any T ≥ 0).
    """
    b, var = _angle_jacobian_and_variance(pose, wheel_rates, dt, drive)
    return np.asarray(np.einsum("...ik,...k,...jk->...ij", b, var, b))


@dataclass(frozen=True, eq=False)
class Motion:
    """A motion model evaluated at a mean: ``f(x, u)`` (3,), A (3, 3) and Q (3, 3) for `ekf.predict`."""

    mean_pred: FloatArray
    jac_state: FloatArray
    cov_process: FloatArray


@dataclass(frozen=True, eq=False)
class WheelTick:
    """One differential-drive odometry sample: wheel rates ``[ω_L, ω_R]`` (2,) averaged over ``dt`` [s]."""

    wheel_rates: FloatArray
    dt: float


@dataclass(frozen=True, eq=False)
class PoseIncrement:
    """One odometry increment ``Δ = [dx, dy, dθ]`` (3,) in the robot frame with covariance (3, 3)."""

    delta: FloatArray
    cov: FloatArray

    @classmethod
    def from_odometry_poses(
        cls, odom_a: ArrayLike, odom_b: ArrayLike, noise: IncrementNoise
    ) -> PoseIncrement:
        """The increment between two odometry poses (3,) with the covariance of ``noise``."""
        d = increment_from_poses(odom_a, odom_b)
        return cls(d, increment_covariance(d, noise))


def predict_wheels(mean: ArrayLike, tick: WheelTick, drive: DiffDrive) -> Motion:
    """Evaluate the differential-drive model at ``mean`` (3,) for one tick → `Motion`."""
    a, _ = diff_drive_jacobians(mean, tick.wheel_rates, tick.dt, drive)
    b, var = _angle_jacobian_and_variance(mean, tick.wheel_rates, tick.dt, drive)
    q = (b * var) @ b.T
    return Motion(diff_drive_motion(mean, tick.wheel_rates, tick.dt, drive), a, q)


@njit(cache=True)
def _predict_wheels_kernel(
    x: FloatArray,
    p: FloatArray,
    wl: float,
    wr: float,
    dt: float,
    rl: float,
    rr: float,
    axle: float,
    var_density: float,
    var_slip: float,
    x_out: FloatArray,
    p_out: FloatArray,
) -> None:  # pragma: no cover - compiled
    sl = rl * wl * dt
    sr = rr * wr * dt
    ds = 0.5 * (sl + sr)
    dth = (sr - sl) / axle
    mid = x[2] + 0.5 * dth
    c = math.cos(mid)
    s = math.sin(mid)
    x_out[0] = x[0] + ds * c
    x_out[1] = x[1] + ds * s
    th = x[2] + dth
    x_out[2] = (th + math.pi) % (2.0 * math.pi) - math.pi
    a02 = -ds * s
    a12 = ds * c
    # A P Aᵀ with A = I + a02 e0 e2ᵀ + a12 e1 e2ᵀ
    ap = np.empty((3, 3))
    for j in range(3):
        ap[0, j] = p[0, j] + a02 * p[2, j]
        ap[1, j] = p[1, j] + a12 * p[2, j]
        ap[2, j] = p[2, j]
    q = np.zeros((3, 3))
    if dt > 0.0:
        for col in range(2):
            w = wl if col == 0 else wr
            rad = rl if col == 0 else rr
            dds = 0.5 * rad  # derivatives with respect to the wheel's rotation Δφ = ω T
            ddth = (-rad if col == 0 else rad) / axle
            b0 = dds * c - ds * s * 0.5 * ddth
            b1 = dds * s + ds * c * 0.5 * ddth
            b2 = ddth
            var = var_density * dt + var_slip * abs(w * dt)
            q[0, 0] += b0 * b0 * var
            q[0, 1] += b0 * b1 * var
            q[0, 2] += b0 * b2 * var
            q[1, 1] += b1 * b1 * var
            q[1, 2] += b1 * b2 * var
            q[2, 2] += b2 * b2 * var
    for i in range(3):
        r0 = ap[i, 0] + ap[i, 2] * a02
        r1 = ap[i, 1] + ap[i, 2] * a12
        r2 = ap[i, 2]
        p_out[i, 0] = r0
        p_out[i, 1] = r1
        p_out[i, 2] = r2
    p_out[0, 1] = p_out[1, 0] = 0.5 * (p_out[0, 1] + p_out[1, 0]) + q[0, 1]
    p_out[0, 2] = p_out[2, 0] = 0.5 * (p_out[0, 2] + p_out[2, 0]) + q[0, 2]
    p_out[1, 2] = p_out[2, 1] = 0.5 * (p_out[1, 2] + p_out[2, 1]) + q[1, 2]
    p_out[0, 0] += q[0, 0]
    p_out[1, 1] += q[1, 1]
    p_out[2, 2] += q[2, 2]


def predict_wheels_fused(
    mean: FloatArray, cov: FloatArray, tick: WheelTick, drive: DiffDrive
) -> tuple[FloatArray, FloatArray]:
    """`predict_wheels` followed by `ekf.predict`, compiled: ``(f(x, u), A P Aᵀ + Q)``; equal to both.

    ``mean`` (3,), ``cov`` (3, 3) float64. Used at the odometry rate by the simulator's filter loop.
    """
    x_out = np.empty(3)
    p_out = np.empty((3, 3))
    u = tick.wheel_rates
    _predict_wheels_kernel(
        mean, cov, float(u[0]), float(u[1]), float(tick.dt), drive.radius_left, drive.radius_right,
        drive.axle_length, drive.sigma_rate_density**2, drive.var_slip_per_rad, x_out, p_out,
    )  # fmt: skip
    return x_out, p_out


# ----------------------------------------------------------------------------- increments
def increment_from_poses(odom_a: ArrayLike, odom_b: ArrayLike) -> FloatArray:
    """``Δ = (⊖ a) ⊕ b``: the motion from odometry pose ``a`` to ``b`` in ``a``'s frame, ``[..., 3]``."""
    return relative_pose(odom_a, odom_b)


@dataclass(frozen=True)
class IncrementNoise:
    """Noise of an odometry increment, diagonal in the robot frame (a proportional model).

    ``σ_x = σ_y = sigma_trans_per_m·|d| + sigma_trans_floor`` and
    ``σ_θ = sigma_rot_per_rad·|dθ| + sigma_rot_per_m·|d| + sigma_rot_floor`` with d the translation.
    """

    sigma_trans_per_m: float = 0.05
    sigma_rot_per_rad: float = 0.05
    sigma_rot_per_m: float = 0.02
    sigma_trans_floor: float = 1e-4
    sigma_rot_floor: float = 1e-4

    def __post_init__(self) -> None:
        for name in (
            "sigma_trans_per_m",
            "sigma_rot_per_rad",
            "sigma_rot_per_m",
            "sigma_trans_floor",
            "sigma_rot_floor",
        ):
            _pos(getattr(self, name), name, allow_zero=True)


def increment_covariance(delta: ArrayLike, noise: IncrementNoise) -> FloatArray:
    """Covariance ``[..., 3, 3]`` of increments ``[..., 3]`` under `IncrementNoise`."""
    d = as_poses(delta, "delta")
    dist = np.hypot(d[..., 0], d[..., 1])
    st = noise.sigma_trans_per_m * dist + noise.sigma_trans_floor
    sr = noise.sigma_rot_per_rad * np.abs(d[..., 2]) + noise.sigma_rot_per_m * dist + noise.sigma_rot_floor
    cov = np.zeros((*d.shape[:-1], 3, 3))
    cov[..., 0, 0] = st**2
    cov[..., 1, 1] = st**2
    cov[..., 2, 2] = sr**2
    return cov


def predict_increment(mean: ArrayLike, increment: PoseIncrement) -> Motion:
    """Evaluate the increment model at ``mean`` (3,) → `Motion` (``x ⊕ Δ``, A, ``J_Δ cov_Δ J_Δᵀ``)."""
    ja, jb = compose_poses_jacobians(mean, increment.delta)
    return Motion(compose_poses(mean, increment.delta), ja, jb @ increment.cov @ jb.T)


def predict_motion(mean: ArrayLike, odometry: WheelTick | PoseIncrement, drive: DiffDrive | None) -> Motion:
    """Dispatch one odometry sample to `predict_wheels` (needs ``drive``) or `predict_increment`."""
    if isinstance(odometry, WheelTick):
        if drive is None:
            raise InputError("a WheelTick needs a DiffDrive model")
        return predict_wheels(mean, odometry, drive)
    return predict_increment(mean, odometry)


# ----------------------------------------------------------------------------- simulation
def simulate_wheel_readings(
    true_wheel_rates: ArrayLike, dt: ArrayLike, drive: DiffDrive, rng: RngLike = None
) -> FloatArray:
    """Noisy wheel-rate readings ``[..., 2]`` of the true rates under ``drive``'s noise model.

    Each reading is the true rate plus zero-mean Gaussian noise of variance `wheel_rate_variance`
    (evaluated at the true rate). Systematic errors are simulated by computing the true rates with a
    `DiffDrive.biased` robot and reading them with the nominal one.
    """
    u = _rates(true_wheel_rates)
    var = wheel_rate_variance(u, dt, drive)
    gen = as_generator(rng)
    return np.asarray(u + gen.standard_normal(u.shape) * np.sqrt(var))


def dead_reckoning(
    initial_pose: ArrayLike, wheel_rates: ArrayLike, dt: ArrayLike, drive: DiffDrive
) -> FloatArray:
    """Integrate wheel readings ``(K, 2)`` with steps ``dt`` ``(K,)`` (or scalar) → poses ``(K+1, 3)``."""
    p0 = as_poses(initial_pose, "initial_pose")
    if p0.shape != (3,):
        raise InputError(f"initial_pose must have shape (3,), got {p0.shape}")
    u = _rates(wheel_rates)
    if u.ndim != 2:
        raise InputError(f"wheel_rates must have shape (K, 2), got {u.shape}")
    t = np.broadcast_to(_dt(dt), u.shape[:1])
    sl = drive.radius_left * u[:, 0] * t
    sr = drive.radius_right * u[:, 1] * t
    ds = 0.5 * (sl + sr)
    dth = (sr - sl) / drive.axle_length
    th = p0[2] + np.concatenate([[0.0], np.cumsum(dth)])
    mid = th[:-1] + 0.5 * dth
    x = p0[0] + np.concatenate([[0.0], np.cumsum(ds * np.cos(mid))])
    y = p0[1] + np.concatenate([[0.0], np.cumsum(ds * np.sin(mid))])
    return np.stack([x, y, wrap_angle(th)], axis=-1)
