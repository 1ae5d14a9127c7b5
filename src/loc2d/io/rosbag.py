"""ROS 1 and ROS 2 bags through the optional ``rosbags`` package: ``sensor_msgs/LaserScan`` and
``nav_msgs/Odometry`` topics chosen by name.

Install with ``pip install 'loc2d[logs]'``. This module opens bags, picks topics and turns messages into
records; `loc2d.io.scanlog.open_scan_log` streams a bag's scans in ``header.seq`` (ROS 1) or
``header.stamp`` order: in some logs the stamps are not monotonic in recording order while ``seq`` is
(``order="auto"`` uses ``seq`` where the messages carry one, i.e. ROS 1, and the stamp otherwise).

LaserScan ranges follow REP 117: NaN, ±inf and values outside ``[range_min, range_max]`` mean "no
return" and are kept as ``inf`` (the `Scan` convention). The beam angles come from the message
(``angle_min + i·angle_increment``) unless ``beam_angles="carmen"``, which applies CARMEN's rule for
logs converted from CARMEN (`loc2d.io.carmen.carmen_beam_angles`). A scan whose range count disagrees
with its angle fields by more than one beam, or whose message cannot be decoded, is corrupt: skipped and
counted (or raised, ``on_error="error"``).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from loc2d._typing import FloatArray
from loc2d.errors import InputError, Loc2dError, LogFormatError
from loc2d.io.carmen import carmen_beam_angles
from loc2d.io.records import LaserRecord, OdometryRecord
from loc2d.io.ros1_chunks import MAGIC as ROS1_MAGIC
from loc2d.io.ros1_chunks import Ros1Bag

__all__ = [
    "BagTopic",
    "bag_topics",
    "laser_record",
    "odometry_record",
    "open_bag",
    "pick_topic",
    "raw_header",
]

LASER_TYPES = ("sensor_msgs/msg/LaserScan", "sensor_msgs/LaserScan")
ODOMETRY_TYPES = ("nav_msgs/msg/Odometry", "nav_msgs/Odometry")
ORDERS = ("auto", "seq", "stamp", "bag")
BEAM_ANGLE_RULES = ("message", "carmen")


class MissingExtraError(Loc2dError):
    """An optional dependency is not installed."""


@dataclass(frozen=True)
class BagTopic:
    """A topic of a bag: name, message type and message count."""

    topic: str
    msgtype: str
    count: int


def _anyreader() -> Any:
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:  # pragma: no cover (rosbags is installed in the dev environment)
        raise MissingExtraError(
            "reading ROS bags needs the 'rosbags' package: pip install 'loc2d[logs]'"
        ) from None
    return AnyReader


#: The first bytes of a ROS 1 bag, an SQLite (ROS 2 ``.db3``) and an MCAP file.
_MAGIC = {b"#ROSBAG V2.0\n": "ROS 1", b"SQLite format 3\x00": "db3", b"\x89MCAP0\r\n": "mcap"}


def _check_bag_path(path: Path) -> None:
    """`LogFormatError` (one line, naming the file) when ``path`` cannot be a bag."""
    if not path.exists():
        raise LogFormatError(str(path), None, None, "no such file or folder")
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise LogFormatError(str(path), None, None, "is a folder without metadata.yaml: not a ROS 2 bag")
        return
    try:
        with path.open("rb") as fh:
            head = fh.read(16)
    except OSError as exc:
        raise LogFormatError(str(path), None, None, f"cannot open: {exc.strerror}") from None
    if not any(head.startswith(m) for m in _MAGIC):
        raise LogFormatError(
            str(path), None, None, "not a ROS bag (no ROS 1 bag, SQLite or MCAP header at the start)"
        )


def _ros1(path: Path) -> Ros1Bag:
    from rosbags.typesys import TypesysError

    try:
        return Ros1Bag(path)
    except TypesysError as exc:
        raise LogFormatError(str(path), None, None, f"not a readable ROS bag: {exc}") from None


def open_bag(path: Path) -> Any:
    """An opened bag reader: `loc2d.io.ros1_chunks.Ros1Bag` for a ROS 1 bag (it reads only the chunks
    iterated), a rosbags ``AnyReader`` for a ROS 2 bag folder or file. Both have ``connections``
    (``topic``, ``msgtype``, ``msgcount``), ``messages(connections=...)``, ``deserialize`` and
    ``close``. `LogFormatError` when the path does not exist or is not a bag, `MissingExtraError`
    without rosbags."""
    _check_bag_path(path)
    reader_cls = _anyreader()
    from rosbags.highlevel import AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    if path.is_file():
        with path.open("rb") as fh:
            ros1 = fh.read(len(ROS1_MAGIC)) == ROS1_MAGIC
        if ros1:
            return _ros1(path)

    try:
        reader = reader_cls([path], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        raise LogFormatError(str(path), None, None, f"not a readable ROS bag: {exc}") from None
    except Exception as exc:  # rosbags raises its own error types for broken bags
        if type(exc).__module__.startswith("rosbags"):
            raise LogFormatError(str(path), None, None, f"not a readable ROS bag: {exc}") from None
        raise
    return reader


def bag_topics(path: str | Path) -> list[BagTopic]:
    """The topics of a bag (or ROS 2 bag folder) with their types and counts."""
    reader = open_bag(Path(path))
    try:
        return [BagTopic(c.topic, c.msgtype, int(c.msgcount)) for c in reader.connections]
    finally:
        reader.close()


def pick_topic(
    topics: list[BagTopic], name: str | None, types: Sequence[str], what: str, path: Path
) -> str | None:
    """Resolve a topic name; ``""`` disables the kind, None picks the only topic of the type."""
    if name == "":
        return None
    candidates = sorted({t.topic for t in topics if t.msgtype in types})
    if name is None:
        if len(candidates) == 1:
            return candidates[0]
        if not candidates:
            return None
        raise InputError(f"{path}: several {what} topics {candidates}; choose one")
    known = {t.topic: t.msgtype for t in topics}
    if name not in known:
        raise InputError(f"{path}: no topic {name!r}; {what} topics: {candidates or 'none'}")
    if known[name] not in types:
        raise InputError(f"{path}: topic {name!r} is {known[name]}, not a {what} topic")
    return name


def raw_header(raw: bytes | memoryview, ros2: bool) -> tuple[int | None, float] | None:
    """``(seq, stamp)`` of a serialized stamped message without decoding it, None when too short.

    ROS 1 messages start with the ``std_msgs/Header`` fields ``uint32 seq, uint32 sec, uint32 nsec``
    (little endian); ROS 2 CDR messages with a 4-byte encapsulation header (its second byte 1 for little
    endian) and ``int32 sec, uint32 nanosec`` (no seq). The stamp is computed as `laser_record` does.
    """
    if ros2:
        if len(raw) < 12:
            return None
        end = "<" if raw[1] == 1 else ">"
        sec, nsec = struct.unpack_from(end + "iI", raw, 4)
        return None, float(sec) + 1e-9 * float(nsec)
    if len(raw) < 12:
        return None
    seq, sec, nsec = struct.unpack_from("<III", raw, 0)
    return int(seq), float(sec) + 1e-9 * float(nsec)


def _stamp(header: Any) -> float:
    st = header.stamp
    return float(st.sec) + 1e-9 * float(st.nanosec)


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), q.w * q.w + q.x * q.x - q.y * q.y - q.z * q.z)


def laser_record(
    msg: Any, rule: str, index: int, topic: str, path: Path, pose_odometry: FloatArray | None = None
) -> LaserRecord:
    """A decoded LaserScan as a `LaserRecord` (REP 117 no-returns as ``inf``); `LogFormatError` when its
    beam count disagrees with its angle fields or a field is not finite."""
    ranges = np.asarray(msg.ranges, dtype=np.float64).reshape(-1)
    n = ranges.shape[0]
    inc = float(msg.angle_increment)
    a0 = float(msg.angle_min)
    if n < 2:
        raise LogFormatError(str(path), None, f"{topic}[{index}].ranges", f"{n} beams")
    if not (math.isfinite(inc) and inc != 0 and math.isfinite(a0) and math.isfinite(float(msg.angle_max))):
        raise LogFormatError(str(path), None, f"{topic}[{index}].angle_increment", f"bad value {inc}")
    expected = round((float(msg.angle_max) - a0) / inc) + 1
    if abs(expected - n) > 1:
        raise LogFormatError(
            str(path), None, f"{topic}[{index}].ranges", f"{n} beams but the angle fields imply {expected}"
        )
    rmax = float(msg.range_max)
    rmin = float(msg.range_min)
    if not (math.isfinite(rmax) and rmax > 0):
        raise LogFormatError(str(path), None, f"{topic}[{index}].range_max", f"bad value {rmax}")
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(ranges) | (ranges >= rmax) | (ranges < rmin)
    ranges = np.where(bad, np.inf, ranges)
    angles = carmen_beam_angles(n) if rule == "carmen" else a0 + inc * np.arange(n, dtype=np.float64)
    return LaserRecord(
        stamp=_stamp(msg.header),
        ranges=ranges,
        angles=angles,
        max_range=rmax,
        pose_odometry=pose_odometry,
        seq=int(getattr(msg.header, "seq", index)),
        topic=topic,
    )


def odometry_record(msg: Any, index: int, topic: str, path: Path) -> OdometryRecord:
    """A decoded Odometry message as an `OdometryRecord`; `LogFormatError` when not finite."""
    pos = msg.pose.pose.position
    yaw = _yaw(msg.pose.pose.orientation)
    pose = np.array([pos.x, pos.y, yaw], dtype=np.float64)
    vel = np.array([msg.twist.twist.linear.x, msg.twist.twist.angular.z], dtype=np.float64)
    if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(vel))):
        raise LogFormatError(str(path), None, f"{topic}[{index}].pose", "not finite")
    return OdometryRecord(
        stamp=_stamp(msg.header),
        pose=pose,
        velocity=vel,
        seq=int(getattr(msg.header, "seq", index)),
        topic=topic,
    )
