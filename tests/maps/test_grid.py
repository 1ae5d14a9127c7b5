"""Occupancy grids: layout, validation, rendering a line map."""

from __future__ import annotations

import numpy as np
import pytest

from loc2d.errors import MapFormatError
from loc2d.maps.grid import OCCUPIED, OccupancyGrid, render_line_map
from loc2d.maps.linemap import LineMap


def test_world_to_cell_is_the_inverse_of_cell_centers_with_yaw() -> None:
    g = OccupancyGrid.create(np.zeros((7, 5)), 0.1, (1.0, -2.0, 0.3))
    centers = g.cell_centers()
    rows, cols = g.world_to_cell(centers)
    ii, jj = np.indices(g.shape)
    np.testing.assert_array_equal(rows, ii)
    np.testing.assert_array_equal(cols, jj)


def test_row_zero_is_at_the_origin() -> None:
    g = OccupancyGrid.create(np.zeros((4, 3)), 0.5, (0.0, 0.0, 0.0))
    assert g.world_to_cell(np.array([0.1, 0.1])) == (0, 0)
    assert g.world_to_cell(np.array([0.1, 1.9])) == (3, 0)


def test_render_marks_every_cell_a_segment_crosses_and_nothing_else() -> None:
    lm = LineMap.from_segments([[[0.0, 0.0], [2.0, 0.0]], [[0.0, 0.0], [0.0, 1.0]]])
    g = render_line_map(lm, 0.1, margin=0.5)
    occ = g.occupied()
    rows, cols = g.world_to_cell(np.array([[x, 0.0] for x in np.arange(0.0, 2.0, 0.05)]))
    assert occ[rows, cols].all()
    centers = g.cell_centers()[occ]
    # every occupied cell centre lies within half a diagonal of a segment
    d = np.minimum(
        np.hypot(np.clip(centers[:, 0], 0, 2) - centers[:, 0], centers[:, 1]),
        np.hypot(centers[:, 0], np.clip(centers[:, 1], 0, 1) - centers[:, 1]),
    )
    assert d.max() <= 0.1 * np.sqrt(2) / 2 + 1e-9
    assert int(np.count_nonzero(g.cells == OCCUPIED)) == int(occ.sum())
    assert np.count_nonzero(g.free()) == g.cells.size - occ.sum()


@pytest.mark.parametrize(
    ("cells", "res", "origin"),
    [
        (np.zeros((0, 3)), 0.1, (0, 0, 0)),
        (np.full((2, 2), 101), 0.1, (0, 0, 0)),
        (np.zeros((2, 2)), 0.0, (0, 0, 0)),
        (np.zeros((2, 2)), 0.1, (0, np.nan, 0)),
    ],
)
def test_bad_grids_are_rejected(cells: np.ndarray, res: float, origin: tuple[float, ...]) -> None:
    with pytest.raises(MapFormatError):
        OccupancyGrid.create(cells, res, origin)


def test_render_rejects_an_empty_map() -> None:
    with pytest.raises(MapFormatError, match="no segments"):
        render_line_map(LineMap.from_segments(np.zeros((0, 2, 2))), 0.1)
