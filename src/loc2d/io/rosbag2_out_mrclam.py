"""A bearing-only MRCLAM run (`loc2d.experiments.mrclam`) as a ROS 2 bag for Foxglove and RViz.

Topics, in the ``map`` frame (the dataset's Vicon frame), stamped with the dataset's Unix stamps:

- ``/robotN/<estimator>/pose`` (``geometry_msgs/msg/PoseWithCovarianceStamped``): the estimate after
  the last bearing of each camera frame (the rows of ``robotN_<estimator>.tum``); the covariance is all
  zeros: the run's result keeps no per-step covariance or bounding set;
- ``/robotN/<estimator>/path`` (``nav_msgs/msg/Path``): the whole trajectory, at its last stamp;
- ``/landmarks`` (``visualization_msgs/msg/MarkerArray``): the landmarks as one SPHERE_LIST marker, once,
  latched (transient local), at the first stamp.

Written as `loc2d.io.rosbag2_out.BagWriter` writes (MCAP, atomically).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from loc2d._typing import FloatArray
from loc2d.errors import InputError
from loc2d.io.rosbag2_out import BagSummary, BagWriter, Rosbag2Config

__all__ = ["MrclamRun", "write_mrclam_bag"]


class _Estimator(Protocol):
    @property
    def name(self) -> str: ...
    def file_stem(self) -> str: ...
    def trajectory(self) -> tuple[FloatArray, FloatArray]: ...


class _Robot(Protocol):
    @property
    def robot(self) -> int: ...
    @property
    def estimators(self) -> Sequence[_Estimator]: ...


class MrclamRun(Protocol):
    """What the bag is written from (`loc2d.experiments.mrclam_result.MrclamResult` is one): robots,
    each with estimators that give a trajectory (stamps (F,), poses (F, 3)), and the landmarks (M, 2)."""

    @property
    def robots(self) -> Sequence[_Robot]: ...
    @property
    def landmarks(self) -> FloatArray: ...


def write_mrclam_bag(path: str | Path, result: MrclamRun, config: Rosbag2Config | None = None) -> BagSummary:
    """Write the bag of an MRCLAM run to the folder ``path`` (replaced when complete); its summary."""
    tracks = [(r.robot, e.file_stem(), *e.trajectory()) for r in result.robots for e in r.estimators]
    tracks = [t for t in tracks if t[2].size]
    if not tracks:
        raise InputError(f"{path}: the MRCLAM run has no estimates to write")
    first = min(float(t[2][0]) for t in tracks)
    with BagWriter(path, config) as bag:
        m, frame = bag.messages, bag.config.frames.map
        lm = np.asarray(result.landmarks, dtype=np.float64).reshape(-1, 2)
        marker = m.marker(
            first, frame, ns="landmarks", id=0, kind="SPHERE_LIST", points=lm,
            scale=(0.15, 0.15, 0.15), color=(1.0, 0.6, 0.0, 1.0),
        )  # fmt: skip
        bag.write("/landmarks", first, m.marker_array([marker]), latched=True)
        for robot, stem, stamps, poses in tracks:
            topic = f"/robot{robot}/{stem}"
            zero = np.zeros((3, 3))
            for t, p in zip(stamps.tolist(), poses, strict=True):
                bag.write(f"{topic}/pose", t, m.pose_with_covariance(t, frame, p, zero))
            last = float(stamps[-1])
            bag.write(f"{topic}/path", last, m.path(last, frame, stamps, poses))
    return bag.summary
