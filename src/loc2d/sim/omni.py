"""An omnidirectional robot on a closed course, and its bounded, correlated dead reckoning.

Hanebeck & Schmidt §5: a fast (2 m/s) omnidirectional service robot drives 10 cycles of a course
through an office; its dead reckoning "suffers from error sources like imperfect wheel coordination
and uncertain wheel/floor contact points" — amplitude-bounded, strongly correlated errors. This module
simulates both:

- `OmniCourse`: a closed polygonal course with filleted corners (circular arcs), driven at up to
  ``speed`` with the speed on each arc limited by a lateral acceleration; the heading follows the
  path tangent (``heading="tangent"``) or stays fixed (``"fixed"``) — an omnidirectional base can do
  either. ``pose_at(t)`` is vectorised and periodic.
- `DeadReckoningModel` + `simulate_dead_reckoning`: relative-posture measurements ẑ_k^Δ between
  consecutive instants (the robot frame at t_{k−1}), corrupted by a per-run bias that drifts slowly
  within its bound (scale errors of x, y and the turn, a heading drift per metre) plus bounded white
  noise proportional to the distance moved; and shape matrices C_k^Δ (eq. (8)) of ellipsoids that
  provably contain the true increments: the box of per-axis error bounds, inflated by √3.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from loc2d._rng import RngLike, as_generator
from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import as_poses, relative_pose


class HeadingMode(StrEnum):
    """How the robot's heading follows the course."""

    TANGENT = "tangent"  # along the path tangent
    FIXED = "fixed"  # constant (an omnidirectional base can do that)


