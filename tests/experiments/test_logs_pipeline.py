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
    LogLocalizeConfig,
    MapFromLogConfig,
    build_map,
    localize,
    run,
)
from loc2d.geometry.poses import compose_poses, relative_pose
from loc2d.io.records import LaserRecord, interpolate_poses, monotone_stamps
from loc2d.io.scanlog import LogSource, open_scan_log
from loc2d.maps.linemap import LineMap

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


def test_scan_log_and_map_from_fixture(test_data_dir: Path) -> None:
    with open_scan_log(test_data_dir / HEAD) as stream:
        scans = list(stream)
    assert len(scans) == 16
    assert all(r.ranges.shape == (180,) for r in scans)
    assert all(r.pose_sensor is not None and r.pose_odometry is not None for r in scans)
    res = build_map(MapFromLogConfig(LogSource(str(test_data_dir / HEAD))))
    assert res.summary()["n_scans"] == 16
    assert res.tables()[0].rows[0] == ("scans", 16)
    lm = res.line_map
    assert len(lm) >= 3
    assert np.all(lm.support >= 3)
    # the scan points lie on the map: most points within 5 cm of some map line (the map explains them)
    pts = res.points
    d = np.min(np.abs(pts[:, :1] * np.cos(lm.psi) + pts[:, 1:] * np.sin(lm.psi) - lm.r), axis=1)
    assert np.mean(d < 0.05) > 0.6


def _office_log(n: int, rng: np.random.Generator) -> tuple[list[LaserRecord], np.ndarray]:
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
    log = [
        LaserRecord(float(k), np.where(s.no_return, np.inf, s.ranges), s.angles, 80.0, pose_odometry=o)
        for k, (s, o) in enumerate(zip(scans, odo, strict=True))
    ]
    return log, truth


def test_localize_simulated_office_beats_odometry() -> None:
    from loc2d.maps.builtin import builtin_line_map

    rng = np.random.default_rng(7)
    log, truth = _office_log(120, rng)
    office = builtin_line_map("office")
    cfg = LocalizeConfig(mounting_pose=(0.0, 0.0, -math.pi / 2))
    run = localize(log, office, config=cfg, initial_pose=truth[0])
    err = np.hypot(*(run.poses[:, :2] - truth[:, :2]).T)
    odometry = np.array([r.pose_odometry for r in log])
    dead = compose_poses(truth[0], relative_pose(odometry[0], odometry))
    err_dead = np.hypot(*(dead[:, :2] - truth[:, :2]).T)
    assert np.median(run.n_matched) >= 2
    # across the corridor and in heading the walls hold the estimate; along it only door niches do
    assert np.median(np.abs(run.poses[:, 1] - truth[:, 1])) < 0.03
    assert np.degrees(np.median(np.abs(run.poses[:, 2] - truth[:, 2]))) < 1.0
    assert err[-1] < 0.5 * err_dead[-1]
    assert not run.summary()["lost"]
    # the matched map segments per scan, ragged: one entry per extracted line, −1 where unmatched
    np.testing.assert_array_equal(np.diff(run.offsets), run.n_lines)
    assert run.offsets[-1] == run.match_ids.shape[0] == int(run.n_lines.sum())
    for k in range(len(run)):
        seg = run.matched_segments(k)
        assert seg.shape == (run.n_matched[k],)
        assert np.all((seg >= 0) & (seg < len(office)))
        np.testing.assert_array_equal(run.line_matches(k)[run.line_matches(k) >= 0], seg)
    with pytest.raises(IndexError):
        run.matched_segments(len(run))


