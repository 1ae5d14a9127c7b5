"""ROS 2 bags out: a localization run (or an MRCLAM run) as a bag that Foxglove and RViz open.

Written through ``rosbags`` (the ``logs`` extra) in MCAP storage with zstd-compressed chunks
(``sqlite3`` on request), one message at a time (beside the run's own arrays only the encoded pose and
TF rows of the run are held, about 0.5 kB a scan), into a hidden folder beside the target that replaces
it only when the bag is complete (`loc2d._files.atomic_dir`). Message conventions:
`loc2d.io.rosbag2_out_msgs`; the per-scan messages are encoded by `loc2d.io.rosbag2_out_cdr`.

A localization bag (`LocalizationBag`) holds, stamped with the scan stamps (those of
``trajectory.tum``), frames `BagFrames` (``map``, ``odom``, ``base_link``, ``base_laser``):

========================  ====================================  ================================
topic                     type                                  what
========================  ====================================  ================================
``/scan``                 ``sensor_msgs/msg/LaserScan``         each input scan, re-stamped
``/loc2d/pose``           ``geometry_msgs/msg/PoseWith…``       the estimate after each scan
``/tf``                   ``tf2_msgs/msg/TFMessage``            ``map → odom`` and ``odom → base_link``
``/tf_static``            ``tf2_msgs/msg/TFMessage``            ``base_link → base_laser``, once
``/loc2d/lines``          ``visualization_msgs/msg/MarkerArray``  matched map lines (LINE_LIST)
``/loc2d/status``         ``diagnostic_msgs/msg/DiagnosticArray``  the ``status.csv`` row
``/map``                  ``nav_msgs/msg/OccupancyGrid``        the line map rendered, once
``/loc2d/path``           ``nav_msgs/msg/Path``                 the whole trajectory, at the end
========================  ====================================  ================================

``map → odom`` is what a localizer publishes so that ``map → odom → base_link`` is the estimate while
odometry keeps publishing ``odom → base_link``: T_map_odom = T_map_base · T_odom_base⁻¹. ``/map`` and
``/tf_static`` are offered with transient-local durability (latched), as ``map_server`` and
``static_transform_publisher`` do. The input scans are written while the run reads them
(`LocalizationBag.observe` wraps the run's `LogSource`; reading the log twice would cost more than the
whole bag), everything else from the finished run (`LocalizationBag.write_run`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol

import numpy as np

from loc2d._files import atomic_dir
from loc2d._progress import Progress
from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.geometry.poses import compose_poses, inverse_pose
from loc2d.io import rosbag2_out_cdr as cdr
from loc2d.io.records import LaserRecord
from loc2d.io.rosbag2_out_msgs import POSE_SLOTS, RosMessages, pose7_array, ros_time, ros_times, stamp_ns
from loc2d.io.scanlog import LogSource, ScanStream
from loc2d.maps.grid import render_line_map
from loc2d.maps.linemap import LineMap

__all__ = [
    "BagFrames",
    "BagStorage",
    "BagSummary",
    "BagWriter",
    "LocalizationBag",
    "LocalizationTrack",
    "ObservedSource",
    "Rosbag2Config",
    "status_level",
]


_NS = 1_000_000_000
#: The colour (RGBA) of the matched-line markers, and the name of the localizer's DiagnosticStatus.
LINE_COLOR = (0.1, 0.8, 0.2, 1.0)
STATUS_NAME = "loc2d: localizer"


class BagStorage(StrEnum):
    """The bag's storage plugin."""

    MCAP = "mcap"
    SQLITE3 = "sqlite3"


@dataclass(frozen=True)
class BagFrames:
    """The TF frame names (REP 105): world, odometry, robot and laser frames."""

    map: str = "map"
    odom: str = "odom"
    base: str = "base_link"
    laser: str = "base_laser"


