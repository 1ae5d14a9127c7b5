"""Teammates as moving objects (`loc2d.experiments.mrclam_team.team_objects`): the nearest estimate in
time of every other robot's EKF bank, its covariance grown with the time gap, none beyond max_gap;
and the configuration's checks."""

from __future__ import annotations

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.experiments.mrclam_config import MrclamConfig
from loc2d.experiments.mrclam_result import EstimatorResult, RobotResult
from loc2d.experiments.mrclam_team import team_objects


def _robot(robot: int, stamps: np.ndarray, xy: np.ndarray, name: str = "EKF bank") -> RobotResult:
    k = stamps.size
    poses = np.column_stack([xy, np.zeros(k)])
    covs = np.repeat((np.eye(3) * 0.01)[None], k, 0)
    z = np.zeros(k)
    ids = np.zeros(k, dtype=np.intp)
    est = EstimatorResult(name, stamps, poses, z, z, ids, ids, ids, z, 0, 0.0, covs=covs)
    return RobotResult(robot, k, 0, 0.0, (est,), np.zeros((0, 3)))


def test_team_objects_are_the_other_robots_nearest_estimates() -> None:
    t = np.array([0.0, 1.0, 2.0])
    first = [
        _robot(1, t, np.zeros((3, 2))),
        _robot(2, t, np.array([[1.0, 0], [2, 0], [3, 0]])),
        _robot(3, t + 10.0, np.ones((3, 2))),
        _robot(4, t, np.ones((3, 2)), name="set-membership"),
    ]
    team = team_objects(first, 1, sigma=0.1, speed=0.5, max_gap=1.0)
    out = team(1.2)
    assert out is not None
    pos, cov = out
    np.testing.assert_allclose(pos, [[2.0, 0.0]])  # robot 2 only: 3 is 8.8 s away, 4 has no bank
    np.testing.assert_allclose(cov[0], np.eye(2) * (0.01 + 0.1**2 + (0.5 * 0.2) ** 2))
    assert team(5.0) is None
    pos12, _ = team_objects(first, 2)(11.0)  # type: ignore[misc]
    np.testing.assert_allclose(pos12, [[1.0, 1.0]])  # robot 3 (robot 1's last estimate is 9 s old)


def test_team_needs_the_bank() -> None:
    with pytest.raises(InputError, match="team"):
        MrclamConfig(team=True, estimators=("sm",))
    assert MrclamConfig(team=True, use_ranges=True).labels == " [ranges] [team]"
