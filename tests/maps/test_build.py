"""Segment merging into a line map."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.geometry.poses import transform_points
from loc2d.maps.build import MapBuildConfig, direction_difference, merge_segments, merged_to_map


def _pieces(rng: np.random.Generator, p: np.ndarray, q: np.ndarray, n: int, noise: float) -> np.ndarray:
    """n random overlapping sub-segments of the segment p-q with end-point noise."""
    out = []
    for _ in range(n):
        a, b = np.sort(rng.uniform(0, 1, 2))
        b = max(b, a + 0.2)
        seg = np.stack([p + a * (q - p), p + min(b, 1.0) * (q - p)])
        out.append(seg + rng.normal(0, noise, (2, 2)))
    return np.array(out)


def test_two_walls_and_an_outlier() -> None:
    rng = np.random.default_rng(1)
    w1 = _pieces(rng, np.array([0.0, 1.0]), np.array([6.0, 1.0]), 40, 0.005)
    w2 = _pieces(rng, np.array([5.0, 0.0]), np.array([5.0, 5.0]), 40, 0.005)
    outlier = np.array([[[2.0, 3.0], [2.3, 3.4]]])
    merged = merge_segments(np.concatenate([w1, w2, outlier]))
    assert sorted(merged.support.tolist()) == [1, 40, 40]
    lm = merged_to_map(merged, MapBuildConfig(min_support=3))
    assert len(lm) == 2
    assert lm.support.tolist() == [40, 40]
    # each merged wall lies on its true line within a few mm and spans (nearly) its true extent
    horiz = int(np.argmin(np.abs(lm.segments[:, 0, 1] - lm.segments[:, 1, 1])))
    seg = lm.segments[horiz]
    np.testing.assert_allclose(seg[:, 1], 1.0, atol=0.01)
    assert np.ptp(seg[:, 0]) > 5.0


def test_parallel_close_walls_stay_apart_and_gaps_split() -> None:
    a = np.array([[[0.0, 0.0], [2.0, 0.0]]] * 5)
    b = np.array([[[0.0, 0.2], [2.0, 0.2]]] * 5)  # 20 cm away: another wall
    c = np.array([[[3.0, 0.0], [4.0, 0.0]]] * 5)  # collinear but 1 m gap (a door)
    merged = merge_segments(np.concatenate([a, b, c]))
    assert len(merged.support) == 3
    assert merged.support.tolist() == [5, 5, 5]


def test_merge_is_frame_invariant() -> None:
    rng = np.random.default_rng(3)
    segs = np.concatenate(
        [_pieces(rng, np.array([0.0, 0.0]), np.array([4.0, 0.5]), 20, 0.003),
         _pieces(rng, np.array([0.0, 2.0]), np.array([-3.0, 5.0]), 20, 0.003)]
    )  # fmt: skip
    pose = np.array([10.0, -4.0, 2.1])
    m1 = merge_segments(segs)
    m2 = merge_segments(transform_points(pose, segs.reshape(-1, 2)).reshape(-1, 2, 2))
    assert sorted(m1.support.tolist()) == sorted(m2.support.tolist())
    moved = transform_points(pose, m1.segments.reshape(-1, 2)).reshape(-1, 2, 2)
    for s in moved:  # every moved segment matches one of m2 (end points in either order)
        d = np.minimum(
            np.abs(m2.segments - s).max(axis=(1, 2)), np.abs(m2.segments[:, ::-1] - s).max(axis=(1, 2))
        )
        assert d.min() < 1e-6


@settings(max_examples=25, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(0.5, 5.0), st.integers(2, 30))
def test_collinear_pieces_merge_into_one(angle: float, length: float, n: int) -> None:
    d = np.array([math.cos(angle), math.sin(angle)])
    t = np.linspace(0, length, n + 1)
    segs = np.stack([t[:-1, None] * d, (t[1:, None] + 0.01) * d], axis=1)
    merged = merge_segments(segs)
    assert merged.support.tolist() == [n]
    assert np.hypot(*(merged.segments[0, 1] - merged.segments[0, 0])) == pytest.approx(
        length + 0.01, abs=1e-6
    )
    assert merged.rms_distance[0] < 1e-6


def test_direction_difference_and_validation() -> None:
    assert direction_difference(0.1, math.pi + 0.1) == pytest.approx(0.0, abs=1e-12)
    assert direction_difference(0.0, math.pi / 2) == pytest.approx(math.pi / 2)
    with pytest.raises(InputError):
        MapBuildConfig(max_distance=-1.0)
    with pytest.raises(InputError):
        merge_segments(np.zeros((3, 2)))
    empty = merge_segments(np.zeros((0, 2, 2)))
    assert len(empty.support) == 0
    assert len(merged_to_map(empty)) == 0
    # NaN and zero-length segments are ignored, not propagated
    m = merge_segments(np.array([[[0, 0], [0, 0]], [[np.nan, 0], [1, 0]], [[0, 0], [1, 0]]], dtype=float))
    assert m.support.tolist() == [1]