@dataclass(frozen=True, eq=False)
class OmniCourse:
    """A closed course with filleted corners, driven periodically. Build with `from_waypoints`.

    Attributes
    ----------
    waypoints : ndarray, shape (K, 2)
        The polygon's corners (closed: the last joins the first).
    speed : float
        Top speed [m/s].
    length : float
        Path length of one cycle [m].
    period : float
        Duration of one cycle [s].
    heading : {"tangent", "fixed"}
    heading0 : float
        Heading for ``heading="fixed"`` [rad].
    """

    waypoints: FloatArray
    speed: float
    lateral_accel: float
    length: float
    period: float
    heading: HeadingMode
    heading0: float
    # arc-length tables (dense samples of s, t, x, y, tangent angle)
    _s: FloatArray
    _t: FloatArray
    _xy: FloatArray
    _tangent: FloatArray

    @classmethod
    def from_waypoints(
        cls,
        waypoints: ArrayLike,
        *,
        speed: float = 2.0,
        corner_radius: float = 0.5,
        lateral_accel: float = 4.0,
        heading: HeadingMode | str = HeadingMode.TANGENT,
        heading0: float = 0.0,
        resolution: float = 0.002,
    ) -> OmniCourse:
        """Build the course.

        Parameters
        ----------
        waypoints : array_like, shape (K, 2), K ≥ 3
        speed : float
            Top speed [m/s] (the paper's 2 m/s).
        corner_radius : float
            Fillet radius [m], reduced where a segment is too short.
        lateral_accel : float
            Speed on an arc of radius ρ is ``min(speed, √(lateral_accel ρ))`` [m/s²].
        heading : {"tangent", "fixed"}
        resolution : float
            Arc-length step of the internal tables [m].
        """
        w = np.asarray(waypoints, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != 2 or w.shape[0] < 3:
            raise InputError(f"course waypoints must have shape (K ≥ 3, 2), got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise InputError("course waypoints must be finite")
        for name, v in (("speed", speed), ("corner_radius", corner_radius), ("lateral_accel", lateral_accel)):
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be positive and finite, got {v}")
        if heading not in tuple(HeadingMode):
            raise InputError(f"heading must be 'tangent' or 'fixed', got {heading!r}")
        s, xy, th, v_tab, s0 = _fillet_tables(w, speed, corner_radius, lateral_accel, resolution)
        dt = np.diff(s) / v_tab[:-1]
        t = np.concatenate([[0.0], np.cumsum(dt)])
        for arr in (s, t, xy, th, w):
            arr.setflags(write=False)
        return cls(
            w, float(speed), float(lateral_accel), float(s0), float(t[-1]), HeadingMode(heading),
            float(heading0), s, t, xy, th,
        )

    def pose_at(self, t: ArrayLike) -> FloatArray:
        """True poses ``(..., 3)`` at times ``t`` ``(...)`` [s] (periodic in `period`)."""
        tt = np.asarray(t, dtype=np.float64)
        if not np.all(np.isfinite(tt)):
            raise InputError("pose_at: times must be finite")
        n_cycle = np.floor(tt / self.period)
        tau = tt - n_cycle * self.period
        x = np.interp(tau, self._t, self._xy[:, 0])
        y = np.interp(tau, self._t, self._xy[:, 1])
        if self.heading == "tangent":
            turn_per_cycle = self._tangent[-1] - self._tangent[0]
            psi = np.interp(tau, self._t, self._tangent) + n_cycle * turn_per_cycle
        else:
            psi = np.full_like(tau, self.heading0)
        return np.stack([x, y, wrap_angle(psi)], axis=-1)

    def arc_length_at(self, t: ArrayLike) -> FloatArray:
        """Distance driven since t = 0 [m] at times ``t``."""
        tt = np.asarray(t, dtype=np.float64)
        n_cycle = np.floor(tt / self.period)
        return np.asarray(n_cycle * self.length + np.interp(tt - n_cycle * self.period, self._t, self._s))


def office_course(
    speed: float = 2.0, *, corner_radius: float = 0.5, heading: HeadingMode | str = HeadingMode.TANGENT
) -> OmniCourse:
    """The closed course through the built-in ``hanebeck_office`` map (`loc2d.maps.landmarks`)."""
    from loc2d.maps.landmarks import hanebeck_course

    return OmniCourse.from_waypoints(
        hanebeck_course(), speed=speed, corner_radius=corner_radius, heading=heading
    )


# ------------------------------------------------------------------------------------ dead reckoning


@dataclass(frozen=True)
class DeadReckoningModel:
    """Amplitude bounds of the dead-reckoning errors (all ≥ 0).

    The error of an increment (robot frame, true increment Δ̃, distance moved d = ‖Δ̃_xy‖):
    ``e_x = β_x Δ̃x + n_x``, ``e_y = β_y Δ̃y + n_y``, ``e_ψ = β_ψ Δ̃ψ + δ d + n_ψ`` with biases
    ``|β_x|, |β_y| ≤ bound_scale``, ``|β_ψ| ≤ bound_scale_turn``, ``|δ| ≤ bound_drift``, and noise
    ``|n_x|, |n_y| ≤ bound_noise d``, ``|n_ψ| ≤ bound_noise_turn d``. The biases are drawn once per run
    and drift slowly (a sinusoid of period ``bias_period``) within their bounds: strongly correlated.

    Attributes
    ----------
    bound_scale : float
        Relative scale error of the x and y increments (e.g. 0.01 = 1 %).
    bound_scale_turn : float
        Relative scale error of the heading increments.
    bound_drift : float
        Heading drift per metre driven [rad/m].
    bound_noise : float
        Bounded white noise of x, y per metre driven [m/m].
    bound_noise_turn : float
        Bounded white noise of ψ per metre driven [rad/m].
    bias_period : float
        Period of the slow bias variation [s].
    floor : float
        A tiny bound [m, rad] added to every axis so the shape matrices stay positive definite.
    """

    bound_scale: float = 0.01
    bound_scale_turn: float = 0.01
    bound_drift: float = math.radians(0.2)
    bound_noise: float = 0.002
    bound_noise_turn: float = math.radians(0.05)
    bias_period: float = 60.0
    floor: float = 1e-7

    def __post_init__(self) -> None:
        names = ("bound_scale", "bound_scale_turn", "bound_drift", "bound_noise", "bound_noise_turn", "floor")
        for name in names:
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"DeadReckoningModel.{name} must be finite and ≥ 0, got {v}")
        if self.bound_scale + math.sqrt(2.0) * self.bound_noise >= 0.5 or self.bound_scale_turn >= 0.5:
            raise InputError("DeadReckoningModel: scale and noise bounds must be well below 0.5")
        if not (math.isfinite(self.bias_period) and self.bias_period > 0):
            raise InputError("DeadReckoningModel.bias_period must be positive")

    def bounds(self, increments: ArrayLike) -> FloatArray:
        """Per-axis half-widths ``(K, 3)`` bounding the errors, from the *measured* increments (K, 3).

        The true magnitudes are bounded from the measured ones: ``d ≤ d̂ / (1 − s − √2 ν)``,
        ``|Δ̃x| ≤ (|Δx̂| + ν d)/(1 − s)``, ``|Δ̃ψ| ≤ (|Δψ̂| + (δ + ν_ψ) d)/(1 − s_ψ)``.
        """
        z = as_poses(increments, "increments")
        s, nu = self.bound_scale, self.bound_noise
        d_up = np.hypot(z[..., 0], z[..., 1]) / (1.0 - s - math.sqrt(2.0) * nu)
        ax = s * (np.abs(z[..., 0]) + nu * d_up) / (1.0 - s) + nu * d_up
        ay = s * (np.abs(z[..., 1]) + nu * d_up) / (1.0 - s) + nu * d_up
        k_psi = (self.bound_drift + self.bound_noise_turn) * d_up
        apsi = self.bound_scale_turn * (np.abs(z[..., 2]) + k_psi) / (1.0 - self.bound_scale_turn) + k_psi
        return np.stack([ax, ay, apsi], axis=-1) * (1.0 + 1e-9) + self.floor

    def shape_bounds(self, increments: ArrayLike) -> FloatArray:
        """C_k^Δ ``(K, 3, 3)`` (eq. (8)): the ellipsoid ``3 diag(a²)`` through the corners of the box."""
        a = self.bounds(increments)
        out = np.zeros((*a.shape[:-1], 3, 3))
        idx = np.arange(3)
        out[..., idx, idx] = 3.0 * a**2
        return out


@dataclass(frozen=True, eq=False)
class DeadReckoning:
    """Simulated dead reckoning between consecutive instants.

    Attributes
    ----------
    stamps : ndarray, shape (K + 1,)
        The instants t_0 … t_K.
    increments : ndarray, shape (K, 3)
        ẑ_k^Δ: the measured relative posture from t_{k−1} to t_k in the robot frame at t_{k−1}.
    shape_bounds : ndarray, shape (K, 3, 3)
        C_k^Δ: the true increment lies in the ellipsoid (ẑ_k^Δ, C_k^Δ).
    errors : ndarray, shape (K, 3)
        ẑ_k^Δ − z̃_k^Δ (ground truth, for tests and scoring; heading wrapped).
    true_increments : ndarray, shape (K, 3)
    """

    stamps: FloatArray
    increments: FloatArray
    shape_bounds: FloatArray
    errors: FloatArray
    true_increments: FloatArray

    def integrate(self, start_pose: ArrayLike) -> FloatArray:
        """Dead-reckoning poses ``(K + 1, 3)`` from ``start_pose`` (3,) by chaining the increments."""
        return integrate_increments(start_pose, self.increments)


def integrate_increments(start_pose: ArrayLike, increments: ArrayLike) -> FloatArray:
    """Chain ``z_k = z_{k−1} ⊕ Δ_k`` (eq. (9) at the nominal values): ``(K + 1, 3)`` poses."""
    p = np.asarray(as_poses(start_pose, "start_pose"), dtype=np.float64).reshape(3)
    inc = as_poses(increments, "increments").reshape(-1, 3)
    out = np.empty((inc.shape[0] + 1, 3))
    out[0] = p
    x, y, th = float(p[0]), float(p[1]), float(p[2])
    for k in range(inc.shape[0]):
        c, s = math.cos(th), math.sin(th)
        x += c * inc[k, 0] - s * inc[k, 1]
        y += s * inc[k, 0] + c * inc[k, 1]
        th += inc[k, 2]
        out[k + 1] = (x, y, th)
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def simulate_dead_reckoning(
    pose_at: Callable[[FloatArray], FloatArray],
    stamps: ArrayLike,
    model: DeadReckoningModel | None = None,
    rng: RngLike = None,
) -> DeadReckoning:
    """Relative-posture measurements between consecutive ``stamps`` with bounded, correlated errors.

    Parameters
    ----------
    pose_at : callable
        True pose ``(k, 3)`` at times ``(k,)`` (e.g. `OmniCourse.pose_at`).
    stamps : array_like, shape (K + 1,)
        Increasing instants.
    model : DeadReckoningModel, optional
    rng : Generator | int | None

    Returns
    -------
    DeadReckoning
        With ``shape_bounds`` that contain every true increment (tested).
    """
    m = model or DeadReckoningModel()
    t = np.asarray(stamps, dtype=np.float64).reshape(-1)
    if t.size < 2:
        raise InputError("simulate_dead_reckoning: needs at least two stamps")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise InputError("simulate_dead_reckoning: stamps must be finite and non-decreasing")
    g = as_generator(rng)
    poses = np.asarray(pose_at(t), dtype=np.float64)
    true_inc = relative_pose(poses[:-1], poses[1:])
    d = np.hypot(true_inc[:, 0], true_inc[:, 1])
    # slowly drifting biases within their bounds: b(t) = B (a + (1 − |a|) sin(2π t/T + φ)) · q, |b| ≤ B
    tm = 0.5 * (t[:-1] + t[1:])

    def bias(bound: float) -> FloatArray:
        a = g.uniform(-0.7, 0.7)
        phase = g.uniform(0.0, 2.0 * np.pi)
        wave = a + (1.0 - abs(a)) * 0.999 * np.sin(2.0 * np.pi * tm / m.bias_period + phase)
        return np.asarray(bound * wave)

    beta_x, beta_y = bias(m.bound_scale), bias(m.bound_scale)
    beta_psi, drift = bias(m.bound_scale_turn), bias(m.bound_drift)
    n = g.uniform(-1.0, 1.0, size=(t.size - 1, 3))
    err = np.stack(
        [
            beta_x * true_inc[:, 0] + m.bound_noise * d * n[:, 0],
            beta_y * true_inc[:, 1] + m.bound_noise * d * n[:, 1],
            beta_psi * true_inc[:, 2] + drift * d + m.bound_noise_turn * d * n[:, 2],
        ],
        axis=-1,
    )
    meas = true_inc + err
    return DeadReckoning(t, meas, m.shape_bounds(meas), err, true_inc)


def _fillet_tables(
    w: FloatArray, speed: float, corner_radius: float, lateral_accel: float, resolution: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float]:
    """Dense arc-length tables (s, xy, tangent angle, speed) of the filleted closed polygon ``w``.

    For each corner i an arc (radius ``corner_radius``, reduced where a segment is too short; speed
    ``min(speed, √(lateral_accel ρ))``), then the straight part of segment i. Returns the tables
    (closed: the first sample repeated at the end) and the path length.
    """
    k = w.shape[0]
    seg = np.roll(w, -1, axis=0) - w
    seg_len = np.linalg.norm(seg, axis=1)
    if np.any(seg_len <= 1e-9):
        raise InputError("course waypoints must not repeat consecutively")
    u = seg / seg_len[:, None]
    # fillet at corner i between segment i-1 (incoming) and segment i (outgoing)
    u_in = np.roll(u, 1, axis=0)
    turn = np.arctan2(u_in[:, 0] * u[:, 1] - u_in[:, 1] * u[:, 0], np.sum(u_in * u, axis=1))
    tan_half = np.tan(np.abs(turn) / 2.0)
    max_tangent = 0.5 * np.minimum(seg_len, np.roll(seg_len, 1))
    with np.errstate(divide="ignore"):
        rad = np.where(tan_half > 1e-12, np.minimum(corner_radius, max_tangent / tan_half), np.inf)
    tangent_len = np.where(np.isfinite(rad), rad * tan_half, 0.0)
    # pieces: for each corner i an arc, then the straight part of segment i
    pieces_s: list[FloatArray] = []
    pieces_xy: list[FloatArray] = []
    pieces_th: list[FloatArray] = []
    pieces_v: list[FloatArray] = []
    s0 = 0.0
    for i in range(k):
        j = (i + 1) % k
        # arc at corner i
        if np.isfinite(rad[i]) and abs(turn[i]) > 1e-12:
            start = w[i] - u_in[i] * tangent_len[i]
            th0 = math.atan2(u_in[i, 1], u_in[i, 0])
            sign = 1.0 if turn[i] > 0 else -1.0
            normal = np.array([-math.sin(th0), math.cos(th0)]) * sign
            centre = start + normal * rad[i]
            arc_len = rad[i] * abs(turn[i])
            n = max(math.ceil(arc_len / resolution), 2)
            ss = np.linspace(0.0, arc_len, n, endpoint=False)
            th = th0 + sign * ss / rad[i]
            xy = centre + rad[i] * np.stack([np.sin(th), -np.cos(th)], axis=-1) * sign
            pieces_s.append(s0 + ss)
            pieces_xy.append(xy)
            pieces_th.append(th)
            pieces_v.append(np.full(n, min(speed, math.sqrt(lateral_accel * float(rad[i])))))
            s0 += arc_len
        # straight part of segment i (between the fillets at i and j)
        a = w[i] + u[i] * tangent_len[i]
        b = w[j] - u[i] * tangent_len[j]
        lin_len = float(np.linalg.norm(b - a))
        n = max(math.ceil(lin_len / resolution), 2)
        ss = np.linspace(0.0, lin_len, n, endpoint=False)
        pieces_s.append(s0 + ss)
        pieces_xy.append(a + ss[:, None] * u[i])
        pieces_th.append(np.full(n, math.atan2(u[i, 1], u[i, 0])))
        pieces_v.append(np.full(n, speed))
        s0 += lin_len
    s = np.concatenate([*pieces_s, [s0]])
    xy = np.concatenate([*pieces_xy, pieces_xy[0][:1]])
    th = np.unwrap(np.concatenate([*pieces_th, pieces_th[0][:1]]))
    v_tab = np.concatenate([*pieces_v, pieces_v[0][:1]])
    return s, xy, th, v_tab, s0
