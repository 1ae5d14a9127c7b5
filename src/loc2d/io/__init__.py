"""Readers and writers: CARMEN logs and ROS bags (one streaming scan reader, `open_scan_log`; bags need
the rosbags extra), MRCLAM, relations, line maps, TUM trajectories."""

from __future__ import annotations

from typing import TYPE_CHECKING

from loc2d._lazy import lazy_exports

if TYPE_CHECKING:
    from loc2d.io.records import OnError as OnError
    from loc2d.io.records import ReadReport as ReadReport
    from loc2d.io.scanlog import LogSource as LogSource
    from loc2d.io.scanlog import open_scan_log as open_scan_log
    from loc2d.io.tum import read_tum as read_tum
    from loc2d.io.tum import write_tum as write_tum

#: public name -> defining module (imported on first access)
_EXPORTS = {
    "OnError": "records",
    "ReadReport": "records",
    "LogSource": "scanlog",
    "open_scan_log": "scanlog",
    "read_tum": "tum",
    "write_tum": "tum",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = [
    "LogSource",
    "OnError",
    "ReadReport",
    "open_scan_log",
    "read_tum",
    "write_tum",
]
