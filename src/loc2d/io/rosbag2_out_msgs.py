"""ROS 2 messages built from loc2d's arrays (the message classes of a ``rosbags`` typestore).

The conventions a ROS 2 consumer (RViz, Foxglove, nav2) expects, in one place:

- Stamps: loc2d's float seconds become ``builtin_interfaces/Time`` (``sec``, ``nanosec``; `ros_time`)
  and the bag's integer nanoseconds (`stamp_ns`); a stamp before 1970 (negative) is an `InputError`.
- A planar pose ``[x, y, heading]`` is a 3-D pose with z = 0 and the rotation about z by ``heading``
  (`yaw_quaternion`, ``w ≥ 0``).
- ``PoseWithCovariance.covariance`` is 6×6 row-major over (x, y, z, rot x, rot y, rot z): the 3×3 pose
  covariance of (x, y, heading) fills rows/columns `POSE_SLOTS` = (0, 1, 5) and every other entry is
  0 (z, roll and pitch are not estimated: the convention of nav2's ``amcl``, which fills the same
  slots; `covariance_6x6`).
- Markers have an identity pose (unit quaternion), lifetime 0 (until replaced by the next marker with
  the same ``ns`` and ``id``) and RGBA colours in 0…1.
- ``OccupancyGrid.data`` is row-major starting with the cell at the origin (row 0 = lowest y), the
  layout `loc2d.maps.grid.OccupancyGrid` keeps, so the cells go out as they are.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.maps.grid import OccupancyGrid

__all__ = [
    "POSE_SLOTS",
    "RosMessages",
    "covariance_6x6",
    "ellipse_points",
    "pose7_array",
    "ros_time",
    "ros_times",
    "stamp_ns",
    "yaw_quaternion",
]

#: Rows/columns of (x, y, heading) in the 6×6 (x, y, z, rot x, rot y, rot z) pose covariance.
POSE_SLOTS = (0, 1, 5)

Rgba = tuple[float, float, float, float]


def ros_time(stamp: float) -> tuple[int, int]:
    """``(sec, nanosec)`` of a stamp [s] ≥ 0, nanoseconds rounded (0 ≤ nanosec < 10⁹)."""
    if not (math.isfinite(stamp) and stamp >= 0.0):
        raise InputError(f"stamp {stamp!r}: a ROS time needs a finite stamp >= 0 s")
    sec = math.floor(stamp)
    nsec = round((stamp - sec) * 1e9)  # the difference is exact in float64
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return int(sec), int(nsec)


def stamp_ns(stamp: float) -> int:
    """A stamp [s] as integer nanoseconds (a bag's message time), consistent with `ros_time`."""
    sec, nsec = ros_time(stamp)
    return sec * 1_000_000_000 + nsec


def ros_times(stamps: ArrayLike) -> tuple[IntArray, IntArray]:
    """`ros_time` of stamps (N,) [s] ≥ 0: ``sec`` (N,) and ``nanosec`` (N,) int64."""
    t = np.asarray(stamps, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(t) & (t >= 0.0)):
        bad = t[~(np.isfinite(t) & (t >= 0.0))][0]
        raise InputError(f"stamp {bad!r}: a ROS time needs a finite stamp >= 0 s")
    sec = np.floor(t)
    nsec = np.rint((t - sec) * 1e9).astype(np.int64)
    sec_i = sec.astype(np.int64) + (nsec >= 1_000_000_000)
    return sec_i, np.where(nsec >= 1_000_000_000, nsec - 1_000_000_000, nsec)


def pose7_array(poses: ArrayLike) -> FloatArray:
    """Planar poses (N, 3) as ROS poses (N, 7): position (x, y, 0) and the `yaw_quaternion`."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    half = 0.5 * np.remainder(p[:, 2] + np.pi, 2.0 * np.pi) - 0.5 * np.pi
    z = np.zeros(len(p))
    return np.stack([p[:, 0], p[:, 1], z, z, z, np.sin(half), np.cos(half)], axis=-1)


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of the rotation by ``yaw`` [rad] about z, with w ≥ 0 (the numbers
    `pose7_array` gives, to the last bit)."""
    q = pose7_array([[0.0, 0.0, yaw]])[0, 3:].tolist()
    return (q[0], q[1], q[2], q[3])


def ellipse_points(center: ArrayLike, shape: ArrayLike, n: int = 48) -> FloatArray:
    """(n + 1, 2) points around the ellipse ``{p : (p − c)ᵀ S⁻¹ (p − c) = 1}`` (centre (2,), shape S
    (2, 2) symmetric positive semi-definite), the first repeated last (a closed LINE_STRIP):
    c + L·(cos t, sin t) with S = L Lᵀ (eigen-decomposition, so a flat set gives a segment)."""
    c = np.asarray(center, dtype=np.float64).reshape(2)
    s = np.asarray(shape, dtype=np.float64).reshape(2, 2)
    w, v = np.linalg.eigh(0.5 * (s + s.T))
    t = np.linspace(0.0, 2.0 * np.pi, n + 1)
    t[-1] = 0.0
    unit = np.stack([np.cos(t), np.sin(t)], axis=-1)
    return np.asarray(c + unit @ (v * np.sqrt(np.maximum(w, 0.0))).T)


def covariance_6x6(cov: ArrayLike) -> FloatArray:
    """The (36,) row-major ROS pose covariance of a (3, 3) covariance of (x, y, heading).

    Entry ``[POSE_SLOTS[i], POSE_SLOTS[j]]`` of the 6×6 is ``cov[i, j]``; all others are 0.
    """
    c = np.asarray(cov, dtype=np.float64)
    if c.shape != (3, 3):
        raise InputError(f"pose covariance must be 3x3, got shape {c.shape}")
    out = np.zeros((6, 6))
    out[np.ix_(POSE_SLOTS, POSE_SLOTS)] = c
    return out.reshape(36)


class RosMessages:
    """Builds ROS 2 messages with the classes of a ``rosbags`` typestore (default ROS 2 Humble).

    Each method returns a message object; `serialize` turns it into CDR bytes.
    """

    def __init__(self, store: str = "ros2_humble") -> None:
        try:
            from rosbags.typesys import Stores, get_typestore
        except ImportError:  # pragma: no cover (rosbags is installed in the dev environment)
            raise InputError(
                "writing ROS 2 bags needs the 'rosbags' package: pip install 'loc2d[logs]'"
            ) from None
        try:
            self.typestore: Any = get_typestore(Stores(store))
        except ValueError:
            raise InputError(f"unknown rosbags type store {store!r}") from None
        t = self.typestore.types
        self._time, self._header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
        self._point, self._quat = t["geometry_msgs/msg/Point"], t["geometry_msgs/msg/Quaternion"]
        self._pose, self._vec = t["geometry_msgs/msg/Pose"], t["geometry_msgs/msg/Vector3"]
        self._types = t
        self._marker: Any = t["visualization_msgs/msg/Marker"]
        self._color = t["std_msgs/msg/ColorRGBA"]

    def msgtype(self, msg: Any) -> str:
        """The message's ROS type name, e.g. ``geometry_msgs/msg/PoseStamped``."""
        return str(msg.__msgtype__)

    def serialize(self, msg: Any) -> memoryview:
        """CDR bytes of ``msg`` (little endian)."""
        data: memoryview = self.typestore.serialize_cdr(msg, msg.__msgtype__)
        return data

    # -- small pieces ------------------------------------------------------------------------------
    def header(self, stamp: float, frame: str) -> Any:
        return self._header(self._time(*ros_time(stamp)), frame)

    def pose(self, pose: ArrayLike) -> Any:
        """``geometry_msgs/Pose`` of a planar pose ``[x, y, heading]``."""
        return self._pose7(pose7_array(pose)[0].tolist())

    def _pose7(self, p: list[float]) -> Any:
        return self._pose(self._point(p[0], p[1], p[2]), self._quat(p[3], p[4], p[5], p[6]))

    def _identity(self) -> Any:
        return self._pose(self._point(0.0, 0.0, 0.0), self._quat(0.0, 0.0, 0.0, 1.0))

    # -- messages ----------------------------------------------------------------------------------
    def pose_with_covariance(self, stamp: float, frame: str, pose: ArrayLike, cov: ArrayLike) -> Any:
        """``geometry_msgs/PoseWithCovarianceStamped``; ``cov`` (3, 3) over (x, y, heading)."""
        t = self._types
        pwc = t["geometry_msgs/msg/PoseWithCovariance"](self.pose(pose), covariance_6x6(cov))
        return t["geometry_msgs/msg/PoseWithCovarianceStamped"](self.header(stamp, frame), pwc)

    def transform(self, stamp: float, parent: str, child: str, pose: ArrayLike) -> Any:
        """``geometry_msgs/TransformStamped``: ``child``'s pose ``[x, y, heading]`` in ``parent``."""
        p = pose7_array(pose)[0].tolist()
        tf = self._types["geometry_msgs/msg/Transform"](self._vec(p[0], p[1], p[2]), self._quat(*p[3:]))
        return self._types["geometry_msgs/msg/TransformStamped"](self.header(stamp, parent), child, tf)

    def tf(self, transforms: Sequence[Any]) -> Any:
        """``tf2_msgs/TFMessage`` of `transform` messages."""
        return self._types["tf2_msgs/msg/TFMessage"](list(transforms))

    def path(self, stamp: float, frame: str, stamps: ArrayLike, poses: ArrayLike) -> Any:
        """``nav_msgs/Path`` of poses (N, 3) at ``stamps`` (N,), all in ``frame``."""
        ps = self._types["geometry_msgs/msg/PoseStamped"]
        st = np.asarray(stamps, dtype=np.float64).reshape(-1)
        pp = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        rows = pose7_array(pp).tolist()
        items = [ps(self.header(s, frame), self._pose7(p)) for s, p in zip(st.tolist(), rows, strict=True)]
        return self._types["nav_msgs/msg/Path"](self.header(stamp, frame), items)

    def marker(
        self,
        stamp: float,
        frame: str,
        *,
        ns: str,
        id: int,
        kind: str,
        points: ArrayLike = (),
        scale: tuple[float, float, float] = (0.05, 0.05, 0.05),
        color: Rgba = (1.0, 1.0, 1.0, 1.0),
        pose: ArrayLike | None = None,
        delete: bool = False,
    ) -> Any:
        """``visualization_msgs/Marker`` of type ``kind`` (``"LINE_LIST"``, ``"LINE_STRIP"``,
        ``"SPHERE_LIST"``, ...) with points (P, 2) at z = 0; ``delete`` removes marker ``(ns, id)``."""
        t = self._types
        m = self._marker
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        mesh = t["visualization_msgs/msg/MeshFile"]("", np.zeros(0, dtype=np.uint8))
        image = t["sensor_msgs/msg/CompressedImage"](
            self.header(stamp, frame), "", np.zeros(0, dtype=np.uint8)
        )
        return m(
            self.header(stamp, frame), ns, int(id), int(getattr(m, kind)), m.DELETE if delete else m.ADD,
            self._identity() if pose is None else self.pose(pose), self._vec(*scale), self._color(*color),
            t["builtin_interfaces/msg/Duration"](0, 0), False,
            [self._point(float(x), float(y), 0.0) for x, y in pts], [], "", image, [], "", "", mesh, False,
        )  # fmt: skip

    def marker_array(self, markers: Sequence[Any]) -> Any:
        return self._types["visualization_msgs/msg/MarkerArray"](list(markers))

    def occupancy_grid(self, stamp: float, frame: str, grid: OccupancyGrid) -> Any:
        """``nav_msgs/OccupancyGrid``: width = columns, height = rows, data row-major from row 0 (the
        row at the origin), values −1 / 0…100 as in `OccupancyGrid`."""
        t = self._types
        h, w = grid.shape
        info = t["nav_msgs/msg/MapMetaData"](
            self._time(*ros_time(stamp)), float(grid.resolution), int(w), int(h), self.pose(grid.origin)
        )
        data = np.ascontiguousarray(grid.cells, dtype=np.int8).reshape(-1)
        return t["nav_msgs/msg/OccupancyGrid"](self.header(stamp, frame), info, data)

    def laser_scan(
        self, stamp: float, frame: str, ranges: ArrayLike, angles: ArrayLike, max_range: float
    ) -> Any:
        """``sensor_msgs/LaserScan`` of ranges (n,) at evenly spaced beam angles (n,) [rad]: the
        increment is (last − first) / (n − 1); no-return beams (``inf`` or ≥ ``max_range``) are
        ``+inf`` (REP 117); no intensities."""
        r = np.asarray(ranges, dtype=np.float64).reshape(-1)
        a = np.asarray(angles, dtype=np.float64).reshape(-1)
        if r.shape != a.shape or r.size == 0:
            raise InputError(f"a scan needs as many ranges as angles (> 0), got {r.size} and {a.size}")
        inc = float(a[-1] - a[0]) / (a.size - 1) if a.size > 1 else 0.0
        out = np.where(r >= max_range, np.inf, r).astype(np.float32)
        return self._types["sensor_msgs/msg/LaserScan"](
            self.header(stamp, frame), float(a[0]), float(a[-1]), inc, 0.0, 0.0, 0.0, float(max_range),
            out, np.zeros(0, dtype=np.float32),
        )  # fmt: skip

    def diagnostics(
        self, stamp: float, name: str, level: int, message: str, values: Mapping[str, str]
    ) -> Any:
        """``diagnostic_msgs/DiagnosticArray`` with one status (``level`` 0 OK, 1 WARN, 2 ERROR)."""
        t = self._types
        kv = t["diagnostic_msgs/msg/KeyValue"]
        status = t["diagnostic_msgs/msg/DiagnosticStatus"](
            int(level), name, message, "", [kv(k, v) for k, v in values.items()]
        )
        return t["diagnostic_msgs/msg/DiagnosticArray"](self.header(stamp, ""), [status])
