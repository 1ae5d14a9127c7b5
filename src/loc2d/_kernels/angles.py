"""Compiled angle wrap for values that are usually, but not surely, near [-π, π).

`wrap_any` returns an angle already in [-π, π) unchanged (bit for bit, unlike the modulo of
`loc2d._kernels.core.wrap`), wraps (-3π, 3π) without a modulo, and anything else by the modulo.
Used by the line-extraction and line-EKF kernels.
"""

from __future__ import annotations

import math

from loc2d._kernels.core import jit, wrap, wrap_near


@jit
def wrap_any(a: float) -> float:  # pragma: no cover - compiled
    """`wrap_near` where it applies, else `wrap`; the result is in [-π, π)."""
    if -3.0 * math.pi < a < 3.0 * math.pi:
        return wrap_near(a)
    return wrap(a)
