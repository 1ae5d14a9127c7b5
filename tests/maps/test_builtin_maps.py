"""Tests of loc2d.maps.builtin: the office and teslic_room maps and the office waypoint loop."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.geometry.angles import angle_diff
from loc2d.geometry.lines import line_from_points, ray_segment_intersection
from loc2d.geometry.poses import compose_poses
from loc2d.maps.builtin import BUILTIN_LINE_MAPS, TESLIC_TABLE3, builtin_line_map, office_waypoints
from loc2d.maps.linemap import LineMap
from loc2d.sensors.lrf import LaserScanner


def _point_segment_distance(p: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Distance from points (P, 2) to segments (M, 2, 2) → (P, M)."""
    a, b = seg[:, 0], seg[:, 1]
    ab = b - a
    t = np.einsum("pmi,mi->pm", p[:, None, :] - a[None], ab) / np.einsum("mi,mi->m", ab, ab)
    t = np.clip(t, 0.0, 1.0)
    foot = a[None] + t[..., None] * ab[None]
    return np.asarray(np.linalg.norm(p[:, None, :] - foot, axis=-1))


def _loop_samples(step: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Points along the closed waypoint loop and the heading of each leg."""
    wp = office_waypoints()
    pts, heads = [], []
    for a, b in zip(wp, np.roll(wp, -1, axis=0), strict=True):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        s = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
        pts.append(a + s * (b - a))
        heads.append(np.full(n, math.atan2(b[1] - a[1], b[0] - a[0])))
    return np.concatenate(pts), np.concatenate(heads)


def test_builtin_names_and_unknown_name() -> None:
    assert set(BUILTIN_LINE_MAPS) == {"office", "teslic_room"}
    for name in BUILTIN_LINE_MAPS:
        m = builtin_line_map(name)
        assert isinstance(m, LineMap)
        assert m.name == name
        assert len(m) >= 3
    with pytest.raises(InputError, match="office"):
        builtin_line_map("castle")


def test_builtin_office_size_and_wall_directions() -> None:
    office = builtin_line_map("office")
    (x0, y0), (x1, y1) = office.bounds
    assert 20.0 <= x1 - x0 <= 30.0
    assert 10.0 <= y1 - y0 <= 15.0
    # walls in several directions: at least three distinct line directions (mod π)
    dirs = np.unique(np.round(np.mod(office.psi, np.pi), 6))
    assert dirs.size >= 3


def test_builtin_office_waypoints_are_collision_free() -> None:
    office = builtin_line_map("office")
    wp = office_waypoints()
    assert wp.ndim == 2
    assert wp.shape[1] == 2
    assert wp.shape[0] >= 4
    # no leg crosses a wall
    for a, b in zip(wp, np.roll(wp, -1, axis=0), strict=True):
        d = b - a
        length = float(np.linalg.norm(d))
        t = ray_segment_intersection(a, (d / length)[None], office.segments)
        assert np.all(t > length)
    # every point of the loop keeps ≥ 1 m clearance
    pts, _ = _loop_samples(0.05)
    assert _point_segment_distance(pts, office.segments).min() >= 1.0
    # the loop is a loop of some tens of metres
    legs = np.linalg.norm(np.roll(wp, -1, axis=0) - wp, axis=1)
    assert 40.0 <= legs.sum() <= 80.0


def test_builtin_office_lms200_sees_two_non_parallel_walls_along_the_course() -> None:
    """From every point of the corridor loop, heading along or against the course, an LMS200
    (180°, 0.5°, 8 m) hits ≥ 5 beams on each of two walls whose directions differ by > 30°."""
    office = builtin_line_map("office")
    sc = LaserScanner.lms200(sigma_d=0.0)
    pts, heads = _loop_samples(0.25)
    for p, h in zip(pts, heads, strict=True):
        for heading in (h, h + math.pi):
            sp = compose_poses([p[0], p[1], heading], sc.mounting_pose)
            a = sp[2] + sc.angles
            t = ray_segment_intersection(sp[:2], np.stack([np.cos(a), np.sin(a)], -1), office.segments)
            hit = np.argmin(t, axis=1)[np.min(t, axis=1) <= sc.max_range]
            ids, counts = np.unique(hit, return_counts=True)
            seen = ids[counts >= 5]
            psi = np.mod(office.psi[seen], np.pi)
            spread = np.abs(angle_diff(2 * psi[:, None], 2 * psi[None, :])) / 2
            assert spread.max() > math.radians(30), (p, heading)


def test_builtin_teslic_room_matches_table3() -> None:
    room = builtin_line_map("teslic_room")
    r, psi = line_from_points(room.segments[:, 0], room.segments[:, 1])
    np.testing.assert_allclose(r, [row[0] for row in TESLIC_TABLE3], rtol=1e-12)
    np.testing.assert_allclose(np.degrees(psi), [row[1] for row in TESLIC_TABLE3], rtol=1e-12)
    np.testing.assert_allclose(room.r, r)


@pytest.mark.parametrize("name", BUILTIN_LINE_MAPS)
def test_builtin_maps_round_trip_json(tmp_path: Path, name: str) -> None:
    m = builtin_line_map(name)
    path = tmp_path / f"{name}.json"
    m.save(path)
    back = LineMap.load(path)
    np.testing.assert_array_equal(back.segments, m.segments)
    np.testing.assert_allclose(back.psi, m.psi)
    assert back.name == name
