"""The ``jit`` decorator and the scalar angle wraps every kernel uses.

`wrap` is the compiled twin of `loc2d.geometry.wrap_angle` (same formula, same [-π, π) result);
`wrap_near` is the cheaper form for angles known to lie in (-3π, 3π).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Literal, TypeVar, cast, overload

from numba import njit

from loc2d._typing import FloatArray

_F = TypeVar("_F", bound=Callable[..., Any])

TWO_PI = 2.0 * math.pi


@overload
def jit(func: _F, /) -> _F: ...
@overload
def jit(
    *,
    fastmath: bool | set[str] = ...,
    error_model: Literal["python", "numpy"] = ...,
    parallel: bool = ...,
) -> Callable[[_F], _F]: ...
def jit(
    func: _F | None = None,
    /,
    *,
    fastmath: bool | set[str] = False,
    error_model: Literal["python", "numpy"] = "python",
    parallel: bool = False,
) -> _F | Callable[[_F], _F]:
    """``numba.njit(cache=True, ...)`` keeping the decorated function's static type.

    Use bare (``@jit``) or with options (``@jit(error_model="numpy")``).
    """

    def deco(f: _F) -> _F:
        return cast(_F, njit(cache=True, fastmath=fastmath, error_model=error_model, parallel=parallel)(f))

    if func is not None:
        return deco(func)
    return deco


def readonly(a: FloatArray) -> FloatArray:
    """A read-only view of ``a`` (no copy), for a kernel's input arrays.

    Numba compiles one specialisation per (dtype, layout, read-only flag) of each argument, so a
    kernel fed a read-only array (a frozen value type's field) in one place and a writable one in
    another compiles twice. Front ends pass every pure input through here: one specialisation.
    """
    v = a.view()
    v.flags.writeable = False
    return v


@jit
def wrap(a: float) -> float:  # pragma: no cover - jitted
    """Wrap an angle to [-π, π): ``(a + π) mod 2π − π``, as `loc2d.geometry.wrap_angle`."""
    w = (a + math.pi) % TWO_PI - math.pi
    if w >= math.pi:  # the modulo can round up to 2π for tiny negative inputs
        w -= TWO_PI
    return w


@jit(error_model="numpy")
def wrap_near(a: float) -> float:  # pragma: no cover - jitted
    """Wrap an angle in (-3π, 3π) to [-π, π) without a modulo (cheaper inside tight loops)."""
    if a >= math.pi:
        a -= TWO_PI
    elif a < -math.pi:
        a += TWO_PI
    if a >= math.pi:  # rounding at the boundary
        a = -math.pi
    return a
