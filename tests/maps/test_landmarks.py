"""LandmarkMap, the built-in office and its course (Hanebeck & Schmidt §2, Fig. 4)."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError, MapFormatError
from loc2d.maps.landmarks import (
    BUILTIN_LANDMARK_MAPS,
    LandmarkMap,
    builtin_landmark_map,
    hanebeck_course,
    line_of_sight,
)


def _course_samples(step: float = 0.05) -> np.ndarray:
    c = hanebeck_course()
    closed = np.vstack([c, c[:1]])
    pts = []
    for a, b in itertools.pairwise(closed):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        t = np.arange(n)[:, None] / n
        pts.append(a + (b - a) * t)
    return np.concatenate(pts)


def _dist_to_segments(points: np.ndarray, segs: np.ndarray) -> np.ndarray:
    a, b = segs[:, 0], segs[:, 1]
    ab = b - a
    t = np.clip(np.einsum("pmi,mi->pm", points[:, None] - a, ab) / np.sum(ab * ab, axis=1), 0, 1)
    closest = a + t[..., None] * ab
    return np.asarray(np.linalg.norm(points[:, None] - closest, axis=-1).min(axis=1))


def test_builtin_office_has_22_landmarks_walls_and_disc_bounds() -> None:
    m = builtin_landmark_map("hanebeck_office")
    assert "hanebeck_office" in BUILTIN_LANDMARK_MAPS
    assert len(m) == 22
    assert m.walls.shape[0] >= 6
    np.testing.assert_allclose(m.shape_bounds, np.broadcast_to(np.eye(2) * 1e-4, (22, 2, 2)))
    np.testing.assert_allclose(m.bound_radii, 0.01)
    with pytest.raises(InputError, match="unknown"):
        builtin_landmark_map("nope")


def test_json_round_trip(tmp_path: Path) -> None:
    m = builtin_landmark_map().perturbed(3)
    path = tmp_path / "lm.json"
    m.save(path)
    back = LandmarkMap.load(path)
    np.testing.assert_array_equal(back.positions, m.positions)
    np.testing.assert_array_equal(back.shape_bounds, m.shape_bounds)
    np.testing.assert_array_equal(back.walls, m.walls)
    assert back.name == m.name


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        ({"format": "other"}, "format"),
        ({"format": "loc2d.landmarkmap/1"}, "positions"),
        ({"format": "loc2d.landmarkmap/1", "positions": []}, "at least one"),
        ({"format": "loc2d.landmarkmap/1", "positions": [[0, "a"]]}, "not numeric"),
        ({"format": "loc2d.landmarkmap/1", "positions": [[0, float("nan")]]}, "finite"),
        (
            {"format": "loc2d.landmarkmap/1", "positions": [[0, 0]], "shape_bounds": [[[1, 0], [0, -1]]]},
            "positive definite",
        ),
        (
            {"format": "loc2d.landmarkmap/1", "positions": [[0, 0]], "walls": [[[0, 0], [0, 0]]]},
            "zero length",
        ),
    ],
)
def test_load_errors_name_file_and_field(tmp_path: Path, payload: dict[str, object], match: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(payload))
    with pytest.raises(MapFormatError, match=match) as info:
        LandmarkMap.load(path)
    assert "bad.json" in str(info.value)


def test_load_not_json_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "x.json"
    path.write_text("{not json")
    with pytest.raises(MapFormatError, match="not valid JSON"):
        LandmarkMap.load(path)
    with pytest.raises(MapFormatError, match="cannot read"):
        LandmarkMap.load(tmp_path / "missing.json")


def test_perturbed_lies_inside_bounds_and_is_reproducible() -> None:
    m = LandmarkMap.from_arrays(
        np.zeros((500, 2)), shape_bounds=np.array([[4e-4, 1e-4], [1e-4, 1e-4]]), name="t"
    )
    t = m.perturbed(7)
    d = t.positions - m.positions
    m2 = np.einsum("mi,mij,mj->m", d, np.linalg.inv(m.shape_bounds), d)
    assert np.all(m2 <= 1.0 + 1e-12)
    assert m2.max() > 0.9  # fills the ellipse, not a point
    np.testing.assert_array_equal(t.positions, m.perturbed(7).positions)


def test_line_of_sight_blocks_and_margin_releases_wall_ends() -> None:
    wall = np.array([[[1.0, -1.0], [1.0, 1.0]]])
    assert not line_of_sight([0.0, 0.0], [2.0, 0.0], wall)
    assert line_of_sight([0.0, 0.0], [0.9, 0.0], wall)
    # a target on the wall's face is not hidden by it
    assert line_of_sight([0.0, 0.0], [1.0, 0.5], wall)
    # crossing 1 cm from the wall end: blocked strictly, released with a 2 cm margin
    assert not line_of_sight([0.0, 0.99], [2.0, 0.99], wall)
    assert line_of_sight([0.0, 0.99], [2.0, 0.99], wall, margin=0.02)


def test_course_is_closed_collision_free_20_to_40_m_and_sees_3_landmarks() -> None:
    m = builtin_landmark_map()
    c = hanebeck_course()
    closed = np.vstack([c, c[:1]])
    length = float(np.sum(np.linalg.norm(np.diff(closed, axis=0), axis=1)))
    assert 20.0 <= length <= 40.0
    assert np.all(line_of_sight(closed[:-1], closed[1:], m.walls))
    pts = _course_samples()
    assert _dist_to_segments(pts, m.walls).min() >= 0.5
    n_visible = m.visible(pts, max_range=30.0).sum(axis=1)
    assert n_visible.min() >= 3


def test_unoccluded_landmarks_are_seen_in_cyclic_map_order_everywhere() -> None:
    """Hanebeck §2's ordering assumption, checked over the whole free space of the office."""
    m = builtin_landmark_map()
    rng = np.random.default_rng(0)
    pts = rng.uniform([0.1, 0.1], [11.9, 6.4], size=(3000, 2))
    pts = pts[_dist_to_segments(pts, m.walls) > 0.1]
    vis = m.visible(pts)
    for p, v in zip(pts, vis, strict=True):
        idx = np.flatnonzero(v)
        d = m.positions[idx] - p
        order = idx[np.argsort(np.arctan2(d[:, 1], d[:, 0]))]
        cyclic_descents = int(np.sum(np.diff(order) < 0)) + int(order[-1] > order[0])
        assert cyclic_descents <= 1, (p, order)


