"""The line-map EKF localizer of Teslić et al. 2010 §2.1 (eqs. (1)–(8)).

One cycle: predict the pose with odometry (eqs. (1)–(2), `loc2d.sensors.odometry`); extract the scan's
line segments with their (r, ψ) covariances (§2.2–2.4, `extract`); transform the map's
lines into the predicted sensor frame (eq. (4), generalised to the scanner's mounting pose, with the
sign flip when the sensor is on the other side of a line); match each extracted segment to the map
segments by overlapping rate (Garulli et al. 2005, which the paper adopts) plus a χ² gate on the
line innovation; stack the matched lines into ``z = [r1, ψ1, …]`` with block-diagonal R (eq. (8))
and correct in Joseph form (eqs. (6)–(7)).

Matching rule (documented choice): an extracted segment is paired with the map segment that (a)
covers at least ``overlap_min`` of the extracted segment's length when the extracted segment, placed
in the world at the predicted pose, is projected on the map segment, and (b) has the smallest line
Mahalanobis distance ``νᵀ S⁻¹ ν`` among those, provided it is below the χ²₂ gate. Each extracted
line gets at most one map line; unmatched lines are reported (``matches = -1``), not used.

Extraction (`extract`): the §2.2 segmentation and the ragged cLSQ/oLSQ fitter, a corner guard
(``corner_guard``) where two segments of one chain of points meet, ``trim_points`` points dropped at
the other ends, segments under ``min_points`` not used; then (defaults, beyond the paper) each line
is refined by maximum likelihood on the range model (``refine="polar"``) and its second-order bias
removed (``debias``); in the correction each line's covariance is moved to the predicted line's
foot point (``cov_at_prediction``). ``line_cov_scale`` (default 1) scales every R_i.

Why (measured on the simulated office run at 75 Hz, against the true pose; issue 3): the EKF
averages hundreds of scans, so line errors that repeat from scan to scan must be far below 0.1 σ.
Four such errors were found, each removed at its source:

1. The paper's LSQ fits are biased when the range noise lies along the beam and not across the
   line (errors in variables): about −0.2 σ_r (up to −0.4 at 45°–70° incidence) → ``refine``.
2. Any fit of a short or distant segment carries the second-order bias ``≈ −r σψ²/2`` of the
   (r, ψ) form (−0.15 σ_r for 35 points at 2 m, normal incidence) → ``debias`` (Box 1971).
3. The covariance of a fit is evaluated at the fitted line: its r–ψ coupling (the along-line
   distance of the points from the foot point) moves with the fit's own angle error, so R
   depends on the error it describes; for the 0.5 m niche sides the best-determined component of
   the innovation was biased by +0.4 σ (the dominant cause of the along-track lag, −1 mm at
   0.5 m/s) → ``cov_at_prediction`` (`move_cov_to_prediction`).
4. Points next to a corner whose ranges to the two walls differ by less than the range noise are
   assigned by their own noise (a selection bias of ~0.2 σ_r on the niche sides) → ``corner_guard``
   selects them by beam angle instead.

Two implementations of the correction exist and are tested equal: `correct` (one compiled kernel:
transform, match, gate and Joseph update) and `correct_reference` (numpy + `ekf.update`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple, Protocol

import numpy as np
from numba import njit
from scipy import stats

from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian, _joseph_into, predict, update
from loc2d.features.linefit import fit_ranges
from loc2d.features.segmentation import SegmentationConfig, segment_scan
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.lines import line_in_frame, line_in_frame_jacobian
from loc2d.geometry.poses import as_poses, compose_poses, compose_poses_jacobians, inverse_transform_points
from loc2d.maps.linemap import LineMap
from loc2d.sensors.odometry import DiffDrive, PoseIncrement, WheelTick, predict_motion

Method = Literal["clsq", "olsq"]


class _FitsLike(Protocol):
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
    def fits(self) -> _FitsLike: ...

    @property
    def endpoints(self) -> FloatArray: ...


@dataclass(frozen=True, eq=False)
class ObservedLines:
    """Extracted lines in the sensor frame: a minimal stand-alone `LinesLike`.

    ``fits`` carries ``r``, ``psi`` (K,), ``cov`` (K, 2, 2), ``ok`` (K,); ``endpoints`` (K, 2, 2).
    """

    fits: _Fits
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
        return cls(_Fits(r_, psi_, cov_, ok_), end)

    def __len__(self) -> int:
        return int(self.fits.r.shape[0])


@dataclass(frozen=True, eq=False)
class _Fits:
    r: FloatArray
    psi: FloatArray
    cov: FloatArray
    ok: BoolArray


@dataclass(frozen=True)
class LineEkfConfig:
    """Configuration of the line-map EKF.

    Attributes
    ----------
    method : {"clsq", "olsq"}
        Line fit (Teslić §2.3–2.4).
    overlap_min : float
        Minimum overlapping rate (fraction of the extracted segment covered by the map segment).
    gate_prob : float
        Probability of the χ²₂ gate on each line's innovation (0.999 → d² ≤ 13.8).
    covariance : {"propagated", "paper"}
        Line-covariance formula passed to the fits (`loc2d.features.linefit`).
    a_priori_sigmas : bool
        Use the scanner's σd, σθ for the line covariances (eqs. 21–23 / 28–30); else estimate from
        the residuals (eq. 17 / eq. 31).
    segmentation : SegmentationConfig or None
        §2.2 segmentation parameters; None = the defaults with ``max_range`` set to the scanner's.
    trim_points : int
        Points dropped at each end of a segment before its fit: the end points of a segment next
        to a corner are often the other wall's (a biased line the covariance does not explain).
    min_points : int
        Segments with fewer points (after trimming) are not used for the correction.
    line_cov_scale : float
        Factor on every line covariance R_i (eq. 8) in the gate and the update (1 = the fits'
        covariances as they are); > 1 accounts for fit errors the covariance does not model and
        that repeat from scan to scan (see the module notes).
    refine : {"none", "polar"}
        ``"polar"`` (default): refine each cLSQ/oLSQ line by Gauss-Newton on the range model
        ``d_i = r / cos(θ_i − ψ)`` (maximum likelihood for the range/bearing noise of eq. (26)),
        with the covariance ``(Jᵀ W J)⁻¹``. Removes the LSQ fits' bias for walls seen at varying
        incidence (beyond the paper; ``"none"`` keeps the paper's fits). cLSQ and oLSQ then only
        give the refinement its starting point.
    corner_guard : float or None
        Where two consecutive segments of one chain of points meet at a corner, drop the points
        whose ranges to the two fitted lines differ by less than ``corner_guard`` range standard
        deviations (default 3; None: the paper's segmentation with ``trim_points`` at every end).
    debias : bool
        Subtract the polar fit's second-order bias (Box 1971; only with ``refine="polar"``).
    cov_at_prediction : bool
        Move each line's covariance to the foot point of its predicted map line before the gate
        and the update (`move_cov_to_prediction`).
    """

    method: Method = "clsq"
    overlap_min: float = 0.5
    gate_prob: float = 0.999
    covariance: Literal["propagated", "paper"] = "propagated"
    a_priori_sigmas: bool = True
    segmentation: SegmentationConfig | None = None
    trim_points: int = 2
    min_points: int = 10
    line_cov_scale: float = 1.0
    refine: Literal["none", "polar"] = "polar"
    corner_guard: float | None = 3.0
    debias: bool = True
    cov_at_prediction: bool = True

    def __post_init__(self) -> None:
        if self.corner_guard is not None and not (
            math.isfinite(self.corner_guard) and self.corner_guard >= 0
        ):
            raise InputError(f"corner_guard must be None or ≥ 0, got {self.corner_guard}")
        if self.refine not in ("none", "polar"):
            raise InputError(f"refine must be 'none' or 'polar', got {self.refine!r}")
        if not (math.isfinite(self.line_cov_scale) and self.line_cov_scale > 0):
            raise InputError(f"line_cov_scale must be positive, got {self.line_cov_scale}")
        if self.trim_points < 0 or self.min_points < 3:
            raise InputError("trim_points must be ≥ 0 and min_points ≥ 3")
        if self.method not in ("clsq", "olsq"):
            raise InputError(f"method must be 'clsq' or 'olsq', got {self.method!r}")
        if not 0.0 <= self.overlap_min <= 1.0:
            raise InputError(f"overlap_min must be in [0, 1], got {self.overlap_min}")
        if not 0.0 < self.gate_prob < 1.0:
            raise InputError(f"gate_prob must be in (0, 1), got {self.gate_prob}")

    @classmethod
    def paper(cls, **kwargs: Any) -> LineEkfConfig:
        """The paper's pipeline: LSQ fits as they are, fixed end trimming, covariances as fitted."""
        base: dict[str, Any] = {
            "refine": "none", "corner_guard": None, "debias": False, "cov_at_prediction": False,
        }  # fmt: skip
        base.update(kwargs)
        return cls(**base)

    @property
    def gate_d2(self) -> float:
        """The χ²₂ gate on a line's Mahalanobis distance squared."""
        return float(stats.chi2.ppf(self.gate_prob, 2))


@dataclass(frozen=True, eq=False)
class LineEkfModel:
    """The localizer's fixed inputs: the map's segments and lines, the scanner's mounting and noise.

    Build with `LineEkfModel.create`.
    """

    segments: FloatArray  # (M, 2, 2) world
    r: FloatArray  # (M,)
    psi: FloatArray  # (M,)
    mounting_pose: FloatArray  # (3,) sensor in robot frame
    sigma_d: float
    sigma_theta: float
    max_range: float
    config: LineEkfConfig
    gate_d2: float
    segmentation: SegmentationConfig
    map_table: FloatArray
    drive: DiffDrive | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def create(
        cls,
        line_map: LineMap,
        *,
        mounting_pose: ArrayLike = (0.0, 0.0, 0.0),
        sigma_d: float = 0.03,
        sigma_theta: float = 0.0,
        max_range: float = math.inf,
        config: LineEkfConfig | None = None,
        drive: DiffDrive | None = None,
    ) -> LineEkfModel:
        """A model from a `LineMap` and the scanner's mounting pose (3,) and noise (σd [m], σθ [rad])."""
        cfg = config or LineEkfConfig()
        mount = as_poses(mounting_pose, "mounting_pose").reshape(3).copy()
        if not (math.isfinite(sigma_d) and sigma_d >= 0 and math.isfinite(sigma_theta) and sigma_theta >= 0):
            raise InputError("sigma_d and sigma_theta must be finite and non-negative")
        if cfg.a_priori_sigmas and sigma_d == 0 and sigma_theta == 0:
            raise InputError("a-priori line covariances need sigma_d > 0 or sigma_theta > 0")
        seg = np.ascontiguousarray(line_map.segments, dtype=np.float64).reshape(-1, 2, 2)
        return cls(
            seg,
            np.ascontiguousarray(line_map.r, dtype=np.float64),
            np.ascontiguousarray(line_map.psi, dtype=np.float64),
            mount,
            float(sigma_d),
            float(sigma_theta),
            float(max_range),
            cfg,
            cfg.gate_d2,
            cfg.segmentation or SegmentationConfig(max_range=float(max_range)),
            _map_table(
                seg, np.asarray(line_map.r, dtype=np.float64), np.asarray(line_map.psi, dtype=np.float64)
            ),
            drive,
            {"map": line_map.name},
        )

    @classmethod
    def for_scanner(
        cls,
        line_map: LineMap,
        scanner: Any,
        *,
        config: LineEkfConfig | None = None,
        drive: DiffDrive | None = None,
    ) -> LineEkfModel:
        """A model for a `loc2d.sensors.lrf.LaserScanner` (mounting pose, σd, σθ, max range)."""
        return cls.create(
            line_map,
            mounting_pose=scanner.mounting_pose,
            sigma_d=float(scanner.sigma_d),
            sigma_theta=float(scanner.sigma_theta),
            max_range=float(scanner.max_range),
            config=config,
            drive=drive,
        )

    def __len__(self) -> int:
        return int(self.segments.shape[0])


# ------------------------------------------------------------------------------ measurement model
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


# ------------------------------------------------------------------------------ correction result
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


# ------------------------------------------------------------------------------ compiled kernel
# map table columns (precomputed once per model, world frame)
_AX, _AY, _UX, _UY, _LEN, _COS, _SIN, _R, _PSI = range(9)


def _map_table(segments: FloatArray, r: FloatArray, psi: FloatArray) -> FloatArray:
    """Per map segment: start point, unit direction, length, cos ψ, sin ψ, r, ψ → (M, 9)."""
    d = segments[:, 1] - segments[:, 0]
    length = np.hypot(d[:, 0], d[:, 1])
    u = d / np.where(length > 0, length, 1.0)[:, None]
    return np.ascontiguousarray(
        np.column_stack([segments[:, 0], u, length, np.cos(psi), np.sin(psi), r, psi]), dtype=np.float64
    )


@njit(cache=True)
def _wrap(a: float) -> float:  # pragma: no cover - compiled
    """Wrap to [-π, π) (branches for the usual case, modulo otherwise)."""
    if -math.pi <= a < math.pi:
        return a
    if math.pi <= a < 3.0 * math.pi:
        return a - 2.0 * math.pi
    if -3.0 * math.pi <= a < -math.pi:
        return a + 2.0 * math.pi
    w = (a + math.pi) % (2.0 * math.pi) - math.pi
    return w - 2.0 * math.pi if w >= math.pi else w


@njit(cache=True)
def _line_model(
    mapd: FloatArray, j: int, xs: float, ys: float, ths: float, dxs_dth: float, dys_dth: float
) -> tuple[float, float, float, float, float]:  # pragma: no cover - compiled
    """Map line j in the sensor frame (eq. 4) and row 0 of H (eq. 6); row 1 is (0, 0, −1)."""
    cp = mapd[j, _COS]
    sp = mapd[j, _SIN]
    cc = mapd[j, _R] - xs * cp - ys * sp
    sgn = -1.0 if cc < 0.0 else 1.0
    ph = mapd[j, _PSI] - ths + (math.pi if cc < 0.0 else 0.0)
    ph = _wrap(ph)
    return abs(cc), ph, -sgn * cp, -sgn * sp, -sgn * (cp * dxs_dth + sp * dys_dth)


@njit(cache=True)
def _foot_shift(z_end: FloatArray, k: int, psi_meas: float, psi_pred: float) -> float:  # pragma: no cover
    """``s_pred − s_meas``: along-line coordinate of line k's mid point (between its end points)
    from the foot of the predicted line minus that from the foot of the measured one (ψ in the
    predicted line's orientation). See `move_cov_to_prediction`."""
    mx = 0.5 * float(z_end[k, 0, 0] + z_end[k, 1, 0])
    my = 0.5 * float(z_end[k, 0, 1] + z_end[k, 1, 1])
    s_meas = -mx * math.sin(psi_meas) + my * math.cos(psi_meas)
    s_pred = -mx * math.sin(psi_pred) + my * math.cos(psi_pred)
    return s_pred - s_meas


@njit(cache=True)
def _correct_kernel(
    x: FloatArray,
    p: FloatArray,
    mount: FloatArray,
    mapd: FloatArray,
    z_r: FloatArray,
    z_psi: FloatArray,
    z_cov: FloatArray,
    z_ok: BoolArray,
    z_end: FloatArray,
    overlap_min: float,
    gate_d2: float,
    cov_scale: float,
    out: FloatArray,
    at_prediction: bool = False,
) -> tuple[float, int, int]:  # pragma: no cover - compiled
    """Transform, match, gate and update. ``out`` (12 + 5K): x⁺ (3), P⁺ (9), matches (K), ν (2K),
    d² (K), overlap (K). Returns ``(nis, n_matched, status)``: status 0 ok, 1 non-finite belief,
    2 S not positive definite."""
    for i in range(3):
        if not math.isfinite(x[i]):
            return 0.0, 0, 1
        for j in range(3):
            if not math.isfinite(p[i, j]):
                return 0.0, 0, 1
    m_map = mapd.shape[0]
    k_lines = z_r.shape[0]
    o_m = 12
    o_nu = o_m + k_lines
    o_d2 = o_nu + 2 * k_lines
    o_ov = o_d2 + k_lines
    c0 = math.cos(x[2])
    s0 = math.sin(x[2])
    xs = x[0] + c0 * mount[0] - s0 * mount[1]
    ys = x[1] + s0 * mount[0] + c0 * mount[1]
    ths = x[2] + mount[2]
    dxs_dth = -s0 * mount[0] - c0 * mount[1]
    dys_dth = c0 * mount[0] - s0 * mount[1]
    cs = math.cos(ths)
    ss = math.sin(ths)
    flip = np.zeros(k_lines, dtype=np.bool_)
    match = np.full(k_lines, -1, dtype=np.int64)
    n_match = 0
    for k in range(k_lines):
        out[o_nu + 2 * k] = 0.0
        out[o_nu + 2 * k + 1] = 0.0
        out[o_d2 + k] = np.inf
        out[o_ov + k] = 0.0
        if not z_ok[k]:
            continue
        # the extracted end points in the world at the predicted pose (overlap is rigid-invariant)
        w0x = xs + cs * z_end[k, 0, 0] - ss * z_end[k, 0, 1]
        w0y = ys + ss * z_end[k, 0, 0] + cs * z_end[k, 0, 1]
        w1x = xs + cs * z_end[k, 1, 0] - ss * z_end[k, 1, 1]
        w1y = ys + ss * z_end[k, 1, 0] + cs * z_end[k, 1, 1]
        le = math.hypot(w1x - w0x, w1y - w0y)
        if not le > 0.0:
            continue
        rr = cov_scale * z_cov[k, 0, 0]
        rp = cov_scale * 0.5 * (z_cov[k, 0, 1] + z_cov[k, 1, 0])
        pp = cov_scale * z_cov[k, 1, 1]
        best = np.inf
        best_ov = 0.0
        for j in range(m_map):
            ux = mapd[j, _UX]
            uy = mapd[j, _UY]
            t0 = (w0x - mapd[j, _AX]) * ux + (w0y - mapd[j, _AY]) * uy
            t1 = (w1x - mapd[j, _AX]) * ux + (w1y - mapd[j, _AY]) * uy
            lo = max(min(t0, t1), 0.0)
            hi = min(max(t0, t1), mapd[j, _LEN])
            ov = max(hi - lo, 0.0) / le
            if ov > best_ov:
                best_ov = ov
            if ov < overlap_min:
                continue
            r_hat, psi_hat, h0, h1, h2 = _line_model(mapd, j, xs, ys, ths, dxs_dth, dys_dth)
            nr = z_r[k] - r_hat
            npsi = _wrap(z_psi[k] - psi_hat)
            fl = False
            if abs(npsi) > 0.5 * math.pi:  # the same line with the opposite normal: (−r, ψ + π)
                fl = True
                nr = -z_r[k] - r_hat
                npsi = _wrap(npsi + math.pi)
            rps = -rp if fl else rp
            rrs = rr
            if at_prediction:
                dl = _foot_shift(z_end, k, z_psi[k] + (math.pi if fl else 0.0), psi_hat)
                rrs = rr + 2.0 * dl * rps + dl * dl * pp
                rps = rps + dl * pp
            # S = H P Hᵀ + R, H = [h0 h1 h2; 0 0 −1]
            hp0 = h0 * p[0, 0] + h1 * p[1, 0] + h2 * p[2, 0]
            hp1 = h0 * p[0, 1] + h1 * p[1, 1] + h2 * p[2, 1]
            hp2 = h0 * p[0, 2] + h1 * p[1, 2] + h2 * p[2, 2]
            s00 = hp0 * h0 + hp1 * h1 + hp2 * h2 + rrs
            s01 = -hp2 + rps
            s11 = p[2, 2] + pp
            det = s00 * s11 - s01 * s01
            if not det > 0.0:
                continue
            d2 = (s11 * nr * nr - 2.0 * s01 * nr * npsi + s00 * npsi * npsi) / det
            if d2 < best:
                best = d2
                if d2 <= gate_d2:
                    match[k] = j
                    out[o_nu + 2 * k] = nr
                    out[o_nu + 2 * k + 1] = npsi
                    flip[k] = fl
        out[o_d2 + k] = best
        out[o_ov + k] = best_ov
        if match[k] >= 0:
            n_match += 1
    for k in range(k_lines):
        out[o_m + k] = match[k]
        if match[k] < 0:
            out[o_nu + 2 * k] = 0.0
            out[o_nu + 2 * k + 1] = 0.0
    for i in range(3):
        out[i] = x[i]
        for j in range(3):
            out[3 + 3 * i + j] = p[i, j]
    if n_match == 0:
        return 0.0, 0, 0
    m = 2 * n_match
    nu = np.empty(m)
    hh = np.zeros((m, 3))
    rm = np.zeros((m, m))
    i = 0
    for k in range(k_lines):
        j = match[k]
        if j < 0:
            continue
        _r, psi_hat, h0, h1, h2 = _line_model(mapd, j, xs, ys, ths, dxs_dth, dys_dth)
        nu[2 * i] = out[o_nu + 2 * k]
        nu[2 * i + 1] = out[o_nu + 2 * k + 1]
        hh[2 * i, 0] = h0
        hh[2 * i, 1] = h1
        hh[2 * i, 2] = h2
        hh[2 * i + 1, 2] = -1.0
        rp = cov_scale * 0.5 * (z_cov[k, 0, 1] + z_cov[k, 1, 0])
        if flip[k]:
            rp = -rp
        rr = cov_scale * z_cov[k, 0, 0]
        pp = cov_scale * z_cov[k, 1, 1]
        if at_prediction:
            dl = _foot_shift(z_end, k, z_psi[k] + (math.pi if flip[k] else 0.0), psi_hat)
            rr = rr + 2.0 * dl * rp + dl * dl * pp
            rp = rp + dl * pp
        rm[2 * i, 2 * i] = rr
        rm[2 * i, 2 * i + 1] = rp
        rm[2 * i + 1, 2 * i] = rp
        rm[2 * i + 1, 2 * i + 1] = pp
        i += 1
    x_new = np.empty(3)
    p_new = np.empty((3, 3))
    s_work = np.empty((m, m))
    g_work = np.empty((3, m))
    d2, ok = _joseph_into(x, p, nu, hh, rm, x_new, p_new, s_work, g_work)
    if not ok:
        return 0.0, n_match, 2
    x_new[2] = _wrap(x_new[2])
    for i in range(3):
        out[i] = x_new[i]
        for j in range(3):
            out[3 + 3 * i + j] = p_new[i, j]
    return d2, n_match, 0


def _check_belief(prior: Gaussian) -> tuple[FloatArray, FloatArray]:
    x = np.ascontiguousarray(prior.mean, dtype=np.float64)
    p = np.ascontiguousarray(prior.cov, dtype=np.float64)
    if x.shape != (3,) or p.shape != (3, 3):
        raise InputError(f"belief must be a pose (3,) with covariance (3, 3), got {x.shape}, {p.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(p))):
        raise InputError("belief must be finite")
    return x, p


def _line_arrays(lines: LinesLike) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray, FloatArray]:
    f = lines.fits
    if isinstance(lines, ObservedLines):  # built contiguous by `extract` / `from_arrays`
        return f.r, f.psi, f.cov, f.ok, lines.endpoints
    k = int(np.size(f.r))
    return (
        np.ascontiguousarray(f.r, dtype=np.float64).reshape(k),
        np.ascontiguousarray(f.psi, dtype=np.float64).reshape(k),
        np.ascontiguousarray(f.cov, dtype=np.float64).reshape(k, 2, 2),
        np.ascontiguousarray(f.ok, dtype=np.bool_).reshape(k),
        np.ascontiguousarray(lines.endpoints, dtype=np.float64).reshape(k, 2, 2),
    )


def correct(model: LineEkfModel, prior: Gaussian, lines: LinesLike) -> Correction:
    """Match the extracted ``lines`` (sensor frame) to the map and correct ``prior`` (eqs. (4)–(8)).

    One compiled kernel does the transform, the matching, the gate and the Joseph update.
    Never returns NaN: with no match the prior is returned (``reason="no matches"``); a
    non-finite belief raises `InputError`.
    """
    x = prior.mean
    p = prior.cov
    if x.shape != (3,) or p.shape != (3, 3):
        raise InputError(f"belief must be a pose (3,) with covariance (3, 3), got {x.shape}, {p.shape}")
    z_r, z_psi, z_cov, z_ok, z_end = _line_arrays(lines)
    k = z_r.shape[0]
    out = np.empty(12 + 5 * k)
    nis, n_match, status = _correct_kernel(
        np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(p, dtype=np.float64),
        model.mounting_pose, model.map_table, z_r, z_psi, z_cov, z_ok, z_end,
        model.config.overlap_min, model.gate_d2, model.config.line_cov_scale, out,
        model.config.cov_at_prediction,
    )  # fmt: skip
    if status == 1:
        raise InputError("correct: the belief is not finite")
    if status == 2:
        raise InputError("correct: the innovation covariance is not positive definite")
    o = 12 + k
    matches = out[12:o].astype(np.intp)
    nu = out[o : o + 2 * k].reshape(k, 2)
    d2l = out[o + 2 * k : o + 3 * k]
    ov = out[o + 3 * k :]
    if n_match:
        belief = Gaussian(out[:3], out[3:12].reshape(3, 3))
        reason = "ok"
    else:
        belief = prior
        reason = "no lines" if k == 0 else "no matches"
    return Correction(belief, prior, matches, nu, d2l, ov, float(nis), int(n_match), reason)


def correct_reference(model: LineEkfModel, prior: Gaussian, lines: LinesLike) -> Correction:
    """`correct` written with numpy and `ekf.update` (slow, for tests and as the readable spec)."""
    x, p = _check_belief(prior)
    z_r, z_psi, z_cov, z_ok, z_end = _line_arrays(lines)
    z_cov = z_cov * model.config.line_cov_scale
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


# ------------------------------------------------------------------------------ full step
@dataclass(frozen=True, eq=False)
class StepResult:
    """One localization cycle: the belief after it, the prediction, the correction record and the lines."""

    belief: Gaussian
    predicted: Gaussian
    correction: Correction
    lines: ObservedLines


def predict_odometry(
    belief: Gaussian,
    odometry: WheelTick | PoseIncrement | Sequence[WheelTick | PoseIncrement],
    drive: DiffDrive | None = None,
) -> Gaussian:
    """Teslić eq. (2): predict through one odometry sample or a sequence of them."""
    items = [odometry] if isinstance(odometry, WheelTick | PoseIncrement) else list(odometry)
    g = belief
    for item in items:
        mo = predict_motion(g.mean, item, drive)
        g = predict(mo.mean_pred, g.cov, mo.jac_state, mo.cov_process)
    return g


@njit(cache=True)
def _trim_ranges(
    starts: IntArray, stops: IntArray, trim: int, min_points: int
) -> tuple[IntArray, IntArray]:  # pragma: no cover - compiled
    k = 0
    a = np.empty(starts.shape[0], dtype=np.int64)
    b = np.empty(starts.shape[0], dtype=np.int64)
    for i in range(starts.shape[0]):
        s0 = starts[i] + trim
        s1 = stops[i] - trim
        if s1 - s0 >= min_points:
            a[k] = s0
            b[k] = s1
            k += 1
    return a[:k], b[:k]


@njit(cache=True)
def _range_on_line(th: float, r: float, psi: float) -> float:  # pragma: no cover - compiled
    """Range along the beam at angle ``th`` to the line (r, ψ); inf when the beam misses it."""
    c = math.cos(th - psi)
    if r <= 0.0 or c <= 1e-9:
        return math.inf
    return r / c


@njit(cache=True)
def _corner_clear(
    th: float, ra: float, pa: float, rb: float, pb: float, side: float, g: float, var_d: float, var_t: float
) -> bool:  # pragma: no cover - compiled
    """Whether the beam at ``th`` lies on line A's side of the A/B corner, outside the guard band."""
    da = _range_on_line(th, ra, pa)
    db = _range_on_line(th, rb, pb)
    if not math.isfinite(db):
        return True
    if not math.isfinite(da):
        return False
    s = da - db
    if s * side <= 0.0:
        return False
    ta = math.tan(th - pa)
    tb = math.tan(th - pb)
    dd = max(abs(da * ta), abs(db * tb))
    return abs(s) >= g * math.sqrt(var_d + dd * dd * var_t)


@njit(cache=True)
def _guard_ranges(
    x: FloatArray,
    y: FloatArray,
    starts: IntArray,
    stops: IntArray,
    r: FloatArray,
    psi: FloatArray,
    status: IntArray,
    guard: float,
    sigma_d: float,
    sigma_theta: float,
    trim: int,
    min_points: int,
) -> tuple[IntArray, IntArray]:  # pragma: no cover - compiled
    """Point ranges after the corner guard (see `LineEkfConfig.corner_guard`) and the end trim.

    ``starts``/``stops`` (K,) are the segmentation's ranges, ``r``, ``psi``, ``status`` (K,) the
    preliminary fits of their trimmed ranges. Two consecutive segments of one chain of points
    (at most two points between them, end points within 0.5 m) whose lines cross at more than
    10° meet at a corner: from each side of it the points are dropped up to the first beam whose
    ranges to the two fitted lines differ by at least ``guard`` standard deviations of a range,
    and whose range on its own line is on that line's side of the corner. This selects the points
    by their beam angle and the two fitted lines, not by their own noise. Ends that are not at a
    corner lose ``trim`` points.
    """
    k_seg = starts.shape[0]
    a = starts.copy()
    b = stops.copy()
    guarded_lo = np.zeros(k_seg, dtype=np.bool_)
    guarded_hi = np.zeros(k_seg, dtype=np.bool_)
    var_d = sigma_d * sigma_d
    var_t = sigma_theta * sigma_theta
    sin_min = math.sin(math.radians(10.0))
    if guard > 0.0:
        for k in range(k_seg - 1):
            if status[k] != 0 or status[k + 1] != 0:
                continue
            e0 = stops[k] - 1
            s1 = starts[k + 1]
            if s1 - stops[k] > 2 or e0 < starts[k] or s1 >= stops[k + 1]:
                continue
            if math.hypot(x[e0] - x[s1], y[e0] - y[s1]) > 0.5:
                continue
            if abs(math.sin(psi[k] - psi[k + 1])) < sin_min:
                continue
            # the side of line A (segment k) at its middle point, and of line B at its middle
            ma = (starts[k] + stops[k]) // 2
            mb = (starts[k + 1] + stops[k + 1]) // 2
            tha = math.atan2(y[ma], x[ma])
            thb = math.atan2(y[mb], x[mb])
            sa = _range_on_line(tha, r[k], psi[k]) - _range_on_line(tha, r[k + 1], psi[k + 1])
            sb = _range_on_line(thb, r[k + 1], psi[k + 1]) - _range_on_line(thb, r[k], psi[k])
            if sa != sa or sb != sb or sa == 0.0 or sb == 0.0:  # NaN: both beams miss a line
                continue
            side_a = 1.0 if sa > 0.0 else -1.0
            side_b = 1.0 if sb > 0.0 else -1.0
            i = stops[k] - 1
            while i >= starts[k]:
                th = math.atan2(y[i], x[i])
                if _corner_clear(th, r[k], psi[k], r[k + 1], psi[k + 1], side_a, guard, var_d, var_t):
                    break
                i -= 1
            b[k] = i + 1
            guarded_hi[k] = True
            i = starts[k + 1]
            while i < stops[k + 1]:
                th = math.atan2(y[i], x[i])
                if _corner_clear(th, r[k + 1], psi[k + 1], r[k], psi[k], side_b, guard, var_d, var_t):
                    break
                i += 1
            a[k + 1] = i
            guarded_lo[k + 1] = True
    n = 0
    oa = np.empty(k_seg, dtype=np.int64)
    ob = np.empty(k_seg, dtype=np.int64)
    for k in range(k_seg):
        lo = a[k] if guarded_lo[k] else a[k] + trim
        hi = b[k] if guarded_hi[k] else b[k] - trim
        if hi - lo >= min_points:
            oa[n] = lo
            ob[n] = hi
            n += 1
    return oa[:n], ob[:n]


@njit(cache=True)
def _refine_polar(
    x: FloatArray,
    y: FloatArray,
    starts: IntArray,
    stops: IntArray,
    r: FloatArray,
    psi: FloatArray,
    cov: FloatArray,
    status: IntArray,
    sigma_d: float,
    sigma_theta: float,
) -> None:  # pragma: no cover - compiled
    """Gauss-Newton on ``d_i = r / cos(θ_i − ψ)`` from each fit, in place (r, ψ, cov).

    Each beam's range residual has variance ``σd² + (∂d/∂θ)² σθ²``. A fit is left as it was when a
    point is (nearly) parallel to the line, when the normal equations are singular, or when the
    iteration does not settle within 4 steps. ``cos(θ − ψ) = (x cos ψ + y sin ψ)/d``: no
    trigonometry per point.
    """
    var_d = sigma_d * sigma_d
    var_t = sigma_theta * sigma_theta
    for k in range(starts.shape[0]):
        if status[k] != 0 or stops[k] - starts[k] < 3:
            continue
        rk = r[k]
        pk = psi[k]
        good = False
        ok = True
        a00 = a01 = a11 = 0.0
        for _it in range(4):
            cp = math.cos(pk)
            sp = math.sin(pk)
            a00 = a01 = a11 = b0 = b1 = 0.0
            for i in range(starts[k], stops[k]):
                d = math.sqrt(x[i] * x[i] + y[i] * y[i])
                if not d > 0.0:
                    ok = False
                    break
                c = (x[i] * cp + y[i] * sp) / d
                if c < 0.02:
                    ok = False
                    break
                sn = (y[i] * cp - x[i] * sp) / d
                j0 = 1.0 / c
                j1 = -rk * sn / (c * c)
                w = 1.0 / (var_d + j1 * j1 * var_t)
                res = d - rk / c
                a00 += w * j0 * j0
                a01 += w * j0 * j1
                a11 += w * j1 * j1
                b0 += w * j0 * res
                b1 += w * j1 * res
            if not ok:
                break
            det = a00 * a11 - a01 * a01
            if not det > 0.0:
                ok = False
                break
            dr = (a11 * b0 - a01 * b1) / det
            dp = (a00 * b1 - a01 * b0) / det
            rk += dr
            pk += dp
            if abs(dr) <= 1e-6 + 1e-6 * abs(rk) and abs(dp) <= 1e-6:
                good = True
                break
        if not (ok and good) or rk <= 0.0:
            continue
        det = a00 * a11 - a01 * a01
        r[k] = rk
        psi[k] = _wrap(pk)
        cov[k, 0, 0] = a11 / det
        cov[k, 0, 1] = -a01 / det
        cov[k, 1, 0] = -a01 / det
        cov[k, 1, 1] = a00 / det


@njit(cache=True)
def _debias_polar(
    x: FloatArray,
    y: FloatArray,
    starts: IntArray,
    stops: IntArray,
    r: FloatArray,
    psi: FloatArray,
    cov: FloatArray,
    status: IntArray,
    sigma_d: float,
    sigma_theta: float,
) -> None:  # pragma: no cover - compiled
    """Subtract the second-order bias of the polar ML fit, in place (Box 1971).

    For the nonlinear least-squares model ``d_i = f_i(β) = r / cos(θ_i − ψ)``, β = (r, ψ), weights
    ``w_i`` and ``Σ = (Jᵀ W J)⁻¹`` (the fit's covariance), the estimate's bias to second order is
    ``b = −½ Σ Jᵀ W a`` with ``a_i = tr(∇²f_i Σ)``. With φ = θ − ψ: ``∂²f/∂r² = 0``,
    ``∂²f/∂r∂ψ = −sec φ tan φ``, ``∂²f/∂ψ² = r (sec φ tan² φ + sec³ φ)``. This is the ``−r σψ²/2``
    pull of a line seen at normal incidence (about −0.15 σr for 35 points at 2 m).
    """
    var_d = sigma_d * sigma_d
    var_t = sigma_theta * sigma_theta
    for k in range(starts.shape[0]):
        if status[k] != 0:
            continue
        rk = r[k]
        pk = psi[k]
        s_rr = cov[k, 0, 0]
        s_rp = cov[k, 0, 1]
        s_pp = cov[k, 1, 1]
        b0 = 0.0
        b1 = 0.0
        cp = math.cos(pk)
        sp = math.sin(pk)
        for i in range(starts[k], stops[k]):
            d = math.sqrt(x[i] * x[i] + y[i] * y[i])
            if not d > 0.0:
                continue
            c = (x[i] * cp + y[i] * sp) / d
            if c < 0.02:
                continue
            sec = 1.0 / c
            tn = (y[i] * cp - x[i] * sp) / d * sec
            j0 = sec
            j1 = -rk * sec * tn
            w = 1.0 / (var_d + j1 * j1 * var_t)
            a = 2.0 * s_rp * (-sec * tn) + s_pp * rk * (sec * tn * tn + sec * sec * sec)
            b0 += w * j0 * a
            b1 += w * j1 * a
        r[k] = rk + 0.5 * (s_rr * b0 + s_rp * b1)
        psi[k] = _wrap(pk + 0.5 * (s_rp * b0 + s_pp * b1))


@njit(cache=True)
def _project_end_points(
    x: FloatArray, y: FloatArray, starts: IntArray, stops: IntArray, r: FloatArray, psi: FloatArray
) -> FloatArray:  # pragma: no cover - compiled
    """The first and last point of each range projected on its fitted line → (K, 2, 2)."""
    k = starts.shape[0]
    ends = np.empty((k, 2, 2))
    for i in range(k):
        c = math.cos(psi[i])
        s = math.sin(psi[i])
        for e in range(2):
            j = starts[i] if e == 0 else stops[i] - 1
            d = x[j] * c + y[j] * s - r[i]
            ends[i, e, 0] = x[j] - d * c
            ends[i, e, 1] = y[j] - d * s
    return ends


def _fit(
    model: LineEkfModel, x: FloatArray, y: FloatArray, starts: IntArray, stops: IntArray
) -> tuple[FloatArray, FloatArray, FloatArray, IntArray]:
    """The configured ragged fit (cLSQ/oLSQ, a-priori or residual σ) of point ranges."""
    cfg = model.config
    if cfg.a_priori_sigmas:
        return fit_ranges(
            x, y, starts, stops, cfg.method, model.sigma_d, model.sigma_theta, covariance=cfg.covariance
        )
    return fit_ranges(x, y, starts, stops, cfg.method, covariance=cfg.covariance)


def extract(model: LineEkfModel, ranges: ArrayLike, angles: ArrayLike) -> ObservedLines:
    """Extract the scan's lines (sensor frame) with the model's fit method and covariances.

    The §2.2 segmentation kernel and the ragged line fitter (`fit_ranges`), the end points projected
    on the fitted lines. With the corner guard (default) the segments' trimmed ranges are fitted
    once to place the corners (`_guard_ranges`), then the guarded ranges are fitted, refined
    (``refine``) and debiased (``debias``). With `LineEkfConfig.paper` and ``trim_points = 0`` the
    lines equal `loc2d.features.extract.extract_lines` (without its per-segment index tuples; this
    runs at the scan rate).
    """
    seg = segment_scan(ranges, angles, model.segmentation)
    cfg = model.config
    x, y = seg.x, seg.y
    if cfg.corner_guard is not None and seg.starts.shape[0] > 1:
        s0 = np.asarray(seg.starts, dtype=np.int64)
        s1 = np.asarray(seg.stops, dtype=np.int64)
        t0 = np.minimum(s0 + cfg.trim_points, s1)
        t1 = np.maximum(s1 - cfg.trim_points, t0)
        pr, ppsi, _pc, pst = _fit(model, x, y, t0, t1)
        starts, stops = _guard_ranges(
            x, y, s0, s1, pr, ppsi, pst, cfg.corner_guard, model.sigma_d, model.sigma_theta,
            cfg.trim_points, cfg.min_points,
        )  # fmt: skip
    else:
        starts, stops = _trim_ranges(seg.starts, seg.stops, cfg.trim_points, cfg.min_points)
    lr, lpsi, lcov, status = _fit(model, x, y, starts, stops)
    if cfg.refine == "polar":
        _refine_polar(x, y, starts, stops, lr, lpsi, lcov, status, model.sigma_d, model.sigma_theta)
        if cfg.debias:
            _debias_polar(x, y, starts, stops, lr, lpsi, lcov, status, model.sigma_d, model.sigma_theta)
    ends = _project_end_points(x, y, starts, stops, lr, lpsi)
    return ObservedLines(_Fits(lr, lpsi, lcov, status == 0), ends)


def step(
    model: LineEkfModel,
    belief: Gaussian,
    ranges: ArrayLike,
    angles: ArrayLike,
    odometry: WheelTick | PoseIncrement | Sequence[WheelTick | PoseIncrement] = (),
) -> StepResult:
    """One cycle: predict with the odometry since the last scan, extract the scan's lines, correct.

    ``ranges``, ``angles`` (n,) are the scan in the sensor frame (no-return beams ``inf``). An
    empty scan (or one without lines) leaves the prediction uncorrected.
    """
    predicted = predict_odometry(belief, odometry, model.drive)
    lines = extract(model, ranges, angles)
    corr = correct(model, predicted, lines)
    return StepResult(corr.belief, predicted, corr, lines)
