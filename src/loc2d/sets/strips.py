"""Measurement strips and their intersection with ellipsoids (Hanebeck & Schmidt §4.2–4.3).

A strip is ``{z : |Aᵀz − b| ≤ 1}`` (eq. (23)), equivalently the slab between the two planes
``Nᵀz + t¹ = 0`` and ``Nᵀz + t² = 0`` in normalised Hesse form (eqs. (21)–(22)).
`intersect_strip` bounds ellipsoid ∩ strip by the Sabater–Thomas family (24), with λ minimising the
volume (26) or the volume of the projection onto a subspace (27)–(28), optionally scaled by the
logistic of the consistency measure (29)–(30).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum, StrEnum

import numpy as np

from loc2d._typing import ArrayLike, BoolArray, FloatArray
from loc2d.errors import InputError
from loc2d.sets._kernels import (
    CASE_CONSISTENT,
    CASE_INCONSISTENT,
    CASE_NO_REDUCTION,
    CASE_PARTIAL,
    CRIT_PROJECTION,
    CRIT_VOLUME,
    WEIGHT_LOGISTIC,
    WEIGHT_NONE,
    strip_fusion,
)
from loc2d.sets.ellipsoid import Ellipsoid


class FusionCase(IntEnum):
    """The four configurations of strip and ellipsoid, Fig. 1.1."""

    NO_REDUCTION = CASE_NO_REDUCTION  # (a) the strip contains the ellipsoid
    CONSISTENT = CASE_CONSISTENT  # (b) both planes cut the ellipsoid
    PARTIAL = CASE_PARTIAL  # (c) one plane cuts it
    INCONSISTENT = CASE_INCONSISTENT  # (d) no common point


@dataclass(frozen=True, eq=False)
class Strip:
    """The strip ``|normalᵀ z − offset| ≤ 1`` (eq. (23)); normal (n,), offset scalar."""

    normal: FloatArray
    offset: float

    def __init__(self, normal: ArrayLike, offset: float) -> None:
        a = np.array(normal, dtype=np.float64).reshape(-1)
        if not (np.all(np.isfinite(a)) and math.isfinite(offset)):
            raise InputError("Strip: normal and offset must be finite")
        if not np.any(a != 0.0):
            raise InputError("Strip: the normal must not be zero")
        a.setflags(write=False)
        object.__setattr__(self, "normal", a)
        object.__setattr__(self, "offset", float(offset))

    @classmethod
    def from_bound(cls, direction: ArrayLike, value: float, bound: float) -> Strip:
        """The strip ``|Dᵀz − r| ≤ e_max`` (eqs. (19)–(20)) → ``A = D/e_max``, ``b = r/e_max``."""
        if not (bound > 0.0 and math.isfinite(bound)):
            raise InputError(f"Strip.from_bound: bound must be positive and finite, got {bound}")
        d = np.asarray(direction, dtype=np.float64)
        return cls(d / bound, value / bound)

    @classmethod
    def from_planes(cls, normal: ArrayLike, t1: float, t2: float) -> Strip:
        """From the Hesse form (21): ``A = 2N/(t² − t¹)``, ``b = −(t² + t¹)/(t² − t¹)``."""
        if t1 == t2:
            raise InputError("Strip.from_planes: the two planes coincide (t1 == t2)")
        n = np.asarray(normal, dtype=np.float64)
        return cls(2.0 * n / (t2 - t1), -(t2 + t1) / (t2 - t1))

    def planes(self) -> tuple[FloatArray, float, float]:
        """The Hesse form (21)–(22): unit normal N and offsets t¹ > t² of ``Nᵀz + t = 0``.

        Eq. (22) with ``D = A e_max`` and ``τ = b e_max``: ``N = −A/‖A‖``, ``t¹ = (b + 1)/‖A‖``,
        ``t² = (b − 1)/‖A‖``; the inverse of `from_planes`.
        """
        norm = float(np.linalg.norm(self.normal))
        return -self.normal / norm, (self.offset + 1.0) / norm, (self.offset - 1.0) / norm

    def width(self) -> float:
        """Euclidean width 2/‖A‖."""
        return 2.0 / float(np.linalg.norm(self.normal))

    def contains(self, points: ArrayLike, *, tol: float = 1e-9) -> BoolArray:
        """Whether points ``[..., n]`` lie in the strip."""
        z = np.asarray(points, dtype=np.float64)
        return np.asarray(np.abs(z @ self.normal - self.offset) <= 1.0 + tol)


def _as_strip(e: Ellipsoid, normal: ArrayLike, offset: float) -> Strip:
    s = Strip(normal, offset)
    if s.normal.shape[0] != e.dim:
        raise InputError(f"strip normal has length {s.normal.shape[0]}, ellipsoid dimension is {e.dim}")
    return s


def fusion_case(e: Ellipsoid, normal: ArrayLike, offset: float) -> FusionCase:
    """Which configuration of Fig. 1.1 the ellipsoid and the strip form."""
    s = _as_strip(e, normal, offset)
    g = float(s.normal @ e.shape @ s.normal)
    r = math.sqrt(max(g, 0.0))
    eta = float(s.normal @ e.center)
    lo, hi = s.offset - 1.0, s.offset + 1.0
    if max(lo, eta - r) > min(hi, eta + r):
        return FusionCase.INCONSISTENT
    below, above = lo > eta - r, hi < eta + r
    if not below and not above:
        return FusionCase.NO_REDUCTION
    return FusionCase.CONSISTENT if below and above else FusionCase.PARTIAL


def consistency_measure(e: Ellipsoid, normal: ArrayLike, offset: float) -> float:
    """Eq. (29): ``CM = W_E / √(W_P W_M)`` ∈ [0, 1], widths along the strip normal (Fig. 1.2).

    W_P is the ellipsoid's width, W_M the strip's, W_E the width of their overlap (0 if disjoint).
    """
    s = _as_strip(e, normal, offset)
    g = float(s.normal @ e.shape @ s.normal)
    r = math.sqrt(max(g, 0.0))
    eta = float(s.normal @ e.center)
    w_e = max(min(s.offset + 1.0, eta + r) - max(s.offset - 1.0, eta - r), 0.0)
    if r == 0.0:
        return 1.0 if w_e >= 0.0 and abs(eta - s.offset) <= 1.0 else 0.0
    return min(w_e / math.sqrt(2.0 * r * 2.0), 1.0)


def logistic_weight(cm: ArrayLike, *, steepness: float = 10.0, midpoint: float = 0.5) -> FloatArray:
    """Eq. (30)'s factor ``1 / (1 + exp(−S (CM − M)))`` with S = 10, M = 0.5 (the midpoint)."""
    c = np.asarray(cm, dtype=np.float64)
    return np.asarray(1.0 / (1.0 + np.exp(-steepness * (c - midpoint))))


