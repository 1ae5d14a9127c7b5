"""A bearing-only MRCLAM run (`loc2d.experiments.mrclam`) as a ROS 2 bag for Foxglove and RViz.

Topics, in the ``map`` frame (the dataset's Vicon frame), stamped with the dataset's Unix stamps:

- ``/robotN/<estimator>/pose`` (``geometry_msgs/msg/PoseWithCovarianceStamped``): the estimate after
  the last bearing of each camera frame (the rows of ``robotN_<estimator>.tum``); the covariance is the
  EKF bank's (x, y, heading slots as in `loc2d.io.rosbag2_out_msgs`), zero for the other estimators;
- ``/robotN/set_membership/set`` (``visualization_msgs/msg/MarkerArray``): the bounding set after each
  frame as a LINE_STRIP ellipse, its projection on (x, y) (shape ``P[:2, :2]``), centred at the estimate
  (the set bounds the camera's pose: with ``--camera-offset`` the ring is the camera's set drawn at the
  robot's position);
- ``/robotN/<estimator>/status`` (``diagnostic_msgs/msg/DiagnosticArray``): the trackers' integrity
  after each frame, the row of ``robotN_<estimator>.status.csv`` (level 0 ``tracking``, 2 ``lost``, 1
  otherwise; the protection radius and σ as key-values);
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

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.io.rosbag2_out import BagSummary, BagWriter, Rosbag2Config, status_level
from loc2d.io.rosbag2_out_msgs import ellipse_points

__all__ = ["MrclamRun", "write_mrclam_bag"]


class _Estimator(Protocol):
    @property
    def name(self) -> str: ...
    @property
    def stamps(self) -> FloatArray: ...
    @property
    def poses(self) -> FloatArray: ...
    @property
    def covs(self) -> FloatArray | None: ...
    @property
    def set_shapes(self) -> FloatArray | None: ...
    def file_stem(self) -> str: ...
    def frame_rows(self) -> IntArray: ...
    def status_rows(
        self,
    ) -> Sequence[tuple[float, str, float, float, float, float, float, float, int, float]]: ...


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
    runs = [(r.robot, e) for r in result.robots for e in r.estimators if e.frame_rows().size]
    if not runs:
        raise InputError(f"{path}: the MRCLAM run has no estimates to write")
    first = min(float(e.stamps[0]) for _, e in runs)
    with BagWriter(path, config) as bag:
        m, frame = bag.messages, bag.config.frames.map
        lm = np.asarray(result.landmarks, dtype=np.float64).reshape(-1, 2)
        marker = m.marker(
            first, frame, ns="landmarks", id=0, kind="SPHERE_LIST", points=lm,
            scale=(0.15, 0.15, 0.15), color=(1.0, 0.6, 0.0, 1.0),
        )  # fmt: skip
        bag.write("/landmarks", first, m.marker_array([marker]), latched=True)
        for robot, est in runs:
            _write_estimator(bag, f"/robot{robot}/{est.file_stem()}", est)
    return bag.summary


def _write_estimator(bag: BagWriter, topic: str, est: _Estimator) -> None:
    """``pose`` (covariance: the bank's, else zero), ``set`` (the bounding set's x-y ellipse, when the
    estimator has one) after each frame, and ``path`` at the end."""
    m, frame = bag.messages, bag.config.frames.map
    rows = est.frame_rows()
    stamps, poses = est.stamps[rows], est.poses[rows]
    covs = np.zeros((len(rows), 3, 3)) if est.covs is None else est.covs[rows]
    for k, t in enumerate(stamps.tolist()):
        bag.write(f"{topic}/pose", t, m.pose_with_covariance(t, frame, poses[k], covs[k]))
        if est.set_shapes is not None:
            ring = ellipse_points(poses[k, :2], est.set_shapes[rows[k], :2, :2])
            mk = m.marker(t, frame, ns="set", id=0, kind="LINE_STRIP", points=ring, scale=(0.02, 0.0, 0.0),
                          color=(0.2, 0.4, 1.0, 1.0))  # fmt: skip
            bag.write(f"{topic}/set", t, m.marker_array([mk]))
    for t, st, _x, _y, _h, sxy, sh, prot, n, ex in est.status_rows():
        values = {"sigma_xy_m": f"{sxy:.6f}", "sigma_heading_deg": f"{sh:.6f}", "protection_m": f"{prot:.6f}",
                  "matched": str(n), "explained": f"{ex:.4f}"}  # fmt: skip
        bag.write(f"{topic}/status", t, m.diagnostics(t, est.name, status_level(st), st, values))
    last = float(stamps[-1])
    bag.write(f"{topic}/path", last, m.path(last, frame, stamps, poses))
