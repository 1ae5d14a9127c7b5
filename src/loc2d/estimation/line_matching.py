"""The line-map EKF's measurement model and matching, in numpy: the readable specification.

Teslić et al. 2010 eq. (4) (the map's lines seen from the sensor, generalised to the scanner's
mounting pose) with its Jacobian eq. (6); the overlapping rate of Garulli et al. 2005, which the paper
adopts for matching; the covariance moved to the predicted line's foot point; and
`correct_reference`, the whole correction (eqs. (4)–(8)) with `loc2d.estimation.ekf.update` —
equal to the compiled `loc2d.estimation.line_ekf.correct` (tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian, update
from loc2d.features.extract import ExtractedLines
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.lines import line_in_frame, line_in_frame_jacobian
from loc2d.geometry.poses import as_poses, compose_poses, compose_poses_jacobians, inverse_transform_points

if TYPE_CHECKING:
    from loc2d.estimation.line_ekf import LineEkfModel

__all__ = [
    "Correction",
    "LinesLike",
    "ObservedLines",
    "correct_reference",
    "map_lines_in_sensor",
    "map_segments_in_sensor",
    "move_cov_to_prediction",
    "overlap_rate",
]


class FitsLike(Protocol):
    """What `LinesLike.fits` carries (a `loc2d.features.LineFit` has it)."""

    @property
    def r(self) -> FloatArray: ...
    @property
    def psi(self) -> FloatArray: ...
    @property
    def cov(self) -> FloatArray: ...
    @property
    def ok(self) -> BoolArray: ...


class LinesLike(Protocol):
    """What `correct` needs of extracted lines (`loc2d.features.extract.ExtractedLines` fits)."""

    @property
    def fits(self) -> FitsLike: ...

    @property
    def endpoints(self) -> FloatArray: ...


@dataclass(frozen=True, eq=False)
class ObservedLines:
    """Extracted lines in the sensor frame: a minimal stand-alone `LinesLike`.

    ``fits`` carries ``r``, ``psi`` (K,), ``cov`` (K, 2, 2), ``ok`` (K,); ``endpoints`` (K, 2, 2).
    """

    fits: LineArrays
    endpoints: FloatArray

    @classmethod
    def from_arrays(
        cls,
        r: ArrayLike,
        psi: ArrayLike,
        cov: ArrayLike,
        endpoints: ArrayLike,
        ok: ArrayLike | None = None,
    ) -> ObservedLines:
        r_ = np.ascontiguousarray(r, dtype=np.float64).reshape(-1)
        k = r_.shape[0]
        psi_ = np.ascontiguousarray(psi, dtype=np.float64).reshape(k)
        cov_ = np.ascontiguousarray(cov, dtype=np.float64).reshape(k, 2, 2)
        end = np.ascontiguousarray(endpoints, dtype=np.float64).reshape(k, 2, 2)
        ok_ = np.ones(k, dtype=bool) if ok is None else np.asarray(ok, dtype=bool).reshape(k)
        return cls(LineArrays(r_, psi_, cov_, ok_), end)

    def __len__(self) -> int:
        return int(self.fits.r.shape[0])


@dataclass(frozen=True, eq=False)
class LineArrays:
    """r, ψ (K,), cov (K, 2, 2), ok (K,) of `ObservedLines`."""

    r: FloatArray
    psi: FloatArray
    cov: FloatArray
    ok: BoolArray


class Correction(NamedTuple):
    """The result of one correction (a record for logging and plotting); an immutable value.

    (A named tuple rather than a frozen dataclass: it is built at the scan rate and is 10× cheaper.)

    Attributes
    ----------
    belief : Gaussian
        Corrected belief (the prior when nothing matched).
    prior : Gaussian
        Predicted belief the correction started from.
    matches : ndarray of int, shape (K,)
        Map segment index of each extracted line, −1 when unmatched (or its fit failed).
    innovations : ndarray, shape (K, 2)
        ``(r − r̂, ψ − ψ̂)`` of each line against its matched map line (zeros when unmatched).
    nis_lines : ndarray, shape (K,)
        Each matched line's ``νᵀ S⁻¹ ν`` (2 dof); ``inf`` for lines without a candidate.
    overlap : ndarray, shape (K,)
        Best overlapping rate found for each line.
    nis : float
        Normalised innovation squared of the stacked update (``2 · n_matched`` dof); 0 when none.
    n_matched : int
    reason : str
        ``"ok"``, ``"no lines"`` or ``"no matches"``.
    """

    belief: Gaussian
    prior: Gaussian
    matches: IntArray
    innovations: FloatArray
    nis_lines: FloatArray
    overlap: FloatArray
    nis: float
    n_matched: int
    reason: str

    def __bool__(self) -> bool:
        return self.n_matched > 0

    @property
    def dof(self) -> int:
        """Degrees of freedom of `nis`."""
        return 2 * self.n_matched

    @property
    def n_unmatched(self) -> int:
        return int(self.matches.shape[0]) - self.n_matched


def map_lines_in_sensor(
    model: LineEkfModel, pose_robot_in_world: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The map's lines seen from the sensor at robot pose (3,): Teslić eq. (4) generalised.

    Returns ``r̂`` (M,), ``ψ̂`` (M,) and ``H = ∂(r̂, ψ̂)/∂pose`` (M, 2, 3) (eq. (6)), with the sensor
    pose ``pose ⊕ mounting`` (for the LMS200, mounting yaw −π/2 gives the paper's φ − π/2).
    """
    pose = as_poses(pose_robot_in_world, "pose_robot_in_world").reshape(3)
    sensor = compose_poses(pose, model.mounting_pose)
    r_hat, psi_hat = line_in_frame(model.r, model.psi, sensor)
    j_line = line_in_frame_jacobian(model.r, model.psi, sensor)  # (M, 2, 3) wrt sensor pose
    j_mount, _ = compose_poses_jacobians(pose, model.mounting_pose)  # (3, 3)
    return r_hat, psi_hat, np.asarray(j_line @ j_mount)


