"""Generic log pipelines (`loc2d.experiments.logs`): scan logs, map building, line-EKF localization,
and the record helpers they rely on (stamp repair, pose interpolation)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.experiments.logs import (
    LocalizeConfig,
    ScanLog,
    build_map_from_log,
    load_scan_log,
    localize,
    parse_pose_deg,
)
from loc2d.geometry.poses import compose_poses, relative_pose
from loc2d.io.records import ReadReport, interpolate_poses, monotone_stamps

HEAD = "intel/intel-corrected-head.log.gz"


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0, 100), min_size=1, max_size=60), st.integers(0, 59), st.floats(0.5, 5.0))
def test_monotone_stamps_properties(steps: list[float], pos: int, jump: float) -> None:
    t = np.cumsum(np.asarray(steps) + 0.1)
    fixed, glitch = monotone_stamps(t)
    np.testing.assert_array_equal(fixed, t)  # already monotone: unchanged
    assert not glitch.any()
    if t.size >= 3:
        i = pos % (t.size - 2) + 1
        bad = t.copy()
        bad[i] = t[-1] + jump  # one stamp far too late
        fixed, glitch = monotone_stamps(bad)
        assert np.all(np.diff(fixed) >= 0)
        assert glitch[i]
        assert glitch.sum() == 1
        assert t[i - 1] <= fixed[i] <= t[i + 1]


def test_interpolate_poses_wraps_heading() -> None:
    t = np.array([0.0, 1.0])
    p = np.array([[0.0, 0.0, 3.0], [1.0, 2.0, -3.0]])  # -3 is 3 + 0.283 across the wrap
    q = interpolate_poses(t, p, [0.5, -1.0, 9.0])
    np.testing.assert_allclose(q[0, :2], [0.5, 1.0])
    # half-way across the wrap is ±π, not 0 (which a naive average of 3 and −3 would give)
    assert abs(abs(q[0, 2]) - math.pi) < 1e-9
    q2 = interpolate_poses(t, p, [0.25])
    assert q2[0, 2] == pytest.approx(3.0 + 0.25 * (2 * math.pi - 6.0))
    np.testing.assert_allclose(q[1], p[0])
    np.testing.assert_allclose(q[2], p[1])
    with pytest.raises(InputError):
        interpolate_poses([1.0, 0.0], p, [0.5])


def test_parse_pose_deg() -> None:
    np.testing.assert_allclose(parse_pose_deg("1, -2.5, 90"), [1.0, -2.5, math.pi / 2])
    for bad in ("1,2", "a,b,c", "1,2,nan"):
        with pytest.raises(InputError):
            parse_pose_deg(bad)


def test_scan_log_and_map_from_fixture(test_data_dir: Path) -> None:
    log = load_scan_log(test_data_dir / HEAD)
    assert len(log) == 16
    assert all(r.shape == (180,) for r in log.ranges)
    assert log.pose_sensor is not None
    res = build_map_from_log(test_data_dir / HEAD)
    lm = res.line_map
    assert len(lm) >= 3
    assert np.all(lm.support >= 3)
    # the scan points lie on the map: most points within 5 cm of some map line (the map explains them)
    pts = res.points
    d = np.min(np.abs(pts[:, :1] * np.cos(lm.psi) + pts[:, 1:] * np.sin(lm.psi) - lm.r), axis=1)
    assert np.mean(d < 0.05) > 0.6


def _office_log(n: int, rng: np.random.Generator) -> tuple[ScanLog, np.ndarray]:
    from loc2d.maps.builtin import builtin_line_map
    from loc2d.sensors.lrf import LaserScanner, simulate

    office = builtin_line_map("office")
    sc = LaserScanner.lms200(resolution_deg=1.0, mode="cm", sigma_d=0.01)
    x = np.linspace(3.0, 3.0 + 0.1 * (n - 1), n)
    truth = np.stack([x, 1.25 + 0.2 * np.sin(x / 2), 0.1 * np.cos(x / 2)], axis=-1)
    scans = [simulate(sc, office, p, rng=rng) for p in truth]
    # odometry: the true increments, scaled by 1.03 and turning 0.05 rad/m too far, from the origin
    inc = relative_pose(truth[:-1], truth[1:])
    inc[:, :2] *= 1.03
    inc[:, 2] += 0.05 * np.hypot(inc[:, 0], inc[:, 1])
    odo = [np.zeros(3)]
    for d in inc:
        odo.append(compose_poses(odo[-1], d))
    log = ScanLog(
        np.arange(n, dtype=float),
        tuple(np.where(s.no_return, np.inf, s.ranges) for s in scans),
        tuple(s.angles for s in scans),
        np.array(odo),
        None,
        80.0,
        ReadReport(),
        "office-sim",
    )
    return log, truth


def test_localize_simulated_office_beats_odometry() -> None:
    from loc2d.maps.builtin import builtin_line_map

    rng = np.random.default_rng(7)
    log, truth = _office_log(120, rng)
    office = builtin_line_map("office")
    cfg = LocalizeConfig(mounting_pose=(0.0, 0.0, -math.pi / 2))
    run = localize(log, office, config=cfg, initial_pose=truth[0])
    err = np.hypot(*(run.poses[:, :2] - truth[:, :2]).T)
    dead = compose_poses(truth[0], relative_pose(log.odometry[0], log.odometry))
    err_dead = np.hypot(*(dead[:, :2] - truth[:, :2]).T)
    assert np.median(run.n_matched) >= 2
    # across the corridor and in heading the walls hold the estimate; along it only door niches do
    assert np.median(np.abs(run.poses[:, 1] - truth[:, 1])) < 0.03
    assert np.degrees(np.median(np.abs(run.poses[:, 2] - truth[:, 2]))) < 1.0
    assert err[-1] < 0.5 * err_dead[-1]
    assert not run.summary()["lost"]
