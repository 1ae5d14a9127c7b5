"""The line-map EKF localizer of Teslić et al. 2010 §2.1 (eqs. (1)–(8)).

One cycle: predict the pose with odometry (eqs. (1)–(2), `loc2d.sensors.odometry`); extract the scan's
line segments with their (r, ψ) covariances (§2.2–2.4, `loc2d.features.extract_lines` with the
model's `ExtractionConfig`); transform the map's lines into the predicted sensor frame (eq. (4),
generalised to the scanner's mounting pose, with the sign flip when the sensor is on the other side
of a line); match each extracted segment to the map segments by overlapping rate (Garulli et al.
2005, which the paper adopts) plus a χ² gate on the line innovation; stack the matched lines into
``z = [r1, ψ1, …]`` with block-diagonal R (eq. (8)) and correct in Joseph form (eqs. (6)–(7)).

Matching rule (documented choice): an extracted segment is paired with the map segment that (a)
covers at least ``overlap_min`` of the extracted segment's length when the extracted segment, placed
in the world at the predicted pose, is projected on the map segment, and (b) has the smallest line
Mahalanobis distance ``νᵀ S⁻¹ ν`` among those, provided it is below the χ²₂ gate. Each extracted
line gets at most one map line; unmatched lines are reported (``matches = -1``), not used.

Beyond the paper (defaults; `LineEkfConfig.paper` turns them off): the refined extraction
(`ExtractionConfig.refined`: corner guard, polar ML refinement, debias) and, in the correction,
each line's covariance moved to the predicted line's foot point (``cov_at_prediction``,
`loc2d.estimation.line_matching.move_cov_to_prediction`): the covariance of a fit is evaluated at
the fitted line, its r–ψ coupling moves with the fit's own angle error, so R depends on the error it
describes (for the 0.5 m niche sides of the simulated office the best-determined innovation
component was biased by +0.4 σ). Measured on the simulated office run at 75 Hz
(`loc2d.experiments.ekf_sim`): the EKF averages hundreds of scans, so line errors that repeat from
scan to scan must be far below 0.1 σ.

The correction is one compiled kernel (`correct`, `loc2d.estimation._line_ekf_kernel`), tested equal
to its numpy specification `loc2d.estimation.line_matching.correct_reference`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy import stats

from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError
from loc2d.estimation._line_ekf_kernel import (
    N_PARAMS,
    P_AT_PREDICTION,
    P_COV_SCALE,
    P_GATE_D2,
    P_OVERLAP_MIN,
    P_VAR_MAP_PSI,
    P_VAR_MAP_R,
    STATUS_NON_FINITE,
    STATUS_NOT_PD,
    correct_kernel,
)
from loc2d.estimation.ekf import Gaussian, predict
from loc2d.estimation.line_matching import (
    Correction,
    LinesLike,
    ObservedLines,
    correct_reference,
    line_arrays,
    map_lines_in_sensor,
    map_segments_in_sensor,
    move_cov_to_prediction,
    overlap_rate,
)
from loc2d.features.config import ExtractionConfig
from loc2d.features.extract import ExtractedLines, extract_lines
from loc2d.geometry.poses import as_poses
from loc2d.maps.linemap import LineMap
from loc2d.sensors.odometry import DiffDrive, PoseIncrement, WheelTick, predict_motion

__all__ = [
    "Correction",
    "LineEkfConfig",
    "LineEkfModel",
    "LinesLike",
    "ObservedLines",
    "StepResult",
    "correct",
    "correct_reference",
    "extract",
    "map_lines_in_sensor",
    "map_segments_in_sensor",
    "move_cov_to_prediction",
    "overlap_rate",
    "predict_odometry",
    "step",
]


def _positive(value: float, key: str) -> None:
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{key} must be positive, got {value}")



@functools.lru_cache(maxsize=64)
def _chi2_2(prob: float) -> float:
    """``χ²₂(prob)``."""
    return float(stats.chi2.ppf(prob, 2))


@dataclass(frozen=True)
class LineEkfConfig:
    """Configuration of the line-map EKF.

    Attributes
    ----------
    extraction : ExtractionConfig
        How each scan is cut into lines (default `ExtractionConfig.refined`); the scanner's noise
        and range are filled in by `LineEkfModel`.
    overlap_min : float
        Minimum overlapping rate (fraction of the extracted segment covered by the map segment).
    gate_prob : float
        Probability of the χ²₂ gate on each line's innovation (0.999 → d² ≤ 13.8).
    line_cov_scale : float
        Factor on every line covariance R_i (eq. 8) in the gate and the update (1 = the fits'
        covariances as they are).
    cov_at_prediction : bool
        Move each line's covariance to the foot point of its predicted map line before the gate
        and the update (`move_cov_to_prediction`).
    sigma_map_r, sigma_map_psi : float
        Uncertainty [m], [rad] of the map's lines, added to each line's R (0: an exact map). A map
        built from a log is only good to a few cm / a degree.
    """

    extraction: ExtractionConfig = field(default_factory=ExtractionConfig.refined)
    overlap_min: float = 0.5
    gate_prob: float = 0.999
    line_cov_scale: float = 1.0
    cov_at_prediction: bool = True
    sigma_map_r: float = 0.0
    sigma_map_psi: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.extraction, ExtractionConfig):
            raise InputError("extraction must be an ExtractionConfig")
        _positive(self.line_cov_scale, "line_cov_scale")
        if not 0.0 <= self.overlap_min <= 1.0:
            raise InputError(f"overlap_min must be in [0, 1], got {self.overlap_min}")
        if not 0.0 < self.gate_prob < 1.0:
            raise InputError(f"gate_prob must be in (0, 1), got {self.gate_prob}")
        for key in ("sigma_map_r", "sigma_map_psi"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"{key} must be finite and >= 0, got {v}")

    @classmethod
    def paper(cls, **changes: Any) -> LineEkfConfig:
        """The paper's pipeline: LSQ fits as they are, fixed end trimming, covariances as fitted."""
        return replace(cls(extraction=ExtractionConfig.paper(), cov_at_prediction=False), **changes)

    @property
    def gate_d2(self) -> float:
        """The χ²₂ gate on a line's Mahalanobis distance squared (cached per probability: scipy's
        quantile costs ~0.3 ms, and the tracker and the bank ask on every scan)."""
        return _chi2_2(self.gate_prob)

    def kernel_params(self) -> FloatArray:
        """The correction kernel's packed parameters."""
        p = np.zeros(N_PARAMS)
        p[P_OVERLAP_MIN] = self.overlap_min
        p[P_GATE_D2] = self.gate_d2
        p[P_COV_SCALE] = self.line_cov_scale
        p[P_AT_PREDICTION] = 1.0 if self.cov_at_prediction else 0.0
        p[P_VAR_MAP_R] = self.sigma_map_r**2
        p[P_VAR_MAP_PSI] = self.sigma_map_psi**2
        p.setflags(write=False)
        return p


