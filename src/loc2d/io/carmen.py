"""CARMEN text logs (``.log``, ``.clf``; gzipped, bz2-compressed or plain): FLASER/RLASER, ROBOTLASER1, ODOM.

Record layouts (one message per line, whitespace separated):

- ``FLASER n r_1 … r_n x y θ odom_x odom_y odom_θ ipc_timestamp ipc_hostname logger_timestamp``
  (``RLASER`` likewise). The first pose is the laser's pose, the second the odometry pose.
  The beam angles are not stored: CARMEN's rule is ``-90° + i·res`` with res = 1° for 180/181 beams,
  0.5° for 360/361 beams and 0.25° for 400/401 beams (``-50°`` start); other counts are taken as a
  180° field of view, ``-90° + i·180°/(n − 1)`` (`carmen_beam_angles`).
- ``ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r_1 … r_n
  m rem_1 … rem_m laser_x laser_y laser_θ robot_x robot_y robot_θ tv rv fwd_safety side_safety
  turn_axis ipc_timestamp ipc_hostname logger_timestamp``; angles ``start_angle + i·resolution``.
- ``ODOM x y θ tv rv accel ipc_timestamp ipc_hostname logger_timestamp``.

Comment lines (``#``), blank lines and other message types (PARAM, NEFF, SYNC, TRUEPOS, …) are
ignored and counted in `ReadReport.n_ignored`. A record with a wrong token count, a non-numeric or
non-finite field or a negative range is corrupt: skipped and counted (``on_error="skip"``) or raised
as a `LogFormatError` naming the file, line and field (``on_error="error"``). A file with none of the
known records in its first lines, or with binary content, is not a CARMEN log: `LogFormatError`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from loc2d._typing import FloatArray
from loc2d.errors import InputError, LogFormatError
from loc2d.io.records import (
    LaserRecord,
    OdometryRecord,
    OnError,
    ReadReport,
    as_on_error,
    iter_lines,
    looks_binary,
)

__all__ = [
    "DEFAULT_MAX_RANGE",
    "CarmenLog",
    "carmen_beam_angles",
    "iter_carmen",
    "read_carmen",
]

#: Readings at or above this range [m] are "no return" unless the log's PARAM lines say otherwise.
DEFAULT_MAX_RANGE = 80.0
#: PARAM names that set the front laser's maximum range.
_MAX_RANGE_PARAMS = ("robot_front_laser_max", "laser_front_laser_max_range")
#: How many leading non-blank, non-comment lines may lack a CARMEN message name before the file is rejected.
_SNIFF_LINES = 3
_MESSAGE = re.compile(r"^[A-Z][A-Z0-9_]*$")
_FLASER_TAIL = 9  # 6 pose values, ipc_timestamp, hostname, logger_timestamp


def carmen_beam_angles(n_beams: int) -> FloatArray:
    """CARMEN's beam angles (n,) [rad] for an FLASER/RLASER scan of ``n_beams`` readings.

    ``-π/2 + i·res`` with res = π/180 for 180 or 181 beams, π/360 for 360 or 361, and
    ``-50° + i·0.25°`` for 400 or 401; any other count is spread over 180°: ``-π/2 + i·π/(n − 1)``.
    """
    if n_beams < 2:
        raise InputError(f"a laser scan needs at least 2 beams, got {n_beams}")
    i = np.arange(n_beams, dtype=np.float64)
    if n_beams in (180, 181):
        return -0.5 * math.pi + i * (math.pi / 180.0)
    if n_beams in (360, 361):
        return -0.5 * math.pi + i * (math.pi / 360.0)
    if n_beams in (400, 401):
        return math.radians(-50.0) + i * (math.pi / 720.0)
    return -0.5 * math.pi + i * (math.pi / (n_beams - 1))


class _BadFieldError(Exception):
    """A corrupt field: (field name, message, reason key)."""

    def __init__(self, field: str, message: str, reason: str) -> None:
        super().__init__(message)
        self.field = field
        self.message = message
        self.reason = reason


def _num(tokens: list[str], index: int, name: str) -> float:
    if index >= len(tokens):
        raise _BadFieldError(name, "missing (record truncated)", "truncated")
    try:
        v = float(tokens[index])
    except ValueError:
        raise _BadFieldError(name, f"not a number: {tokens[index][:20]!r}", "non-numeric field") from None
    if not math.isfinite(v):
        raise _BadFieldError(name, f"not finite: {tokens[index]!r}", "non-finite value")
    return v


def _count(tokens: list[str], index: int, name: str) -> int:
    if index >= len(tokens):
        raise _BadFieldError(name, "missing (record truncated)", "truncated")
    try:
        n = int(tokens[index])
    except ValueError:
        raise _BadFieldError(name, f"not an integer: {tokens[index][:20]!r}", "non-numeric field") from None
    if n < 0 or n > 100_000:
        raise _BadFieldError(name, f"implausible count {n}", "wrong beam count")
    return n


def _floats(tokens: list[str], start: int, n: int, name: str) -> FloatArray:
    if start + n > len(tokens):
        raise _BadFieldError(name, f"expected {n} values, found {max(0, len(tokens) - start)}", "truncated")
    try:
        arr = np.array(tokens[start : start + n], dtype=np.float64)
    except ValueError:
        for k, tok in enumerate(tokens[start : start + n]):
            try:
                float(tok)
            except ValueError:
                raise _BadFieldError(
                    f"{name}[{k}]", f"not a number: {tok[:20]!r}", "non-numeric field"
                ) from None
        raise  # pragma: no cover (numpy and float agree)
    if not np.all(np.isfinite(arr)):
        k = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise _BadFieldError(f"{name}[{k}]", f"not finite: {tokens[start + k]!r}", "non-finite value")
    return arr


def _ranges(tokens: list[str], start: int, n: int) -> FloatArray:
    r = _floats(tokens, start, n, "range")
    if np.any(r < 0):
        k = int(np.flatnonzero(r < 0)[0])
        raise _BadFieldError(f"range[{k}]", f"negative range {r[k]}", "negative range")
    return r


def _check_length(tokens: list[str], expected: int, what: str) -> None:
    if len(tokens) == expected:
        return
    if len(tokens) < expected:
        raise _BadFieldError(what, f"{len(tokens)} tokens, expected {expected}", "truncated")
    raise _BadFieldError(what, f"{len(tokens)} tokens, expected {expected}", "wrong beam count")


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _parse_flaser(tokens: list[str], max_range: float, seq: int, line: int) -> LaserRecord:
    n = _count(tokens, 1, "num_readings")
    if n < 2:
        raise _BadFieldError("num_readings", f"a scan needs at least 2 beams, got {n}", "wrong beam count")
    expected = 2 + n + _FLASER_TAIL
    if len(tokens) != expected or _is_number(tokens[expected - 2]):
        # a hostname that parses as a number means the beam count and the values disagree
        if len(tokens) < expected:
            _floats(tokens, 2, min(n, len(tokens) - 2), "range")  # name a bad range first if there is one
        raise _BadFieldError(
            "num_readings",
            f"declares {n} beams but the record has {len(tokens)} tokens (expected {expected})",
            "truncated" if len(tokens) < expected else "wrong beam count",
        )
    ranges = _ranges(tokens, 2, n)
    poses = _floats(tokens, 2 + n, 6, "pose")
    stamp = _num(tokens, 2 + n + 6, "ipc_timestamp")
    return LaserRecord(
        stamp=stamp,
        ranges=ranges,
        angles=carmen_beam_angles(n),
        max_range=max_range,
        pose_sensor=poses[:3].copy(),
        pose_odometry=poses[3:].copy(),
        seq=seq,
        line=line,
        topic=tokens[0],
    )


def _parse_robotlaser(tokens: list[str], seq: int, line: int) -> LaserRecord:
    head = _floats(tokens, 1, 7, "header")  # type start fov res max_range accuracy remission_mode
    start, res, max_range = head[1], head[3], head[4]
    n = _count(tokens, 8, "num_readings")
    if n < 2:
        raise _BadFieldError("num_readings", f"a scan needs at least 2 beams, got {n}", "wrong beam count")
    m = _count(tokens, 9 + n, "num_remissions")
    expected = 9 + n + 1 + m + 14
    _check_length(tokens, expected, "num_readings")
    if _is_number(tokens[expected - 2]):
        raise _BadFieldError("num_readings", "the beam count and the values disagree", "wrong beam count")
    if not (res > 0 and max_range > 0):
        raise _BadFieldError("angular_resolution", "resolution and max_range must be > 0", "bad value")
    ranges = _ranges(tokens, 9, n)
    tail = 9 + n + 1 + m
    poses = _floats(tokens, tail, 6, "pose")
    stamp = _num(tokens, tail + 11, "ipc_timestamp")
    return LaserRecord(
        stamp=stamp,
        ranges=ranges,
        angles=start + res * np.arange(n, dtype=np.float64),
        max_range=float(max_range),
        pose_sensor=poses[:3].copy(),
        pose_odometry=poses[3:].copy(),
        seq=seq,
        line=line,
        topic=tokens[0],
    )


def _parse_odom(tokens: list[str], seq: int, line: int) -> OdometryRecord:
    _check_length(tokens, 10, "record")
    vals = _floats(tokens, 1, 6, "odometry")
    stamp = _num(tokens, 7, "ipc_timestamp")
    return OdometryRecord(
        stamp=stamp, pose=vals[:3].copy(), velocity=vals[3:5].copy(), seq=seq, line=line, topic="ODOM"
    )


#: The record kinds read (others are counted as ignored).
_RECORDS = ("FLASER", "RLASER", "ROBOTLASER1", "ODOM")


def _param_max_range(tokens: list[str], current: float, fixed: bool) -> float:
    """The front laser's maximum range from a ``PARAM`` line, unless fixed by the caller."""
    if fixed or len(tokens) < 3 or tokens[1] not in _MAX_RANGE_PARAMS:
        return current
    try:
        value = float(tokens[2])
    except ValueError:
        return current
    return value if value > 0 and math.isfinite(value) else current


