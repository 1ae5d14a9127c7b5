"""Readers and writers: CARMEN logs, ROS bags (rosbags extra), MRCLAM, relations, TUM trajectories."""

from loc2d.io.records import OnError, ReadReport
from loc2d.io.tum import read_tum, write_tum

__all__ = ["OnError", "ReadReport", "read_tum", "write_tum"]
