"""Ellipsoids ``{z : (z - c)ᵀ P⁻¹ (z - c) ≤ 1}`` with centre c and SPD shape matrix P."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._typing import ArrayLike, BoolArray, FloatArray
from loc2d.errors import InputError


@dataclass(frozen=True, eq=False)
class Ellipsoid:
    """An ellipsoid in n dimensions (DESIGN.md convention).

    Attributes
    ----------
    center : ndarray, shape (n,)
    shape : ndarray, shape (n, n)
        Symmetric positive definite shape matrix P.
    """

    center: FloatArray
    shape: FloatArray

    def __init__(self, center: ArrayLike, shape: ArrayLike) -> None:
        c = np.array(center, dtype=np.float64).reshape(-1)
        p = np.array(shape, dtype=np.float64)
        n = c.shape[0]
        if p.shape != (n, n):
            raise InputError(f"Ellipsoid: shape matrix must be ({n}, {n}), got {p.shape}")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(p))):
            raise InputError("Ellipsoid: centre and shape must be finite")
        p = 0.5 * (p + p.T)
        c.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "shape", p)

    @classmethod
    def from_radii(cls, center: ArrayLike, radii: ArrayLike) -> Ellipsoid:
        """Axis-aligned ellipsoid with semi-axes ``radii`` (n,)."""
        r = np.asarray(radii, dtype=np.float64)
        return cls(center, np.diag(r**2))

    @property
    def dim(self) -> int:
        return int(self.center.shape[0])

    def is_valid(self) -> bool:
        """True when the shape matrix is positive definite."""
        try:
            np.linalg.cholesky(self.shape)
        except np.linalg.LinAlgError:
            return False
        return True

    def mahalanobis2(self, points: ArrayLike) -> FloatArray:
        """``(z - c)ᵀ P⁻¹ (z - c)`` for points ``[..., n]`` → ``[...]``."""
        z = np.asarray(points, dtype=np.float64)
        d = z - self.center
        sol = np.linalg.solve(self.shape, d.reshape(-1, self.dim).T).T.reshape(d.shape)
        return np.asarray(np.einsum("...i,...i->...", d, sol))

    def contains(self, points: ArrayLike, *, tol: float = 1e-9) -> BoolArray:
        """Whether points ``[..., n]`` lie in the ellipsoid (with relative tolerance ``tol``)."""
        return np.asarray(self.mahalanobis2(points) <= 1.0 + tol)

    def volume(self) -> float:
        """n-dimensional volume: ``V_n √det P`` with V_n the unit-ball volume."""
        n = self.dim
        unit = math.pi ** (n / 2) / math.gamma(n / 2 + 1)
        return float(unit * math.sqrt(max(float(np.linalg.det(self.shape)), 0.0)))

    def project(self, axes: ArrayLike) -> Ellipsoid:
        """Projection (shadow) onto the coordinate subspace ``axes``: rows/columns kept."""
        idx = np.asarray(axes, dtype=np.intp).reshape(-1)
        return Ellipsoid(self.center[idx], self.shape[np.ix_(idx, idx)])

    def support(self, direction: ArrayLike) -> FloatArray:
        """Half-width ``√(dᵀ P d)`` along directions ``[..., n]`` (support function minus dᵀc)."""
        d = np.asarray(direction, dtype=np.float64)
        return np.asarray(np.sqrt(np.einsum("...i,ij,...j->...", d, self.shape, d)))

    def semi_axes(self) -> tuple[FloatArray, FloatArray]:
        """Semi-axis lengths (ascending) and unit axis directions as columns."""
        w, v = np.linalg.eigh(self.shape)
        return np.sqrt(np.maximum(w, 0.0)), v

    def sample_boundary(self, n_points: int = 64) -> FloatArray:
        """For 2-D ellipsoids: ``n_points`` points on the boundary, shape (n_points, 2)."""
        if self.dim != 2:
            raise InputError("sample_boundary is defined for 2-D ellipsoids")
        t = np.linspace(0.0, 2.0 * np.pi, n_points)
        circle = np.stack([np.cos(t), np.sin(t)], axis=-1)
        chol = np.linalg.cholesky(self.shape)
        return np.asarray(self.center + circle @ chol.T)