def _not_a_message(
    path: str, number: int, kind: str, rep: ReadReport, policy: OnError, sniffing: bool
) -> None:
    """A line that does not start with a message name: not a CARMEN log at all (while ``sniffing`` the
    first lines), else one corrupt record."""
    if sniffing:
        raise LogFormatError(path, number, None, f"not a CARMEN log (line starts with {kind[:20]!r})")
    rep.handle(
        LogFormatError(path, number, "message", f"not a CARMEN message: {kind[:20]!r}"),
        "not a record",
        policy,
    )


def iter_carmen(
    path: str | Path,
    *,
    on_error: OnError | str = OnError.SKIP,
    report: ReadReport | None = None,
    max_range: float | None = None,
    laser: bool = True,
    odometry: bool = True,
) -> Iterator[LaserRecord | OdometryRecord]:
    """Stream the laser and odometry records of a CARMEN log, in file order.

    Parameters
    ----------
    path : the log (plain, gzip or bz2 by content).
    on_error : ``"skip"`` (count corrupt records in ``report``) or ``"error"`` (raise `LogFormatError`).
    report : filled while streaming (counts by kind and by skip reason).
    max_range : FLASER readings ``>= max_range`` [m] are "no return"; default: the log's
        ``robot_front_laser_max`` PARAM, else `DEFAULT_MAX_RANGE`. ROBOTLASER1 records carry their own.
    laser, odometry : which record kinds to yield.

    Yields `LaserRecord` (``seq`` counts laser records) and `OdometryRecord` (``seq`` counts ODOM).
    """
    policy = as_on_error(on_error)
    rep = report if report is not None else ReadReport()
    rep.path = str(path)
    fixed_range = max_range is not None
    if fixed_range and not (max_range is not None and max_range > 0):
        raise InputError(f"max_range must be > 0, got {max_range}")
    current_max = float(max_range) if max_range is not None else DEFAULT_MAX_RANGE
    n_laser = 0
    n_odom = 0
    content_lines = 0
    seen_message = False
    for number, text in iter_lines(path):
        if looks_binary(text):
            raise LogFormatError(str(path), number, None, "binary content: not a CARMEN text log")
        stripped = text.strip()
        if not stripped or stripped.startswith("#"):
            rep.n_ignored += 1
            continue
        tokens = stripped.split()
        kind = tokens[0]
        content_lines += 1
        if not _MESSAGE.match(kind):
            _not_a_message(
                str(path),
                number,
                kind,
                rep,
                policy,
                sniffing=not seen_message and content_lines >= _SNIFF_LINES,
            )
            continue
        seen_message = True
        if kind == "PARAM":
            current_max = _param_max_range(tokens, current_max, fixed_range)
        if kind not in _RECORDS or not (laser if kind != "ODOM" else odometry):
            rep.n_ignored += 1 if kind not in _RECORDS else 0
            continue
        try:
            if kind == "ODOM":
                rec: LaserRecord | OdometryRecord = _parse_odom(tokens, n_odom, number)
                n_odom += 1
                rep.n_read["odometry"] += 1
            else:
                if kind == "ROBOTLASER1":
                    rec = _parse_robotlaser(tokens, n_laser, number)
                else:
                    rec = _parse_flaser(tokens, current_max, n_laser, number)
                n_laser += 1
                rep.n_read["laser"] += 1
        except _BadFieldError as bad:
            rep.handle(
                LogFormatError(str(path), number, f"{kind} {bad.field}", bad.message), bad.reason, policy
            )
            continue
        yield rec
    if not seen_message:
        raise LogFormatError(str(path), None, None, "not a CARMEN log (no CARMEN message lines)")


