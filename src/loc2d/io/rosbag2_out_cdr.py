"""Direct CDR encoding of the messages a localization bag writes once per scan.

A ROS 2 bag stores each message in CDR (OMG DDS-XTypes §7.4, "XCDR1", little endian, as ``rmw``
serializes): a 4-byte encapsulation header ``00 01 00 00``, then the fields in declaration order, each
primitive aligned to its size (at most 8) relative to the end of that header; a string is its length
with the terminating NUL (uint32) and the bytes with the NUL; a sequence its length (uint32) and the
elements. The per-scan messages (pose, TF, laser scan, matched-line marker, diagnostics) are encoded
here straight from arrays, without building message objects first: it is several times faster than
the generic serializer of ``rosbags``, whose output it equals byte for byte (checked in the tests for
every message type here).
"""

from __future__ import annotations

import struct
from collections.abc import Mapping

import numpy as np

from loc2d._typing import ArrayLike, FloatArray, IntArray

__all__ = [
    "CdrBuffer",
    "diagnostic_array",
    "laser_scan",
    "line_list_marker_array",
    "pose_with_covariance_rows",
    "pose_with_covariance_stamped",
    "tf_message",
    "tf_message_rows",
]

_HEADER = b"\x00\x01\x00\x00"
#: Encoded strings (length, bytes, NUL) by value: frame ids, names and keys repeat in every message.
_STRINGS: dict[str, bytes] = {}
_MAX_CACHED = 4096
_PADDED: dict[str, bytes] = {}
_TIME = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_ONE = _U32.pack(1)
_EMPTY_SEQ = _U32.pack(0)


class CdrBuffer:
    """A CDR message being written: aligned little-endian primitives, strings, sequences."""

    __slots__ = ("buf",)

    def __init__(self, start: bytes = _HEADER) -> None:
        """An empty message, or one continuing ``start`` (bytes of a message begun before, with its
        encapsulation header)."""
        self.buf = bytearray(start)

    def _align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf += b"\x00" * pad

    def u8(self, v: int) -> None:
        self.buf.append(v & 0xFF)

    def u32(self, v: int) -> None:
        self._align(4)
        self.buf += struct.pack("<I", v)

    def i32(self, v: int) -> None:
        self._align(4)
        self.buf += struct.pack("<i", v)

    def time(self, sec: int, nanosec: int) -> None:
        """``builtin_interfaces/Time`` or ``Duration``: int32 sec, uint32 nanosec."""
        self._align(4)
        self.buf += struct.pack("<iI", sec, nanosec)

    def string(self, s: str) -> None:
        body = _STRINGS.get(s)
        if body is None:
            data = s.encode()
            body = struct.pack("<I", len(data) + 1) + data + b"\x00"
            if len(_STRINGS) < _MAX_CACHED:
                _STRINGS[s] = body
        self._align(4)
        self.buf += body

    def raw(self, data: bytes) -> None:
        """Bytes encoded before (`encoded`), whose fields need at most 4-byte alignment, at a 4-byte
        aligned position."""
        self._align(4)
        self.buf += data

    def f64s(self, values: FloatArray) -> None:
        """Consecutive float64 fields (or a fixed array), e.g. a Pose's 7 numbers."""
        self._align(8)
        self.buf += np.ascontiguousarray(values, dtype="<f8").tobytes()

    def f32s(self, values: FloatArray) -> None:
        self._align(4)
        self.buf += np.ascontiguousarray(values, dtype="<f4").tobytes()

    def seq_len(self, n: int) -> None:
        self.u32(n)

    def header(self, sec: int, nanosec: int, frame: str) -> None:
        """``std_msgs/Header``."""
        self.time(sec, nanosec)
        self.string(frame)

    def bytes(self) -> bytes:
        return bytes(self.buf)


def pose_with_covariance_stamped(
    sec: int, nanosec: int, frame: str, pose7: FloatArray, cov36: FloatArray
) -> bytes:
    """``geometry_msgs/PoseWithCovarianceStamped``: ``pose7`` (7,) = position (3,), quaternion (x, y,
    z, w); ``cov36`` (36,) row-major."""
    b = CdrBuffer()
    b.header(sec, nanosec, frame)
    b.f64s(np.concatenate([pose7, cov36]))
    return b.bytes()


