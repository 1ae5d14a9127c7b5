"""One streaming reader for the scans of a log: CARMEN text logs (plain, gzip, bz2) and ROS 1/2 bags.

`open_scan_log` is a context manager yielding a `ScanStream`: an iterable of `LaserRecord` in time order,
each carrying the robot's odometry pose at the scan (``pose_odometry``) and, for CARMEN, the stored laser
pose (``pose_sensor``), plus the skip-and-count `ReadReport`. Nothing but the current record (and, for
bags, a per-message index of stamps) is held in memory, so a log of any length can be processed; reading
stops when the consumer stops (``max_scans``) or leaves the ``with`` block.

- CARMEN: records come in file order with the odometry stored in each laser record; a scan stamped before
  the previous one is kept (its place in the file is its time order) and counted in
  ``report.n_out_of_order``.
- Bags: a first pass reads only the serialized headers of the scans (``seq``, stamp: `raw_header`, no
  decoding) and decodes the (small) odometry messages; the scans' order is decided from that index
  (``header.seq`` for ROS 1, the stamp for ROS 2, or the recording order), the stamps of both streams are
  repaired in that order (`monotone_stamps`: in the Intel bag the stamps jump back and forth while ``seq``
  is right; the repaired stamps are counted as out of time order) and the odometry is interpolated at every
  scan (`interpolate_poses`). The second pass decodes the scans one at a time and yields them in the
  decided order (messages arriving early wait, serialized, until their turn). With ``max_scans`` the first
  pass stops after ``max_scans`` + `ORDER_MARGIN` scans and keeps their serialized bytes, so a short run
  reads only the start of the bag (ROS 1 bags are read chunk by chunk by `loc2d.io.ros1_chunks`,
  without loading the bag's whole message index first: ``--max-scans 1000`` reads 9.6 % of the
  Intel bag's bytes).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from loc2d._progress import Progress, track
from loc2d._typing import FloatArray
from loc2d.errors import InputError, LogFormatError
from loc2d.io.carmen import iter_carmen
from loc2d.io.records import (
    LaserRecord,
    OnError,
    ReadReport,
    as_on_error,
    interpolate_poses,
    monotone_stamps,
)

__all__ = [
    "BAG_SUFFIXES",
    "ORDER_MARGIN",
    "LogKind",
    "LogSource",
    "ScanStream",
    "detect_log_kind",
    "open_scan_log",
]

BAG_SUFFIXES = (".bag", ".db3", ".mcap")
#: Scans read beyond ``max_scans`` to decide the order of the first ``max_scans`` (a bag's messages are
#: recorded out of ``seq`` order by at most a few dozen in the logs seen).
ORDER_MARGIN = 256


class LogKind(StrEnum):
    """What kind of log a path is: ``auto`` decides by `detect_log_kind`."""

    AUTO = "auto"
    CARMEN = "carmen"
    BAG = "bag"


def detect_log_kind(path: str | Path) -> LogKind:
    """`LogKind.BAG` for a ROS bag (``.bag``/``.db3``/``.mcap`` file, or a folder), else CARMEN."""
    p = Path(path)
    if p.is_dir():
        return LogKind.BAG
    return LogKind.BAG if p.name.lower().endswith(BAG_SUFFIXES) else LogKind.CARMEN


@dataclass(eq=False)
class ScanStream:
    """The scans of an open log (iterate once) and what reading them found.

    Attributes
    ----------
    source : the log's path
    kind : CARMEN or BAG
    report : skip-and-count report, filled while iterating
    n_scans : how many scans the stream will yield at most, where known before reading (bags), else None
    stamps, odometry : (bags) the stamps (M,) and odometry poses (M, 3) of the indexed scans in the
        order they will come (before ``start``, ``stride`` and corrupt scans are dropped), known before
        reading;
        None for CARMEN logs
    """

    source: str
    kind: LogKind
    report: ReadReport
    n_scans: int | None
    _records: Iterator[LaserRecord] = field(repr=False)
    stamps: FloatArray | None = None
    odometry: FloatArray | None = None

    def __iter__(self) -> Iterator[LaserRecord]:
        return self._records


@contextlib.contextmanager
def open_scan_log(
    path: str | Path,
    *,
    kind: LogKind | str = LogKind.AUTO,
    on_error: OnError | str = OnError.SKIP,
    scan_topic: str | None = None,
    odom_topic: str | None = None,
    order: str = "auto",
    beam_angles: str = "message",
    max_range: float | None = None,
    max_scans: int | None = None,
    start: float = 0.0,
    stride: int = 1,
    progress: Progress | None = None,
) -> Iterator[ScanStream]:
    """Open a CARMEN log or a ROS bag and stream its scans in time order (see the module docstring).

    Parameters
    ----------
    path : a CARMEN log file, a ROS 1 ``.bag`` or a ROS 2 bag folder / file.
    kind : ``"auto"``, ``"carmen"`` or ``"bag"``.
    on_error : ``"skip"`` (count corrupt records) or ``"error"`` (raise `LogFormatError`).
    scan_topic, odom_topic : bag topic names; None picks the only topic of the type.
    order : bags: ``"seq"``, ``"stamp"``, ``"auto"`` (seq for ROS 1, stamp for ROS 2) or ``"bag"``
        (recording order).
    beam_angles : bags: ``"message"`` (``angle_min + i·angle_increment``) or ``"carmen"`` (CARMEN's rule,
        for bags converted from CARMEN logs).
    max_range : CARMEN FLASER readings at or above are "no return" (default: the log's PARAM).
    max_scans : stop after this many scans (None: all), counted after ``start`` and ``stride``.
    start : skip the scans of the first ``start`` seconds (from the first scan's stamp).
    stride : keep every ``stride``-th scan from the first after ``start`` (1: every scan); a corrupt
        scan that was skipped does not count.
    progress : reports the bags' index pass (the scans themselves are reported by the consumer).

    Raises `LogFormatError` for a missing file, a folder given as a CARMEN log, a file that is not a log
    of the kind, and (bags) a bag without scans or odometry.
    """
    p = Path(path)
    try:
        k = LogKind(kind)
    except ValueError:
        raise InputError(f"log kind must be 'auto', 'carmen' or 'bag', got {kind!r}") from None
    if k is LogKind.AUTO:
        k = detect_log_kind(p)
    if max_scans is not None and max_scans < 1:
        raise InputError(f"max_scans must be >= 1, got {max_scans}")
    if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
        raise InputError(f"stride must be an integer >= 1, got {stride!r}")
    if not (math.isfinite(start) and start >= 0):
        raise InputError(f"start must be a finite number of seconds >= 0, got {start}")
    policy = as_on_error(on_error)
    rep = ReadReport(str(p))
    if k is LogKind.CARMEN:
        records = _carmen_scans(p, policy, rep, max_range)
        yield ScanStream(str(p), k, rep, max_scans, _limit(records, max_scans, start, stride))
        return
    from loc2d.io.rosbag import open_bag

    reader = open_bag(p)
    try:
        bag = _BagScans(reader, p, policy, rep, scan_topic, odom_topic, order, beam_angles)
        bag.index(None if max_scans is None else max_scans * stride + ORDER_MARGIN, progress, start)
        m = bag.n_scans if max_scans is None else min(bag.n_scans, max_scans * stride)
        n = -(-bag.n_scans // stride) if max_scans is None else min(-(-bag.n_scans // stride), max_scans)
        yield ScanStream(
            str(p), k, rep, n, _limit(bag.scans(), max_scans, start, stride), bag.stamps[:m], bag.odometry[:m]
        )
    finally:
        reader.close()


def _limit(
    records: Iterator[LaserRecord], max_scans: int | None, start: float, stride: int = 1
) -> Iterator[LaserRecord]:
    first: float | None = None
    n = 0
    seen = 0
    for rec in records:
        if first is None:
            first = rec.stamp
        if start > 0 and rec.stamp - first < start:
            continue
        seen += 1
        if (seen - 1) % stride:
            continue
        yield rec
        n += 1
        if max_scans is not None and n >= max_scans:
            return


def _carmen_scans(
    path: Path, policy: OnError, report: ReadReport, max_range: float | None
) -> Iterator[LaserRecord]:
    if path.is_dir():
        raise LogFormatError(str(path), None, None, "is a folder, not a CARMEN log file")
    last = -math.inf
    for rec in iter_carmen(path, on_error=policy, report=report, max_range=max_range, odometry=False):
        if isinstance(rec, LaserRecord):
            if rec.stamp < last:
                report.n_out_of_order["laser"] += 1
            last = max(last, rec.stamp)
            yield rec


class _BagScans:
    """The two passes over a bag (see the module docstring)."""

    def __init__(
        self,
        reader: Any,
        path: Path,
        policy: OnError,
        report: ReadReport,
        scan_topic: str | None,
        odom_topic: str | None,
        order: str,
        beam_angles: str,
    ) -> None:
        from loc2d.io.rosbag import BEAM_ANGLE_RULES, ORDERS, BagTopic, pick_topic

        if order not in ORDERS:
            raise InputError(f"order must be one of {ORDERS}, got {order!r}")
        if beam_angles not in BEAM_ANGLE_RULES:
            raise InputError(f"beam_angles must be one of {BEAM_ANGLE_RULES}, got {beam_angles!r}")
        topics = [BagTopic(c.topic, c.msgtype, int(c.msgcount)) for c in reader.connections]
        from loc2d.io.rosbag import LASER_TYPES, ODOMETRY_TYPES

        scan_t = pick_topic(topics, scan_topic, LASER_TYPES, "LaserScan", path)
        odom_t = pick_topic(topics, odom_topic, ODOMETRY_TYPES, "Odometry", path)
        if scan_t is None:
            raise LogFormatError(str(path), None, None, "the bag has no laser scans (LaserScan topic)")
        if odom_t is None:
            raise LogFormatError(
                str(path), None, None, "the bag has no odometry: choose the topic with --odom-topic"
            )
        self.reader, self.path, self.policy, self.report = reader, path, policy, report
        self.scan_topic, self.odom_topic = scan_t, odom_t
        self.order, self.beam_angles = order, beam_angles
        self.ros2 = bool(getattr(reader, "is2", False))
        self.rank: dict[int, int] = {}  # arrival index of a scan -> its place in the decided order
        self.cached: list[bytes] | None = None
        self.odometry = np.zeros((0, 3))
        self.stamps = np.zeros(0)
        self.n_scans = 0

    def _key(self, seq: int | None, stamp: float, arrival: int) -> float:
        if self.order == "bag":
            return float(arrival)
        if self.order == "seq" or (self.order == "auto" and seq is not None):
            if seq is None:
                raise InputError(f"{self.path}: ROS 2 messages have no header.seq; use order 'stamp'")
            return float(seq)
        return stamp

    def index(self, scan_limit: int | None, progress: Progress | None = None, start: float = 0.0) -> None:
        """Pass 1: scan headers and odometry; the scans' order and the odometry at each scan.

        With ``scan_limit``, stop after that many scans stamped ``start`` seconds or more after the
        first (the serialized scans are kept for pass 2)."""
        from loc2d.io.rosbag import odometry_record, raw_header

        conns = [c for c in self.reader.connections if c.topic in (self.scan_topic, self.odom_topic)]
        s_key: list[float] = []
        s_stamp: list[float] = []
        s_arrival: list[int] = []
        o_key: list[float] = []
        o_stamp: list[float] = []
        o_pose: list[FloatArray] = []
        cached: list[bytes] = []
        n_arrived = 0
        n_odom = 0
        n_counted = 0
        total = sum(int(c.msgcount) for c in conns) if scan_limit is None else None
        messages = track(self.reader.messages(connections=conns), progress, total=total, desc="index bag")
        for conn, _t, raw in messages:
            if conn.topic == self.scan_topic:
                arrival = n_arrived
                n_arrived += 1
                head = raw_header(raw, self.ros2)
                if head is None:
                    where = f"{conn.topic}[{arrival}]"
                    self.report.handle(
                        LogFormatError(str(self.path), None, where, "truncated message"),
                        "bad message",
                        self.policy,
                    )
                    continue
                s_key.append(self._key(head[0], head[1], arrival))
                s_stamp.append(head[1])
                s_arrival.append(arrival)
                if scan_limit is not None:
                    cached.append(bytes(raw))
                    n_counted += head[1] - s_stamp[0] >= start
                    if n_counted >= scan_limit:
                        break
                continue
            index = n_odom
            n_odom += 1
            try:
                try:
                    msg = self.reader.deserialize(raw, conn.msgtype)
                except Exception as exc:  # a broken message: rosbags raises assorted errors
                    where = f"{conn.topic}[{index}]"
                    raise LogFormatError(str(self.path), None, where, f"cannot decode: {exc}") from None
                rec = odometry_record(msg, index, conn.topic, self.path)
            except LogFormatError as err:
                self.report.handle(err, "bad message", self.policy)
                continue
            o_key.append(self._key(rec.seq if hasattr(msg.header, "seq") else None, rec.stamp, index))
            o_stamp.append(rec.stamp)
            o_pose.append(rec.pose)
            self.report.n_read["odometry"] += 1
        if not s_arrival:
            raise LogFormatError(str(self.path), None, None, "the bag has no laser scans")
        if not o_stamp:
            raise LogFormatError(
                str(self.path), None, None, "the bag has no odometry: choose the topic with --odom-topic"
            )
        s_order = np.argsort(np.asarray(s_key), kind="stable")
        o_order = np.argsort(np.asarray(o_key), kind="stable")
        t_scan, s_glitch = monotone_stamps(np.asarray(s_stamp)[s_order])
        t_odom, o_glitch = monotone_stamps(np.asarray(o_stamp)[o_order])
        self.report.n_out_of_order["laser"] += int(np.count_nonzero(s_glitch))
        self.report.n_out_of_order["odometry"] += int(np.count_nonzero(o_glitch))
        self.odometry = interpolate_poses(t_odom, np.asarray(o_pose).reshape(-1, 3)[o_order], t_scan)
        self.stamps = np.asarray(s_stamp)[s_order]
        arrivals = np.asarray(s_arrival)[s_order]
        self.rank = {int(a): i for i, a in enumerate(arrivals)}
        if scan_limit is not None:
            self.cached = [cached[int(j)] for j in s_order]
        self.n_scans = len(arrivals)

    def _decode(self, raw: bytes | memoryview, msgtype: str, arrival: int, rank: int) -> LaserRecord | None:
        from loc2d.io.rosbag import laser_record

        try:
            try:
                msg = self.reader.deserialize(raw, msgtype)
            except Exception as exc:  # a broken message: rosbags raises assorted errors
                where = f"{self.scan_topic}[{arrival}]"
                raise LogFormatError(str(self.path), None, where, f"cannot decode: {exc}") from None
            rec = laser_record(
                msg, self.beam_angles, arrival, self.scan_topic, self.path, self.odometry[rank]
            )
        except LogFormatError as err:
            self.report.handle(err, "wrong beam count" if "beams" in str(err) else "bad message", self.policy)
            return None
        self.report.n_read["laser"] += 1
        return rec

    def scans(self) -> Iterator[LaserRecord]:
        """Pass 2: the scans decoded one at a time, in the decided order."""
        conn = next(c for c in self.reader.connections if c.topic == self.scan_topic)
        if self.cached is not None:
            inverse = {r: a for a, r in self.rank.items()}
            for rank, raw in enumerate(self.cached):
                rec = self._decode(raw, conn.msgtype, inverse[rank], rank)
                if rec is not None:
                    yield rec
            return
        waiting: dict[int, tuple[int, bytes]] = {}
        following = 0
        arrival = -1
        for c, _t, raw in self.reader.messages(connections=[conn]):
            arrival += 1
            if arrival not in self.rank:  # skipped in the first pass
                continue
            rank = self.rank[arrival]
            if rank != following:
                waiting[rank] = (arrival, bytes(raw))
                continue
            rec = self._decode(raw, c.msgtype, arrival, rank)
            following += 1
            if rec is not None:
                yield rec
            while following in waiting:
                a, r = waiting.pop(following)
                rec = self._decode(r, c.msgtype, a, following)
                following += 1
                if rec is not None:
                    yield rec


@dataclass(frozen=True)
class LogSource:
    """Where a pipeline's scans come from and how to read them (the arguments of `open_scan_log`).

    ``path`` is a CARMEN log or a ROS bag; the other fields are as in `open_scan_log` (``stride`` = k
    keeps every k-th scan).
    """

    path: str
    kind: LogKind = LogKind.AUTO
    on_error: OnError = OnError.SKIP
    scan_topic: str | None = None
    odom_topic: str | None = None
    order: str = "auto"
    beam_angles: str = "message"
    max_range: float | None = None
    max_scans: int | None = None
    start: float = 0.0
    stride: int = 1

    def open(self, progress: Progress | None = None) -> contextlib.AbstractContextManager[ScanStream]:
        """`open_scan_log` with these settings."""
        return open_scan_log(
            self.path,
            kind=self.kind,
            on_error=self.on_error,
            scan_topic=self.scan_topic,
            odom_topic=self.odom_topic,
            order=self.order,
            beam_angles=self.beam_angles,
            max_range=self.max_range,
            max_scans=self.max_scans,
            start=self.start,
            stride=self.stride,
            progress=progress,
        )
