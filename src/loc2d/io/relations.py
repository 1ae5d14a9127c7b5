"""Kümmerle et al. (2009) ``.relations`` files and the relation-based error metric.

A relation line is ``t1 t2 x y z roll pitch yaw``: the pose of the robot at time t2 expressed in its
frame at time t1 (z, roll and pitch are 0 in 2D). The metric (Kümmerle et al., "On measuring the
accuracy of SLAM algorithms", Auton. Robots 27(4), 2009, eq. (2)) compares, for every relation, the
estimated relative pose ``δ_est = x(t1)⁻¹ ⊕ x(t2)`` with the reference ``δ_ref``:
``ε = δ_ref⁻¹ ⊕ δ_est``; reported are the mean (and RMS, std, max) of ``|ε_xy|`` and ``|ε_θ|``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import as_poses, compose_poses, inverse_pose, relative_pose
from loc2d.io.mrclam import iter_rows
from loc2d.io.records import OnError, ReadReport

__all__ = [
    "PoseErrors",
    "RelationError",
    "Relations",
    "match_stamps",
    "pose_errors",
    "read_relations",
    "relation_error",
]

_COLUMNS = ("t1", "t2", "x", "y", "z", "roll", "pitch", "yaw")


@dataclass(frozen=True, eq=False)
class Relations:
    """K relations: stamps t1, t2 (K,) and relative poses ``delta`` (K, 3) = pose(t2) in frame(t1)."""

    t1: FloatArray
    t2: FloatArray
    delta: FloatArray

    def __len__(self) -> int:
        return int(self.t1.shape[0])


def read_relations(
    path: str | Path, *, on_error: OnError | str = OnError.SKIP, report: ReadReport | None = None
) -> Relations:
    """Read a ``.relations`` file (8 columns; z, roll, pitch ignored)."""
    rows = [v for _, v in iter_rows(path, _COLUMNS, on_error=on_error, report=report)]
    t = np.array(rows, dtype=np.float64).reshape(-1, 8)
    return Relations(t[:, 0].copy(), t[:, 1].copy(), t[:, [2, 3, 7]].copy())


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
