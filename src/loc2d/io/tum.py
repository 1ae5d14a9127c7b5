"""TUM trajectory files (the format the ``evo`` tool reads): one pose per line, ``t x y z qx qy qz qw``.

A 2D pose ``[x, y, heading]`` is written with ``z = 0`` and the yaw-only quaternion
``(0, 0, sin(θ/2), cos(θ/2))``. Reading accepts any quaternion (any norm) and keeps its yaw
(``atan2(2 (qw qz + qx qy), qw² + qx² − qy² − qz²)``); lines starting with ``#`` and blank lines are skipped.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from loc2d._files import atomic_write
from loc2d._typing import ArrayLike, FloatArray
from loc2d.errors import InputError, LogFormatError
from loc2d.geometry.angles import wrap_angle

_FIELDS = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")


def poses_to_tum_rows(stamps: ArrayLike, poses: ArrayLike) -> FloatArray:
    """Rows ``(K, 8)`` ``t x y z qx qy qz qw`` for stamps ``(K,)`` and poses ``(K, 3)``."""
    t = np.asarray(stamps, dtype=np.float64).reshape(-1)
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"poses must have shape (K, 3), got {p.shape}")
    if t.shape[0] != p.shape[0]:
        raise InputError(f"stamps ({t.shape[0]}) and poses ({p.shape[0]}) differ in length")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise InputError("stamps and poses must be finite to be written as TUM")
    half = 0.5 * p[:, 2]
    rows = np.zeros((t.shape[0], 8))
    rows[:, 0] = t
    rows[:, 1] = p[:, 0]
    rows[:, 2] = p[:, 1]
    rows[:, 6] = np.sin(half)
    rows[:, 7] = np.cos(half)
    return rows


def write_tum(path: str | Path, stamps: ArrayLike, poses: ArrayLike, *, header: str | None = None) -> Path:
    """Write stamps ``(K,)`` [s] and poses ``(K, 3)`` to a TUM file (atomically); returns the path.

    ``header`` (optional) is written as ``#`` comment lines first.
    """
    rows = poses_to_tum_rows(stamps, poses)
    p = Path(path)
    with atomic_write(p) as fh:
        if header:
            fh.writelines(f"# {h}\n" for h in header.splitlines())
        fh.writelines(
            f"{r[0]:.9f} {r[1]:.9f} {r[2]:.9f} {r[3]:.9f} {r[4]:.9f} {r[5]:.9f} {r[6]:.9f} {r[7]:.9f}\n"
            for r in rows
        )
    return p


def read_tum(path: str | Path) -> tuple[FloatArray, FloatArray]:
    """Read a TUM file → ``(stamps (K,), poses (K, 3))`` with heading = the quaternion's yaw.

    A malformed line raises `LogFormatError` naming the file, line and field.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        msg = exc.strerror if isinstance(exc, OSError) else "not a text file"
        raise LogFormatError(str(p), None, None, f"cannot read TUM trajectory: {msg}") from None
    rows: list[list[float]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 8:
            raise LogFormatError(
                str(p), lineno, None, f"expected 8 fields 't x y z qx qy qz qw', got {len(parts)}"
            )
        vals = []
        for name, s in zip(_FIELDS, parts, strict=True):
            try:
                v = float(s)
            except ValueError:
                raise LogFormatError(str(p), lineno, name, f"not a number: {s!r}") from None
            if not np.isfinite(v):
                raise LogFormatError(str(p), lineno, name, f"not finite: {s!r}")
            vals.append(v)
        qn = np.sqrt(sum(v * v for v in vals[4:]))
        if not qn > 1e-9:
            raise LogFormatError(str(p), lineno, "qw", "quaternion has zero norm")
        rows.append(vals)
    if not rows:
        return np.zeros(0), np.zeros((0, 3))
    a = np.asarray(rows, dtype=np.float64)
    qx, qy, qz, qw = a[:, 4], a[:, 5], a[:, 6], a[:, 7]
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz)
    poses = np.stack([a[:, 1], a[:, 2], wrap_angle(yaw)], axis=-1)
    return a[:, 0].copy(), poses
