"""Tests of loc2d.features.segmentation: clustering + split-and-merge (Teslić 2010 §2.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.features.segmentation import Segmentation, SegmentationConfig, segment_scan
from loc2d.geometry.lines import ray_segment_intersection
from loc2d.geometry.poses import compose_poses
from loc2d.maps.builtin import builtin_line_map, office_waypoints
from loc2d.sensors.lrf import LaserScanner, cast_ranges, simulate

LMS = LaserScanner.lms200(sigma_d=0.0)  # 361 beams over 0..180°, mounting yaw −π/2
POSE0 = np.array([0.0, 0.0, 0.0])  # robot at the origin looking along +x


def _owner(scanner: LaserScanner, segments: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Index of the wall each beam hits first (−1: none within range)."""
    sp = compose_poses(pose, scanner.mounting_pose)
    a = sp[2] + scanner.angles
    t = ray_segment_intersection(sp[:2], np.stack([np.cos(a), np.sin(a)], -1), np.asarray(segments))
    return np.where(t.min(axis=1) <= scanner.max_range, t.argmin(axis=1), -1)


def _scan(segments: list[list[list[float]]], sigma_d: float = 0.0, seed: int = 0, pose=POSE0):  # type: ignore[no-untyped-def]
    sc = LMS.with_noise(sigma_d=sigma_d)
    segs = np.asarray(segments, dtype=float)
    return simulate(sc, segs, pose, rng=seed), _owner(sc, segs, np.asarray(pose))


def _incidence(wall: np.ndarray, sensor_pose: np.ndarray, rng: float) -> float:
    """Angle [deg] between a beam of range ``rng`` hitting ``wall`` and the wall's line."""
    d = wall[1] - wall[0]
    r_line = abs(d[0] * (sensor_pose[1] - wall[0, 1]) - d[1] * (sensor_pose[0] - wall[0, 0])) / np.hypot(*d)
    return math.degrees(math.asin(min(r_line / rng, 1.0)))


