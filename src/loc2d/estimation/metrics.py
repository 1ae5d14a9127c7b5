"""Trajectory-error and filter-consistency metrics.

- `absolute_trajectory_error`: RMS / max / median of the position and heading errors of an estimated
  trajectory against a reference sampled at the same instants (optionally after an SE(2) alignment).
- `nees_per_step`, `nees_band`, `consistency`: the normalised estimation error squared
  ``eᵀ P⁻¹ e`` per step (heading error wrapped), its average with the two-sided 95 % χ² band
  (Bar-Shalom et al.), and the fraction of steps whose true pose lies inside the 3σ ellipse.
- `pose_errors`: errors of a stamped estimate at the stamps of a stamped reference (no alignment).
- `relation_error`: the relation metric of Kümmerle et al., "On measuring the accuracy of SLAM
  algorithms", Auton. Robots 27(4), 2009, eq. (2): for every relation (the pose at t2 in the frame at
  t1) it compares the estimated relative pose ``δ_est = x(t1)⁻¹ ⊕ x(t2)`` with the reference ``δ_ref``,
  ``ε = δ_ref⁻¹ ⊕ δ_est``; reported are the mean (and RMS, std, max) of ``|ε_xy|`` and ``|ε_θ|``.
  The ``.relations`` files are read by `loc2d.io.relations.read_relations`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import as_poses, compose_poses, inverse_pose, relative_pose


def _as_traj(a: ArrayLike, name: str) -> FloatArray:
    p = np.asarray(a, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{name} must have shape (K, 3), got {p.shape}")
    return p


def pose_difference(est: ArrayLike, ref: ArrayLike) -> FloatArray:
    """Errors ``est − ref`` ``[..., 3]`` with the heading difference wrapped to [-π, π)."""
    e = np.asarray(est, dtype=np.float64)
    r = np.asarray(ref, dtype=np.float64)
    if e.shape[-1:] != (3,) or r.shape[-1:] != (3,):
        raise InputError(f"poses must have shape (..., 3), got {e.shape} and {r.shape}")
    d = e - r
    d[..., 2] = wrap_angle(d[..., 2])
    return d


def align_se2(est: ArrayLike, ref: ArrayLike) -> FloatArray:
    """The SE(2) transform ``T`` (pose (3,)) minimising Σ‖T ⊕ est_xy − ref_xy‖² (2-D Umeyama, no scale)."""
    e, r = _as_traj(est, "est"), _as_traj(ref, "ref")
    me, mr = e[:, :2].mean(axis=0), r[:, :2].mean(axis=0)
    a, b = e[:, :2] - me, r[:, :2] - mr
    num = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    den = float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    th = float(np.arctan2(num, den)) if (num != 0.0 or den != 0.0) else 0.0
    c, s = np.cos(th), np.sin(th)
    t = mr - np.array([c * me[0] - s * me[1], s * me[0] + c * me[1]])
    return np.array([t[0], t[1], th])


@dataclass(frozen=True)
class TrajectoryError:
    """Absolute trajectory error (ATE) figures: position in metres, heading in radians."""

    n: int
    position_rms: float
    position_max: float
    position_median: float
    heading_rms: float
    heading_max: float
    heading_median: float

    def as_dict(self) -> dict[str, float]:
        """The figures with SI units named in the keys (heading also in degrees)."""
        return {
            "n": self.n,
            "position_rms_m": self.position_rms,
            "position_max_m": self.position_max,
            "position_median_m": self.position_median,
            "heading_rms_deg": float(np.rad2deg(self.heading_rms)),
            "heading_max_deg": float(np.rad2deg(self.heading_max)),
            "heading_median_deg": float(np.rad2deg(self.heading_median)),
        }


def absolute_trajectory_error(est: ArrayLike, ref: ArrayLike, *, align: bool = False) -> TrajectoryError:
    """Absolute trajectory error of ``est`` ``(K, 3)`` against ``ref`` ``(K, 3)`` (same instants).

    With ``align=True`` the estimate is first moved by the best SE(2) transform (`align_se2`), as
    evo's ``-a``; a map-based localizer is scored without alignment (the default).
    """
    e, r = _as_traj(est, "est"), _as_traj(ref, "ref")
    if e.shape != r.shape:
        raise InputError(f"est {e.shape} and ref {r.shape} must have the same shape")
    if e.shape[0] == 0:
        raise InputError("absolute_trajectory_error: empty trajectories")
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(r))):
        raise InputError("absolute_trajectory_error: trajectories must be finite")
    if align:
        e = compose_poses(align_se2(e, r), e)
    d = pose_difference(e, r)
    dp = np.hypot(d[:, 0], d[:, 1])
    dh = np.abs(d[:, 2])
    return TrajectoryError(
        n=int(e.shape[0]),
        position_rms=float(np.sqrt(np.mean(dp**2))),
        position_max=float(dp.max()),
        position_median=float(np.median(dp)),
        heading_rms=float(np.sqrt(np.mean(dh**2))),
        heading_max=float(dh.max()),
        heading_median=float(np.median(dh)),
    )


def nees_per_step(
    est: ArrayLike, cov: ArrayLike, ref: ArrayLike, *, axes: tuple[int, ...] = (0, 1, 2)
) -> FloatArray:
    """NEES ``eᵀ P⁻¹ e`` per step for estimates ``(K, 3)``, covariances ``(K, 3, 3)``, truth ``(K, 3)``.

    ``axes`` selects the pose components (``(0, 1)`` for position only). Returns ``(K,)``. A
    covariance that is not positive definite raises `InputError` (never a silent NaN).
    """
    d = pose_difference(est, ref)
    p = np.asarray(cov, dtype=np.float64)
    if p.shape != (*d.shape, 3):
        raise InputError(f"cov must have shape {(*d.shape, 3)}, got {p.shape}")
    ix = np.asarray(axes, dtype=np.intp)
    e = d[..., ix]
    sub = p[..., ix[:, None], ix[None, :]]
    try:
        chol = np.linalg.cholesky(sub)
    except np.linalg.LinAlgError:
        raise InputError("nees_per_step: a covariance is not positive definite") from None
    y = np.linalg.solve(chol, e[..., None])[..., 0]
    return np.asarray(np.einsum("...i,...i->...", y, y))


def nees_band(dim: int, n_samples: int, prob: float = 0.95) -> tuple[float, float]:
    """Two-sided ``prob`` acceptance band of the average of ``n_samples`` independent NEES of ``dim`` dof.

    ``n_samples · mean NEES ~ χ²(n_samples · dim)`` for a consistent filter (Bar-Shalom, Li and
    Kirubarajan 2001, §5.4). Returns ``(low, high)`` for the *average*.
    """
    if dim < 1 or n_samples < 1 or not 0.0 < prob < 1.0:
        raise InputError("nees_band: dim ≥ 1, n_samples ≥ 1 and 0 < prob < 1 are required")
    dof = dim * n_samples
    lo = float(stats.chi2.ppf(0.5 * (1.0 - prob), dof)) / n_samples
    hi = float(stats.chi2.ppf(0.5 * (1.0 + prob), dof)) / n_samples
    return lo, hi


@dataclass(frozen=True)
class Consistency:
    """Filter-consistency figures over a run.

    ``nees_mean`` is the time average of the 3-dof pose NEES; ``band`` its 95 % χ² band for
    ``n_independent`` independent samples; ``inside_3sigma`` the fraction of steps whose true
    position lies inside the 3σ position ellipse (expected 1 − e^{−4.5} = 98.9 %) and
    ``inside_3sigma_pose`` the same for the 3-D pose ellipsoid (expected χ²₃(9) = 97.1 %).
    """

    nees_mean: float
    band: tuple[float, float]
    n_independent: int
    inside_band: bool
    nees_position_mean: float
    inside_3sigma: float
    inside_3sigma_pose: float

    def as_dict(self) -> dict[str, object]:
        return {
            "nees_mean": self.nees_mean,
            "nees_band_95": list(self.band),
            "n_independent": self.n_independent,
            "inside_band": self.inside_band,
            "nees_position_mean": self.nees_position_mean,
            "inside_3sigma_position": self.inside_3sigma,
            "inside_3sigma_pose": self.inside_3sigma_pose,
        }


#: Probability mass inside the 3σ ellipse in 2-D and the 3σ ellipsoid in 3-D.
P_INSIDE_3SIGMA_2D = float(stats.chi2.cdf(9.0, 2))
P_INSIDE_3SIGMA_3D = float(stats.chi2.cdf(9.0, 3))


def consistency(
    est: ArrayLike,
    cov: ArrayLike,
    ref: ArrayLike,
    *,
    n_independent: int | None = None,
    prob: float = 0.95,
) -> Consistency:
    """NEES average, its χ² band and 3σ containment of a run (``(K, 3)``, ``(K, 3, 3)``, ``(K, 3)``).

    ``n_independent`` is the number of independent NEES samples the average stands for: K for
    independent steps or Monte Carlo runs (default). Consecutive steps of one run are correlated;
    pass a smaller effective count (e.g. the run's length over the error's correlation time) for
    an honest band.
    """
    n3 = nees_per_step(est, cov, ref)
    n2 = nees_per_step(est, cov, ref, axes=(0, 1))
    k = int(n3.shape[0])
    if k == 0:
        raise InputError("consistency: empty run")
    n_ind = k if n_independent is None else max(1, int(n_independent))
    band = nees_band(3, n_ind, prob)
    mean = float(np.mean(n3))
    return Consistency(
        nees_mean=mean,
        band=band,
        n_independent=n_ind,
        inside_band=bool(band[0] <= mean <= band[1]),
        nees_position_mean=float(np.mean(n2)),
        inside_3sigma=float(np.mean(n2 <= 9.0)),
        inside_3sigma_pose=float(np.mean(n3 <= 9.0)),
    )


def effective_sample_size(x: ArrayLike, *, max_lag: int | None = None) -> int:
    """Effective number of independent samples of a correlated series ``(K,)``.

    Geyer's initial positive sequence:

    ``K / (1 + 2 Σ ρ_k)`` with the autocorrelations summed while consecutive pairs stay positive.
    """
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    k = a.shape[0]
    if k < 4:
        return max(k, 1)
    c = a - a.mean()
    var = float(c @ c) / k
    if not var > 0:
        return k
    n_fft = 1 << int(np.ceil(np.log2(2 * k)))
    f = np.fft.rfft(c, n_fft)
    acf = np.fft.irfft(f * np.conj(f), n_fft)[:k] / (k * var)
    lag_max = k - 1 if max_lag is None else min(max_lag, k - 1)
    tau = 1.0
    i = 1
    while i + 1 <= lag_max:
        pair = acf[i] + acf[i + 1]
        if pair <= 0:
            break
        tau += 2.0 * pair
        i += 2
    return max(1, int(k / tau))


# ------------------------------------------------------------- stamped trajectories, relations
@dataclass(frozen=True, eq=False)
class Relations:
    """K relations: stamps t1, t2 (K,) and relative poses ``delta`` (K, 3) = pose(t2) in frame(t1)."""

    t1: FloatArray
    t2: FloatArray
    delta: FloatArray

    def __len__(self) -> int:
        return int(self.t1.shape[0])


def match_stamps(query: ArrayLike, stamps: ArrayLike, max_dt: float) -> tuple[IntArray, BoolArray]:
    """Index of the nearest of ``stamps`` (N,) for each ``query`` (K,), and whether it is within ``max_dt``.

    ``stamps`` need not be sorted. Returns ``(index (K,), found (K,))``.
    """
    q = np.asarray(query, dtype=np.float64).reshape(-1)
    s = np.asarray(stamps, dtype=np.float64).reshape(-1)
    if s.size == 0:
        return np.zeros(q.shape, dtype=np.intp), np.zeros(q.shape, dtype=bool)
    if not max_dt >= 0:
        raise InputError(f"max_dt must be >= 0, got {max_dt}")
    order = np.argsort(s, kind="stable")
    ss = s[order]
    hi = np.clip(np.searchsorted(ss, q), 0, ss.size - 1)
    lo = np.clip(hi - 1, 0, ss.size - 1)
    pick = np.where(np.abs(ss[lo] - q) <= np.abs(ss[hi] - q), lo, hi)
    found = np.abs(ss[pick] - q) <= max_dt
    return order[pick].astype(np.intp), found


@dataclass(frozen=True, eq=False)
class RelationError:
    """The relation metric over the relations whose two stamps were found in the trajectory.

    Attributes
    ----------
    trans, rot : ndarray (K_used,)
        ``|ε_xy|`` [m] and ``|ε_θ|`` [rad] per used relation.
    n_used, n_missing : int
    """

    trans: FloatArray
    rot: FloatArray
    n_used: int
    n_missing: int

    def __bool__(self) -> bool:
        return self.n_used > 0

    def summary(self) -> dict[str, float | int]:
        def stats(a: FloatArray, prefix: str) -> dict[str, float]:
            if a.size == 0:
                return {f"{prefix}_mean": float("nan")}
            return {
                f"{prefix}_mean": float(np.mean(a)),
                f"{prefix}_std": float(np.std(a)),
                f"{prefix}_rms": float(np.sqrt(np.mean(a * a))),
                f"{prefix}_max": float(np.max(a)),
            }

        out: dict[str, float | int] = {"n_used": self.n_used, "n_missing": self.n_missing}
        out.update(stats(self.trans, "trans_m"))
        out.update(stats(np.degrees(self.rot), "rot_deg"))
        return out


def relation_error(
    stamps: ArrayLike, poses: ArrayLike, relations: Relations, *, max_dt: float = 1e-3
) -> RelationError:
    """Kümmerle et al. eq. (2) for a trajectory (stamps (N,), poses (N, 3)) against ``relations``.

    A relation is used when both its stamps match trajectory stamps within ``max_dt`` [s].
    """
    p = as_poses(poses, "poses")
    t = np.asarray(stamps, dtype=np.float64).reshape(-1)
    if p.ndim != 2 or p.shape[0] != t.shape[0]:
        raise InputError(f"stamps ({t.shape}) and poses ({p.shape}) must be (N,) and (N, 3)")
    i1, f1 = match_stamps(relations.t1, t, max_dt)
    i2, f2 = match_stamps(relations.t2, t, max_dt)
    use = f1 & f2
    d_est = relative_pose(p[i1[use]], p[i2[use]])
    eps = compose_poses(inverse_pose(relations.delta[use]), d_est)
    return RelationError(
        trans=np.hypot(eps[:, 0], eps[:, 1]),
        rot=np.abs(eps[:, 2]),
        n_used=int(np.count_nonzero(use)),
        n_missing=int(np.count_nonzero(~use)),
    )


@dataclass(frozen=True, eq=False)
class PoseErrors:
    """Errors of an estimated trajectory at the reference poses whose stamps it has.

    Attributes
    ----------
    stamps : (K_used,) reference stamps used
    position : (K_used,) ``|p_est − p_ref|`` [m]
    heading : (K_used,) ``wrap(θ_est − θ_ref)`` [rad]
    n_used, n_missing : int
    """

    stamps: FloatArray
    position: FloatArray
    heading: FloatArray
    n_used: int
    n_missing: int

    def __bool__(self) -> bool:
        return self.n_used > 0

    def summary(self) -> dict[str, float | int]:
        out: dict[str, float | int] = {"n_used": self.n_used, "n_missing": self.n_missing}
        if self.n_used == 0:
            return out
        pe = self.position
        he = np.degrees(np.abs(self.heading))
        out.update(
            {
                "position_median_m": float(np.median(pe)),
                "position_p90_m": float(np.percentile(pe, 90)),
                "position_p95_m": float(np.percentile(pe, 95)),
                "position_rms_m": float(np.sqrt(np.mean(pe * pe))),
                "position_max_m": float(np.max(pe)),
                "heading_median_deg": float(np.median(he)),
                "heading_p95_deg": float(np.percentile(he, 95)),
                "heading_max_deg": float(np.max(he)),
            }
        )
        return out


def pose_errors(
    est_stamps: ArrayLike,
    est_poses: ArrayLike,
    ref_stamps: ArrayLike,
    ref_poses: ArrayLike,
    *,
    max_dt: float = 1e-3,
    interpolate: bool = False,
) -> PoseErrors:
    """Compare an estimate (N,), (N, 3) with a reference (K,), (K, 3) at the reference stamps.

    Each reference pose is paired with the estimate at the nearest stamp within ``max_dt`` [s]; with
    ``interpolate`` the estimate is instead interpolated linearly (heading by the wrapped difference)
    between its two neighbouring stamps when they bracket the reference stamp within ``max_dt`` each.
    No alignment is applied: both must be in the same world frame (e.g. the map's).
    """
    te = np.asarray(est_stamps, dtype=np.float64).reshape(-1)
    pe = as_poses(est_poses, "estimate")
    tr = np.asarray(ref_stamps, dtype=np.float64).reshape(-1)
    pr = as_poses(ref_poses, "reference")
    if pe.ndim != 2 or pe.shape[0] != te.shape[0] or pr.ndim != 2 or pr.shape[0] != tr.shape[0]:
        raise InputError("stamps must be (N,) and poses (N, 3), for the estimate and the reference")
    if interpolate and te.size >= 2:
        order = np.argsort(te, kind="stable")
        ts, ps = te[order], pe[order]
        hi = np.clip(np.searchsorted(ts, tr), 1, ts.size - 1)
        lo = hi - 1
        found = (
            (tr >= ts[lo] - max_dt)
            & (tr <= ts[hi] + max_dt)
            & (np.minimum(tr - ts[lo], ts[hi] - tr) <= max_dt)
        )
        span = np.where(ts[hi] > ts[lo], ts[hi] - ts[lo], 1.0)
        f = np.clip((tr - ts[lo]) / span, 0.0, 1.0)[:, None]
        d = ps[hi] - ps[lo]
        d[:, 2] = wrap_angle(d[:, 2])
        est = ps[lo] + f * d
    else:
        idx, found = match_stamps(tr, te, max_dt)
        est = pe[idx] if te.size else np.zeros_like(pr)
    e = est[found] - pr[found]
    return PoseErrors(
        stamps=tr[found],
        position=np.hypot(e[:, 0], e[:, 1]),
        heading=wrap_angle(e[:, 2]),
        n_used=int(np.count_nonzero(found)),
        n_missing=int(np.count_nonzero(~found)),
    )