def map_segments_in_sensor(model: LineEkfModel, pose_robot_in_world: ArrayLike) -> FloatArray:
    """The map's segment end points in the sensor frame at robot pose (3,), shape (M, 2, 2)."""
    sensor = compose_poses(as_poses(pose_robot_in_world).reshape(3), model.mounting_pose)
    return inverse_transform_points(sensor, model.segments.reshape(-1, 2)).reshape(-1, 2, 2)


def overlap_rate(extracted: ArrayLike, map_segments: ArrayLike) -> FloatArray:
    """Overlapping rate of extracted segments (K, 2, 2) with map segments (M, 2, 2) → (K, M).

    The length of the extracted segment's projection onto the map segment that falls inside it,
    over the extracted segment's length (0 for a zero-length extracted segment).
    """
    e = np.asarray(extracted, dtype=np.float64)[:, None]
    m = np.asarray(map_segments, dtype=np.float64)[None]
    d = m[..., 1, :] - m[..., 0, :]
    length = np.hypot(d[..., 0], d[..., 1])
    u = d / np.where(length > 0, length, 1.0)[..., None]
    t = np.einsum("...ki,...i->...k", e - m[..., :1, :], u)
    lo = np.maximum(t.min(axis=-1), 0.0)
    hi = np.minimum(t.max(axis=-1), length)
    de = e[..., 1, :] - e[..., 0, :]
    le = np.hypot(de[..., 0], de[..., 1])
    return np.asarray(np.where(le > 0, np.maximum(hi - lo, 0.0) / np.where(le > 0, le, 1.0), 0.0))


def move_cov_to_prediction(
    cov: ArrayLike, endpoints: ArrayLike, psi_measured: float, psi_predicted: float
) -> FloatArray:
    """A line's (r, ψ) covariance (2, 2) re-expressed at the predicted line's foot point.

    The fit's covariance is evaluated at the *fitted* line: its r–ψ coupling is the along-line
    distance ``s`` of the points from the foot of the perpendicular, which moves with the fit's own
    angle error (``δs ≈ r δψ``). Used as is, R then depends on the error it describes and the
    update is biased (for a short segment far from its foot point, e.g. a niche side, by ~0.3–0.5 σ
    of its best-determined component). With ``q = r − s ψ`` the line's offset at the segment's
    mid point (between ``endpoints`` (2, 2), sensor frame), ``cov(q, ψ)`` does not depend on the
    foot; moving it to the predicted line's foot gives ``K cov Kᵀ``, ``K = [[1, s_pred − s_meas],
    [0, 1]]``. ``psi_measured`` is the fit's ψ in the predicted line's orientation (ψ + π when the
    fit has the opposite normal, with its r–ψ covariance negated by the caller).
    """
    c = np.asarray(cov, dtype=np.float64).reshape(2, 2)
    e = np.asarray(endpoints, dtype=np.float64).reshape(2, 2)
    m = e.mean(axis=0)
    dl = (-m[0] * math.sin(psi_predicted) + m[1] * math.cos(psi_predicted)) - (
        -m[0] * math.sin(psi_measured) + m[1] * math.cos(psi_measured)
    )
    k = np.array([[1.0, dl], [0.0, 1.0]])
    return np.asarray(k @ c @ k.T)


