"""Tests of loc2d.sensors.lrf: LMS200 presets, ray casting, eq. (26) noise, Scan."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.geometry.lines import ray_segment_intersection
from loc2d.geometry.poses import compose_poses
from loc2d.maps.builtin import builtin_line_map
from loc2d.sensors.lrf import LaserScanner, Scan, cast_ranges, simulate

WALL_X3 = np.array([[[3.0, -50.0], [3.0, 50.0]]])


def _reference_ranges(scanner: LaserScanner, segments: np.ndarray, pose: np.ndarray) -> np.ndarray:
    sp = compose_poses(pose, scanner.mounting_pose)
    a = sp[2] + scanner.angles
    d = np.stack([np.cos(a), np.sin(a)], axis=-1)
    t = ray_segment_intersection(sp[:2], d, segments).min(axis=1)
    return np.where(t <= scanner.max_range, t, np.inf)


@pytest.mark.parametrize(
    ("fov", "res", "mode", "n", "first", "last", "max_range"),
    [
        (180, 0.5, "mm", 361, 0.0, 180.0, 8.0),
        (180, 1.0, "cm", 181, 0.0, 180.0, 80.0),
        (100, 0.25, "mm", 401, 40.0, 140.0, 8.0),
    ],
)
def test_lrf_lms200_presets(
    fov: float, res: float, mode: str, n: int, first: float, last: float, max_range: float
) -> None:
    sc = LaserScanner.lms200(fov, res, mode)
    assert sc.n_beams == n
    assert np.degrees(sc.angles[0]) == pytest.approx(first)
    assert np.degrees(sc.angles[-1]) == pytest.approx(last)
    assert sc.max_range == max_range
    assert sc.mounting_pose[2] == pytest.approx(-math.pi / 2)
    assert not sc.full_circle


def test_lrf_lms200_rejects_unknown_modes() -> None:
    with pytest.raises(InputError, match="no mode"):
        LaserScanner.lms200(180, 0.25)
    with pytest.raises(InputError, match="mode"):
        LaserScanner.lms200(mode="km")


def test_lrf_constructor_validates() -> None:
    with pytest.raises(InputError, match="whole number"):
        LaserScanner(0.0, 1.0, 0.3, 8.0, np.zeros(3))
    with pytest.raises(InputError, match="max_range"):
        LaserScanner(0.0, math.pi, math.pi / 180, -1.0, np.zeros(3))
    with pytest.raises(InputError, match="mounting_pose"):
        LaserScanner(0.0, math.pi, math.pi / 180, 8.0, np.zeros(2))
    with pytest.raises(InputError, match="sigma_d"):
        LaserScanner(0.0, math.pi, math.pi / 180, 8.0, np.zeros(3), -0.1)


def test_lrf_full_circle_has_no_duplicate_beam() -> None:
    sc = LaserScanner.create(fov_deg=360, resolution_deg=0.5, max_range=10.0)
    assert sc.full_circle
    assert sc.n_beams == 720
    assert np.degrees(sc.angles[-1] - sc.angles[0]) == pytest.approx(359.5)


def test_lrf_heading_beam_is_90_degrees() -> None:
    # robot at the origin facing +x, wall x = 3: the 90° beam (index 180) measures 3 m
    sc = LaserScanner.lms200(sigma_d=0.0)
    r = cast_ranges(sc, WALL_X3, [0.0, 0.0, 0.0])
    assert r[180] == pytest.approx(3.0)
    # the 0° beam points to the robot's right (-y): parallel to the wall, no hit
    assert np.isinf(r[0])
    # beam θ hits at 3 / sin θ
    th = sc.angles[60:300]
    np.testing.assert_allclose(r[60:300], 3.0 / np.sin(th), rtol=1e-12)


def test_lrf_mounting_offset_shifts_the_origin() -> None:
    sc = LaserScanner.lms200(sigma_d=0.0, mount_xy=(0.5, 0.0))
    r = cast_ranges(sc, WALL_X3, [0.0, 0.0, 0.0])
    assert r[180] == pytest.approx(2.5)


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(1.0, 25.0),
    y=st.floats(1.0, 12.0),
    heading=st.floats(-math.pi, math.pi),
    full=st.booleans(),
)
def test_lrf_cast_matches_reference_intersection(x: float, y: float, heading: float, full: bool) -> None:
    office = builtin_line_map("office")
    sc = (
        LaserScanner.create(fov_deg=360, resolution_deg=1.0, max_range=8.0)
        if full
        else LaserScanner.lms200(sigma_d=0.0)
    )
    pose = np.array([x, y, heading])
    got = cast_ranges(sc, office, pose)
    ref = _reference_ranges(sc, office.segments, pose)
    np.testing.assert_array_equal(np.isinf(got), np.isinf(ref))
    fin = np.isfinite(ref)
    np.testing.assert_allclose(got[fin], ref[fin], rtol=1e-9, atol=1e-12)


def test_lrf_cast_batches_over_poses() -> None:
    office = builtin_line_map("office")
    sc = LaserScanner.lms200()
    poses = np.array([[[2.0, 1.2, 0.1], [5.0, 1.3, 3.0]], [[24.0, 6.0, 1.5], [12.0, 11.7, -2.0]]])
    got = cast_ranges(sc, office, poses)
    assert got.shape == (2, 2, 361)
    for idx in np.ndindex(2, 2):
        ref = _reference_ranges(sc, office.segments, poses[idx])
        np.testing.assert_allclose(got[idx], ref, rtol=1e-9)


def test_lrf_max_range_gives_no_return() -> None:
    sc = LaserScanner.lms200(sigma_d=0.0)  # 8 m
    far = np.array([[[6.0, -50.0], [6.0, 50.0]]])
    scan = simulate(sc, far, [0.0, 0.0, 0.0], rng=0)
    # beams with 6 / sin θ > 8 return nothing
    expect_none = 6.0 / np.maximum(np.sin(sc.angles), 1e-12) > 8.0
    np.testing.assert_array_equal(scan.no_return, expect_none)
    assert np.all(np.isinf(scan.ranges[scan.no_return]))
    assert 0 < scan.n_returns == int(np.count_nonzero(~expect_none)) < 361


def test_lrf_noise_matches_eq26_monte_carlo() -> None:
    sc = LaserScanner.lms200(sigma_d=0.03, sigma_theta=0.0017)
    pose = np.array([0.0, 0.0, 0.0])
    true = cast_ranges(sc, WALL_X3, pose)
    rng = np.random.default_rng(7)
    sel = slice(120, 241)  # beams 60..120 deg: all hit within range
    dr, da = [], []
    for _ in range(200):
        s = simulate(sc, WALL_X3, pose, rng)
        dr.append(s.ranges[sel] - true[sel])
        da.append(s.angles[sel] - sc.angles[sel])
    dr_a, da_a = np.concatenate(dr), np.concatenate(da)
    # 24,200 samples: std within 3 %, mean within 4 standard errors
    assert np.std(dr_a) == pytest.approx(0.03, rel=0.03)
    assert np.std(da_a) == pytest.approx(0.0017, rel=0.03)
    assert abs(np.mean(dr_a)) < 4 * 0.03 / math.sqrt(dr_a.size)
    assert abs(np.mean(da_a)) < 4 * 0.0017 / math.sqrt(da_a.size)


def test_lrf_simulate_is_reproducible_and_noise_free_without_sigmas() -> None:
    office = builtin_line_map("office")
    sc = LaserScanner.lms200()
    pose = [6.0, 1.25, 0.2]
    a, b = simulate(sc, office, pose, rng=3), simulate(sc, office, pose, rng=3)
    np.testing.assert_array_equal(a.ranges, b.ranges)
    c = simulate(sc, office, pose, rng=4)
    assert not np.array_equal(a.ranges, c.ranges)
    quiet = sc.with_noise(sigma_d=0.0)
    clean = simulate(quiet, office, pose)
    np.testing.assert_array_equal(clean.ranges, cast_ranges(sc, office, pose))
    np.testing.assert_array_equal(clean.angles, sc.angles)


def test_lrf_simulate_rejects_bad_pose() -> None:
    sc = LaserScanner.lms200()
    with pytest.raises(InputError):
        simulate(sc, WALL_X3, [0.0, 0.0])
    with pytest.raises(InputError):
        simulate(sc, WALL_X3, [0.0, np.nan, 0.0])
    with pytest.raises(InputError):
        simulate(sc, WALL_X3, [[0.0, 0.0, 0.0]])


def test_lrf_scan_from_ranges_marks_invalid() -> None:
    s = Scan.from_ranges([1.0, np.nan, np.inf, 0.0, -1.0, 9.0, 2.0], np.arange(7) * 0.1, max_range=8.0)
    np.testing.assert_array_equal(s.no_return, [False, True, True, True, True, True, False])
    assert np.all(np.isinf(s.ranges[s.no_return]))
    pts = s.points_in_sensor()
    assert pts.shape == (2, 2)
    np.testing.assert_allclose(pts[1], [2.0 * math.cos(0.6), 2.0 * math.sin(0.6)])
    with pytest.raises(InputError, match="same length"):
        Scan.from_ranges([1.0, 2.0], [0.0])


def test_lrf_teslic_room_lines_have_36_beams_each() -> None:
    room = builtin_line_map("teslic_room")
    sc = LaserScanner.lms200(180, 1.0, "cm", sigma_d=0.0)
    for i, (first, last) in enumerate([(60, 95), (80, 115), (97, 132)]):
        r = cast_ranges(sc, room.segments[i : i + 1], [0.0, 0.0, math.pi / 2])
        hit = np.flatnonzero(np.isfinite(r))
        assert hit.size == 36
        assert np.degrees(sc.angles[hit[[0, -1]]]) == pytest.approx([first, last])
