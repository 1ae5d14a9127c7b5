"""Record types shared by the log readers, and the skip-and-count policy for corrupt records.

Every reader streams its file (a log need not fit in memory) and yields these small frozen records.
A malformed record either raises `LogFormatError` naming the file, line and field
(``on_error="error"``) or is skipped and counted in a `ReadReport` (``on_error="skip"``, the default):
the report tells how many records were read, how many were skipped and why, and shows the first few.
"""

from __future__ import annotations

import bisect
import bz2
import gzip
import io
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import IO

import numpy as np

from loc2d._typing import ArrayLike, BoolArray, FloatArray
from loc2d.errors import InputError, LogFormatError

__all__ = [
    "LaserRecord",
    "OdometryRecord",
    "OnError",
    "ReadReport",
    "as_on_error",
    "interpolate_poses",
    "iter_lines",
    "monotone_stamps",
    "open_text",
]


class OnError(StrEnum):
    """What a reader does with a malformed record."""

    ERROR = "error"
    SKIP = "skip"


def as_on_error(value: OnError | str) -> OnError:
    """Validate an ``on_error`` policy given as an enum or its string value."""
    try:
        return OnError(value)
    except ValueError:
        raise InputError(f"on_error must be 'skip' or 'error', got {value!r}") from None


@dataclass
class ReadReport:
    """Counts of what a reader read and skipped (mutable: the reader fills it while streaming).

    Attributes
    ----------
    path : str
    n_read : Counter
        Records yielded, by kind (e.g. ``"laser"``, ``"odometry"``).
    n_skipped : Counter
        Records skipped, by reason.
    examples : list of str
        The first `max_examples` skip messages (``path:line: field ...: why``).
    n_ignored : int
        Lines of kinds the reader does not handle (comments, other message types): not errors.
    n_out_of_order : Counter
        Records stamped before an earlier one, by kind: kept in the log's order (CARMEN) or, for bags,
        with their stamps repaired (`monotone_stamps`); not errors, but worth knowing.
    """

    path: str = ""
    n_read: Counter[str] = field(default_factory=Counter)
    n_skipped: Counter[str] = field(default_factory=Counter)
    examples: list[str] = field(default_factory=list)
    n_ignored: int = 0
    n_out_of_order: Counter[str] = field(default_factory=Counter)
    max_examples: int = 5

    @property
    def total_read(self) -> int:
        return int(sum(self.n_read.values()))

    @property
    def total_skipped(self) -> int:
        return int(sum(self.n_skipped.values()))

    def skip(self, error: LogFormatError, reason: str) -> None:
        """Count one skipped record."""
        self.n_skipped[reason] += 1
        if len(self.examples) < self.max_examples:
            self.examples.append(str(error))

    def handle(self, error: LogFormatError, reason: str, policy: OnError) -> None:
        """Raise ``error`` under the ``error`` policy, else count it."""
        if policy is OnError.ERROR:
            raise error
        self.skip(error, reason)

    def summary(self) -> str:
        """One line: ``read 910 laser, 14541 odometry; skipped 3 (2 bad number, 1 truncated)``."""
        read = ", ".join(f"{n} {k}" for k, n in sorted(self.n_read.items())) or "nothing"
        text = f"{self.path}: read {read}"
        if self.total_skipped:
            why = ", ".join(f"{n} {k}" for k, n in sorted(self.n_skipped.items()))
            text += f"; skipped {self.total_skipped} corrupt record(s) ({why})"
        else:
            text += "; no corrupt records"
        if self.n_out_of_order:
            late = ", ".join(f"{n} {k}" for k, n in sorted(self.n_out_of_order.items()))
            text += f"; stamps out of time order: {late}"
        return text

    def to_dict(self) -> dict[str, object]:
        return {
            "path": self.path,
            "read": dict(self.n_read),
            "skipped": dict(self.n_skipped),
            "total_skipped": self.total_skipped,
            "examples": list(self.examples),
            "out_of_order": dict(self.n_out_of_order),
        }


@dataclass(frozen=True, eq=False)
class LaserRecord:
    """One laser scan as read from a log.

    Attributes
    ----------
    stamp : float
        Time [s] (the log's own time base).
    ranges : ndarray, shape (n,)
        Ranges [m] as recorded (no-return beams keep the recorded maximum value; see `no_return`).
    angles : ndarray, shape (n,)
        Beam angles [rad] in the sensor frame.
    max_range : float
        Readings ``>= max_range`` are "no return".
    pose_sensor : ndarray, shape (3,) or None
        The pose of the laser in the log's world frame when the log has one (CARMEN FLASER: x y θ).
    pose_odometry : ndarray, shape (3,) or None
        The robot's odometry pose at the scan when the log has one.
    seq : int
        Index of the record among the laser records of its source (file order, or ``header.seq``).
    line : int or None
        1-based line number in a text log.
    topic : str
        The message type (``FLASER``, ``ROBOTLASER1``) or the ROS topic it came from.
    """

    stamp: float
    ranges: FloatArray
    angles: FloatArray
    max_range: float
    pose_sensor: FloatArray | None = None
    pose_odometry: FloatArray | None = None
    seq: int = 0
    line: int | None = None
    topic: str = ""

    @property
    def no_return(self) -> np.ndarray:
        """Boolean mask (n,) of beams without a return."""
        return np.asarray(self.ranges >= self.max_range)

    def ranges_inf(self) -> FloatArray:
        """Ranges (n,) with no-return beams set to ``inf`` (the `Scan` convention)."""
        return np.where(self.no_return, np.inf, self.ranges)