def check_belief(prior: Gaussian) -> tuple[FloatArray, FloatArray]:
    """The belief's mean (3,) and covariance (3, 3) as contiguous float arrays; `InputError` otherwise."""
    x = np.ascontiguousarray(prior.mean, dtype=np.float64)
    p = np.ascontiguousarray(prior.cov, dtype=np.float64)
    if x.shape != (3,) or p.shape != (3, 3):
        raise InputError(f"belief must be a pose (3,) with covariance (3, 3), got {x.shape}, {p.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(p))):
        raise InputError("belief must be finite")
    return x, p


def line_arrays(lines: LinesLike) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray, FloatArray]:
    """r, ψ (K,), cov (K, 2, 2), ok (K,), end points (K, 2, 2) of ``lines`` as contiguous arrays."""
    f = lines.fits
    if isinstance(lines, ObservedLines | ExtractedLines):  # built contiguous
        return f.r, f.psi, f.cov, f.ok, lines.endpoints
    k = int(np.size(f.r))
    return (
        np.ascontiguousarray(f.r, dtype=np.float64).reshape(k),
        np.ascontiguousarray(f.psi, dtype=np.float64).reshape(k),
        np.ascontiguousarray(f.cov, dtype=np.float64).reshape(k, 2, 2),
        np.ascontiguousarray(f.ok, dtype=np.bool_).reshape(k),
        np.ascontiguousarray(lines.endpoints, dtype=np.float64).reshape(k, 2, 2),
    )


def correct_reference(model: LineEkfModel, prior: Gaussian, lines: LinesLike) -> Correction:
    """`correct` written with numpy and `ekf.update` (slow, for tests and as the readable spec)."""
    x, p = check_belief(prior)
    z_r, z_psi, z_cov, z_ok, z_end = line_arrays(lines)
    cfg = model.config
    cov_map = np.diag([cfg.sigma_map_r**2, cfg.sigma_map_psi**2])
    z_cov = (z_cov + cov_map) * cfg.line_cov_scale
    k = z_r.shape[0]
    matches = np.full(k, -1, dtype=np.intp)
    nu_all = np.zeros((k, 2))
    d2_all = np.full(k, np.inf)
    ov_all = np.zeros(k)
    if k == 0 or len(model) == 0:
        return Correction(prior, prior, matches, nu_all, d2_all, ov_all, 0.0, 0,
                          "no lines" if k == 0 else "no matches")  # fmt: skip
    r_hat, psi_hat, h = map_lines_in_sensor(model, x)
    ov = overlap_rate(z_end, map_segments_in_sensor(model, x))  # (K, M)
    ov_all = ov.max(axis=1)
    flips = np.zeros(k, dtype=bool)
    for i in range(k):
        if not z_ok[i]:
            ov_all[i] = 0.0
            continue
        nr = z_r[i] - r_hat
        npsi = wrap_angle(z_psi[i] - psi_hat)
        fl = np.abs(npsi) > 0.5 * np.pi
        nr = np.where(fl, -z_r[i] - r_hat, nr)
        npsi = np.where(fl, wrap_angle(npsi + np.pi), npsi)
        best = np.inf
        for j in np.flatnonzero(ov[i] >= model.config.overlap_min):
            rj = z_cov[i].copy()
            if fl[j]:
                rj[0, 1] = rj[1, 0] = -0.5 * (z_cov[i, 0, 1] + z_cov[i, 1, 0])
            if model.config.cov_at_prediction:
                rj = move_cov_to_prediction(rj, z_end[i], z_psi[i] + (np.pi if fl[j] else 0.0), psi_hat[j])
            s = h[j] @ p @ h[j].T + rj
            nu = np.array([nr[j], npsi[j]])
            d2 = float(nu @ np.linalg.solve(s, nu))
            if d2 < best:
                best = d2
                if d2 <= model.gate_d2:
                    matches[i] = j
                    nu_all[i] = nu
                    flips[i] = fl[j]
        d2_all[i] = best
    sel = np.flatnonzero(matches >= 0)
    nu_all[matches < 0] = 0.0
    if sel.size == 0:
        return Correction(prior, prior, matches, nu_all, d2_all, ov_all, 0.0, 0, "no matches")
    blocks = []
    for idx in sel.tolist():
        rb = z_cov[idx].copy()
        if flips[idx]:
            rb[0, 1] = rb[1, 0] = -rb[0, 1]
        if model.config.cov_at_prediction:
            rb = move_cov_to_prediction(
                rb, z_end[idx], z_psi[idx] + (np.pi if flips[idx] else 0.0), psi_hat[matches[idx]]
            )
        blocks.append(rb)
    cov_meas = np.zeros((2 * sel.size, 2 * sel.size))
    for b, rb in enumerate(blocks):
        cov_meas[2 * b : 2 * b + 2, 2 * b : 2 * b + 2] = rb
    u = update(x, p, nu_all[sel].reshape(-1), h[matches[sel]].reshape(-1, 3), cov_meas)
    mean = u.belief.mean.copy()
    mean[2] = float(wrap_angle(mean[2]))
    return Correction(Gaussian(mean, u.belief.cov), prior, matches, nu_all, d2_all, ov_all,
                      u.mahalanobis2, int(sel.size), "ok")  # fmt: skip
