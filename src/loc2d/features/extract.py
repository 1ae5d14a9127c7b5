"""Line extraction from one scan: segmentation (§2.2) + line fits with covariances (§2.2–2.3).

`extract_lines` runs the numba segmentation kernel of `loc2d.features.segmentation`, fits every
segment with `loc2d.features.linefit`'s ragged fitter in one call, and projects each segment's
first and last point on its fitted line (its end points). Python overhead is a few microseconds:
the beam indices of each segment are built only when asked for.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numba import njit

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.features import linefit as _lf
from loc2d.features.linefit import LineFit, fit_ranges
from loc2d.features.segmentation import (
    DEFAULT_CONFIG,
    SegmentationConfig,
    as_scan_arrays,
    run_segmentation,
)

__all__ = ["ExtractedLines", "SegmentationConfig", "extract_lines"]

Method = Literal["clsq", "olsq"]

# Fast path: call linefit's ragged kernel directly (fit_ranges validates its inputs in Python,
# which costs tens of microseconds; the segmentation kernel's output needs no validation).
_KERNEL = getattr(_lf, "_fit_ranges_kernel", None)
_METHOD_CODE = getattr(_lf, "_method_code", None)
_MODE_CODE = getattr(_lf, "_mode_code", None)
_COV_LABEL = getattr(_lf, "_covariance_label", None)
_FAST = None not in (_KERNEL, _METHOD_CODE, _MODE_CODE, _COV_LABEL)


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
    _ss: IntArray

    def __len__(self) -> int:
        return int(self.n_points.shape[0])

    @functools.cached_property
    def indices(self) -> tuple[IntArray, ...]:
        """Beam indices of each segment's points: K int arrays (no point shared or lost)."""
        bi = self._beam_index.astype(np.intp)
        return tuple(bi[a:b] for a, b in zip(self._ss[0].tolist(), self._ss[1].tolist(), strict=True))

    @property
    def lengths(self) -> FloatArray:
        """Length of each segment between its end points [m], shape (K,)."""
        d = self.endpoints[:, 1] - self.endpoints[:, 0]
        return np.asarray(np.hypot(d[:, 0], d[:, 1]))


@njit(cache=True)
def _project_ends(
    pts: FloatArray, ss: IntArray, r: FloatArray, psi: FloatArray
) -> FloatArray:  # pragma: no cover - jitted
    k = ss.shape[1]
    out = np.empty((k, 2, 2))
    for q in range(k):
        c = np.cos(psi[q])
        s = np.sin(psi[q])
        for e in range(2):
            j = ss[0, q] if e == 0 else ss[1, q] - 1
            x = pts[0, j]
            y = pts[1, j]
            d = x * c + y * s - r[q]
            out[q, e, 0] = x - d * c
            out[q, e, 1] = y - d * s
    return out


@functools.lru_cache(maxsize=32)
def _codes(method: str, no_sigma_d: bool, no_sigma_theta: bool, covariance: str) -> tuple[int, int, str]:
    """linefit's (method code, covariance mode, covariance label) for the fast path."""
    code = int(_METHOD_CODE(method))  # type: ignore[misc]
    mode = int(_MODE_CODE(None if no_sigma_d else 1.0, None if no_sigma_theta else 1.0, covariance))  # type: ignore[misc]
    return code, mode, str(_COV_LABEL(mode))  # type: ignore[misc]


