"""Ray casting into hit / visit counts and the trinary grid a SLAM package writes from them."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.maps.grid import cast_rays_into, grid_from_counts


def _cells_on_segment(p: np.ndarray, q: np.ndarray, res: float) -> set[tuple[int, int]]:
    """Cells a dense sampling of p → q touches (reference for the voxel walk)."""
    t = np.linspace(0.0, 1.0, 20001)
    pts = p + t[:, None] * (q - p)
    ij = np.floor(pts[:, ::-1] / res).astype(int)
    return set(map(tuple, ij.tolist()))


@settings(max_examples=40)
@given(st.floats(0.3, 9.7), st.floats(0.3, 9.7), st.floats(0.3, 9.7), st.floats(0.3, 9.7))
def test_a_ray_visits_exactly_the_cells_it_crosses(x0: float, y0: float, x1: float, y1: float) -> None:
    res = 0.5
    hits = np.zeros((20, 20), np.int32)
    visits = np.zeros((20, 20), np.int32)
    # off the lattice by different amounts in x and y: no ray through a cell corner
    p, q = np.array([x0 + 0.0137, y0 + 0.0291]), np.array([x1 + 0.0137, y1 + 0.0291])
    cast_rays_into(hits, visits, (0.0, 0.0), res, p, q[None], [True])
    got = set(map(tuple, np.argwhere(visits > 0).tolist()))
    ref = _cells_on_segment(p, q, res)
    # a 4-connected walk through every cell the segment passes through: |Δi| + |Δj| + 1 cells (a
    # cell the segment only clips near a corner may fall between the reference's samples)
    assert ref <= got
    t = np.linspace(0.0, 1.0, 20001)
    pts = p + t[:, None] * (q - p)
    for i, j in got - ref:
        lo = np.array([j, i]) * res
        gap = np.hypot(*(np.clip(pts, lo, lo + res) - pts).T).min()
        assert gap <= 1e-3
    end = tuple(np.floor(q[::-1] / res).astype(int).tolist())
    first = tuple(np.floor(p[::-1] / res).astype(int).tolist())
    assert len(got) == abs(end[0] - first[0]) + abs(end[1] - first[1]) + 1
    assert np.all(visits <= 1)
    assert hits[end] == 1
    assert hits.sum() == 1
    assert first in got


def test_counts_make_a_trinary_grid_with_unknown_where_no_ray_went() -> None:
    hits = np.zeros((10, 10), np.int32)
    visits = np.zeros((10, 10), np.int32)
    start = np.array([0.55, 0.55])
    ends = np.array([[0.55, 0.95], [0.95, 0.55], [0.35, 0.55]])  # returns in three cells
    cast_rays_into(hits, visits, (0.0, 0.0), 0.1, start, ends, [True, True, False])
    g = grid_from_counts(hits, visits, 0.1, (0.0, 0.0))
    assert g.cells[9, 5] == 100
    assert g.cells[5, 9] == 100
    assert g.cells[5, 3] == 0  # a beam without a return only frees
    assert g.cells[5, 5] == 0
    assert g.cells[7, 5] == 0
    assert g.cells[0, 0] == -1
    assert int(np.count_nonzero(g.cells >= 0)) == int(np.count_nonzero(visits))
    # a cell hit once in four visits is occupied at the 0.25 ratio, free at 0.3
    h = np.array([[1]], np.int32)
    v = np.array([[4]], np.int32)
    assert grid_from_counts(h, v, 0.1, (0, 0)).cells[0, 0] == 100
    assert grid_from_counts(h, v, 0.1, (0, 0), occupied_ratio=0.3).cells[0, 0] == 0


def test_rays_leaving_the_grid_stop_and_bad_input_is_named() -> None:
    hits = np.zeros((5, 5), np.int32)
    visits = np.zeros((5, 5), np.int32)
    cast_rays_into(hits, visits, (0.0, 0.0), 1.0, (2.5, 2.5), [[20.0, 2.5], [np.nan, 1.0]], [True, True])
    np.testing.assert_array_equal(visits[2], [0, 0, 1, 1, 1])
    assert hits.sum() == 0
    with pytest.raises(InputError, match="int32"):
        cast_rays_into(hits.astype(np.int64), visits, (0, 0), 1.0, (0, 0), [[1, 1]], [True])
    with pytest.raises(InputError, match="hit flags"):
        cast_rays_into(hits, visits, (0, 0), 1.0, (0, 0), [[1, 1]], [True, False])
    with pytest.raises(InputError, match="resolution"):
        cast_rays_into(hits, visits, (0, 0), 0.0, (0, 0), [[1, 1]], [True])
    with pytest.raises(InputError, match="occupied_ratio"):
        grid_from_counts(hits, visits, 1.0, (0, 0), occupied_ratio=0.0)
