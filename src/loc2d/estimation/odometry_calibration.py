"""Online set-membership self-calibration of the dead reckoning's heading biases.

Heading error model of one increment (robot frame, true increment Δψ̃, distance moved d; the model of
Hanebeck & Schmidt §5's correlated dead reckoning, `loc2d.sim.omni.DeadReckoningModel`):

    Δψ̂ − Δψ̃ = β(t) Δψ̃ + δ(t) d + n,   |β| ≤ B_β,  |δ| ≤ B_δ,  |n| ≤ ν_ψ d,           (C1)

with biases that vary slowly: |β̇| ≤ r_β, |δ̇| ≤ r_δ (for a sinusoid of period T and amplitude ≤ B:
r = 2π B / T). Two instants i < j at which the tracker's sets bound the heading, ψ_i ∈ c_i ± h_i and
ψ_j ∈ c_j ± h_j (h = √P_ψψ, the projection of the ellipsoid), bound the true heading change
Δψ̃ = m + u, |u| ≤ h_i + h_j =: w, m the sets' change unwrapped next to the odometry's Σ Δψ̂. Summing
(C1) over the increments between them, with β_k = β_j + (β_k − β_j) and |β_k − β_j| ≤ r_β (t_j − t_k):

    β_j m + δ_j D̂ ∈ Y ± E,   Y = Σ Δψ̂ − m,                                               (C2)
    E = w (1 + B_β) + B_δ Σ e_d + ν_ψ Σ d⁺ + r_β Σ (t_j − t_k) U_k + r_δ Σ (t_j − t_k) d⁺_k,

where D̂ = Σ d̂_k (the odometry's distance), e_d ≥ |d − d̂|, d⁺ = d̂ + e_d ≥ d and U ≥ |Δψ̃| per
increment (from the increments' own error bounds). (C2) is a strip in (β, δ) that holds for the true
biases at t_j whenever both sets contain the true pose. `HeadingBiasBox` keeps the box of biases
consistent with every strip so far: between updates it grows by the rates (and is clipped to the
prior bounds), each strip contracts it (interval constraint propagation), an empty box resets it to
the prior (the sets were not consistent: a kidnapping, a wrong association).

`calibrate_increments` corrects the increments by the box's midpoint (β̂, δ̂) and replaces the heading
bound by what the box backs (with ε the box's half-widths):

    Δψ_c = Δψ̂ − β̂ Δψ̂ − δ̂ d̂,
    |Δψ_c − Δψ̃| ≤ ε_β U + |β̂| a_ψ + ε_δ d⁺ + |δ̂| e_d + ν_ψ d⁺ =: a'_ψ,                     (C3)

(a_ψ ≥ |Δψ̂ − Δψ̃| the increment's own bound), scaling the heading axis of the shape C^Δ = 3 diag(a²)
(eq. (8), the box of per-axis bounds inflated by √3) by a'_ψ / a_ψ. At the prior box (ε = B, midpoint
0) a'_ψ equals the prior bound up to the noise term's order, so calibration never needs a wider set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle

__all__ = [
    "HeadingBiasBounds",
    "HeadingBiasBox",
    "IncrementSums",
    "bias_strip",
    "calibrate_increments",
    "increment_bounds",
]


@dataclass(frozen=True)
class HeadingBiasBounds:
    """Prior bounds of the heading biases of (C1) and their rates of change (all ≥ 0).

    Attributes
    ----------
    scale_turn : float
        B_β, relative scale error of the heading increments [-].
    drift : float
        B_δ, heading drift per metre driven [rad/m].
    noise_turn : float
        ν_ψ, bounded white heading noise per metre driven [rad/m].
    rate_scale_turn : float
        r_β, bound of |dβ/dt| [1/s].
    rate_drift : float
        r_δ, bound of |dδ/dt| [rad/m/s].
    """

    scale_turn: float
    drift: float
    noise_turn: float
    rate_scale_turn: float
    rate_drift: float

    def __post_init__(self) -> None:
        for name in ("scale_turn", "drift", "noise_turn", "rate_scale_turn", "rate_drift"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"odometry calibration {name} must be finite and ≥ 0, got {v}")
        if self.scale_turn >= 0.5:
            raise InputError("odometry calibration scale_turn must be well below 0.5")

    @classmethod
    def periodic(cls, scale_turn: float, drift: float, noise_turn: float, period: float) -> HeadingBiasBounds:
        """Bounds of biases that vary at most like a sinusoid of ``period`` [s] within their bounds:
        r = 2π B / T."""
        if not (math.isfinite(period) and period > 0):
            raise InputError(f"odometry calibration period must be positive, got {period}")
        w = 2.0 * math.pi / period
        return cls(scale_turn, drift, noise_turn, w * scale_turn, w * drift)


def increment_bounds(increments: ArrayLike, shape_increments: ArrayLike) -> tuple[FloatArray, ...]:
    """Per-increment magnitudes from the measured increments (K, 3) and their shapes (K, 3, 3).

    Returns ``(d_hat, e_d, d_up, u_turn, a_psi)`` (K,) each: the odometry's distance ‖Δ̂_xy‖, a bound
    e_d ≥ |d − d̂| (‖(√C_xx, √C_yy)‖: the ellipsoid's bounding box), d⁺ = d̂ + e_d ≥ d, U = |Δψ̂| + √C_ψψ
    ≥ |Δψ̃| and the heading bound a_ψ = √C_ψψ (valid for any shape; the box half-width is √(C_ψψ / 3)
    for shapes built by eq. (8)).
    """
    dz = np.asarray(increments, dtype=np.float64).reshape(-1, 3)
    cd = np.asarray(shape_increments, dtype=np.float64).reshape(-1, 3, 3)
    if cd.shape[0] != dz.shape[0]:
        raise InputError(f"increments ({dz.shape[0]}) and shapes ({cd.shape[0]}) differ in number")
    a = np.sqrt(np.maximum(np.diagonal(cd, axis1=1, axis2=2), 0.0))
    d_hat = np.hypot(dz[:, 0], dz[:, 1])
    e_d = np.hypot(a[:, 0], a[:, 1])
    return d_hat, e_d, d_hat + e_d, np.abs(dz[:, 2]) + a[:, 2], a[:, 2]


@dataclass(frozen=True, eq=False)
class IncrementSums:
    """Prefix sums over K increments at their stamps, so that (C2) between any two events costs O(1).

    Row k of every array (K + 1 rows) sums increments 0 … k−1: ``psi`` ΣΔψ̂, ``dist`` Σd̂, ``e_d`` Σe_d,
    ``d_up`` Σd⁺, ``t_d_up`` Σ t d⁺, ``u`` ΣU, ``t_u`` Σ t U; ``stamps`` (K,) the increments' end times.
    """

    stamps: FloatArray
    psi: FloatArray
    dist: FloatArray
    e_d: FloatArray
    d_up: FloatArray
    t_d_up: FloatArray
    u: FloatArray
    t_u: FloatArray

    @classmethod
    def build(cls, increments: ArrayLike, shape_increments: ArrayLike, stamps: ArrayLike) -> IncrementSums:
        dz = np.asarray(increments, dtype=np.float64).reshape(-1, 3)
        t = np.asarray(stamps, dtype=np.float64).reshape(-1)
        if t.shape != (dz.shape[0],) or not np.all(np.isfinite(t)):
            raise InputError(f"stamps must be {dz.shape[0]} finite values, got shape {t.shape}")
        d_hat, e_d, d_up, u, _ = increment_bounds(dz, shape_increments)

        def prefix(v: FloatArray) -> FloatArray:
            return np.concatenate([[0.0], np.cumsum(v)])

        return cls(t, prefix(dz[:, 2]), prefix(d_hat), prefix(e_d), prefix(d_up), prefix(t * d_up),
                   prefix(u), prefix(t * u))  # fmt: skip


def bias_strip(
    sums: IncrementSums,
    i: int,
    j: int,
    heading_i: tuple[float, float],
    heading_j: tuple[float, float],
    bounds: HeadingBiasBounds,
) -> tuple[float, float, float, float]:
    """The strip (C2) ``m β + D̂ δ ∈ Y ± E`` from the sets after events i < j.

    ``heading_i`` / ``heading_j`` are (centre, half-width) of the sets' heading [rad]. Returns
    ``(m, D̂, Y, E)``; it holds for the biases at event j's stamp whenever both sets contain the truth.
    """
    if not 0 <= i < j < sums.stamps.size:
        raise InputError(f"bias_strip needs 0 ≤ i < j < {sums.stamps.size}, got {i}, {j}")
    a, b = i + 1, j + 1  # increments i+1 … j lie between the two sets
    t_j = float(sums.stamps[j])
    psi = float(sums.psi[b] - sums.psi[a])
    m = psi + float(wrap_angle(heading_j[0] - heading_i[0] - psi))
    w = abs(heading_i[1]) + abs(heading_j[1])
    d_up = float(sums.d_up[b] - sums.d_up[a])
    lag_d = t_j * d_up - float(sums.t_d_up[b] - sums.t_d_up[a])
    lag_u = t_j * float(sums.u[b] - sums.u[a]) - float(sums.t_u[b] - sums.t_u[a])
    e = (
        w * (1.0 + bounds.scale_turn)
        + bounds.drift * float(sums.e_d[b] - sums.e_d[a])
        + bounds.noise_turn * d_up
        + bounds.rate_scale_turn * max(lag_u, 0.0)
        + bounds.rate_drift * max(lag_d, 0.0)
    )
    return m, float(sums.dist[b] - sums.dist[a]), psi - m, e * (1.0 + 1e-9)


class HeadingBiasBox:
    """The box of heading biases (β, δ) consistent with the strips so far (see the module docstring).

    ``lo`` / ``hi`` (2,) hold the bounds of (β, δ) valid at ``stamp``; ``resets`` counts the empty
    intersections (the box went back to the prior).
    """

    def __init__(self, bounds: HeadingBiasBounds, stamp: float = 0.0) -> None:
        self.bounds = bounds
        self.prior = np.array([bounds.scale_turn, bounds.drift])
        self.rates = np.array([bounds.rate_scale_turn, bounds.rate_drift])
        self.lo = -self.prior.copy()
        self.hi = self.prior.copy()
        self.stamp = float(stamp)
        self.resets = 0

    def reset(self, stamp: float) -> None:
        """Back to the prior box at ``stamp``."""
        self.lo, self.hi, self.stamp = -self.prior.copy(), self.prior.copy(), float(stamp)

    def at(self, stamp: float) -> tuple[FloatArray, FloatArray]:
        """The box valid at any instant in [`stamp`, ``stamp``]: grown by the rates, within the prior."""
        grow = self.rates * max(float(stamp) - self.stamp, 0.0)
        return np.maximum(self.lo - grow, -self.prior), np.minimum(self.hi + grow, self.prior)

    def advance(self, stamp: float) -> None:
        """Move the box's validity to ``stamp`` (later than `stamp`)."""
        if stamp > self.stamp:
            self.lo, self.hi = self.at(stamp)
            self.stamp = float(stamp)

    def contract(self, m: float, dist: float, y: float, e: float) -> bool:
        """Intersect with the strip ``m β + dist δ ∈ y ± e`` (valid at `stamp`; two propagation passes).

        Returns False (and resets to the prior) when the intersection is empty.
        """
        lo, hi = self.lo.copy(), self.hi.copy()
        coef = (m, dist)
        for _ in range(2):
            for v in (0, 1):
                c, o = coef[v], 1 - v
                if abs(c) < 1e-12:
                    continue
                rest_lo = min(coef[o] * lo[o], coef[o] * hi[o])
                rest_hi = max(coef[o] * lo[o], coef[o] * hi[o])
                q1, q2 = (y - e - rest_hi) / c, (y + e - rest_lo) / c
                lo[v], hi[v] = max(lo[v], min(q1, q2)), min(hi[v], max(q1, q2))
            if np.any(lo > hi):
                self.resets += 1
                self.reset(self.stamp)
                return False
        self.lo, self.hi = lo, hi
        return True

    def estimate(self, stamp: float) -> tuple[FloatArray, FloatArray]:
        """Midpoint (β̂, δ̂) and half-widths (ε_β, ε_δ) of the box valid over [`stamp`, ``stamp``]."""
        lo, hi = self.at(stamp)
        return 0.5 * (lo + hi), 0.5 * (hi - lo)


def calibrate_increments(
    increments: ArrayLike,
    shape_increments: ArrayLike,
    estimate: ArrayLike,
    half_width: ArrayLike,
    noise_turn: float,
    *,
    box_inflation: float = 3.0,
) -> tuple[FloatArray, FloatArray]:
    """Increments (K, 3) corrected by (β̂, δ̂) = ``estimate`` and shapes (K, 3, 3) bounded by (C3).

    ``half_width`` (ε_β, ε_δ) must bound |β − β̂|, |δ − δ̂| over the increments, ``noise_turn`` is ν_ψ;
    both (2,) for all increments or (K, 2) one per increment.
    The heading axis of every shape is scaled by a'_ψ / a_box where a_box = √(C_ψψ / ``box_inflation``)
    is the box half-width the shape was built from (eq. (8): 3); x and y stay as they are.
    """
    dz = np.array(increments, dtype=np.float64).reshape(-1, 3)
    cd = np.array(shape_increments, dtype=np.float64).reshape(-1, 3, 3)
    est = np.broadcast_to(np.asarray(estimate, dtype=np.float64), (dz.shape[0], 2))
    eps = np.broadcast_to(np.asarray(half_width, dtype=np.float64), (dz.shape[0], 2))
    if not (np.all(np.isfinite(est)) and np.all(eps >= 0) and noise_turn >= 0 and box_inflation >= 1):
        raise InputError("calibrate_increments: finite estimate, half-widths ≥ 0, noise ≥ 0, inflation ≥ 1")
    d_hat, e_d, d_up, u, a_psi = increment_bounds(dz, cd)
    b_hat, d_est = est[:, 0], est[:, 1]
    a_new = eps[:, 0] * u + np.abs(b_hat) * a_psi + eps[:, 1] * d_up + np.abs(d_est) * e_d + noise_turn * d_up
    a_new = a_new * (1.0 + 1e-9) + 1e-12
    a_box = np.sqrt(cd[:, 2, 2] / box_inflation)
    f = np.where(a_box > 0, a_new / np.where(a_box > 0, a_box, 1.0), 1.0)
    dz[:, 2] = dz[:, 2] - b_hat * dz[:, 2] - d_est * d_hat
    cd[:, 2, :] *= f[:, None]
    cd[:, :, 2] *= f[:, None]
    return dz, cd