@dataclass(frozen=True, eq=False)
class OdometryRecord:
    """One odometry reading.

    Attributes
    ----------
    stamp : float
    pose : ndarray, shape (3,)
        The integrated odometry pose ``[x, y, heading]`` in the odometry frame.
    velocity : ndarray, shape (2,)
        ``[v, ω]`` [m/s, rad/s] where the log has them (zeros otherwise).
    seq : int
    line : int or None
    topic : str
    """

    stamp: float
    pose: FloatArray
    velocity: FloatArray
    seq: int = 0
    line: int | None = None
    topic: str = ""


def _magic(path: Path) -> bytes:
    try:
        with path.open("rb") as fh:
            return fh.read(3)
    except OSError as exc:
        raise LogFormatError(str(path), None, None, f"cannot open: {exc.strerror}") from None


def open_text(path: str | Path) -> IO[str]:
    """Open a text log, transparently gunzipping (``1f 8b``) or bunzipping (``BZh``) by content.

    Raises `LogFormatError` for a missing/unreadable file.
    """
    p = Path(path)
    if p.is_dir():
        raise LogFormatError(str(p), None, None, "is a folder, not a log file")
    if not p.is_file():
        raise LogFormatError(str(p), None, None, "no such file")
    magic = _magic(p)
    if magic[:2] == b"\x1f\x8b":
        return io.TextIOWrapper(gzip.open(p, "rb"), encoding="utf-8", errors="replace")
    if magic == b"BZh":
        return io.TextIOWrapper(bz2.open(p, "rb"), encoding="utf-8", errors="replace")
    return p.open("r", encoding="utf-8", errors="replace")


def iter_lines(path: str | Path) -> Iterator[tuple[int, str]]:
    """Stream ``(line_number, text)`` pairs (1-based) of a possibly compressed text file.

    A truncated compressed stream ends the iteration with a `LogFormatError` naming the line.
    """
    number = 0
    with open_text(path) as fh:
        try:
            for number, text in enumerate(fh, start=1):
                yield number, text
        except (EOFError, OSError, gzip.BadGzipFile) as exc:
            raise LogFormatError(
                str(path), number + 1, None, f"compressed stream is corrupt: {exc}"
            ) from None


def looks_binary(text: str) -> bool:
    """True when a decoded line has NUL or replacement characters (a binary file read as text)."""
    return "\x00" in text or "\ufffd" in text


def monotone_stamps(stamps: ArrayLike) -> tuple[FloatArray, BoolArray]:
    """Repair stamps (n,) that should be non-decreasing in record order but have glitches.

    The longest non-decreasing subsequence is kept; every other stamp is replaced by linear
    interpolation (in record index) between its kept neighbours (held constant beyond the ends).
    Returns ``(repaired (n,), glitch (n,) bool)``. Used where a log's stamps jump back and forth while
    its record order (``header.seq``) is right.
    """
    t = np.asarray(stamps, dtype=np.float64).reshape(-1)
    n = t.shape[0]
    if n == 0:
        return t.copy(), np.zeros(0, dtype=bool)
    # patience sorting for the longest non-decreasing subsequence, O(n log n)
    tails: list[float] = []
    tail_idx: list[int] = []
    prev = np.full(n, -1, dtype=np.intp)
    for i in range(n):
        v = float(t[i])
        j = bisect.bisect_right(tails, v)
        if j == len(tails):
            tails.append(v)
            tail_idx.append(i)
        else:
            tails[j] = v
            tail_idx[j] = i
        prev[i] = tail_idx[j - 1] if j > 0 else -1
    keep = np.zeros(n, dtype=bool)
    k = tail_idx[-1]
    while k >= 0:
        keep[k] = True
        k = int(prev[k])
    idx = np.arange(n, dtype=np.float64)
    repaired = np.interp(idx, idx[keep], t[keep])
    return repaired, ~keep


def interpolate_poses(stamps: ArrayLike, poses: ArrayLike, query: ArrayLike) -> FloatArray:
    """Poses (K, 3) at ``query`` (K,) by linear interpolation of ``poses`` (n, 3) at sorted ``stamps`` (n,).

    Headings are unwrapped before and wrapped after; queries outside the stamps take the end poses.
    """
    t = np.asarray(stamps, dtype=np.float64).reshape(-1)
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(query, dtype=np.float64).reshape(-1)
    if t.shape[0] != p.shape[0] or t.shape[0] == 0:
        raise InputError(f"stamps ({t.shape[0]}) and poses ({p.shape[0]}) must be non-empty and match")
    if np.any(np.diff(t) < 0):
        raise InputError(
            "interpolate_poses: stamps must be non-decreasing (repair them with monotone_stamps)"
        )
    th = np.unwrap(p[:, 2])
    out = np.stack([np.interp(q, t, p[:, 0]), np.interp(q, t, p[:, 1]), np.interp(q, t, th)], axis=-1)
    out[:, 2] = np.mod(out[:, 2] + np.pi, 2 * np.pi) - np.pi
    return out
