"""Window start from range–bearing measurements (`loc2d.estimation.range_window_init`): the true
pose is found among the modes (best when the map is not self-similar), false measurements do not
outvote it, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.range_window_init import RangeVoteConfig, range_window_modes
from loc2d.geometry.angles import wrap_angle

LANDMARKS = np.array([[4.0, 0.5], [2.5, 3.5], [-1.5, 3.5], [-4.5, 1.0], [-3.5, -3.0], [1.0, -3.5],
                      [4.0, -2.5], [0.0, 5.0], [4.3, 0.8]])  # fmt: skip


def _window(seed: int, start: np.ndarray, n_false: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bearings, ranges and odometry poses (K, 3) of a robot turning on the spot and creeping
    forward from ``start``: every landmark within ±0.6 rad, σ_β = 0.01, σ_ρ = 0.03 + 2 %; plus
    ``n_false`` false measurements uniform in the field of view and 0.5–4 m."""
    rng = np.random.default_rng(seed)
    rel = np.stack([np.linspace(0, 0.3, 40), np.zeros(40), np.linspace(0, 2 * math.pi, 40)], -1)
    bs, rs, ps = [], [], []
    for p_rel in rel:
        c, s = math.cos(start[2]), math.sin(start[2])
        p = np.array([start[0] + c * p_rel[0] - s * p_rel[1], start[1] + s * p_rel[0] + c * p_rel[1],
                      start[2] + p_rel[2]])  # fmt: skip
        d = LANDMARKS - p[:2]
        beta = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - p[2])
        rho = np.hypot(d[:, 0], d[:, 1])
        for j in np.flatnonzero(np.abs(beta) <= 0.6):
            bs.append(beta[j] + rng.normal(0, 0.01))
            rs.append(rho[j] + rng.normal(0, 0.03 + 0.02 * rho[j]))
            ps.append(p_rel)
    for _ in range(n_false):
        bs.append(rng.uniform(-0.6, 0.6))
        rs.append(rng.uniform(0.5, 4.0))
        ps.append(rel[int(rng.integers(40))])
    return np.array(bs), np.array(rs), np.array(ps)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_true_start_is_the_best_mode(seed: int) -> None:
    start = np.array([0.5, -0.4, 0.3 + seed])
    b, r, rel = _window(seed, start, n_false=8)
    modes, votes = range_window_modes(b, r, rel, LANDMARKS, 6)
    assert modes.shape[0] >= 1
    assert np.all(np.diff(votes) <= 0)
    assert np.hypot(*(modes[0, :2] - start[:2])) < 0.1
    assert abs(float(wrap_angle(modes[0, 2] - start[2]))) < 0.05
    assert votes[0] >= 0.8 * (b.size - 8)


def test_too_few_measurements_give_no_mode_and_bad_input_raises() -> None:
    b, r, rel = _window(0, np.array([0.0, 0.0, 0.0]), n_false=0)
    modes, votes = range_window_modes(b[:2], r[:2], rel[:2], LANDMARKS, 4)
    assert modes.shape == (0, 3)
    assert votes.size == 0
    with pytest.raises(InputError, match="must agree"):
        range_window_modes(b, r[:-1], rel, LANDMARKS, 4)
    with pytest.raises(InputError, match="min_explained"):
        RangeVoteConfig(min_explained=1)


def test_min_landmarks_counts_distinct_landmarks() -> None:
    """Repeated sightings of two points (a parked teammate and one landmark) explain many measurements
    but only two distinct landmarks: modes with the default ``min_landmarks`` = 2, none with 3."""
    rng = np.random.default_rng(4)
    pose = np.array([0.0, 0.0, 0.0])
    pts = np.array([LANDMARKS[0], [2.0, 1.2]])  # a landmark, and an object 2.3 m ahead
    d = pts - pose[:2]
    beta0, rho0 = np.arctan2(d[:, 1], d[:, 0]), np.hypot(d[:, 0], d[:, 1])
    b = np.tile(beta0, 12) + rng.normal(0, 0.01, 24)
    r = np.tile(rho0, 12) + rng.normal(0, 0.03, 24)
    rel = np.zeros((24, 3))
    modes, _ = range_window_modes(b, r, rel, LANDMARKS, 4)
    assert modes.shape[0] >= 1
    modes3, _ = range_window_modes(b, r, rel, LANDMARKS, 4, RangeVoteConfig(min_landmarks=3))
    assert modes3.shape == (0, 3)
