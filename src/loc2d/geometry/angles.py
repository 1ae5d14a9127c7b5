"""Angle wrapping: the one place where angles are brought to [-π, π)."""

from __future__ import annotations

import numpy as np

from loc2d._typing import ArrayLike, FloatArray

_TWO_PI = 2.0 * np.pi


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Wrap angles to the half-open interval [-π, π).

    Parameters
    ----------
    a : array_like, shape (...)
        Angles in radians.

    Returns
    -------
    ndarray, shape (...)
        ``a`` shifted by a multiple of 2π into [-π, π). NaN stays NaN.
    """
    x = np.asarray(a, dtype=np.float64)
    w = np.mod(x + np.pi, _TWO_PI) - np.pi
    # np.mod can round up to exactly 2π for tiny negative inputs
    return np.where(w >= np.pi, w - _TWO_PI, w)


def angle_diff(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Wrapped difference ``a - b`` in [-π, π), shape broadcast of ``a`` and ``b``."""
    return wrap_angle(np.subtract(a, b, dtype=np.float64))


def deg2rad(a_deg: ArrayLike) -> FloatArray:
    """Degrees (I/O boundary) to radians."""
    return np.deg2rad(np.asarray(a_deg, dtype=np.float64))


def rad2deg(a: ArrayLike) -> FloatArray:
    """Radians to degrees (I/O boundary)."""
    return np.rad2deg(np.asarray(a, dtype=np.float64))
