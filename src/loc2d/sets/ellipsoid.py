"""Ellipsoids ``{z : (z - c)ᵀ P⁻¹ (z - c) ≤ 1}`` with centre c and SPD shape matrix P.

Flat (positive semi-definite P) and unbounded sets have their own constructors, so that a shape
matrix that is not positive definite never passes silently (Hanebeck & Schmidt eq. (7)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from loc2d._kernels.linalg import SHAPE_NOT_FINITE, SHAPE_NOT_SYMMETRIC, is_positive_definite, shape_check
from loc2d._typing import ArrayLike, BoolArray, FloatArray
from loc2d.errors import InputError


class EllipsoidKind(StrEnum):
    """What an `Ellipsoid` value is: a proper ellipsoid, a flat (degenerate) one, or all of space."""

    PROPER = "proper"  # P symmetric positive definite
    DEGENERATE = "degenerate"  # P symmetric positive semi-definite (a flat ellipsoid, a point)
    UNBOUNDED = "unbounded"  # no bound at all (e.g. a dead-reckoning bound that has saturated)


@dataclass(frozen=True, eq=False)
class Ellipsoid:
    """An ellipsoid in n dimensions (DESIGN.md convention).

    ``Ellipsoid(center, shape)`` needs a finite, symmetric, positive definite shape matrix and raises
    `InputError` otherwise. The other cases have their own constructors: `Ellipsoid.degenerate`
    (positive semi-definite: a flat ellipsoid or a point) and `Ellipsoid.unbounded` (all of space).

    Attributes
    ----------
    center : ndarray, shape (n,)
    shape : ndarray, shape (n, n)
        Symmetric shape matrix P (positive definite unless degenerate; +inf on the diagonal and 0
        elsewhere when unbounded).
    kind : EllipsoidKind
    """

    center: FloatArray
    shape: FloatArray
    kind: EllipsoidKind

    def __init__(self, center: ArrayLike, shape: ArrayLike) -> None:
        c, p = _checked(center, shape)
        if not is_positive_definite(p):
            raise InputError(
                "Ellipsoid: the shape matrix is not positive definite "
                "(use Ellipsoid.degenerate for a flat set or Ellipsoid.unbounded for no bound)"
            )
        self._set(c, p, EllipsoidKind.PROPER)

    def _set(self, c: FloatArray, p: FloatArray, kind: EllipsoidKind) -> None:
        c.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "shape", p)
        object.__setattr__(self, "kind", kind)

    @classmethod
    def degenerate(cls, center: ArrayLike, shape: ArrayLike) -> Ellipsoid:
        """A flat ellipsoid: ``shape`` symmetric positive semi-definite (e.g. zeros for a point)."""
        c, p = _checked(center, shape)
        w = np.linalg.eigvalsh(p)
        if w.size and w[0] < -1e-12 * max(float(np.max(np.abs(w))), 1e-300):
            raise InputError("Ellipsoid.degenerate: the shape matrix is not positive semi-definite")
        out = cls.__new__(cls)
        out._set(c, p, EllipsoidKind.DEGENERATE if w.size and w[0] <= 0.0 else EllipsoidKind.PROPER)
        return out

    @classmethod
    def point(cls, center: ArrayLike) -> Ellipsoid:
        """The single point ``center`` (a degenerate ellipsoid with a zero shape matrix)."""
        c = np.asarray(center, dtype=np.float64).reshape(-1)
        return cls.degenerate(c, np.zeros((c.shape[0], c.shape[0])))

    @classmethod
    def unbounded(cls, center: ArrayLike) -> Ellipsoid:
        """All of space, centred (nominally) at ``center``: every point is contained."""
        c = np.array(center, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(c)):
            raise InputError("Ellipsoid.unbounded: the centre must be finite")
        out = cls.__new__(cls)
        out._set(c, np.diag(np.full(c.shape[0], np.inf)), EllipsoidKind.UNBOUNDED)
        return out

    @classmethod
    def from_radii(cls, center: ArrayLike, radii: ArrayLike) -> Ellipsoid:
        """Axis-aligned ellipsoid with semi-axes ``radii`` (n,), all positive."""
        r = np.asarray(radii, dtype=np.float64)
        return cls(center, np.diag(r**2))

    @property
    def bounded(self) -> bool:
        """False for `Ellipsoid.unbounded`."""
        return self.kind != EllipsoidKind.UNBOUNDED

    @property
    def dim(self) -> int:
        return int(self.center.shape[0])

    def is_valid(self) -> bool:
        """True when the shape matrix is positive definite (a proper, bounded ellipsoid)."""
        return self.kind == EllipsoidKind.PROPER

    def mahalanobis2(self, points: ArrayLike) -> FloatArray:
        """``(z - c)ᵀ P⁻¹ (z - c)`` for points ``[..., n]`` → ``[...]``.

        Unbounded: 0 everywhere. Degenerate: the pseudo-inverse form on P's range, +inf off it.
        """
        z = np.asarray(points, dtype=np.float64)
        d = z - self.center
        if self.kind == EllipsoidKind.UNBOUNDED:
            return np.zeros(d.shape[:-1])
        if self.kind == EllipsoidKind.DEGENERATE:
            w, v = np.linalg.eigh(self.shape)
            tol = 1e-12 * max(float(w[-1]), 1e-300)
            u = d @ v
            big = w > tol
            m2 = np.sum(u[..., big] ** 2 / w[big], axis=-1)
            off = np.any(np.abs(u[..., ~big]) > 1e-12 * (1.0 + np.abs(z).max(initial=0.0)), axis=-1)
            return np.asarray(np.where(off, np.inf, m2))
        sol = np.linalg.solve(self.shape, d.reshape(-1, self.dim).T).T.reshape(d.shape)
        return np.asarray(np.einsum("...i,...i->...", d, sol))

    def contains(self, points: ArrayLike, *, tol: float = 1e-9) -> BoolArray:
        """Whether points ``[..., n]`` lie in the ellipsoid (with relative tolerance ``tol``)."""
        return np.asarray(self.mahalanobis2(points) <= 1.0 + tol)

    def volume(self) -> float:
        """n-dimensional volume: ``V_n √det P`` with V_n the unit-ball volume."""
        n = self.dim
        if self.kind == EllipsoidKind.UNBOUNDED:
            return math.inf
        unit = math.pi ** (n / 2) / math.gamma(n / 2 + 1)
        return float(unit * math.sqrt(max(float(np.linalg.det(self.shape)), 0.0)))

    def project(self, axes: ArrayLike) -> Ellipsoid:
        """Projection (shadow) onto the coordinate subspace ``axes``: rows/columns kept."""
        idx = np.asarray(axes, dtype=np.intp).reshape(-1)
        if self.kind == EllipsoidKind.UNBOUNDED:
            return Ellipsoid.unbounded(self.center[idx])
        sub = self.shape[np.ix_(idx, idx)]
        if self.kind == EllipsoidKind.PROPER:
            return Ellipsoid(self.center[idx], sub)
        return Ellipsoid.degenerate(self.center[idx], sub)

    def support(self, direction: ArrayLike) -> FloatArray:
        """Half-width ``√(dᵀ P d)`` along directions ``[..., n]`` (support function minus dᵀc)."""
        d = np.asarray(direction, dtype=np.float64)
        if self.kind == EllipsoidKind.UNBOUNDED:
            return np.full(d.shape[:-1], np.inf)
        return np.asarray(np.sqrt(np.einsum("...i,ij,...j->...", d, self.shape, d)))

    def semi_axes(self) -> tuple[FloatArray, FloatArray]:
        """Semi-axis lengths (ascending) and unit axis directions as columns."""
        if self.kind == EllipsoidKind.UNBOUNDED:
            return np.full(self.dim, np.inf), np.eye(self.dim)
        w, v = np.linalg.eigh(self.shape)
        return np.sqrt(np.maximum(w, 0.0)), v

    def sample_boundary(self, n_points: int = 64) -> FloatArray:
        """For 2-D ellipsoids: ``n_points`` points on the boundary, shape (n_points, 2)."""
        if self.dim != 2:
            raise InputError("sample_boundary is defined for 2-D ellipsoids")
        if self.kind != EllipsoidKind.PROPER:
            raise InputError(f"sample_boundary needs a proper ellipsoid, this one is {self.kind.value}")
        t = np.linspace(0.0, 2.0 * np.pi, n_points)
        circle = np.stack([np.cos(t), np.sin(t)], axis=-1)
        chol = np.linalg.cholesky(self.shape)
        return np.asarray(self.center + circle @ chol.T)


def _checked(center: ArrayLike, shape: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Centre (n,) and shape (n, n): finite, matching sizes, symmetric to rounding (then symmetrised)."""
    try:
        c = np.array(center, dtype=np.float64).reshape(-1)
        p = np.array(shape, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"Ellipsoid: centre and shape must be numeric arrays ({exc})") from None
    n = c.shape[0]
    if n == 0:
        raise InputError("Ellipsoid: the centre is empty")
    if p.shape != (n, n):
        raise InputError(f"Ellipsoid: shape matrix must be ({n}, {n}), got {p.shape}")
    status, asym = shape_check(p)
    if status == SHAPE_NOT_FINITE or not math.isfinite(float(c.sum())):
        raise InputError("Ellipsoid: centre and shape must be finite")
    if status == SHAPE_NOT_SYMMETRIC:
        raise InputError(f"Ellipsoid: the shape matrix is not symmetric (max |P - Pᵀ| = {asym:.3g})")
    return c, 0.5 * (p + p.T)
