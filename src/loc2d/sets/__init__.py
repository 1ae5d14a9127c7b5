"""Ellipsoidal set algebra (Hanebeck & Schmidt §4): ellipsoids, Minkowski-sum bounds, strips.

Public contract: `Ellipsoid(center, shape)`, `minkowski_sum_bound(a, b, size=...)` and
`intersect_strip(e, normal, offset, ...)` for the strip ``|normalᵀ z − offset| ≤ 1``.
"""

from loc2d.sets.ellipsoid import Ellipsoid, EllipsoidKind
from loc2d.sets.minkowski import SizeMeasure, minkowski_shape, minkowski_sum_bound, size_measure
from loc2d.sets.strips import (
    Criterion,
    FusionCase,
    Strip,
    StripFusion,
    Weighting,
    consistency_measure,
    fusion_case,
    intersect_strip,
    logistic_weight,
)

__all__ = [
    "Criterion",
    "Ellipsoid",
    "EllipsoidKind",
    "FusionCase",
    "SizeMeasure",
    "Strip",
    "StripFusion",
    "Weighting",
    "consistency_measure",
    "fusion_case",
    "intersect_strip",
    "logistic_weight",
    "minkowski_shape",
    "minkowski_sum_bound",
    "size_measure",
]