@dataclass(frozen=True)
class Rosbag2Config:
    """How a ROS 2 bag is written.

    Attributes
    ----------
    storage : MCAP (default) or sqlite3 (``--rosbag2-storage``)
    version : rosbag2 metadata version (8: the oldest ``rosbags`` writes, read by Iron and later)
    store : the ``rosbags`` type store whose message definitions go into the bag
    frames : TF frame names
    grid_resolution, grid_margin : cell size and margin [m] of the ``/map`` grid rendered from the line map
    line_width : width [m] of the matched-line markers
    mounting_pose : (3,) the laser in the robot frame (``base_link → base_laser`` on ``/tf_static``)
    compress : zstd-compress the MCAP file's chunks (readers decompress them transparently; about 3×
        smaller for laser scans); not for sqlite3
    """

    storage: BagStorage = BagStorage.MCAP
    version: int = 8
    store: str = "ros2_humble"
    frames: BagFrames = field(default_factory=BagFrames)
    grid_resolution: float = 0.05
    grid_margin: float = 1.0
    line_width: float = 0.05
    mounting_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    compress: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "storage", _storage(self.storage))
        if self.version not in (8, 9):
            raise InputError(f"rosbag2 version must be 8 or 9, got {self.version!r}")
        for name in ("grid_resolution", "grid_margin", "line_width"):
            v = getattr(self, name)
            if not (math.isfinite(v) and (v > 0 or (name == "grid_margin" and v == 0))):
                raise InputError(f"rosbag2 {name} must be a positive number, got {v!r}")
        if len(self.mounting_pose) != 3 or not all(math.isfinite(v) for v in self.mounting_pose):
            raise InputError("rosbag2 mounting_pose must be 3 finite numbers (x, y, heading)")


def _storage(value: BagStorage | str) -> BagStorage:
    try:
        return BagStorage(value)
    except ValueError:
        raise InputError(f"--rosbag2-storage must be 'mcap' or 'sqlite3', got {value!r}") from None


@dataclass(frozen=True)
class BagSummary:
    """What a finished bag holds: messages per topic, its size [bytes], the time spent writing [s]."""

    path: Path
    counts: dict[str, int]
    size_bytes: int
    seconds: float

    def summary(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "messages": dict(self.counts),
            "size_bytes": self.size_bytes,
            "write_seconds": self.seconds,
        }

    def line(self) -> str:
        n = sum(self.counts.values())
        return f"{self.path}: {n} messages, {self.size_bytes / 1e6:.1f} MB, written in {self.seconds:.2f} s"