def test_localize_streams_a_generator_and_checks_the_start() -> None:
    from loc2d.maps.builtin import builtin_line_map

    rng = np.random.default_rng(3)
    log, truth = _office_log(60, rng)
    office = builtin_line_map("office")
    cfg = LocalizeConfig(mounting_pose=(0.0, 0.0, -math.pi / 2))
    listed = localize(log, office, config=cfg, initial_pose=truth[0])
    streamed = localize((r for r in log), office, config=cfg, initial_pose=truth[0])
    np.testing.assert_array_equal(listed.poses, streamed.poses)
    assert len(streamed) == 60
    assert streamed.seconds > 0
    # a start pose far outside the map: nothing matches, the status says so, and the background
    # relocalization finds the robot (never tracking while off)
    far = truth[0] + np.array([40.0, 40.0, 0.0])
    wrong = localize(log, office, config=cfg, initial_pose=far)
    assert wrong.statuses[0] != "tracking"
    off = np.hypot(*(wrong.poses[:, :2] - truth[: len(wrong), :2]).T)
    assert not np.any((wrong.statuses == "tracking") & (off > 1.0))
    # the office corridor's niches repeat every few metres: seen by a 180° scanner the candidates stay
    # equally good, and the run says so instead of picking one
    assert wrong.statuses[-1] in ("tracking", "ambiguous")
    assert int(wrong.n_matched[-20:].min()) > 0


def test_run_localizes_the_fixture_log(test_data_dir: Path, tmp_path: Path) -> None:
    from loc2d.io.linemaps import save_line_map

    res = build_map(MapFromLogConfig(LogSource(str(test_data_dir / HEAD))))
    mp = save_line_map(res.line_map, tmp_path / "m.json")
    out = run(LogLocalizeConfig(LogSource(str(test_data_dir / HEAD), max_scans=10), str(mp)))
    assert len(out.run) == 10
    assert out.summary()["summary"]["n_scans"] == 10
    assert not out.summary()["summary"]["lost"]
    assert out.tables()[0].rows[0] == ("scans", 10)
    empty = save_line_map(LineMap.from_segments(np.zeros((0, 2, 2))), tmp_path / "e.json")
    with pytest.raises(InputError, match="no segments"):
        run(LogLocalizeConfig(LogSource(str(test_data_dir / HEAD)), str(empty)))


def test_localization_run_ragged_matches_and_status_checked() -> None:
    from loc2d.experiments.logs import LocalizationRun

    n = 3
    covs = np.tile(np.eye(3) * 0.01, (n, 1, 1))
    covs[1, :2, :2] = np.diag([4.0, 0.01])  # σ = 2 m > lost_sigma
    args = (np.arange(n, dtype=float), np.zeros((n, 3)), covs, np.zeros((n, 3)),
            np.array([2, 0, 1]), np.array([1, 0, 1]), np.zeros(n), 0.1)  # fmt: skip
    run_ = LocalizationRun(*args, 1.0, np.array([4, -1, 7]), np.array([0, 2, 2, 3]))
    np.testing.assert_array_equal(run_.matched_segments(0), [4])
    np.testing.assert_array_equal(run_.line_matches(0), [4, -1])
    assert run_.matched_segments(1).shape == (0,)
    np.testing.assert_array_equal(run_.matched_segments(2), [7])
    # without statuses the σ rule gives them; given ones are kept
    assert run_.statuses.tolist() == ["tracking", "lost", "tracking"]
    np.testing.assert_array_equal(run_.lost, [False, True, False])
    given_ = LocalizationRun(*args, 1.0, status=np.array(["tracking", "tracking", "lost"]))
    np.testing.assert_array_equal(given_.lost, [False, False, True])
    assert given_.offsets.tolist() == [0, 0, 0, 0]  # no matches recorded
    for ids, off in (([4, -1, 7], [0, 2, 3]), ([4, -1, 7], [0, 2, 1, 3]), ([4], [0, 0, 0, 2])):
        with pytest.raises(InputError, match="match_offsets"):
            LocalizationRun(*args, 1.0, np.array(ids), np.array(off))
    with pytest.raises(InputError, match="status"):
        LocalizationRun(*args, status=np.array(["lost"]))
