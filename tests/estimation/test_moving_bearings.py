"""The moving-object bearing test (`loc2d.estimation.moving_bearings`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.moving_bearings import MovingBearingConfig, dead_reckoned, moving_bearings


def _stream(target: np.ndarray, rng: np.random.Generator, sigma: float = 0.005) -> tuple[np.ndarray, ...]:
    """A camera standing still at the origin facing +x, one bearing per frame at 4 Hz to the points
    ``target`` (K, 2)."""
    k = target.shape[0]
    t = 0.25 * np.arange(k)
    b = np.arctan2(target[:, 1], target[:, 0]) + rng.normal(0.0, sigma, k)
    inc = np.zeros((k, 3))
    cov = np.tile(np.diag([1e-8, 1e-8, 1e-8]), (k, 1, 1))
    return t, b, inc, cov


def test_a_static_point_is_supported_and_a_crossing_object_is_moving() -> None:
    rng = np.random.default_rng(0)
    cfg = MovingBearingConfig(sigma_bearing=0.005)
    static = np.tile([3.0, 0.5], (40, 1))
    out = moving_bearings(*_stream(static, rng), cfg)
    assert out.supported[3:].all()
    assert not out.moving.any()
    # an object crossing the view at 0.3 m/s, 3 m away (0.1 rad/s, 4 σ per frame)
    cross = np.c_[np.full(40, 3.0), -1.0 + 0.075 * np.arange(40)]
    out = moving_bearings(*_stream(cross, rng), cfg)
    assert out.moving[8:].mean() > 0.9
    assert not out.moving[:2].any()  # too few earlier frames to judge: unknown


def test_dead_reckoned_composes_the_increments() -> None:
    inc = np.array([[1.0, 0.0, math.pi / 2], [1.0, 0.0, math.pi / 2], [1.0, 0.0, 0.0]])
    p = dead_reckoned(inc)
    np.testing.assert_allclose(p[-1], [0.0, 1.0, math.pi], atol=1e-12)
    np.testing.assert_allclose(dead_reckoned(inc, gain=0.0)[-1], [3.0, 0.0, 0.0], atol=1e-12)


def test_bad_input_is_named() -> None:
    with pytest.raises(InputError, match="window"):
        MovingBearingConfig(window=0.0)
    with pytest.raises(InputError, match="agree"):
        moving_bearings(np.zeros(3), np.zeros(2), np.zeros((3, 3)), np.zeros((3, 3, 3)))
