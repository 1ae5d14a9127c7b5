"""Teammates as moving objects for the MRCLAM EKF bank (`MrclamConfig.team`).

The camera of an MRCLAM robot also sees the other robots (their barcodes are not landmarks). To a
bank that may only call such a measurement clutter, a wrong pose that puts a landmark where the
teammate stands explains it better than the true pose does, over and over while the teammate stays in
view. A team that shares its poses knows where its members are: `team_objects` turns the EKF-bank
trajectories of a first pass of every robot (each robot's own estimate, never Vicon) into the
``objects`` of `loc2d.estimation.bearing_mht.track_mht` for a second pass: at time t each teammate
whose estimate lies within ``max_gap`` seconds is an object at its estimated position, with its bank
covariance plus ``sigma`` per axis and the motion ``speed · |Δt|`` it may have made since.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from loc2d._typing import FloatArray
from loc2d.experiments.mrclam_result import RobotResult

__all__ = ["TeamFn", "team_objects"]

#: ``team(t)``: the teammates' positions (J, 2) and covariances (J, 2, 2) at time t, or None.
TeamFn = Callable[[float], "tuple[FloatArray, FloatArray] | None"]


def team_objects(
    first_pass: Sequence[RobotResult],
    robot: int,
    *,
    sigma: float = 0.1,
    speed: float = 0.3,
    max_gap: float = 1.0,
) -> TeamFn:
    """The ``team(t)`` of ``robot`` from the other robots' EKF-bank results of ``first_pass``."""
    tracks: list[tuple[FloatArray, FloatArray, FloatArray]] = []
    for r in first_pass:
        if r.robot == robot:
            continue
        for e in r.estimators:
            if e.name.startswith("EKF bank") and e.covs is not None and e.stamps.size:
                tracks.append((e.stamps, e.poses[:, :2], e.covs[:, :2, :2]))
                break

    def team(t: float) -> tuple[FloatArray, FloatArray] | None:
        pos: list[FloatArray] = []
        cov: list[FloatArray] = []
        for stamps, xy, c in tracks:
            i = int(np.clip(np.searchsorted(stamps, t), 1, stamps.size - 1)) if stamps.size > 1 else 0
            j = i if stamps.size == 1 or abs(stamps[i] - t) <= abs(stamps[i - 1] - t) else i - 1
            gap = abs(float(stamps[j]) - t)
            if gap > max_gap:
                continue
            pos.append(xy[j])
            cov.append(c[j] + (sigma**2 + (speed * gap) ** 2) * np.eye(2))
        if not pos:
            return None
        return np.array(pos), np.array(cov)

    return team
