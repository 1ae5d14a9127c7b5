"""Maps: line-segment maps (`LineMap`) and landmark maps with position bounds and walls (`LandmarkMap`)."""

from loc2d.maps.builtin import BUILTIN_LINE_MAPS, builtin_line_map, office_waypoints
from loc2d.maps.landmarks import BUILTIN_LANDMARK_MAPS, LandmarkMap, builtin_landmark_map, hanebeck_course
from loc2d.maps.linemap import LineMap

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
