"""The omnidirectional course and its bounded, correlated dead reckoning (Hanebeck & Schmidt §5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.geometry import angle_diff, relative_pose
from loc2d.sim.omni import (
    DeadReckoningModel,
    OmniCourse,
    integrate_increments,
    office_course,
    simulate_dead_reckoning,
)

SQUARE = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])


def test_course_is_closed_continuous_and_respects_speed() -> None:
    c = office_course(2.0)
    assert 30.0 < c.length < 36.0
    t = np.arange(0.0, 2.0 * c.period, 0.002)
    p = c.pose_at(t)
    step = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1) / 0.002
    assert step.max() <= 2.0 * (1 + 1e-6)
    assert step.max() > 1.99  # drives at top speed on the straights
    ends = c.pose_at(np.array([0.0, c.period]))
    np.testing.assert_allclose(ends, c.pose_at(np.array([0.0, 0.0])), atol=1e-9)
    # continuous heading: no jumps beyond the turn rate bound √(a/ρ)
    dpsi = np.abs(angle_diff(p[1:, 2], p[:-1, 2])) / 0.002
    assert dpsi.max() < 3.0
    # distance driven matches the arc length
    assert c.arc_length_at(np.array([c.period]))[0] == pytest.approx(c.length, rel=1e-9)


def test_fixed_heading_and_square_course() -> None:
    c = OmniCourse.from_waypoints(SQUARE, speed=1.0, heading="fixed", heading0=0.3, corner_radius=0.5)
    p = c.pose_at(np.linspace(0, c.period, 50))
    np.testing.assert_allclose(p[:, 2], 0.3)
    # fillets shorten the perimeter by (2 − π/2) ρ per right-angle corner
    assert c.length == pytest.approx(14.0 - 4 * (2 - math.pi / 2) * 0.5, rel=1e-3)


def test_course_bad_input() -> None:
    with pytest.raises(InputError):
        OmniCourse.from_waypoints(SQUARE[:2])
    with pytest.raises(InputError):
        OmniCourse.from_waypoints(SQUARE, speed=-1.0)
    with pytest.raises(InputError):
        OmniCourse.from_waypoints(np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]]))
    with pytest.raises(InputError):
        office_course().pose_at(np.array([np.nan]))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), dt=st.sampled_from([0.002, 0.01, 0.05, 0.3]))
def test_shape_bounds_contain_true_increments(seed: int, dt: float) -> None:
    c = office_course(2.0)
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 60.0, 400))
    model = DeadReckoningModel(bound_scale=0.02, bound_drift=math.radians(1.0), bias_period=20.0)
    stamps = np.concatenate([[0.0], t, t[-1] + dt * np.arange(1, 50)])
    dr = simulate_dead_reckoning(c.pose_at, stamps, model, rng)
    err = dr.increments - dr.true_increments
    err[:, 2] = angle_diff(dr.increments[:, 2], dr.true_increments[:, 2])
    np.testing.assert_allclose(err, dr.errors, atol=1e-12)
    m2 = np.einsum("ki,ki->k", err, np.linalg.solve(dr.shape_bounds, err[..., None])[..., 0])
    assert np.all(m2 <= 1.0)
    # the box bounds (not just the ellipsoid) hold per axis
    a = model.bounds(dr.increments)
    assert np.all(np.abs(err) <= a)


def test_errors_are_strongly_correlated_and_accumulate() -> None:
    c = office_course(2.0)
    t = np.arange(0.0, 60.0, 0.01)
    dr = simulate_dead_reckoning(c.pose_at, t, DeadReckoningModel(), 3)
    d = np.hypot(dr.true_increments[:, 0], dr.true_increments[:, 1])
    # heading error per metre: a slowly varying bias, so neighbouring steps agree in sign
    rate = dr.errors[:, 2] / np.maximum(d, 1e-9)
    moving = d > 1e-3
    r = rate[moving]
    corr = np.corrcoef(r[:-1], r[1:])[0, 1]
    assert corr > 0.5
    # dead-reckoning error grows (random walk would grow ~ √t; bias grows ~ t)
    est = dr.integrate(c.pose_at(np.array([0.0]))[0])
    truth = c.pose_at(t)
    e = np.hypot(est[:, 0] - truth[:, 0], est[:, 1] - truth[:, 1])
    assert e[-1] > 0.05
    assert e[len(e) // 10] < e[-1]


def test_integrate_true_increments_reproduces_truth() -> None:
    c = office_course(2.0)
    t = np.arange(0.0, 10.0, 0.02)
    truth = c.pose_at(t)
    inc = relative_pose(truth[:-1], truth[1:])
    poses = integrate_increments(truth[0], inc)
    np.testing.assert_allclose(poses[:, :2], truth[:, :2], atol=1e-9)
    np.testing.assert_allclose(angle_diff(poses[:, 2], truth[:, 2]), 0.0, atol=1e-9)


def test_dead_reckoning_bad_input() -> None:
    c = office_course()
    with pytest.raises(InputError):
        simulate_dead_reckoning(c.pose_at, [0.0])
    with pytest.raises(InputError):
        simulate_dead_reckoning(c.pose_at, [0.0, 1.0, 0.5])
    with pytest.raises(InputError):
        DeadReckoningModel(bound_scale=-0.1)
    with pytest.raises(InputError):
        DeadReckoningModel(bound_scale=0.6)


def test_heading_mode_is_an_enum() -> None:
    from loc2d.sim.omni import HeadingMode

    c = OmniCourse.from_waypoints(SQUARE, speed=1.0, heading="fixed", heading0=0.3)
    assert c.heading is HeadingMode.FIXED
    with pytest.raises(InputError, match="heading must be"):
        OmniCourse.from_waypoints(SQUARE, heading="sideways")
