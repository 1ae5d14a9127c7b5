"""UTIAS MRCLAM ``.dat`` files (gzipped or plain): odometry, range-bearing measurements, Vicon ground truth.

Formats (whitespace separated, ``#`` comment lines):

- ``Barcodes.dat``: ``subject barcode`` (subjects 1–5 robots, 6–20 landmarks);
- ``Landmark_Groundtruth.dat``: ``subject x y sigma_x sigma_y`` [m];
- ``RobotN_Odometry.dat``: ``t v ω`` [s, m/s, rad/s] (commanded velocities);
- ``RobotN_Measurement.dat``: ``t barcode range bearing`` [s, -, m, rad]; the second column holds a
  *barcode* number, mapped to a subject through ``Barcodes.dat`` (unknown barcodes get subject −1 and are
  dropped: they are spurious; counted in the report as ``"unknown barcode"``);
- ``RobotN_Groundtruth.dat``: ``t x y θ`` (Vicon).

Rows are streamed; a row with the wrong column count or a non-numeric / non-finite value is corrupt:
skipped and counted, or raised as `LogFormatError` (file, line, column) with ``on_error="error"``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError, LogFormatError
from loc2d.geometry.angles import wrap_angle
from loc2d.io.records import OnError, ReadReport, as_on_error, iter_lines, looks_binary

__all__ = [
    "MrclamDataset",
    "MrclamLandmarks",
    "MrclamMeasurements",
    "MrclamRobot",
    "find_file",
    "iter_rows",
    "load_dataset",
    "load_robot",
    "read_barcodes",
    "read_groundtruth",
    "read_landmarks",
    "read_measurements",
    "read_odometry",
]


def iter_rows(
    path: str | Path,
    columns: tuple[str, ...],
    *,
    on_error: OnError | str = OnError.SKIP,
    report: ReadReport | None = None,
) -> Iterator[tuple[int, FloatArray]]:
    """Stream ``(line, values (len(columns),))`` of a whitespace-separated numeric table."""
    policy = as_on_error(on_error)
    rep = report if report is not None else ReadReport()
    rep.path = str(path)
    n_cols = len(columns)
    n_data = 0
    for number, text in iter_lines(path):
        if looks_binary(text):
            raise LogFormatError(str(path), number, None, "binary content: not a text data file")
        s = text.strip()
        if not s or s.startswith("#"):
            rep.n_ignored += 1
            continue
        tokens = s.split()
        if len(tokens) != n_cols:
            if n_data == 0 and rep.total_skipped >= 2:
                raise LogFormatError(
                    str(path), number, None, f"not an MRCLAM table of {n_cols} columns {columns}"
                )
            reason = "truncated" if len(tokens) < n_cols else "extra columns"
            rep.handle(
                LogFormatError(str(path), number, None, f"{len(tokens)} columns, expected {n_cols}"),
                reason,
                policy,
            )
            continue
        try:
            values = np.array([float(t) for t in tokens], dtype=np.float64)
        except ValueError:
            k = next(i for i, t in enumerate(tokens) if not _is_float(t))
            if n_data == 0 and rep.total_skipped >= 2:
                raise LogFormatError(
                    str(path), number, columns[k], "not a number: not an MRCLAM table"
                ) from None
            rep.handle(
                LogFormatError(str(path), number, columns[k], f"not a number: {tokens[k][:20]!r}"),
                "non-numeric field",
                policy,
            )
            continue
        if not np.all(np.isfinite(values)):
            k = int(np.flatnonzero(~np.isfinite(values))[0])
            rep.handle(
                LogFormatError(str(path), number, columns[k], "not finite"), "non-finite value", policy
            )
            continue
        n_data += 1
        rep.n_read["rows"] += 1
        yield number, values
    if n_data == 0 and rep.total_skipped > 0:
        raise LogFormatError(str(path), None, None, f"no valid rows of {n_cols} columns {columns}")


def _is_float(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _fast_table(path: str | Path, n_cols: int, report: ReadReport | None) -> FloatArray | None:
    """The whole table parsed at once when every line is clean (``n_cols`` finite numbers, a comment or
    blank), else None (then `iter_rows` reads it again line by line, to name and handle what is wrong)."""
    lines = [text for _, text in iter_lines(path)]
    data: list[str] = []
    ignored = 0
    for text in lines:
        s = text.strip()
        if not s or s.startswith("#"):
            ignored += 1
        else:
            data.append(s)
    tokens = " ".join(data).split()
    if len(tokens) != n_cols * len(data) or any(len(s.split()) != n_cols for s in data):
        return None
    try:
        values = np.array(list(map(float, tokens)), dtype=np.float64).reshape(-1, n_cols)
    except ValueError:
        return None
    if any(looks_binary(text) for text in lines) or not np.all(np.isfinite(values)):
        return None
    if report is not None:
        report.path = str(path)
        report.n_ignored += ignored
        report.n_read["rows"] += len(data)
    return values


def _table(
    path: str | Path, columns: tuple[str, ...], on_error: OnError | str, report: ReadReport | None
) -> FloatArray:
    fast = _fast_table(path, len(columns), report)
    if fast is not None:
        return fast
    rows = [v for _, v in iter_rows(path, columns, on_error=on_error, report=report)]
    return np.array(rows, dtype=np.float64).reshape(-1, len(columns))


def read_barcodes(
    path: str | Path, *, on_error: OnError | str = OnError.SKIP, report: ReadReport | None = None
) -> dict[int, int]:
    """``{barcode: subject}`` from ``Barcodes.dat``."""
    t = _table(path, ("subject", "barcode"), on_error, report)
    return {int(b): int(s) for s, b in t}


@dataclass(frozen=True, eq=False)
class MrclamLandmarks:
    """Vicon landmark positions: subjects (M,), positions (M, 2) [m], sigma (M, 2) [m]."""

    subjects: IntArray
    positions: FloatArray
    sigma: FloatArray


def read_landmarks(
    path: str | Path, *, on_error: OnError | str = OnError.SKIP, report: ReadReport | None = None
) -> MrclamLandmarks:
    t = _table(path, ("subject", "x", "y", "sigma_x", "sigma_y"), on_error, report)
    return MrclamLandmarks(t[:, 0].astype(np.intp), t[:, 1:3].copy(), t[:, 3:5].copy())


def read_odometry(
    path: str | Path, *, on_error: OnError | str = OnError.SKIP, report: ReadReport | None = None
) -> tuple[FloatArray, FloatArray]:
    """``(stamps (K,), velocities (K, 2) = [v, ω])``, sorted by time (stable)."""
    t = _table(path, ("time", "v", "omega"), on_error, report)
    order = np.argsort(t[:, 0], kind="stable")
    return t[order, 0], t[order, 1:3]


def read_groundtruth(
    path: str | Path, *, on_error: OnError | str = OnError.SKIP, report: ReadReport | None = None
) -> tuple[FloatArray, FloatArray]:
    """``(stamps (K,), poses (K, 3))`` (headings wrapped), sorted by time."""
    t = _table(path, ("time", "x", "y", "theta"), on_error, report)
    order = np.argsort(t[:, 0], kind="stable")
    poses = t[order, 1:4].copy()
    poses[:, 2] = wrap_angle(poses[:, 2])
    return t[order, 0], poses


@dataclass(frozen=True, eq=False)
class MrclamMeasurements:
    """Range-bearing measurements, sorted by time.

    Attributes
    ----------
    stamps : (K,) [s]
    barcodes : (K,) int, as recorded
    subjects : (K,) int, through ``Barcodes.dat`` (rows with unlisted barcodes are dropped)
    ranges : (K,) [m]
    bearings : (K,) [rad], CCW from the robot's heading, wrapped
    """

    stamps: FloatArray
    barcodes: IntArray
    subjects: IntArray
    ranges: FloatArray
    bearings: FloatArray

    def __len__(self) -> int:
        return int(self.stamps.shape[0])


def read_measurements(
    path: str | Path,
    barcodes: dict[int, int],
    *,
    on_error: OnError | str = OnError.SKIP,
    report: ReadReport | None = None,
) -> MrclamMeasurements:
    rep = report if report is not None else ReadReport()
    t = _table(path, ("time", "barcode", "range", "bearing"), on_error, rep)
    order = np.argsort(t[:, 0], kind="stable")
    t = t[order]
    codes = np.rint(t[:, 1]).astype(np.intp)
    subjects = np.array([barcodes.get(int(c), -1) for c in codes], dtype=np.intp)
    known = subjects >= 0
    n_unknown = int(np.count_nonzero(~known))
    if n_unknown:
        rep.n_skipped["unknown barcode"] += n_unknown
        rep.n_read["rows"] -= n_unknown
    t, codes, subjects = t[known], codes[known], subjects[known]
    return MrclamMeasurements(t[:, 0].copy(), codes, subjects, t[:, 2].copy(), wrap_angle(t[:, 3]))


def find_file(folder: str | Path, stem: str) -> Path:
    """``folder/stem.dat`` or ``folder/stem.dat.gz``; `InputError` naming both when neither exists."""
    d = Path(folder)
    for name in (f"{stem}.dat", f"{stem}.dat.gz"):
        if (d / name).is_file():
            return d / name
    raise InputError(f"{d}: neither {stem}.dat nor {stem}.dat.gz found (is this an MRCLAM dataset folder?)")


@dataclass(frozen=True, eq=False)
class MrclamRobot:
    """One robot's streams."""

    robot: int
    odometry_stamps: FloatArray
    odometry: FloatArray
    measurements: MrclamMeasurements
    groundtruth_stamps: FloatArray
    groundtruth: FloatArray
    reports: tuple[ReadReport, ...]


