"""Waypoint trajectories: through the waypoints, at the speed, turns in place, exact integration."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.geometry.angles import angle_diff
from loc2d.geometry.poses import compose_poses
from loc2d.maps.builtin import office_waypoints
from loc2d.sim.trajectory import arc_increment, waypoint_trajectory


def test_office_loop_passes_through_waypoints_at_speed() -> None:
    wp = office_waypoints()
    tr = waypoint_trajectory(wp, speed=0.5, turn_rate=0.8, dt=1 / 75)
    v, w = tr.velocities[:, 0], tr.velocities[:, 1]
    assert np.all(v <= 0.5 + 1e-12)
    assert np.all(np.abs(w) <= 0.8 + 1e-12)
    # every tick is a pure drive or a pure turn in place
    assert np.all((v == 0) | (w == 0))
    perimeter = float(np.sum(np.hypot(*(np.roll(wp, -1, axis=0) - wp).T)))
    assert tr.length == pytest.approx(perimeter, rel=1e-9)
    # all waypoints are visited (closed loop ends at the start)
    for p in wp:
        assert np.min(np.hypot(*(tr.poses[:, :2] - p).T)) < 1e-9
    np.testing.assert_allclose(tr.poses[-1, :2], wp[0], atol=1e-9)
    # driving ticks are nearly at the set speed
    assert np.median(v[v > 0]) == pytest.approx(0.5, rel=0.01)


def test_duration_repeats_the_loop_and_cuts() -> None:
    tr = waypoint_trajectory(office_waypoints(), speed=1.0, duration=200.0, dt=0.01)
    assert len(tr) == 20000
    assert tr.duration == pytest.approx(200.0)
    assert tr.length > 1.5 * 70.0  # more than one lap of the ~70 m corridor loop


@settings(max_examples=30, deadline=None)
@given(st.floats(-2, 2), st.floats(-2, 2), st.floats(0.01, 0.5))
def test_arc_increment_matches_fine_integration(v: float, w: float, dt: float) -> None:
    inc = arc_increment(v, w, dt)
    p = np.zeros(3)
    n = 400
    for _ in range(n):
        ds, dth = v * dt / n, w * dt / n
        p = compose_poses(p, [ds * np.cos(dth / 2), ds * np.sin(dth / 2), dth])  # mid-point step
    np.testing.assert_allclose(inc, p, atol=1e-6)


def test_pose_at_interpolates_exactly() -> None:
    tr = waypoint_trajectory(
        [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]], speed=1.0, turn_rate=1.0, dt=0.1, closed=False
    )
    np.testing.assert_allclose(tr.pose_at(tr.stamps), tr.poses, atol=1e-12)
    np.testing.assert_allclose(tr.pose_at(0.55), [0.55, 0.0, 0.0], atol=1e-12)
    # halfway through the turn at (2, 0): heading π/4
    t_turn = 2.0 + 0.5 * (np.pi / 2)
    p = tr.pose_at(t_turn)
    assert float(angle_diff(p[2], np.pi / 4)) == pytest.approx(0.0, abs=0.06)
    np.testing.assert_allclose(p[:2], [2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(tr.pose_at(1e9), tr.poses[-1])


def test_bad_input() -> None:
    with pytest.raises(InputError):
        waypoint_trajectory([[0.0, 0.0]])
    with pytest.raises(InputError):
        waypoint_trajectory([[0.0, 0.0], [0.0, 0.0]])
    with pytest.raises(InputError):
        waypoint_trajectory([[0.0, 0.0], [1.0, 0.0]], speed=0.0)
    with pytest.raises(InputError):
        waypoint_trajectory([[0.0, 0.0], [1.0, 0.0]], duration=5.0, closed=False)