def test_visible_respects_range_and_input_shape() -> None:
    m = builtin_landmark_map()
    near = m.visible([2.0, 3.0], max_range=2.5)
    assert near.shape == (22,)
    d = np.linalg.norm(m.positions - [2.0, 3.0], axis=1)
    assert not np.any(near & (d > 2.5))
    with pytest.raises(InputError):
        m.visible([1.0, 2.0, 3.0])


def _crossing_reference(o: np.ndarray, t: np.ndarray, walls: np.ndarray, margin: float) -> np.ndarray:
    """The wall-crossing test written out with numpy (the former `line_of_sight`)."""
    d = (t - o)[..., None, :]
    a = walls[:, 0, :]
    e = walls[:, 1, :] - a
    ao = a - o[..., None, :]
    denom = d[..., 0] * e[:, 1] - d[..., 1] * e[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (ao[..., 0] * e[:, 1] - ao[..., 1] * e[:, 0]) / denom
        u = (ao[..., 0] * d[..., 1] - ao[..., 1] * d[..., 0]) / denom
    lim = margin / np.maximum(np.hypot(e[:, 0], e[:, 1]), 1e-300)
    hit = (denom != 0) & (s > 1e-12) & (s < 1.0 - 1e-9) & (u >= lim) & (u <= 1.0 - lim)
    return ~np.any(hit, axis=-1)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), margin=st.sampled_from([0.0, 0.05, 0.3]))
def test_line_of_sight_matches_the_reference_crossing_test(seed: int, margin: float) -> None:
    """One compiled wall-crossing test (`loc2d._kernels.visibility`) = the numpy formula, broadcast."""
    rng = np.random.default_rng(seed)
    walls = rng.uniform(0.0, 10.0, (7, 2, 2))
    o = rng.uniform(0.0, 10.0, (40, 1, 2))
    t = rng.uniform(0.0, 10.0, (1, 9, 2))
    ob, tb = np.broadcast_arrays(o, t)
    got = line_of_sight(o, t, walls, margin=margin)
    np.testing.assert_array_equal(got, _crossing_reference(ob, tb, walls, margin))
    # a target on a wall's face stays visible; the empty wall set blocks nothing
    assert line_of_sight([0.0, 0.0], [1.0, 0.0], [[[1.0, -1.0], [1.0, 1.0]]])
    assert np.all(line_of_sight(o, t, np.zeros((0, 2, 2))))
