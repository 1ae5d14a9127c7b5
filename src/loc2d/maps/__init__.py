"""Maps: line-segment maps and landmark maps."""

from loc2d.maps.linemap import LineMap

__all__ = ["LineMap"]
