"""Kümmerle et al. (2009) ``.relations`` files.

A relation line is ``t1 t2 x y z roll pitch yaw``: the pose of the robot at time t2 expressed in its
frame at time t1 (z, roll and pitch are 0 in 2D). The metric over them (Kümmerle et al., "On measuring
the accuracy of SLAM algorithms", Auton. Robots 27(4), 2009, eq. (2)) is
`loc2d.estimation.metrics.relation_error`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from loc2d.estimation.metrics import Relations
from loc2d.io.mrclam import iter_rows
from loc2d.io.records import OnError, ReadReport

__all__ = ["Relations", "read_relations"]

_COLUMNS = ("t1", "t2", "x", "y", "z", "roll", "pitch", "yaw")


def read_relations(
    path: str | Path, *, on_error: OnError | str = OnError.SKIP, report: ReadReport | None = None
) -> Relations:
    """Read a ``.relations`` file (8 columns; z, roll, pitch ignored) into `Relations`."""
    rows = [v for _, v in iter_rows(path, _COLUMNS, on_error=on_error, report=report)]
    t = np.array(rows, dtype=np.float64).reshape(-1, 8)
    return Relations(t[:, 0].copy(), t[:, 1].copy(), t[:, [2, 3, 7]].copy())
