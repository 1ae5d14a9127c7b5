"""The bearing-window initialiser (`loc2d.estimation.window_init`): the vote against a plain reference,
pose recovery, ambiguity and too few bearings."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.window_init import (
    WindowVoteConfig,
    distinct_pose,
    initialize_window,
    predicted_bearings,
    vote_grid,
    window_modes,
)
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import compose_poses

LANDMARKS = np.array([[0.0, 0.0], [6.0, 0.5], [5.5, 5.0], [0.5, 6.0], [3.0, 7.5], [-1.0, 3.0]])
START = np.array([2.5, 2.0, 0.4])
AREA = np.array([[-1.0, -1.0], [6.0, 7.5]])


def _window(noise: float = 0.003) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The robot drives a line then an arc, seeing every landmark inside ±34° at each frame."""
    rng = np.random.default_rng(3)
    bearings, stamps, rels = [], [], []
    for k in range(40):
        r = np.array([0.05 * k, 0.0, 0.0]) if k < 20 else np.array([1.0, 0.0, 0.15 * (k - 19)])
        pose = compose_poses(START, r)
        b = wrap_angle(np.arctan2(LANDMARKS[:, 1] - pose[1], LANDMARKS[:, 0] - pose[0]) - pose[2])
        for bb in b[np.abs(b) < math.radians(34)]:
            bearings.append(bb + rng.normal(0, noise))
            stamps.append(0.25 * k)
            rels.append(r)
    return np.array(bearings), np.array(stamps), np.array(rels)


def _reference_votes(grid, bearings, stamps, rel, cfg):  # type: ignore[no-untyped-def]
    """The vote written out in numpy, bearing by bearing (with misses)."""
    votes = np.zeros(grid.votes.shape, dtype=np.intp)
    cost = np.zeros(grid.votes.shape)
    frames = np.flatnonzero(np.r_[True, np.diff(stamps) > 1e-6, True])
    for h, th0 in enumerate(grid.headings):
        starts = np.column_stack([grid.gx, grid.gy, np.full(grid.gx.size, th0)])
        pred, rng = predicted_bearings(starts, rel, LANDMARKS)  # (G, K, M)
        err = np.abs(wrap_angle(bearings[None, :, None] - pred))
        err = np.where(rng <= cfg.max_range, err, np.inf)
        best = np.minimum(err.min(axis=2), cfg.tolerance)
        v = np.count_nonzero(best < cfg.tolerance, axis=1)
        misses = np.zeros(grid.gx.size, dtype=np.intp)
        for a, b in itertools.pairwise(frames):
            in_view = (np.abs(pred[:, a, :]) <= cfg.fov) & (rng[:, a, :] <= cfg.seen_range)
            seen = np.any(
                np.abs(wrap_angle(bearings[a:b, None][None] - pred[:, a, None, :])) < cfg.tolerance, axis=1
            )
            misses += np.count_nonzero(in_view & ~seen, axis=1)
        votes[h] = v - np.round(cfg.miss_weight * misses).astype(np.intp)
        cost[h] = best.sum(axis=1)
    return votes, cost


@pytest.mark.parametrize("miss_weight", [0.0, 0.5])
def test_vote_kernel_matches_a_plain_reference(miss_weight: float) -> None:
    bearings, stamps, rels = _window()
    cfg = WindowVoteConfig(
        grid=1.0, heading_step=math.radians(30), tolerance=0.05, miss_weight=miss_weight, seen_range=5.0
    )
    grid = vote_grid(bearings, stamps, rels, LANDMARKS, AREA, cfg)
    votes, cost = _reference_votes(grid, bearings, stamps, rels, cfg)
    np.testing.assert_array_equal(grid.votes, votes)
    np.testing.assert_allclose(grid.cost, cost, rtol=1e-12, atol=1e-12)


def test_window_initialiser_recovers_pose() -> None:
    bearings, stamps, rels = _window()
    cfg = WindowVoteConfig(grid=0.25, heading_step=math.radians(5), tolerance=0.02)
    got = initialize_window(bearings, stamps, rels, LANDMARKS, AREA, cfg)
    assert got is not None
    pose, votes = got
    assert votes >= 0.8 * len(bearings)
    assert np.hypot(*(pose[:2] - START[:2])) < 0.1
    assert abs(wrap_angle(pose[2] - START[2])) < math.radians(2)
    # two bearings are not enough
    assert initialize_window(bearings[:2], stamps[:2], rels[:2], LANDMARKS, AREA, cfg) is None
    modes, mv = window_modes(bearings, stamps, rels, LANDMARKS, AREA, 4, cfg)
    assert 1 <= modes.shape[0] <= 4
    assert np.all(np.diff(mv) <= 0)
    assert np.hypot(*(modes[0, :2] - START[:2])) < 0.3
    for i in range(1, modes.shape[0]):
        assert distinct_pose(modes[i], list(modes[:i]))
    none, _ = window_modes(bearings[:2], stamps[:2], rels[:2], LANDMARKS, AREA, 4, cfg)
    assert none.shape == (0, 3)


def test_config_is_validated() -> None:
    with pytest.raises(InputError, match="grid"):
        WindowVoteConfig(grid=0.0)
    with pytest.raises(InputError, match="miss_weight"):
        WindowVoteConfig(miss_weight=-1.0)
    with pytest.raises(InputError, match="min_fraction"):
        WindowVoteConfig(min_fraction=2.0)


@pytest.mark.parametrize("miss_weight", [0.0, 0.5])
def test_vote_wedges_equal_the_full_grid_kernel_bit_for_bit(miss_weight: float) -> None:
    """The wedge-restricted vote visits fewer cells but gives the same votes and costs as the kernel
    that tests every cell (random bearings, including clutter, headings on and off the grid axes)."""
    from loc2d.estimation._window_init_kernel import vote_kernel, vote_params, vote_wedges

    rng = np.random.default_rng(11)
    bearings, stamps, rels = _window()
    bearings = np.concatenate([bearings, rng.uniform(-0.6, 0.6, 10)])
    stamps = np.concatenate([stamps, np.full(10, stamps[-1])])
    rels = np.vstack([rels, np.repeat(rels[-1:], 10, axis=0)])
    xs = np.arange(-1.0, 6.0 + 1e-9, 0.25)
    ys = np.arange(-1.0, 7.5 + 1e-9, 0.25)
    gx, gy = (np.ascontiguousarray(a.ravel()) for a in np.meshgrid(xs, ys, indexing="ij"))
    heads = np.r_[np.arange(-math.pi, math.pi, math.radians(7.0)), 0.0, 0.5 * math.pi, -0.5 * math.pi]
    frames = np.flatnonzero(np.r_[True, np.diff(stamps) > 1e-6, True]).astype(np.intp)
    for tol, max_range in ((0.1, 10.0), (0.3, 4.0)):
        params = vote_params(tol, max_range, 0.5, 4.0, miss_weight)
        v1, c1 = vote_kernel(gx, gy, heads, bearings, rels, LANDMARKS, frames, params)
        v2, c2 = vote_wedges(xs, ys, heads, bearings, rels, LANDMARKS, frames, params)
        np.testing.assert_array_equal(v1, v2)
        np.testing.assert_array_equal(c1, c2)
        assert np.count_nonzero(v1 > 0) > 0
