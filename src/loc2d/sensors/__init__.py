"""Sensors: laser scanner, goniometer, odometry — models, simulation, Jacobians.

``loc2d.sensors.lrf.simulate`` casts a laser scan; ``loc2d.sensors.goniometer.simulate_scan`` a bearing scan.
"""

from loc2d.sensors import goniometer, lrf, odometry
from loc2d.sensors.goniometer import BearingScan, Goniometer
from loc2d.sensors.lrf import LaserScanner, Scan
from loc2d.sensors.odometry import DiffDrive, PoseIncrement, WheelTick

__all__ = [
    "BearingScan",
    "DiffDrive",
    "Goniometer",
    "LaserScanner",
    "PoseIncrement",
    "Scan",
    "WheelTick",
    "goniometer",
    "lrf",
    "odometry",
]