def tf_message(transforms: list[tuple[int, int, str, str, FloatArray]]) -> bytes:
    """``tf2_msgs/TFMessage`` of ``(sec, nanosec, parent, child, pose7)`` transforms (translation (3,),
    rotation quaternion (4,))."""
    b = CdrBuffer()
    b.seq_len(len(transforms))
    for sec, nsec, parent, child, pose7 in transforms:
        b.header(sec, nsec, parent)
        b.string(child)
        b.f64s(pose7)
    return b.bytes()


def _time_into(rows: np.ndarray, offset: int, sec: IntArray, nanosec: IntArray) -> None:
    """Write ``builtin_interfaces/Time`` (int32 sec, uint32 nanosec) at byte ``offset`` of each row."""
    n = rows.shape[0]
    rows[:, offset : offset + 4] = np.asarray(sec, dtype="<i4").view(np.uint8).reshape(n, 4)
    rows[:, offset + 4 : offset + 8] = np.asarray(nanosec, dtype="<u4").view(np.uint8).reshape(n, 4)


def _f64_into(rows: np.ndarray, offset: int, values: FloatArray) -> None:
    n = rows.shape[0]
    v = np.ascontiguousarray(values, dtype="<f8").reshape(n, -1)
    rows[:, offset : offset + 8 * v.shape[1]] = v.view(np.uint8)


def pose_with_covariance_rows(
    sec: IntArray, nanosec: IntArray, frame: str, pose7: FloatArray, cov36: FloatArray
) -> np.ndarray:
    """`pose_with_covariance_stamped` of N messages at once (one frame): (N, size) uint8, row k the
    bytes of message k (all of one size: the layout is fixed)."""
    b = CdrBuffer()
    b.header(0, 0, frame)
    b._align(8)
    start = len(b.buf)
    rows = np.tile(np.frombuffer(bytes(b.buf) + bytes(8 * 43), dtype=np.uint8), (len(sec), 1))
    _time_into(rows, len(_HEADER), sec, nanosec)
    _f64_into(rows, start, np.concatenate([pose7, cov36], axis=1))
    return rows


def tf_message_rows(
    sec: IntArray, nanosec: IntArray, transforms: list[tuple[str, str, FloatArray]]
) -> np.ndarray:
    """`tf_message` of N messages at once, each with the same ``(parent, child, pose7 (N, 7))``
    transforms, all stamped ``sec``, ``nanosec`` (N,): (N, size) uint8."""
    b = CdrBuffer()
    b.seq_len(len(transforms))
    spots = []
    for parent, child, _ in transforms:
        b._align(4)
        at = len(b.buf)
        b.header(0, 0, parent)
        b.string(child)
        b._align(8)
        spots.append((at, len(b.buf)))
        b.f64s(np.zeros(7))
    rows = np.tile(np.frombuffer(bytes(b.buf), dtype=np.uint8), (len(sec), 1))
    for (at, start), (_, _, pose7) in zip(spots, transforms, strict=True):
        _time_into(rows, at, sec, nanosec)
        _f64_into(rows, start, pose7)
    return rows


def laser_scan(sec: int, nanosec: int, frame: str, fields7: ArrayLike, ranges: ArrayLike) -> bytes:
    """``sensor_msgs/LaserScan``: ``fields7`` = angle_min, angle_max, angle_increment, time_increment,
    scan_time, range_min, range_max; ``ranges`` (n,) as float32; no intensities.

    Every field after the stamp needs 4-byte alignment at most, so the message is its parts joined.
    """
    r = np.ascontiguousarray(ranges, dtype="<f4")
    return b"".join(
        (_HEADER, _TIME.pack(sec, nanosec), _string_padded(frame), np.asarray(fields7, dtype="<f4").tobytes(),
         _U32.pack(r.shape[0]), r.tobytes(), _EMPTY_SEQ)
    )  # fmt: skip