def _points_in_robot(ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Scan points in the robot frame (LMS200 mounting yaw −π/2)."""
    a = angles - math.pi / 2
    return np.stack([ranges * np.cos(a), ranges * np.sin(a)], -1)


def _check_partition(seg: Segmentation, n_min: int) -> None:
    """Segments are disjoint, contiguous in processing order and at least n_min long."""
    assert np.all(seg.stops - seg.starts >= n_min)
    assert np.all(seg.starts[1:] >= seg.stops[:-1])
    all_idx = np.concatenate(seg.indices()) if len(seg) else np.zeros(0, int)
    assert np.unique(all_idx).size == all_idx.size


# ------------------------------------------------------------------------------ basic cases
@pytest.mark.parametrize("sigma_d", [0.0, 0.01, 0.03])
def test_segmentation_single_wall_is_one_segment_with_every_point(sigma_d: float) -> None:
    wall = [[[2.0, -3.0], [2.0, 3.0]]]  # x = 2, ahead of the robot
    for seed in range(20):
        scan, owner = _scan(wall, sigma_d, seed)
        seg = segment_scan(scan.ranges, scan.angles)
        assert len(seg) == 1, seed
        # no point lost: every returned beam is in the segment
        np.testing.assert_array_equal(seg.indices()[0], np.flatnonzero(~scan.no_return))
        np.testing.assert_array_equal(np.flatnonzero(owner == 0), np.flatnonzero(~scan.no_return))


@pytest.mark.parametrize("sigma_d", [0.0, 0.03])
def test_segmentation_corner_gives_two_segments_split_at_the_corner(sigma_d: float) -> None:
    walls = [[[3.0, -4.0], [3.0, 1.0]], [[3.0, 1.0], [-1.0, 1.0]]]  # an L: ahead, then left
    for seed in range(20):
        scan, owner = _scan(walls, sigma_d, seed)
        seg = segment_scan(scan.ranges, scan.angles)
        assert len(seg) == 2, seed
        _check_partition(seg, 5)
        for idx, wall in zip(seg.indices(), (0, 1), strict=True):
            wrong = idx[owner[idx] != wall]
            # only beams at the corner may go either way: within noise (3σ + spacing) of it
            pts = _points_in_robot(scan.ranges[wrong], scan.angles[wrong])
            assert np.all(np.hypot(pts[:, 0] - 3.0, pts[:, 1] - 1.0) < 3 * sigma_d + 0.05), (seed, wall)
            assert wrong.size <= 3
        # nothing lost at the split
        assert sum(len(i) for i in seg.indices()) == scan.n_returns


def test_segmentation_gap_between_collinear_walls_is_not_bridged() -> None:
    # a wall x = 2 with a 0.9 m door gap; beams through the gap see nothing (max range)
    walls = [[[2.0, -3.0], [2.0, -0.45]], [[2.0, 0.45], [2.0, 3.0]]]
    scan, owner = _scan(walls)
    seg = segment_scan(scan.ranges, scan.angles, SegmentationConfig(max_range=8.0))
    assert len(seg) == 2
    for idx, wall in zip(seg.indices(), (0, 1), strict=True):
        assert np.all(owner[idx] == wall)
    # same with a far wall behind the gap: three segments, none across the gap
    scan, owner = _scan([*walls, [[6.0, -3.0], [6.0, 3.0]]])
    seg = segment_scan(scan.ranges, scan.angles)
    assert len(seg) == 3
    for idx in seg.indices():
        assert np.unique(owner[idx]).size == 1


def test_segmentation_depth_jump_is_a_break() -> None:
    # two parallel walls, the second 0.5 m behind: a niche edge
    walls = [[[2.0, -3.0], [2.0, 0.0]], [[2.5, 0.0], [2.5, 3.0]]]
    scan, owner = _scan(walls, 0.01, 1)
    seg = segment_scan(scan.ranges, scan.angles)
    assert len(seg) == 2
    for idx in seg.indices():
        assert np.unique(owner[idx]).size == 1


def test_segmentation_drops_invalid_beams_and_max_range() -> None:
    wall = np.array([[[2.0, -30.0], [2.0, 30.0]]])
    true = cast_ranges(LMS.with_noise(sigma_d=0.0), wall, POSE0)
    ranges = true.copy()
    ranges[100] = np.nan
    ranges[101] = -1.0
    ranges[102] = 0.0
    angles = LMS.angles
    # beams beyond R_LRF = 4 m are dropped: 2 / sin θ > 4 ⇔ θ < 30° or > 150°
    seg = segment_scan(ranges, angles, SegmentationConfig(max_range=4.0))
    kept = np.concatenate(seg.indices())
    assert not np.isin([100, 101, 102], kept).any()
    assert np.all(true[kept] <= 4.0)
    assert kept.size == np.count_nonzero(true <= 4.0) - 3
    # a single wall broken only by 3 dropped beams stays one segment (its neighbours are close)
    assert len(seg) == 1
    # nothing valid: no segments
    empty = segment_scan(np.full(361, np.inf), angles)
    assert len(empty) == 0
    assert empty.x.shape == (0,)


def test_segmentation_small_clusters_are_dropped() -> None:
    # a post (2.4 cm wide) 1 m ahead: 2-3 beams, fewer than N_min = 5
    walls = [[[1.0, -0.012], [1.0, 0.012]], [[4.0, -6.0], [4.0, 6.0]]]
    scan, owner = _scan(walls)
    seg = segment_scan(scan.ranges, scan.angles)
    for idx in seg.indices():
        assert np.all(owner[idx] == 1)
    seg3 = segment_scan(scan.ranges, scan.angles, SegmentationConfig(n_min=2))
    assert any(np.all(owner[idx] == 0) for idx in seg3.indices())


# ------------------------------------------------------------------------------ 360° wrap
def _full_scanner() -> LaserScanner:
    return LaserScanner.create(fov_deg=360, resolution_deg=0.5, max_range=8.0, start_angle_deg=-180)


def test_segmentation_wrap_joins_first_and_last_cluster() -> None:
    sc = _full_scanner()
    # walls around the sensor; the wall behind (x = -2) crosses the scan's start/end at ±180°;
    # a gap in the front wall keeps the scan from being one closed ring
    walls = np.array(
        [
            [[-2.0, -3.0], [-2.0, 3.0]],
            [[-2.0, 3.0], [5.0, 3.0]],
            [[5.0, 3.0], [5.0, 0.6]],
            [[5.0, -0.6], [5.0, -3.0]],
            [[5.0, -3.0], [-2.0, -3.0]],
        ]
    )
    pose = np.zeros(3)
    ranges = cast_ranges(sc, walls, pose)
    owner = _owner(sc, walls, pose)
    seg = segment_scan(ranges, sc.angles)  # wrap detected from the angles
    assert len(seg) == 5
    back = [idx for idx in seg.indices() if np.count_nonzero(owner[idx] == 0) > idx.size // 2]
    assert len(back) == 1
    idx = back[0]
    assert 0 in idx  # one segment across the wrap
    assert sc.n_beams - 1 in idx
    assert np.count_nonzero(owner[idx] != 0) <= 2  # the corner beams may go either way
    assert abs(np.count_nonzero(owner == 0) - np.count_nonzero(owner[idx] == 0)) <= 2
    # the same scan without wrap: the back wall is cut in two at the scan start
    seg_nowrap = segment_scan(ranges, sc.angles, SegmentationConfig(wrap=False))
    assert len(seg_nowrap) == 6


def test_segmentation_closed_room_ring_is_opened_at_a_corner() -> None:
    sc = _full_scanner()
    box = np.array(
        [
            [[-2.0, -3.0], [4.0, -3.0]],
            [[4.0, -3.0], [4.0, 2.0]],
            [[4.0, 2.0], [-2.0, 2.0]],
            [[-2.0, 2.0], [-2.0, -3.0]],
        ]
    )
    for pose in (np.zeros(3), np.array([0.5, -0.7, 2.0])):
        ranges = cast_ranges(sc, box, pose)
        owner = _owner(sc, box, pose)
        seg = segment_scan(ranges, sc.angles)
        assert len(seg) == 4
        for idx in seg.indices():
            _, counts = np.unique(owner[idx], return_counts=True)
            assert idx.size - counts.max() <= 2  # a corner beam at either end may go either way
        assert sum(len(i) for i in seg.indices()) == sc.n_beams


# ------------------------------------------------------------------------------ properties
@settings(max_examples=40, deadline=None)
@given(
    n_edges=st.integers(1, 5),
    seed=st.integers(0, 10_000),
)
def test_segmentation_polyline_pieces_cover_every_point(n_edges: int, seed: int) -> None:
    """A convex chain of walls at 1.5-4 m, each seen by ≥ 20 beams: one segment per wall, the
    segments partition the points (none lost at a split) and each lies on one wall."""
    rng = np.random.default_rng(seed)
    cuts = np.sort(rng.choice(np.arange(25, 336), size=n_edges - 1, replace=False)) if n_edges > 1 else []
    bounds = [0, *cuts, 360]
    if np.any(np.diff(bounds) < 22):
        return
    th = LMS.angles[np.array(bounds)] - math.pi / 2  # robot-frame directions of the corners
    dist = rng.uniform(1.5, 4.0, size=len(bounds))
    corners = np.stack([dist * np.cos(th), dist * np.sin(th)], -1)
    # stretch the first and last walls a little so the end beams hit
    corners[0] += (corners[0] - corners[1]) * 0.05
    corners[-1] += (corners[-1] - corners[-2]) * 0.05
    walls = np.stack([corners[:-1], corners[1:]], axis=1)
    turn = np.diff(np.unwrap(np.arctan2(*(walls[:, 1] - walls[:, 0]).T[::-1])))
    if np.any(np.abs(np.degrees(turn)) < 25):  # nearly collinear walls are one line
        return
    ranges = cast_ranges(LMS, walls, POSE0)
    owner = _owner(LMS, walls, POSE0)
    seg = segment_scan(ranges, LMS.angles, SegmentationConfig(cluster_distance=10.0))
    _check_partition(seg, 5)
    assert len(seg) == n_edges
    assert sum(len(i) for i in seg.indices()) == np.count_nonzero(np.isfinite(ranges))
    for idx in seg.indices():
        _, counts = np.unique(owner[idx], return_counts=True)
        assert idx.size - counts.max() <= 1


def test_segmentation_noisy_long_wall_is_rarely_over_split() -> None:
    """Monte Carlo: a corridor wall 1.25 m to the side, σd = 30 mm, 300 scans: one segment in
    ≥ 99 % (measured: 3 in 1000 over-split, at a noise spike near the wall's end).

    The wall ends 6 m ahead, so every beam meets it at ≥ 11.8°, above the default grazing angle
    (10°) of the adaptive clustering threshold; below it points are too sparse to chain."""
    walls = [[[-1.0, 1.25], [6.0, 1.25]]]
    counts = []
    for seed in range(300):
        scan, _ = _scan(walls, 0.03, seed)
        seg = segment_scan(scan.ranges, scan.angles, SegmentationConfig(max_range=8.0))
        counts.append(len(seg))
    assert min(counts) >= 1
    assert sum(c != 1 for c in counts) <= 3


def test_segmentation_office_walls_found_once() -> None:
    """Simulated office scans (LMS200, σd = 30 mm) along the corridor loop: every wall seen by
    ≥ 12 beams is found; at most 1 % of the walls come out split in two, and at most 1 % of the
    segments hold points of another wall farther than 15 cm off their own (points of a wall seen
    edge-on, < 5° incidence, excepted: they lie along the beams)."""
    office = builtin_line_map("office")
    sc = LaserScanner.lms200(sigma_d=0.03)
    cfg = SegmentationConfig(max_range=8.0)
    rng = np.random.default_rng(2024)
    wp = office_waypoints()
    n_walls = n_split = n_impure = n_segments = 0
    for _ in range(80):
        i = rng.integers(len(wp))
        a, b = wp[i], wp[(i + 1) % len(wp)]
        p = a + rng.uniform() * (b - a) + rng.normal(0.0, 0.1, 2)
        heading = math.atan2(b[1] - a[1], b[0] - a[0]) + rng.choice([0.0, math.pi]) + rng.normal(0, 0.1)
        pose = np.array([p[0], p[1], heading])
        scan = simulate(sc, office, pose, rng)
        owner = _owner(sc, office.segments, pose)
        seg = segment_scan(scan.ranges, scan.angles, cfg)
        _check_partition(seg, 5)
        n_segments += len(seg)
        majority: dict[int, list[int]] = {}
        for q, idx in enumerate(seg.indices()):
            vals, counts = np.unique(owner[idx], return_counts=True)
            major = int(vals[counts.argmax()])
            foreign = idx[owner[idx] != major]
            sp = compose_poses(pose, sc.mounting_pose)
            # points of a wall seen edge-on (< 5° incidence) lie along the beams: not checked
            foreign = np.array(
                [b for b in foreign if _incidence(office.segments[owner[b]], sp, scan.ranges[b]) > 5]
            )
            if foreign.size:  # foreign points must be within noise of the segment's wall
                w = office.segments[major]
                d = w[1] - w[0]
                sel = np.isin(seg.beam_index, foreign)
                x, y = seg.x[sel], seg.y[sel]
                c, s = math.cos(sp[2]), math.sin(sp[2])
                wx, wy = sp[0] + c * x - s * y, sp[1] + s * x + c * y
                off = np.abs(d[0] * (wy - w[0, 1]) - d[1] * (wx - w[0, 0])) / np.hypot(*d)
                n_impure += bool(np.any(off >= 0.15))
            majority.setdefault(major, []).append(q)
        for wall in np.unique(owner[(owner >= 0) & ~scan.no_return]):
            hits = np.count_nonzero((owner == wall) & ~scan.no_return)
            if hits >= 12:
                assert wall in majority, (pose, wall)
        for wall, qs in majority.items():
            n_walls += 1
            big = [q for q in qs if np.count_nonzero(owner[seg.indices()[q]] == wall) >= 5]
            n_split += len(big) > 1
    assert n_split <= 0.01 * n_walls, (n_split, n_walls)
    # a segment across a corner happens only at features of ~15 cm seen nearly edge-on (e.g. the
    # step between a corridor wall and a niche's back wall, right at the niche's edge)
    assert n_impure <= 0.01 * n_segments, (n_impure, n_segments)


# ------------------------------------------------------------------------------ validation
def test_segmentation_config_and_input_validation() -> None:
    with pytest.raises(InputError, match="n_min"):
        SegmentationConfig(n_min=1)
    with pytest.raises(InputError, match="cluster_distance"):
        SegmentationConfig(cluster_distance=0.0)
    with pytest.raises(InputError, match="max_range"):
        SegmentationConfig(max_range=-1.0)
    with pytest.raises(InputError, match="grazing_angle"):
        SegmentationConfig(grazing_angle=2.0)
    with pytest.raises(InputError, match="equal length"):
        segment_scan(np.ones(5), np.ones(4))
    with pytest.raises(InputError, match="1-D"):
        segment_scan(np.ones((2, 5)), np.ones((2, 5)))


def test_segmentation_paper_fixed_threshold_splits_grazing_walls() -> None:
    """With grazing_angle=None (the paper's fixed 15 cm) a wall seen at grazing incidence far away
    falls apart; the adaptive threshold (default) keeps it whole."""
    walls = [[[-1.0, 0.8], [9.0, 0.8]]]
    scan, _ = _scan(walls, 0.0, 0)
    fixed = segment_scan(scan.ranges, scan.angles, SegmentationConfig.paper(max_range=8.0))
    adaptive = segment_scan(scan.ranges, scan.angles, SegmentationConfig(max_range=8.0))
    assert len(adaptive) == 1
    assert adaptive.n_points[0] > fixed.n_points.max()
