"""Ellipsoidal set algebra (Hanebeck & Schmidt §4): ellipsoids, Minkowski-sum bounds, strips.

Public contract: `Ellipsoid(center, shape)`, `minkowski_sum_bound(a, b, size=...)` and
`intersect_strip(e, normal, offset, ...)` for the strip ``|normalᵀ z − offset| ≤ 1``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from loc2d._lazy import lazy_exports

if TYPE_CHECKING:
    from loc2d.sets.ellipsoid import Ellipsoid as Ellipsoid
    from loc2d.sets.ellipsoid import EllipsoidKind as EllipsoidKind
    from loc2d.sets.minkowski import SizeMeasure as SizeMeasure
    from loc2d.sets.minkowski import minkowski_shape as minkowski_shape
    from loc2d.sets.minkowski import minkowski_sum_bound as minkowski_sum_bound
    from loc2d.sets.minkowski import size_measure as size_measure
    from loc2d.sets.strips import Criterion as Criterion
    from loc2d.sets.strips import FusionCase as FusionCase
    from loc2d.sets.strips import Strip as Strip
    from loc2d.sets.strips import StripFusion as StripFusion
    from loc2d.sets.strips import Weighting as Weighting
    from loc2d.sets.strips import consistency_measure as consistency_measure
    from loc2d.sets.strips import fusion_case as fusion_case
    from loc2d.sets.strips import intersect_strip as intersect_strip
    from loc2d.sets.strips import logistic_weight as logistic_weight

#: public name -> defining module (imported on first access)
_EXPORTS = {
    "Criterion": "strips",
    "Ellipsoid": "ellipsoid",
    "EllipsoidKind": "ellipsoid",
    "FusionCase": "strips",
    "SizeMeasure": "minkowski",
    "Strip": "strips",
    "StripFusion": "strips",
    "Weighting": "strips",
    "consistency_measure": "strips",
    "fusion_case": "strips",
    "intersect_strip": "strips",
    "logistic_weight": "strips",
    "minkowski_shape": "minkowski",
    "minkowski_sum_bound": "minkowski",
    "size_measure": "minkowski",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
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