def line_list_marker_array(
    sec: int,
    nanosec: int,
    frame: str,
    ns: str,
    marker_id: int,
    points: FloatArray,
    scale: tuple[float, float, float],
    color: tuple[float, float, float, float],
    *,
    delete: bool = False,
) -> bytes:
    """``visualization_msgs/MarkerArray`` of one LINE_LIST marker (type 5; action ADD 0 or DELETE 2)
    with identity pose, lifetime 0 and points (P, 2) at z = 0; the texture, UV, text and mesh fields
    empty."""
    key = (frame, ns, marker_id, delete, scale, color)
    cached = _MARKER_PREFIXES.get(key)
    if cached is None:
        pb = CdrBuffer()
        pb.seq_len(1)
        pb.header(0, 0, frame)  # the stamp goes to bytes 8:16
        pb.string(ns)
        pb.i32(marker_id)
        pb.i32(5)
        pb.i32(2 if delete else 0)
        pb.f64s(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, *scale]))
        pb.f32s(np.asarray(color))
        pb.time(0, 0)  # lifetime
        pb.u8(0)  # frame_locked
        pb._align(4)  # the points' count
        n_pad = -len(pb.buf) % 8  # (the count is 4 bytes, then the points align to 8 from byte 4)
        cached = (bytes(pb.buf[16:]), b"\x00" * n_pad)
        if len(_MARKER_PREFIXES) < _MAX_CACHED:
            _MARKER_PREFIXES[key] = cached
    rest, pad = cached
    p = np.asarray(points, dtype=np.float64)
    p = p.reshape(-1, p.shape[-1] if p.ndim > 1 else 2)
    if p.shape[1] == 2:
        p = np.column_stack([p, np.zeros(p.shape[0])])
    stamp = _TIME.pack(sec, nanosec)
    pts = (pad, np.ascontiguousarray(p, dtype="<f8").tobytes()) if p.shape[0] else ()
    return b"".join(
        (_HEADER, _ONE, stamp, rest, _U32.pack(p.shape[0]), *pts, _MARKER_MIDDLE, stamp, _marker_tail(frame))
    )


def _encoded(*parts: tuple[str, object]) -> bytes:
    """The bytes of fields that need at most 4-byte alignment, encoded from a 4-byte aligned start."""
    b = CdrBuffer()
    for kind, value in parts:
        getattr(b, kind)(value)
    return bytes(b.buf[len(_HEADER) :])


_MARKER_PREFIXES: dict[tuple[object, ...], tuple[bytes, bytes]] = {}
_DIAGNOSTIC_PREFIXES: dict[tuple[object, ...], bytes] = {}
_MARKER_MIDDLE = _encoded(("seq_len", 0), ("string", "")) + b"\x00" * 3  # colors, texture_resource, pad
_MARKER_TAILS: dict[str, bytes] = {}


def _marker_tail(frame: str) -> bytes:
    tail = _MARKER_TAILS.get(frame)
    if tail is None:
        tail = _encoded(
            ("string", frame), ("string", ""), ("seq_len", 0), ("seq_len", 0), ("string", ""),
            ("string", ""), ("string", ""), ("seq_len", 0), ("u8", 0),
        )  # fmt: skip
        if len(_MARKER_TAILS) < _MAX_CACHED:
            _MARKER_TAILS[frame] = tail
    return tail


def diagnostic_array(
    sec: int, nanosec: int, name: str, level: int, message: str, values: Mapping[str, str]
) -> bytes:
    """``diagnostic_msgs/DiagnosticArray`` with one status (header frame empty, no hardware id)."""
    key = (name, level, message, len(values))
    prefix = _DIAGNOSTIC_PREFIXES.get(key)
    if prefix is None:
        pb = CdrBuffer()
        pb.header(0, 0, "")  # the stamp goes to bytes 4:12
        pb.seq_len(1)
        pb.u8(level)
        pb.string(name)
        pb.string(message)
        pb.string("")
        pb.seq_len(len(values))
        prefix = bytes(pb.buf[12:])
        if len(_DIAGNOSTIC_PREFIXES) < _MAX_CACHED:
            _DIAGNOSTIC_PREFIXES[key] = prefix
    parts = [_HEADER, _TIME.pack(sec, nanosec), prefix]
    offset = 8 + len(prefix)  # from the end of the encapsulation header; a multiple of 4
    for k, v in values.items():
        for text in (k, v):
            pad = -offset % 4
            body = _STRINGS.get(text) or _string_body(text)
            parts.append(b"\x00" * pad + body if pad else body)
            offset += pad + len(body)
    return b"".join(parts)


def _string_body(s: str) -> bytes:
    """A string's CDR bytes: length with the NUL (uint32), the bytes, the NUL."""
    data = s.encode()
    return _U32.pack(len(data) + 1) + data + b"\x00"


def _string_padded(s: str) -> bytes:
    """A string's CDR bytes (length, bytes, NUL) padded to a multiple of 4, to follow a 4-aligned field."""
    body = _PADDED.get(s)
    if body is None:
        data = s.encode()
        body = _U32.pack(len(data) + 1) + data + b"\x00" * (1 + (-(len(data) + 1) % 4))
        if len(_PADDED) < _MAX_CACHED:
            _PADDED[s] = body
    return body
