"""Maps: line-segment maps (`LineMap`) and landmark maps with position bounds and walls (`LandmarkMap`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from loc2d._lazy import lazy_exports

if TYPE_CHECKING:
    from loc2d.maps.builtin import BUILTIN_LINE_MAPS as BUILTIN_LINE_MAPS
    from loc2d.maps.builtin import builtin_line_map as builtin_line_map
    from loc2d.maps.builtin import office_waypoints as office_waypoints
    from loc2d.maps.landmarks import BUILTIN_LANDMARK_MAPS as BUILTIN_LANDMARK_MAPS
    from loc2d.maps.landmarks import LandmarkMap as LandmarkMap
    from loc2d.maps.landmarks import builtin_landmark_map as builtin_landmark_map
    from loc2d.maps.landmarks import hanebeck_course as hanebeck_course
    from loc2d.maps.linemap import (
        LineMap as LineMap,
    )

#: public name -> defining module (imported on first access)
_EXPORTS = {
    "BUILTIN_LANDMARK_MAPS": "landmarks",
    "BUILTIN_LINE_MAPS": "builtin",
    "LandmarkMap": "landmarks",
    "LineMap": "linemap",
    "builtin_landmark_map": "landmarks",
    "builtin_line_map": "builtin",
    "hanebeck_course": "landmarks",
    "office_waypoints": "builtin",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = [
    "BUILTIN_LANDMARK_MAPS",
    "BUILTIN_LINE_MAPS",
    "LandmarkMap",
    "LineMap",
    "builtin_landmark_map",
    "builtin_line_map",
    "hanebeck_course",
    "office_waypoints",
]