def _latched() -> Any:
    """Transient-local, reliable, keep-last-1 QoS: a late subscriber still gets the message."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(0, 0)
    return Qos(
        QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
        zero, zero, QosLiveliness.AUTOMATIC, zero, False,
    )  # fmt: skip


def _check_target(path: Path) -> None:
    """Refuse to replace anything but a ROS 2 bag folder (``metadata.yaml``) or an empty folder."""
    if path.is_file():
        raise InputError(f"{path}: is a file; --rosbag2 needs a folder path")
    if path.is_dir() and any(path.iterdir()) and not (path / "metadata.yaml").is_file():
        raise InputError(f"{path}: exists and is not a ROS 2 bag folder; not overwriting it")


class BagWriter:
    """A ROS 2 bag being written (a context manager): `write` registers each topic on first use.

    On a clean exit the bag is closed and moved to ``path``; on an exception nothing is left behind.
    ``seconds`` adds up the time spent in this writer's methods.
    """

    def __init__(self, path: str | Path, config: Rosbag2Config | None = None) -> None:
        self.path = Path(path)
        self.config = config or Rosbag2Config()
        self.messages = RosMessages(self.config.store)
        self.counts: dict[str, int] = {}
        self.seconds = 0.0
        self._summary: BagSummary | None = None
        self._stack = contextlib.ExitStack()
        self._writer: Any = None
        self._connections: dict[str, Any] = {}

    def __enter__(self) -> BagWriter:
        from rosbags.rosbag2 import StoragePlugin, Writer

        t0 = time.perf_counter()
        _check_target(self.path)
        tmp = self._stack.enter_context(atomic_dir(self.path))
        plugin = StoragePlugin.MCAP if self.config.storage is BagStorage.MCAP else StoragePlugin.SQLITE3
        try:
            writer = Writer(tmp, version=self.config.version, storage_plugin=plugin)  # type: ignore[arg-type]
            if self.config.compress and self.config.storage is BagStorage.MCAP:
                from rosbags.rosbag2 import CompressionFormat, CompressionMode

                writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            writer.open()
        except BaseException as exc:
            self._stack.__exit__(type(exc), exc, exc.__traceback__)  # removes the temporary folder
            raise
        self._writer = writer
        self.seconds += time.perf_counter() - t0
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        t0 = time.perf_counter()
        writer, self._writer = self._writer, None
        if kind is None:
            writer.close()
        else:
            with contextlib.suppress(Exception):
                writer.close()
        self._stack.__exit__(kind, exc, tb)  # renames the folder into place, or removes it
        self.seconds += time.perf_counter() - t0
        if kind is None:
            size = sum(p.stat().st_size for p in self.path.iterdir() if p.is_file())
            self._summary = BagSummary(self.path, dict(self.counts), size, self.seconds)

    @property
    def summary(self) -> BagSummary:
        """What the bag holds, once the ``with`` block has ended without an error."""
        if self._summary is None:
            raise InputError(f"{self.path}: the bag is not complete")
        return self._summary

    def write(self, topic: str, stamp: float, msg: Any, *, latched: bool = False) -> None:
        """Serialize ``msg`` and write it on ``topic`` at the bag time ``stamp`` [s]."""
        self.write_cdr(
            topic, self.messages.msgtype(msg), stamp_ns(stamp), self.messages.serialize(msg), latched
        )

    def write_cdr(
        self, topic: str, msgtype: str, time_ns: int, data: bytes | memoryview, latched: bool = False
    ) -> None:
        """Write an already serialized (CDR) message of type ``msgtype`` at ``time_ns`` [ns]."""
        if self._writer is None:
            raise InputError(f"{self.path}: the bag is not open (use BagWriter in a with block)")
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(
                topic,
                msgtype,
                typestore=self.messages.typestore,
                offered_qos_profiles=[_latched()] if latched else [],
            )
            self._connections[topic] = conn
            self.counts[topic] = 0
        self._writer.write(conn, time_ns, data)
        self.counts[topic] += 1


class LocalizationTrack(Protocol):
    """What a localization bag is written from (`loc2d.experiments.logs.LocalizationRun` is one):
    per scan k of N, the stamp, pose (3,) and covariance (3, 3) in the map, the odometry pose (3,),
    extracted and matched line counts, the status word, protection radius [m], explained share,
    whether it has a pose, and the map segments matched (`matched_segments`)."""

    @property
    def stamps(self) -> FloatArray: ...
    @property
    def poses(self) -> FloatArray: ...
    @property
    def covs(self) -> FloatArray: ...
    @property
    def odometry(self) -> FloatArray: ...
    @property
    def n_lines(self) -> IntArray: ...
    @property
    def n_matched(self) -> IntArray: ...
    @property
    def sigma_position(self) -> FloatArray: ...
    @property
    def statuses(self) -> np.ndarray: ...
    @property
    def protection(self) -> FloatArray | None: ...
    @property
    def explained(self) -> FloatArray | None: ...
    @property
    def has_pose(self) -> np.ndarray | None: ...

    def matched_segments(self, k: int) -> IntArray: ...


def status_level(status: str) -> int:
    """The ``DiagnosticStatus`` level of an integrity status: 0 OK (``tracking``), 2 ERROR (``lost``),
    1 WARN otherwise (``initializing``, ``degraded``, ``ambiguous``)."""
    return {"tracking": 0, "lost": 2}.get(status, 1)


@dataclass(frozen=True)
class ObservedSource(LogSource):
    """A `LogSource` that hands every record to ``on_scan`` as the consumer takes it (before the
    consumer processes it): a second reader of the scans without a second pass over the log."""

    on_scan: Callable[[LaserRecord], None] | None = None

    def open(self, progress: Progress | None = None) -> contextlib.AbstractContextManager[ScanStream]:
        return self._observed(progress)

    @contextlib.contextmanager
    def _observed(self, progress: Progress | None) -> Iterator[ScanStream]:
        with LogSource.open(self, progress) as stream:
            yield ScanStream(
                stream.source, stream.kind, stream.report, stream.n_scans, self._tee(iter(stream)),
                stream.stamps, stream.odometry,
            )  # fmt: skip

    def _tee(self, records: Iterator[LaserRecord]) -> Iterator[LaserRecord]:
        for rec in records:
            if self.on_scan is not None:
                self.on_scan(rec)
            yield rec


class LocalizationBag(BagWriter):
    """The bag of a line-EKF localization run (the topics in the module docstring).

    Use: ``with LocalizationBag(out) as bag:`` run the localizer on ``bag.observe(source)`` (its scans go
    to ``/scan`` as they are read, or call `scan` per record), then ``bag.write_run(run, line_map)``.
    """

    def scan(self, rec: LaserRecord) -> None:
        """Write one input scan on ``/scan`` (frame ``base_laser``, stamped as the run stamps it)."""
        t0 = time.perf_counter()
        a = rec.angles
        if a.size < 1 or rec.ranges.shape != a.shape:
            raise InputError(f"scan at {rec.stamp}: needs as many ranges as beam angles (> 0)")
        first, last = float(a[0]), float(a[-1])
        inc = (last - first) / (a.size - 1) if a.size > 1 else 0.0
        fields = (first, last, inc, 0.0, 0.0, 0.0, rec.max_range)
        ranges = rec.ranges.astype(np.float32)
        ranges[rec.ranges >= rec.max_range] = np.inf
        sec, nsec = ros_time(rec.stamp)
        data = cdr.laser_scan(sec, nsec, self.config.frames.laser, fields, ranges)
        self.write_cdr("/scan", "sensor_msgs/msg/LaserScan", sec * _NS + nsec, data)
        self.seconds += time.perf_counter() - t0

    def observe(self, source: LogSource) -> ObservedSource:
        """``source`` with every scan it yields written by `scan`."""
        values = {f.name: getattr(source, f.name) for f in dataclasses.fields(LogSource)}
        return ObservedSource(**values, on_scan=self.scan)

    def write_run(
        self,
        track: LocalizationTrack,
        line_map: LineMap,
        *,
        status: Sequence[str] | np.ndarray | None = None,
        protection: FloatArray | None = None,
        explained: FloatArray | None = None,
    ) -> None:
        """Write every topic but ``/scan`` from a finished run of N scans, as ``status.csv`` and
        ``trajectory.tum`` hold it: ``/loc2d/pose``, ``/tf`` and ``/loc2d/path`` for the scans with a
        pose (`track.has_pose`), ``/loc2d/lines`` and ``/loc2d/status`` for every scan.

        ``status`` (N,), ``protection`` (N,) [m] and ``explained`` (N,) override the run's
        (`track.statuses`, `track.protection`, `track.explained`; NaN explained: left empty).
        """
        t0 = time.perf_counter()
        n = len(track.stamps)
        if n == 0:
            raise InputError(f"{self.path}: the run has no scans to write")
        if protection is None:
            protection = getattr(track, "protection", None)
        prot = np.full(n, np.inf) if protection is None else np.asarray(protection, dtype=np.float64)
        states = [str(x) for x in (track.statuses if status is None else status)]
        if len(states) != n or prot.shape != (n,):
            raise InputError(f"status and protection need one entry per scan ({n})")
        has_pose = getattr(track, "has_pose", None)  # (a run without the field has a pose at every scan)
        self._has_pose = np.ones(n, dtype=bool) if has_pose is None else np.asarray(has_pose, dtype=bool)
        posed = np.flatnonzero(self._has_pose)
        sec, nsec = ros_times(track.stamps)
        self._write_static(float(np.min(track.stamps)), line_map)
        self._write_poses(track, posed, sec[posed], nsec[posed])
        self._write_lines(track, line_map, sec, nsec)
        if explained is None:
            explained = getattr(track, "explained", None)
        ex = np.full(n, np.nan) if explained is None else np.asarray(explained, dtype=np.float64)
        self._write_status(track, states, prot, ex, sec, nsec)
        if posed.size:
            order = posed[np.argsort(track.stamps[posed], kind="stable")]
            last = float(track.stamps[order[-1]])
            path = self.messages.path(last, self.config.frames.map, track.stamps[order], track.poses[order])
            self.write("/loc2d/path", last, path)
        self.seconds += time.perf_counter() - t0

    def _write_static(self, stamp: float, line_map: LineMap) -> None:
        m, fr, cfg = self.messages, self.config.frames, self.config
        laser = m.transform(stamp, fr.base, fr.laser, cfg.mounting_pose)
        self.write("/tf_static", stamp, m.tf([laser]), latched=True)
        grid = render_line_map(line_map, cfg.grid_resolution, margin=cfg.grid_margin)
        self.write("/map", stamp, m.occupancy_grid(stamp, fr.map, grid), latched=True)

    def _write_poses(self, track: LocalizationTrack, rows: IntArray, sec: IntArray, nsec: IntArray) -> None:
        """``/loc2d/pose`` and ``/tf`` (T_map_odom = T_map_base · T_odom_base⁻¹, and T_odom_base)."""
        fr = self.config.frames
        poses = np.asarray(track.poses, dtype=np.float64)[rows]
        odom = np.asarray(track.odometry, dtype=np.float64)[rows]
        pose7, odom7 = pose7_array(poses), pose7_array(odom)
        map_odom7 = pose7_array(compose_poses(poses, inverse_pose(odom)))
        cov = np.zeros((len(poses), 6, 6))
        cov[:, np.array(POSE_SLOTS)[:, None], np.array(POSE_SLOTS)] = np.asarray(track.covs)[rows]
        cov36 = cov.reshape(-1, 36)
        times = (sec * _NS + nsec).tolist()
        pose_rows = cdr.pose_with_covariance_rows(sec, nsec, fr.map, pose7, cov36)
        tf_rows = cdr.tf_message_rows(sec, nsec, [(fr.map, fr.odom, map_odom7), (fr.odom, fr.base, odom7)])
        for k, t in enumerate(times):
            self.write_cdr(
                "/loc2d/pose", "geometry_msgs/msg/PoseWithCovarianceStamped", t, pose_rows[k].tobytes()
            )
            self.write_cdr("/tf", "tf2_msgs/msg/TFMessage", t, tf_rows[k].tobytes())

    def _write_lines(self, track: LocalizationTrack, lm: LineMap, sec: IntArray, nsec: IntArray) -> None:
        """``/loc2d/lines``: the map segments scan k matched, one LINE_LIST marker (DELETE when none)."""
        frame, scale = self.config.frames.map, (self.config.line_width, 0.0, 0.0)
        ends = np.zeros((len(lm), 2, 3))  # the segments' end points at z = 0
        ends[:, :, :2] = lm.segments
        times = (sec * _NS + nsec).tolist()
        for k, (s, ns) in enumerate(zip(sec.tolist(), nsec.tolist(), strict=True)):
            ids = sorted({i for i in np.asarray(track.matched_segments(k)).tolist() if i >= 0})
            data = cdr.line_list_marker_array(
                s, ns, frame, "matched", 0, ends[ids].reshape(-1, 3), scale, LINE_COLOR, delete=not ids
            )
            self.write_cdr("/loc2d/lines", "visualization_msgs/msg/MarkerArray", times[k], data)

    def _write_status(
        self,
        track: LocalizationTrack,
        states: Sequence[str],
        prot: FloatArray,
        ex: FloatArray,
        sec: IntArray,
        nsec: IntArray,
    ) -> None:
        """``/loc2d/status``: the ``status.csv`` row of each scan as a DiagnosticStatus (the sigmas empty
        without a pose, ``explained`` empty where not computed)."""
        sig = np.asarray(track.sigma_position, dtype=np.float64).tolist()
        sh = np.degrees(np.sqrt(np.maximum(np.asarray(track.covs)[:, 2, 2], 0.0))).tolist()
        n_match = np.asarray(track.n_matched).tolist()
        explained = ex.tolist()
        has_pose = self._has_pose.tolist()
        pr, times = prot.tolist(), (sec * _NS + nsec).tolist()
        for k, (s, ns) in enumerate(zip(sec.tolist(), nsec.tolist(), strict=True)):
            ex = explained[k]
            values = {
                "sigma_xy_m": f"{sig[k]:.6f}" if has_pose[k] else "",
                "sigma_heading_deg": f"{sh[k]:.6f}" if has_pose[k] else "",
                "protection_m": f"{pr[k]:.6f}",
                "matched": str(n_match[k]),
                "explained": f"{ex:.4f}" if math.isfinite(ex) else "",
            }
            state = states[k]
            data = cdr.diagnostic_array(s, ns, STATUS_NAME, status_level(state), state, values)
            self.write_cdr("/loc2d/status", "diagnostic_msgs/msg/DiagnosticArray", times[k], data)
