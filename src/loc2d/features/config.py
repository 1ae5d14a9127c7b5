"""`ExtractionConfig`: how a scan is cut into lines, for map building and localization alike.

One config object drives the one pipeline, `loc2d.features.extract.extract_lines`: the §2.2
segmentation (`SegmentationConfig`), the cLSQ/oLSQ fits of Teslić §2.3–2.4 and, beyond the paper,
a corner guard, a maximum-likelihood refinement on the range model and a second-order debias.
The defaults are the paper's extraction (segments as the segmentation cuts them, LSQ fits);
`ExtractionConfig.refined` is the pipeline the line EKF uses on every scan.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, replace
from enum import StrEnum
from typing import Any

import numpy as np

from loc2d._typing import FloatArray
from loc2d.errors import InputError
from loc2d.features._extract_kernel import (
    N_PARAMS,
    P_DEBIAS,
    P_GUARD,
    P_METHOD,
    P_MIN_POINTS,
    P_MODE,
    P_REFINE,
    P_SIGMA_D,
    P_SIGMA_T,
    P_TRIM,
)
from loc2d.features.linefit import CovarianceMode, FitMethod, covariance_label, method_code, mode_code
from loc2d.features.segmentation import SegmentationConfig

__all__ = ["ExtractionConfig", "RefineMode"]


class RefineMode(StrEnum):
    """What follows the LSQ fit: nothing (the paper) or the polar maximum-likelihood refinement."""

    NONE = "none"
    POLAR = "polar"


def _mode(enum: type[StrEnum], value: Any, key: str) -> Any:
    try:
        return enum(value)
    except ValueError:
        allowed = ", ".join(repr(m.value) for m in enum)
        raise InputError(f"{key} must be one of {allowed}, got {value!r}") from None


def _optional_sigma(value: Any, key: str) -> float | None:
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{key} must be a number or None, got {value!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise InputError(f"{key} must be finite and >= 0, got {v}")
    return v


@dataclass(frozen=True)
class ExtractionConfig:
    """How scans are cut into lines (see the module notes).

    Attributes
    ----------
    method : FitMethod
        ``"clsq"`` (Teslić eqs. 10–12) or ``"olsq"`` (eqs. 13–14).
    sigma_d, sigma_theta : float or None
        The scanner's range [m] and bearing [rad] noise (eq. 26) for the a-priori line covariances
        (eqs. 21–23 / 28–30); None: the covariances from the residuals (eq. 17 / eq. 31).
    covariance : CovarianceMode
        With sigmas: exact first-order propagation or the paper's formulas (`loc2d.features.linefit`).
    segmentation : SegmentationConfig or None
        §2.2 segmentation parameters; None: its defaults.
    trim_points : int
        Points dropped at each end of a segment before its fit (the end points of a segment next to
        a corner are often the other wall's). With the corner guard only at ends not at a corner.
    min_points : int
        Segments with fewer points (after trimming) are not fitted (≥ 3).
    corner_guard : float or None
        Where two consecutive segments of one chain of points meet at a corner, drop the points
        whose ranges to the two fitted lines differ by less than ``corner_guard`` range standard
        deviations (None: no guard; needs ``sigma_d``). Selects the points near a corner by their
        beam angle, not by their own noise (which biases the lines by ~0.2 σ_r).
    refine : RefineMode
        ``"polar"``: refine each LSQ line by Gauss-Newton on the range model
        ``d_i = r / cos(θ_i − ψ)`` (maximum likelihood for the noise of eq. 26), covariance
        ``(Jᵀ W J)⁻¹``; removes the LSQ fits' errors-in-variables bias (about −0.2 σ_r) for walls
        seen at varying incidence (needs ``sigma_d``).
    debias : bool
        Subtract the polar fit's second-order bias ``≈ −r σψ²/2`` (Box 1971; only with ``refine``).
    """

    method: FitMethod = FitMethod.CLSQ
    sigma_d: float | None = None
    sigma_theta: float | None = None
    covariance: CovarianceMode = CovarianceMode.PROPAGATED
    segmentation: SegmentationConfig | None = None
    trim_points: int = 0
    min_points: int = 3
    corner_guard: float | None = None
    refine: RefineMode = RefineMode.NONE
    debias: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "method", _mode(FitMethod, self.method, "method"))
        object.__setattr__(self, "covariance", _mode(CovarianceMode, self.covariance, "covariance"))
        object.__setattr__(self, "refine", _mode(RefineMode, self.refine, "refine"))
        object.__setattr__(self, "sigma_d", _optional_sigma(self.sigma_d, "sigma_d"))
        object.__setattr__(self, "sigma_theta", _optional_sigma(self.sigma_theta, "sigma_theta"))
        if self.sigma_d is None and self.sigma_theta is not None:
            raise InputError("sigma_theta needs sigma_d (eq. 31 estimates σd only with σθ = 0)")
        for key in ("trim_points", "min_points"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise InputError(f"{key} must be an integer >= 0, got {v!r}")
        if self.min_points < 3:
            raise InputError(f"min_points must be >= 3 (a line fit needs 3 points), got {self.min_points}")
        g = self.corner_guard
        if g is not None and not (isinstance(g, int | float) and math.isfinite(g) and g >= 0):
            raise InputError(f"corner_guard must be None or a number >= 0, got {g!r}")
        if self.segmentation is not None and not isinstance(self.segmentation, SegmentationConfig):
            raise InputError("segmentation must be a SegmentationConfig or None")

    @classmethod
    def refined(cls, **changes: Any) -> ExtractionConfig:
        """The line EKF's pipeline (beyond the paper): 2 points trimmed at ends not at a corner,
        segments of ≥ 10 points, the corner guard at 3 σ, the polar refinement and its debias."""
        base = cls(trim_points=2, min_points=10, corner_guard=3.0, refine=RefineMode.POLAR, debias=True)
        return replace(base, **changes)

    @classmethod
    def paper(cls, **changes: Any) -> ExtractionConfig:
        """`refined` without what goes beyond the paper: LSQ fits as they are, fixed end trimming."""
        base = replace(cls.refined(), corner_guard=None, refine=RefineMode.NONE, debias=False)
        return replace(base, **changes)

    def with_sensor(self, sigma_d: float, sigma_theta: float, max_range: float) -> ExtractionConfig:
        """This config for one scanner: its noise and, without an explicit segmentation, its range."""
        seg = self.segmentation or SegmentationConfig(max_range=float(max_range))
        return replace(self, sigma_d=float(sigma_d), sigma_theta=float(sigma_theta), segmentation=seg)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready data (what a map file records under ``extraction``)."""
        out = asdict(self)
        for key in ("method", "covariance", "refine"):
            out[key] = str(out[key])
        seg = out["segmentation"]
        if seg is not None and not math.isfinite(seg["max_range"]):
            seg["max_range"] = None  # JSON has no inf
        return out

    @classmethod
    def from_dict(cls, data: Any, where: str = "extraction") -> ExtractionConfig:
        """Inverse of `to_dict`; unknown or bad keys raise `InputError` naming ``where.key``."""
        if not isinstance(data, dict):
            raise InputError(f"{where} must be an object")
        known = set(cls.__dataclass_fields__)
        extra = sorted(set(data) - known)
        if extra:
            raise InputError(f"{where}: unknown key {extra[0]!r}")
        kw = dict(data)
        seg = kw.get("segmentation")
        if seg is not None:
            if not isinstance(seg, dict):
                raise InputError(f"{where}.segmentation must be an object or null")
            seg = dict(seg)
            if seg.get("max_range") is None:
                seg["max_range"] = math.inf
            try:
                kw["segmentation"] = SegmentationConfig(**seg)
            except TypeError as exc:
                raise InputError(f"{where}.segmentation: {exc}") from None
        return cls(**kw)

    @functools.cached_property
    def kernel_params(self) -> tuple[FloatArray, str]:
        """The extraction kernel's packed parameters and the covariance label (computed once)."""
        config = self
        needs_sigma = config.refine is RefineMode.POLAR or bool(config.corner_guard)
        if needs_sigma and config.sigma_d is None:
            raise InputError("extraction: refine='polar' and corner_guard need the scanner's sigma_d")
        mode = mode_code(config.sigma_d, config.sigma_theta, str(config.covariance))
        p = np.zeros(N_PARAMS)
        p[P_METHOD] = method_code(str(config.method))
        p[P_MODE] = mode
        p[P_SIGMA_D] = config.sigma_d or 0.0
        p[P_SIGMA_T] = config.sigma_theta or 0.0
        p[P_TRIM] = config.trim_points
        p[P_MIN_POINTS] = config.min_points
        p[P_GUARD] = config.corner_guard or 0.0
        p[P_REFINE] = 1.0 if config.refine is RefineMode.POLAR else 0.0
        p[P_DEBIAS] = 1.0 if (config.debias and config.refine is RefineMode.POLAR) else 0.0
        p.setflags(write=False)
        label = "ml-polar" if config.refine is RefineMode.POLAR else covariance_label(mode)
        return p, label