def _fit(
    pts: FloatArray,
    ss: IntArray,
    method: Method,
    sigma_d: float | None,
    sigma_theta: float | None,
    covariance: str,
) -> tuple[FloatArray, FloatArray, FloatArray, IntArray, str]:
    k = ss.shape[1]
    if _FAST:
        code, mode, label = _codes(method, sigma_d is None, sigma_theta is None, covariance)
        r = np.empty(k)
        psi = np.empty(k)
        cov = np.empty((k, 2, 2))
        status = np.empty(k, dtype=np.int64)
        v_d = 0.0 if sigma_d is None else sigma_d
        v_t = 0.0 if sigma_theta is None else sigma_theta
        sd = np.empty(k)  # (np.empty + fill is faster than np.full for small arrays)
        sd.fill(v_d)
        if v_t == v_d:
            st = sd
        else:
            st = np.empty(k)
            st.fill(v_t)
        if k:
            _KERNEL(pts[0], pts[1], ss[0], ss[1], code, mode, sd, st, r, psi, cov, status)  # type: ignore[misc]
        return r, psi, cov, status, label
    r, psi, cov, status = fit_ranges(
        pts[0], pts[1], ss[0], ss[1], method, sigma_d, sigma_theta, covariance=covariance  # type: ignore[arg-type]
    )
    label = "residual" if sigma_d is None else covariance
    return r, psi, cov, status, label


def _check_sigma(value: float | None, name: str) -> float | None:
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"extract_lines: {name} must be a number or None, got {value!r}") from None
    if not (np.isfinite(v) and v >= 0):
        raise InputError(f"extract_lines: {name} must be finite and >= 0, got {v}")
    return v


def extract_lines(
    ranges: ArrayLike,
    angles: ArrayLike,
    *,
    method: Method = "clsq",
    sigma_d: float | None = None,
    sigma_theta: float | None = None,
    config: SegmentationConfig | None = None,
    covariance: Literal["propagated", "paper"] = "propagated",
) -> ExtractedLines:
    """Extract the line segments of one scan with their normal-form fits and covariances.

    Parameters
    ----------
    ranges : array_like, shape (n,)
        Beam ranges [m]; invalid beams (NaN, inf, ≤ 0, > ``config.max_range``) are dropped.
    angles : array_like, shape (n,)
        Beam angles in the sensor frame [rad], in scan order.
    method : {"clsq", "olsq"}
        Classic (Teslić eqs. 10–12) or orthogonal LSQ (eqs. 13–14).
    sigma_d, sigma_theta : float, optional
        Sensor noise (eq. 26) for the a-priori covariances; None: from the residuals (eq. 17 /
        eq. 31). See `loc2d.features.linefit.fit_line`.
    config : SegmentationConfig, optional
        Segmentation parameters (paper defaults: 15 cm clustering, N_min = 5).
    covariance : {"propagated", "paper"}
        Passed to the fitter (with sigmas).

    Returns
    -------
    ExtractedLines
        ``.fits`` (K,), ``.endpoints`` (K, 2, 2), ``.indices`` (K beam-index arrays),
        ``.n_points`` (K,); segments whose fit failed are dropped and counted in ``.n_failed``.
    """
    if method not in ("clsq", "olsq"):
        raise InputError(f"extract_lines: method must be 'clsq' or 'olsq', got {method!r}")
    sd = _check_sigma(sigma_d, "sigma_d")
    st = _check_sigma(sigma_theta, "sigma_theta")
    if sd is None and st is not None:
        raise InputError("extract_lines: sigma_theta needs sigma_d")
    r_arr, a_arr = as_scan_arrays(ranges, angles)
    pts, ss = run_segmentation(r_arr, a_arr, DEFAULT_CONFIG if config is None else config)
    r, psi, cov, status, label = _fit(pts, ss, method, sd, st, covariance)
    n_failed = 0
    if status.any():
        keep = status == 0
        n_failed = int(np.count_nonzero(~keep))
        r, psi, cov, status = r[keep], psi[keep], cov[keep], status[keep]
        ss = np.ascontiguousarray(ss[:, keep])
    n_pts = ss[1] - ss[0]
    status_i = status.astype(np.intp)
    fits = LineFit(
        r=r,
        psi=psi,
        cov=cov,
        n=n_pts,
        ok=status_i == 0,
        reason=status_i,
        method=method,
        covariance=label,
    )
    ends = _project_ends(pts, ss, r, psi)
    return ExtractedLines(fits, ends, n_pts, n_failed, pts[2], ss)
