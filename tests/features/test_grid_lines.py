"""Wall lines from occupancy grids: chains, round trip line map → grid → lines, covariance, config."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.features.grid_lines import (
    GridLinesConfig,
    boundary_cells,
    extract_grid_lines,
    quantisation_covariance,
    trace_chains,
)
from loc2d.features.linefit import fit_jacobian
from loc2d.maps.grid import OccupancyGrid, render_line_map
from loc2d.maps.linemap import LineMap


def _distance_to_segment(points: np.ndarray, seg: np.ndarray) -> np.ndarray:
    p, q = seg
    d = q - p
    t = np.clip((points - p) @ d / (d @ d), 0.0, 1.0)
    return np.asarray(np.hypot(*(p + t[:, None] * d - points).T))


def _recovered(truth: np.ndarray, found: LineMap, tol: float, max_angle_deg: float = 6.0) -> bool:
    """Every true segment's sample points lie within ``tol`` of some found segment, and the found
    segment is parallel within ``max_angle_deg``."""
    pts = truth[0] + np.linspace(0.1, 0.9, 9)[:, None] * (truth[1] - truth[0])
    u = (truth[1] - truth[0]) / np.linalg.norm(truth[1] - truth[0])
    best = np.full(len(pts), np.inf)
    for s in found.segments:
        v = (s[1] - s[0]) / np.linalg.norm(s[1] - s[0])
        if abs(u @ v) > math.cos(math.radians(max_angle_deg)):
            best = np.minimum(best, _distance_to_segment(pts, s))
    return bool(np.all(best <= tol))


def test_chains_cover_every_cell_once_in_neighbour_order() -> None:
    mask = np.zeros((12, 15), dtype=bool)
    mask[2, 1:13] = True  # a wall
    mask[2:10, 7] = True  # a wall ending on it (T junction)
    mask[9, 2:5] = True  # a separate short piece
    rows, cols, starts = trace_chains(mask)
    owned = set()
    for k in range(len(starts) - 1):
        r, c = rows[starts[k] : starts[k + 1]], cols[starts[k] : starts[k + 1]]
        assert np.all(np.maximum(abs(np.diff(r)), abs(np.diff(c))) == 1)  # 8-neighbours in order
        owned |= set(zip(r.tolist(), c.tolist(), strict=True))
    assert owned == set(zip(*np.nonzero(mask), strict=True))
    # the T junction's branch reaches the wall: the junction cell is its end point too
    assert rows.shape[0] == int(mask.sum()) + 1
    assert len(starts) - 1 == 3


def test_boundary_cells_need_a_free_edge_neighbour() -> None:
    cells = np.full((5, 6), -1)
    cells[1:4, 1:5] = 100  # a block, free only on its left
    cells[:, 0] = 0
    b = boundary_cells(OccupancyGrid.create(cells, 0.1))
    np.testing.assert_array_equal(np.argwhere(b)[:, 1], [1, 1, 1])


def test_a_room_gives_its_four_walls_through_the_cell_centres() -> None:
    corners = np.array([[0.013, 0.021], [4.013, 0.121], [3.94, 3.121], [-0.087, 3.021]])
    segs = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)
    g = render_line_map(LineMap.from_segments(segs), 0.05)
    res = extract_grid_lines(g)
    assert len(res.line_map) == 4
    for s in segs:
        assert _recovered(s, res.line_map, 0.025)
    assert np.all(res.line_map.support >= 50)
    assert res.line_map.meta["resolution"] == 0.05
    assert res.n_boundary > 0
    assert len(res.line_map.meta["cov_line"]) == 4


def test_thick_walls_give_one_line_per_side() -> None:
    cells = np.zeros((40, 60), dtype=np.int16)
    cells[18:22, 5:55] = 100  # a wall four cells thick
    g = OccupancyGrid.create(cells, 0.05, (0.0, 0.0, 0.0))
    lm = extract_grid_lines(g).line_map
    ys = sorted(float(s[:, 1].mean()) for s in lm.segments if abs(s[1, 1] - s[0, 1]) < 0.02)
    assert len(ys) == 2  # the two long sides (the short ends are below the split distance)
    np.testing.assert_allclose(ys, [18.5 * 0.05, 21.5 * 0.05], atol=0.01)


def test_unknown_behind_a_wall_is_not_a_wall_side() -> None:
    cells = np.full((30, 40), -1, dtype=np.int16)
    cells[:15] = 0
    cells[15:18] = 100  # seen only from below
    lm = extract_grid_lines(OccupancyGrid.create(cells, 0.1)).line_map
    assert len(lm) == 1
    np.testing.assert_allclose(lm.segments[:, :, 1], 1.55, atol=1e-9)


@settings(max_examples=25)
@given(
    st.floats(0.0, math.pi),
    st.floats(0.8, 3.0),
    st.floats(0.0, 1.0),
    st.floats(0.0, 1.0),
    st.sampled_from([0.03, 0.05, 0.1]),
)
def test_round_trip_recovers_a_segment_within_a_cell(
    angle: float, length: float, x0: float, y0: float, res: float
) -> None:
    p = np.array([x0, y0])
    seg = np.stack([p, p + length * np.array([math.cos(angle), math.sin(angle)])])
    g = render_line_map(LineMap.from_segments(seg[None]), res)
    lm = extract_grid_lines(g).line_map
    assert 1 <= len(lm) <= 2
    # cells quantise the direction: a segment whose cells span two rows can come back as one straight
    # row (the lone end cell is below the minimum length), a tilt of up to atan(2 res / length)
    assert _recovered(seg, lm, res, max(6.0, math.degrees(math.atan(2 * res / length))))
    ends = lm.segments.reshape(-1, 2)
    assert min(np.hypot(*(ends - seg[0]).T)) <= 1.5 * res
    assert min(np.hypot(*(ends - seg[1]).T)) <= 1.5 * res


def test_covariance_equals_first_order_propagation_of_the_cell_noise() -> None:
    # n points evenly along a segment: σ² Σ_j J_j J_jᵀ from the oLSQ Jacobian vs the closed form
    rng = np.random.default_rng(3)
    for _ in range(5):
        p = rng.uniform(-5, 5, 2)
        d = rng.normal(size=2)
        d /= np.linalg.norm(d)
        n, length, sigma = 60, 2.4, 0.05 / math.sqrt(12)
        t = (np.arange(n) + 0.5) / n * length
        pts = p + t[:, None] * d
        jac = fit_jacobian(pts[:, 0], pts[:, 1], "olsq")  # (2, n, 2)
        ref = sigma**2 * np.einsum("inj,knj->ik", jac, jac)
        seg = np.stack([p, p + length * d])[None]
        cov = quantisation_covariance(seg, np.array([n]), sigma)[0]
        np.testing.assert_allclose(cov, ref, rtol=2e-3, atol=1e-12)


def test_covariance_matches_the_scatter_of_fits_to_jittered_points() -> None:
    # Monte Carlo: cell-centre points off a line by uniform errors in the cell (σ = res/√12 per axis)
    rng = np.random.default_rng(7)
    res, n, length = 0.05, 40, 2.0
    d = np.array([math.cos(0.4), math.sin(0.4)])
    p = np.array([1.0, 2.0])
    t = (np.arange(n) + 0.5) / n * length
    base = p + t[:, None] * d
    fits = []
    for _ in range(2000):
        pts = base + rng.uniform(-res / 2, res / 2, base.shape)
        c = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - c)
        nrm = vt[1] * np.sign(vt[1] @ c)
        fits.append((nrm @ c, math.atan2(nrm[1], nrm[0])))
    f = np.array(fits)
    cov = quantisation_covariance(np.stack([p, p + length * d])[None], np.array([n]), res / math.sqrt(12))[0]
    np.testing.assert_allclose(np.cov(f.T), cov, rtol=0.12)


def test_config_validation_and_empty_grid() -> None:
    with pytest.raises(InputError, match="free_threshold"):
        GridLinesConfig(free_threshold=70)
    with pytest.raises(InputError, match="n_min"):
        GridLinesConfig(n_min=2)
    with pytest.raises(InputError, match="split_cells"):
        GridLinesConfig(split_cells=-1.0)
    with pytest.raises(InputError, match="trim_points"):
        GridLinesConfig(trim_points=-1)
    with pytest.raises(InputError, match="through_cells"):
        GridLinesConfig(through_cells=9)
    with pytest.raises(InputError, match="OccupancyGrid"):
        extract_grid_lines(np.zeros((3, 3)))  # type: ignore[arg-type]
    empty = extract_grid_lines(OccupancyGrid.create(np.zeros((10, 10)), 0.1))
    assert len(empty.line_map) == 0
    assert empty.cov.shape == (0, 2, 2)


def test_a_branch_goes_on_through_a_two_cell_wall_up_to_through_cells() -> None:
    mask = np.zeros((15, 20), dtype=bool)
    mask[5, :] = True  # a wall two cells thick (both rows boundary), traced first from its thin end
    mask[6, 3:] = True
    mask[7:13, 10] = True  # a door frame ending on it
    for through, extra in ((0, 0), (1, 1), (3, 2)):
        rows, cols, starts = trace_chains(mask, through)
        assert rows.shape[0] == int(mask.sum()) + extra
        stub = [k for k in range(len(starts) - 1) if 12 in rows[starts[k] : starts[k + 1]].tolist()]
        assert len(stub) == 1
        sr = rows[starts[stub[0]] : starts[stub[0] + 1]]
        sc = cols[starts[stub[0]] : starts[stub[0] + 1]]
        assert np.all(sc == 10)
        assert sorted(sr.tolist()) == list(range(7 - extra, 13))
    with pytest.raises(InputError, match="through"):
        trace_chains(mask, -1)