@dataclass(frozen=True, eq=False)
class StripFusion:
    """Result of `intersect_strip`. Falsy when the sets are inconsistent (Fig. 1.1 d).

    Attributes
    ----------
    ellipsoid : Ellipsoid
        The bound of ellipsoid ∩ strip (the input ellipsoid when inconsistent or no reduction).
    lam, lam_opt : float
        The λ used in eq. (24) and the optimal λ of the criterion (before weighting).
    case : FusionCase
    cm : float
        Consistency measure (29).
    reason : str
        Empty on success; why the fusion failed otherwise.
    """

    ellipsoid: Ellipsoid
    lam: float
    lam_opt: float
    case: FusionCase
    cm: float
    reason: str = ""

    def __bool__(self) -> bool:
        return self.case != FusionCase.INCONSISTENT

    # convenience: the result reads like the bounding ellipsoid it holds
    @property
    def center(self) -> FloatArray:
        return self.ellipsoid.center

    @property
    def shape(self) -> FloatArray:
        return self.ellipsoid.shape

    def contains(self, points: ArrayLike, *, tol: float = 1e-9) -> BoolArray:
        return self.ellipsoid.contains(points, tol=tol)

    def volume(self) -> float:
        return self.ellipsoid.volume()


class Criterion(StrEnum):
    """What λ of the strip intersection minimises (§4.3)."""

    VOLUME = "volume"  # the bound's volume, eq. (26)
    PROJECTION = "projection"  # the volume of its projection onto a subspace, eqs. (27)–(28)