def _map_table(segments: FloatArray, r: FloatArray, psi: FloatArray) -> FloatArray:
    """Per map segment: start point, unit direction, length, cos ψ, sin ψ, r, ψ → (M, 9)
    (the columns `loc2d.estimation._line_ekf_kernel.AX` … `PSI`)."""
    d = segments[:, 1] - segments[:, 0]
    length = np.hypot(d[:, 0], d[:, 1])
    u = d / np.where(length > 0, length, 1.0)[:, None]
    return np.ascontiguousarray(
        np.column_stack([segments[:, 0], u, length, np.cos(psi), np.sin(psi), r, psi]), dtype=np.float64
    )


@dataclass(frozen=True, eq=False)
class LineEkfModel:
    """The localizer's fixed inputs: the map's segments and lines, the scanner's mounting, the
    extraction for this scanner (its σd, σθ and range filled in). Build with `LineEkfModel.create`."""

    segments: FloatArray  # (M, 2, 2) world
    r: FloatArray  # (M,)
    psi: FloatArray  # (M,)
    mounting_pose: FloatArray  # (3,) sensor in robot frame
    config: LineEkfConfig
    extraction: ExtractionConfig
    gate_d2: float
    map_table: FloatArray
    params: FloatArray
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
        """A model from a `LineMap`, the scanner's mounting pose (3,), noise (σd [m], σθ [rad]) and
        range [m] (the segmentation's ``max_range`` unless the config sets a segmentation)."""
        cfg = config or LineEkfConfig()
        mount = as_poses(mounting_pose, "mounting_pose").reshape(3).copy()
        if not (math.isfinite(sigma_d) and sigma_d >= 0 and math.isfinite(sigma_theta) and sigma_theta >= 0):
            raise InputError("sigma_d and sigma_theta must be finite and non-negative")
        if sigma_d == 0 and sigma_theta == 0:
            raise InputError("a-priori line covariances need sigma_d > 0 or sigma_theta > 0")
        seg = np.ascontiguousarray(line_map.segments, dtype=np.float64).reshape(-1, 2, 2)
        r = np.ascontiguousarray(line_map.r, dtype=np.float64)
        psi = np.ascontiguousarray(line_map.psi, dtype=np.float64)
        return cls(
            seg, r, psi, mount, cfg,
            cfg.extraction.with_sensor(sigma_d, sigma_theta, max_range),
            cfg.gate_d2, _map_table(seg, r, psi), cfg.kernel_params(), drive, {"map": line_map.name},
        )  # fmt: skip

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
    z_r, z_psi, z_cov, z_ok, z_end = line_arrays(lines)
    k = z_r.shape[0]
    out = np.empty(12 + 5 * k)
    nis, n_match, status = correct_kernel(
        np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(p, dtype=np.float64),
        model.mounting_pose, model.map_table, z_r, z_psi, z_cov, z_ok, z_end, model.params, out,
    )  # fmt: skip
    if status == STATUS_NON_FINITE:
        raise InputError("correct: the belief is not finite")
    if status == STATUS_NOT_PD:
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


def extract(model: LineEkfModel, ranges: ArrayLike, angles: ArrayLike) -> ExtractedLines:
    """The scan's lines as the model extracts them: `extract_lines` with ``model.extraction``."""
    return extract_lines(ranges, angles, config=model.extraction)


# ------------------------------------------------------------------------------ full step
@dataclass(frozen=True, eq=False)
class StepResult:
    """One localization cycle: the belief after it, the prediction, the correction record and the lines."""

    belief: Gaussian
    predicted: Gaussian
    correction: Correction
    lines: ExtractedLines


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

