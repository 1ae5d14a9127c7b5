"""Line extraction from one scan: the one pipeline for map building and localization.

`extract_lines` runs, as an `ExtractionConfig` says:

1. the §2.2 segmentation kernel (`loc2d.features.segmentation`: clustering, split-and-merge);
2. per segment, a fixed end trim or (``corner_guard``) the corner guard: where two segments of one
   chain of points meet at a corner, a first pass of cheap line fits (r, ψ only) places the
   corner, and the points whose ranges to the two lines differ by less than ``corner_guard``
   range standard deviations are dropped — chosen by their beam angle, not by their own noise;
3. the cLSQ / oLSQ fit with its covariance (Teslić §2.3–2.4, `loc2d.features.linefit`);
4. (``refine="polar"``) Gauss-Newton on the range model ``d_i = r / cos(θ_i − ψ)``, maximum
   likelihood for the noise of eq. (26), and (``debias``) its second-order bias removed (Box 1971);
5. each segment's first and last point projected on its line (its end points).

Steps 2–5 are one compiled kernel (`loc2d.features._extract_kernel`). Why each step beyond the paper
exists (measured on the simulated office run, `loc2d.experiments.ekf_sim`): the EKF averages
hundreds of scans, so line errors that repeat from scan to scan must be far below 0.1 σ — the LSQ
errors-in-variables bias (−0.2 σ_r, up to −0.4 at 45°–70° incidence), the (r, ψ) form's
second-order bias (−0.15 σ_r for 35 points at 2 m) and the corner points' selection bias (~0.2 σ_r)
are removed at their source.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.features._extract_kernel import extract_kernel
from loc2d.features.config import ExtractionConfig
from loc2d.features.linefit import LineFit, Method
from loc2d.features.segmentation import DEFAULT_CONFIG, SegmentationConfig, as_scan_arrays, run_segmentation

__all__ = ["ExtractedLines", "ExtractionConfig", "SegmentationConfig", "extract_lines"]

_DEFAULT = ExtractionConfig()


@dataclass(frozen=True, eq=False)
class ExtractedLines:
    """The line segments of one scan, in scan order.

    Attributes
    ----------
    fits : LineFit
        Batch (K,) of fits in the sensor frame: ``.r``, ``.psi``, ``.cov`` (K, 2, 2), ``.n``.
    endpoints : ndarray, shape (K, 2, 2)
        Each segment's first and last point projected on its fitted line (sensor frame).
    n_points : ndarray of int, shape (K,)
    n_failed : int
        Segments dropped because their fit failed (e.g. grazing beams); 0 normally.
    """

    fits: LineFit
    endpoints: FloatArray
    n_points: IntArray
    n_failed: int
    _beam_index: FloatArray
    _starts: IntArray
    _stops: IntArray

    def __len__(self) -> int:
        return int(self.n_points.shape[0])

    @functools.cached_property
    def indices(self) -> tuple[IntArray, ...]:
        """Beam indices of each segment's points: K int arrays (no point shared or lost)."""
        bi = self._beam_index.astype(np.intp)
        return tuple(bi[a:b] for a, b in zip(self._starts.tolist(), self._stops.tolist(), strict=True))

    @property
    def lengths(self) -> FloatArray:
        """Length of each segment between its end points [m], shape (K,)."""
        d = self.endpoints[:, 1] - self.endpoints[:, 0]
        return np.asarray(np.hypot(d[:, 0], d[:, 1]))


def _resolve(
    config: ExtractionConfig | None, method: Method | None, sigma_d: float | None, sigma_theta: float | None
) -> ExtractionConfig:
    if method is None and sigma_d is None and sigma_theta is None and type(config) is ExtractionConfig:
        return config  # the per-scan path: no copy, no hashing
    return _resolve_changes(config, method, sigma_d, sigma_theta)


@functools.lru_cache(maxsize=64)
def _resolve_changes(
    config: ExtractionConfig | None, method: Method | None, sigma_d: float | None, sigma_theta: float | None
) -> ExtractionConfig:
    cfg = _DEFAULT if config is None else config
    if not isinstance(cfg, ExtractionConfig):
        raise InputError(f"extract_lines: config must be an ExtractionConfig, got {type(cfg).__name__}")
    changes: dict[str, Any] = {}
    if method is not None:
        changes["method"] = method
    if sigma_d is not None:
        changes["sigma_d"] = sigma_d
    if sigma_theta is not None:
        changes["sigma_theta"] = sigma_theta
    return replace(cfg, **changes) if changes else cfg


def extract_lines(
    ranges: ArrayLike,
    angles: ArrayLike,
    *,
    config: ExtractionConfig | None = None,
    method: Method | None = None,
    sigma_d: float | None = None,
    sigma_theta: float | None = None,
) -> ExtractedLines:
    """Extract the line segments of one scan with their normal-form fits and covariances.

    Parameters
    ----------
    ranges : array_like, shape (n,)
        Beam ranges [m]; invalid beams (NaN, inf, ≤ 0, > the segmentation's ``max_range``) are dropped.
    angles : array_like, shape (n,)
        Beam angles in the sensor frame [rad], in scan order.
    config : ExtractionConfig, optional
        The pipeline (default: the paper's extraction, `ExtractionConfig()`).
    method, sigma_d, sigma_theta : optional
        Shorthands that override the same fields of ``config`` (``"clsq"``/``"olsq"``; the sensor
        noise of eq. 26 for a-priori covariances, None: from the residuals, eq. 17 / eq. 31).

    Returns
    -------
    ExtractedLines
        ``.fits`` (K,), ``.endpoints`` (K, 2, 2), ``.indices`` (K beam-index arrays),
        ``.n_points`` (K,); segments whose fit failed are dropped and counted in ``.n_failed``.
    """
    cfg = _resolve(config, method, sigma_d, sigma_theta)
    params, label = cfg.kernel_params
    r_arr, a_arr = as_scan_arrays(ranges, angles)
    seg = cfg.segmentation
    pts, ss = run_segmentation(r_arr, a_arr, DEFAULT_CONFIG if seg is None else seg)
    r, psi, cov, status, starts, stops, ends = extract_kernel(pts, ss, params)
    n_failed = 0
    if status.any():
        keep = status == 0
        n_failed = int(np.count_nonzero(~keep))
        r, psi, cov, status = r[keep], psi[keep], cov[keep], status[keep]
        starts, stops, ends = starts[keep], stops[keep], ends[keep]
    n_pts = stops - starts
    fits = LineFit(
        r=r,
        psi=psi,
        cov=cov,
        n=n_pts,
        ok=np.ones(r.shape[0], dtype=bool),
        reason=np.zeros(r.shape[0], dtype=np.intp),
        method=str(cfg.method),
        covariance=label,
    )
    return ExtractedLines(fits, ends, n_pts, n_failed, pts[2], starts, stops)