@dataclass(frozen=True, eq=False)
class MrclamDataset:
    """Barcodes, landmarks and the robots read so far."""

    folder: Path
    barcodes: dict[int, int]
    landmarks: MrclamLandmarks

    def landmark_subjects(self) -> IntArray:
        return self.landmarks.subjects


def load_dataset(folder: str | Path, *, on_error: OnError | str = OnError.SKIP) -> MrclamDataset:
    d = Path(folder)
    if not d.is_dir():
        raise InputError(f"{d}: not a folder")
    return MrclamDataset(
        d,
        read_barcodes(find_file(d, "Barcodes"), on_error=on_error),
        read_landmarks(find_file(d, "Landmark_Groundtruth"), on_error=on_error),
    )


def load_robot(
    folder: str | Path, robot: int, barcodes: dict[int, int], *, on_error: OnError | str = OnError.SKIP
) -> MrclamRobot:
    """Read ``RobotN_{Odometry,Measurement,Groundtruth}.dat[.gz]`` of robot ``robot`` (1-based)."""
    if robot < 1 or not math.isfinite(robot):
        raise InputError(f"robot must be a number >= 1, got {robot}")
    reps = tuple(ReadReport() for _ in range(3))
    ts, odo = read_odometry(find_file(folder, f"Robot{robot}_Odometry"), on_error=on_error, report=reps[0])
    meas = read_measurements(
        find_file(folder, f"Robot{robot}_Measurement"), barcodes, on_error=on_error, report=reps[1]
    )
    tg, gt = read_groundtruth(
        find_file(folder, f"Robot{robot}_Groundtruth"), on_error=on_error, report=reps[2]
    )
    return MrclamRobot(robot, ts, odo, meas, tg, gt, reps)