class Weighting(StrEnum):
    """How λ_OPT is scaled by the consistency of ellipsoid and strip."""

    NONE = "none"  # the common scheme (Fig. 2 top)
    LOGISTIC = "logistic"  # eq. (30) of the consistency measure (29)


def intersect_strip(
    e: Ellipsoid,
    normal: ArrayLike,
    offset: float,
    *,
    criterion: Criterion | str = Criterion.VOLUME,
    axes: ArrayLike | None = None,
    weighting: Weighting | str = Weighting.NONE,
    steepness: float = 10.0,
    midpoint: float = 0.5,
    clip: bool = False,
    lam: float | None = None,
) -> StripFusion:
    """A bounding ellipsoid of ``e ∩ {z : |normalᵀ z − offset| ≤ 1}`` by eq. (24).

    Parameters
    ----------
    e : Ellipsoid
        The prediction set Ω^P (dimension n).
    normal : array_like, shape (n,)
        A of eq. (23).
    offset : float
        b of eq. (23).
    criterion : {"volume", "projection"}
        λ_OPT minimising the volume (eq. (26)) or the volume of the projection onto ``axes``
        (eqs. (27)–(28), derived from the appendix's eq. (34)).
    axes : array_like of int, optional
        The subspace for ``criterion="projection"`` (e.g. ``(0, 1)`` for x, y).
    weighting : {"none", "logistic"}
        "logistic" uses ``λ = λ_OPT / (1 + exp(−S (CM − M)))`` (eq. (30)) with the consistency
        measure CM of eq. (29).
    clip : bool
        Narrow the strip to its overlap with the ellipsoid's extent first (a tighter valid bound).
    lam : float, optional
        Use this λ ≥ 0 instead (every λ ≥ 0 gives a valid bound, eq. (25)).

    Returns
    -------
    StripFusion
        Falsy with a reason when the sets share no point. Case (a) returns ``e`` with λ = 0.
    """
    s = _as_strip(e, normal, offset)
    if criterion == "volume":
        crit = CRIT_VOLUME
        ax = np.arange(e.dim)
    elif criterion == "projection":
        crit = CRIT_PROJECTION
        if axes is None:
            raise InputError("intersect_strip: criterion='projection' needs axes")
        ax = np.unique(np.asarray(axes, dtype=np.intp).reshape(-1))
        if ax.size == 0 or ax[0] < 0 or ax[-1] >= e.dim:
            raise InputError(f"intersect_strip: axes {ax.tolist()} out of range for dimension {e.dim}")
    else:
        raise InputError(f"criterion must be 'volume' or 'projection', got {criterion!r}")
    if weighting not in tuple(Weighting):
        raise InputError(f"weighting must be 'none' or 'logistic', got {weighting!r}")
    if lam is not None and not (lam >= 0.0 and math.isfinite(lam)):
        raise InputError(f"intersect_strip: lam must be a finite number ≥ 0, got {lam}")
    if not e.is_valid():
        raise InputError("intersect_strip: the ellipsoid's shape matrix is not positive definite")
    c, p, lam_used, lam_opt, case, cm = strip_fusion(
        np.ascontiguousarray(e.center),
        np.ascontiguousarray(e.shape),
        np.ascontiguousarray(s.normal),
        s.offset,
        crit,
        np.ascontiguousarray(ax),
        WEIGHT_LOGISTIC if weighting == "logistic" else WEIGHT_NONE,
        float(steepness),
        float(midpoint),
        bool(clip),
        -1.0 if lam is None else float(lam),
    )
    fc = FusionCase(int(case))
    if fc == FusionCase.INCONSISTENT:
        return StripFusion(e, 0.0, 0.0, fc, 0.0, "inconsistent: the strip and the ellipsoid are disjoint")
    if fc == FusionCase.NO_REDUCTION:
        return StripFusion(e, 0.0, 0.0, fc, float(cm))
    return StripFusion(Ellipsoid(c, p), float(lam_used), float(lam_opt), fc, float(cm))
