"""Ellipsoidal set algebra (Hanebeck & Schmidt §4): ellipsoids, Minkowski-sum bounds, strips.

Public contract: `Ellipsoid(center, shape)`, `minkowski_sum_bound(a, b, size=...)` and
`intersect_strip(e, normal, offset, ...)` for the strip ``|normalᵀ z − offset| ≤ 1``.
"""

from loc2d.sets.ellipsoid import Ellipsoid
from loc2d.sets.minkowski import minkowski_shape, minkowski_sum_bound, size_measure
from loc2d.sets.strips import (
    FusionCase,
    Strip,
    StripFusion,
    consistency_measure,
    fusion_case,
    intersect_strip,
    logistic_weight,
)

__all__ = [
    "Ellipsoid",
    "FusionCase",
    "Strip",
    "StripFusion",
    "consistency_measure",
    "fusion_case",
    "intersect_strip",
    "logistic_weight",
    "minkowski_shape",
    "minkowski_sum_bound",
    "size_measure",
]
