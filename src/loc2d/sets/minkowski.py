"""Bounding ellipsoids of Minkowski sums (Hanebeck & Schmidt §4.1, eqs. (14)–(17); Schweppe 1973)."""

from __future__ import annotations

from enum import StrEnum

import numpy as np

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.sets._kernels import SIZE_M, SIZE_TRACE, SIZE_VOLUME
from loc2d.sets._kernels import minkowski_shape as kernel_minkowski_shape
from loc2d.sets.ellipsoid import Ellipsoid, EllipsoidKind


class SizeMeasure(StrEnum):
    """What κ of the Minkowski-sum bound minimises (§4.1)."""

    TRACE = "trace"  # tr(C), κ in closed form
    M = "M"  # the paper's measure, eq. (15); κ from the cubic (16)–(17)
    VOLUME = "volume"  # det(C), κ found numerically

    @classmethod
    def parse(cls, value: str) -> SizeMeasure:
        """The member named ``value``; InputError naming the choices otherwise."""
        try:
            return cls(value)
        except ValueError:
            raise InputError(f"size must be one of {[m.value for m in cls]}, got {value!r}") from None

    @property
    def code(self) -> int:
        """The kernel's code (`loc2d.sets._kernels` SIZE_*)."""
        codes = {
            SizeMeasure.TRACE: SIZE_TRACE, SizeMeasure.M: SIZE_M, SizeMeasure.VOLUME: SIZE_VOLUME
        }
        return codes[self]


def _size_code(size: str) -> int:
    return SizeMeasure.parse(size).code


def _m_axes(n: int, trace_axes: ArrayLike | None, width_axis: int | None) -> tuple[IntArray, int]:
    ta = np.arange(n - 1) if trace_axes is None else np.asarray(trace_axes, dtype=np.intp).reshape(-1)
    wa = n - 1 if width_axis is None else int(width_axis)
    if ta.size == 0 or np.any((ta < 0) | (ta >= n)) or not 0 <= wa < n:
        raise InputError(f"trace_axes/width_axis out of range for dimension {n}")
    return np.ascontiguousarray(ta), wa


def minkowski_shape(
    shape_a: ArrayLike,
    shape_b: ArrayLike,
    size: SizeMeasure | str = SizeMeasure.TRACE,
    *,
    trace_axes: ArrayLike | None = None,
    width_axis: int | None = None,
) -> tuple[FloatArray, float]:
    """Shape of the bound ``Ξ/(1−κ) + Γ/κ`` (eq. (14)) and the κ ∈ (0, 1) minimising ``size``.

    Parameters
    ----------
    shape_a, shape_b : array_like, shape (n, n)
        Shape matrices Ξ and Γ of the two summands (positive semi-definite).
    size : {"trace", "M", "volume"}
        "trace": tr(C), κ in closed form; "M": eq. (15) ``tr(proj_xy C) · proj_ψ C`` with κ the root of
        the cubic (16)–(17); "volume": det(C), κ found numerically (the paper's quartic).
    trace_axes, width_axis
        Axes of the "xy" trace and of the "ψ" factor of M (default: all but the last, the last).

    Returns
    -------
    (shape (n, n), κ)
    """
    xi = np.ascontiguousarray(shape_a, dtype=np.float64)
    ga = np.ascontiguousarray(shape_b, dtype=np.float64)
    if xi.ndim != 2 or xi.shape[0] != xi.shape[1] or ga.shape != xi.shape:
        raise InputError(f"shape matrices must both be (n, n), got {xi.shape} and {ga.shape}")
    if not (np.all(np.isfinite(xi)) and np.all(np.isfinite(ga))):
        raise InputError("shape matrices must be finite")
    code = _size_code(size)
    if code == SIZE_M:
        ta, wa = _m_axes(xi.shape[0], trace_axes, width_axis)
    else:
        ta, wa = np.zeros(1, dtype=np.intp), 0
    out, kappa = kernel_minkowski_shape(xi, ga, code, ta, wa)
    return np.asarray(out), float(kappa)


def minkowski_sum_bound(
    a: Ellipsoid,
    b: Ellipsoid,
    size: SizeMeasure | str = SizeMeasure.TRACE,
    *,
    trace_axes: ArrayLike | None = None,
    width_axis: int | None = None,
) -> Ellipsoid:
    """An ellipsoid containing the Minkowski sum ``{x + y : x ∈ a, y ∈ b}`` (eq. (14)).

    The centre is ``c_a + c_b``; the shape is ``P_a/(1−κ) + P_b/κ`` with κ minimising ``size``
    (see `minkowski_shape`). Every κ ∈ (0, 1) gives a valid bound; the choice only sets its size.
    """
    if a.dim != b.dim:
        raise InputError(f"minkowski_sum_bound: dimensions differ ({a.dim} vs {b.dim})")
    if not (a.bounded and b.bounded):
        return Ellipsoid.unbounded(a.center + b.center)
    shape, _ = minkowski_shape(a.shape, b.shape, size, trace_axes=trace_axes, width_axis=width_axis)
    if a.kind == EllipsoidKind.PROPER or b.kind == EllipsoidKind.PROPER:
        return Ellipsoid(a.center + b.center, shape)
    return Ellipsoid.degenerate(a.center + b.center, shape)


def size_measure(
    shape: ArrayLike,
    size: SizeMeasure | str,
    *,
    trace_axes: ArrayLike | None = None,
    width_axis: int | None = None,
) -> float:
    """The value of a size measure of a shape matrix (n, n): trace, M (eq. (15)) or det."""
    p = np.asarray(shape, dtype=np.float64)
    code = _size_code(size)
    if code == SIZE_TRACE:
        return float(np.trace(p))
    if code == SIZE_VOLUME:
        return float(np.linalg.det(p))
    ta, wa = _m_axes(p.shape[0], trace_axes, width_axis)
    return float(np.trace(p[np.ix_(ta, ta)]) * p[wa, wa])