@dataclass(frozen=True, eq=False)
class CarmenLog:
    """A CARMEN log read into memory.

    Attributes
    ----------
    scans : tuple of LaserRecord
    odometry_stamps : ndarray, shape (K,)
    odometry_poses : ndarray, shape (K, 3)
    report : ReadReport
    """

    scans: tuple[LaserRecord, ...]
    odometry_stamps: FloatArray
    odometry_poses: FloatArray
    report: ReadReport

    @property
    def scan_stamps(self) -> FloatArray:
        return np.array([s.stamp for s in self.scans], dtype=np.float64)

    @property
    def scan_poses(self) -> FloatArray:
        """The laser poses stored in the scans, (N, 3) (NaN rows never occur: FLASER always has one)."""
        if not self.scans:
            return np.zeros((0, 3))
        return np.array([s.pose_sensor for s in self.scans], dtype=np.float64)


def read_carmen(
    path: str | Path,
    *,
    on_error: OnError | str = OnError.SKIP,
    max_range: float | None = None,
    laser: bool = True,
    odometry: bool = True,
) -> CarmenLog:
    """Read a whole CARMEN log (see `iter_carmen`); the report is in ``.report``."""
    rep = ReadReport(str(path))
    scans: list[LaserRecord] = []
    stamps: list[float] = []
    poses: list[FloatArray] = []
    for rec in iter_carmen(
        path, on_error=on_error, report=rep, max_range=max_range, laser=laser, odometry=odometry
    ):
        if isinstance(rec, LaserRecord):
            scans.append(rec)
        else:
            stamps.append(rec.stamp)
            poses.append(rec.pose)
    return CarmenLog(
        scans=tuple(scans),
        odometry_stamps=np.array(stamps, dtype=np.float64),
        odometry_poses=np.array(poses, dtype=np.float64).reshape(-1, 3),
        report=rep,
    )
