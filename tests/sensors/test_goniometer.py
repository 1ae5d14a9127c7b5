"""The rotating goniometer: per-bearing instants, bounded noise, occlusion, misses, false bearings."""

from __future__ import annotations

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.landmarks import builtin_landmark_map
from loc2d.sensors.goniometer import Goniometer, crossing_times, simulate_scan, simulate_static_scan


def _moving(v: float = 2.0, omega: float = 1.0, start: tuple[float, float, float] = (1.1, 1.1, 0.3)):
    def pose_at(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        return np.stack([start[0] + v * t, start[1] + 0.0 * t, start[2] + omega * t], axis=-1)

    return pose_at


def test_static_scan_sees_every_visible_landmark_within_the_bound() -> None:
    m = builtin_landmark_map()
    true = m.perturbed(1)
    g = Goniometer()
    pose = np.array([6.0, 3.2, 0.4])
    s = simulate_static_scan(g, true, pose, t_start=2.0, rng=5)
    expected = np.flatnonzero(true.visible(pose[:2], max_range=g.max_range))
    np.testing.assert_array_equal(np.sort(s.landmark_ids), expected)
    d = true.positions[s.landmark_ids] - pose[:2]
    truth = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - pose[2])
    err = np.abs(wrap_angle(s.bearings - truth))
    assert err.max() <= g.bound_alpha
    assert err.max() > 0.3 * g.bound_alpha  # noise is really applied
    assert np.all((s.stamps >= 2.0) & (s.stamps < 2.0 + g.period))
    assert np.all(np.diff(s.stamps) >= 0)
    assert s.t_end == pytest.approx(2.0 + 0.05)


def test_moving_robot_each_bearing_at_its_own_instant() -> None:
    m = builtin_landmark_map()
    g = Goniometer(bound_alpha=0.0)
    pose_at = _moving(v=2.0, omega=1.5)
    s = simulate_scan(g, m, pose_at, t_start=0.0, rng=0)
    assert len(s) >= 3
    p = pose_at(s.stamps)
    d = m.positions[s.landmark_ids] - p[:, :2]
    truth = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - p[:, 2])
    np.testing.assert_allclose(wrap_angle(s.bearings - truth), 0.0, atol=1e-9)
    # the beam points at the landmark at that instant
    np.testing.assert_allclose(wrap_angle(g.beam_angle(s.stamps, 0.0) - s.bearings), 0.0, atol=1e-9)
    # the robot really moves during the scan: a static model at t_start would be off
    p0 = pose_at(np.zeros(len(s)))
    d0 = m.positions[s.landmark_ids] - p0[:, :2]
    static = wrap_angle(np.arctan2(d0[:, 1], d0[:, 0]) - p0[:, 2])
    assert np.abs(wrap_angle(s.bearings - static)).max() > 1e-3


def test_crossing_times_converge() -> None:
    m = builtin_landmark_map()
    g = Goniometer()
    t, res = crossing_times(g, m.positions, _moving(), 0.0)
    ok = res < 1e-9
    assert ok.mean() > 0.9
    assert np.all((t >= 0.0) & (t < g.period))


def test_occlusion_and_max_range() -> None:
    m = builtin_landmark_map()
    g = Goniometer(max_range=3.0)
    pose = np.array([2.0, 3.2, 0.0])
    s = simulate_static_scan(g, m, pose, rng=1)
    d = np.linalg.norm(m.positions[s.landmark_ids] - pose[:2], axis=1)
    assert np.all(d <= 3.0)
    # landmark 6 (east face of the partition at x = 8) is never seen from the left room
    s_all = simulate_static_scan(Goniometer(), m, pose, rng=1)
    assert 6 not in s_all.landmark_ids
    assert 0 in s_all.landmark_ids


def test_miss_and_false_rates() -> None:
    m = builtin_landmark_map()
    g = Goniometer(p_miss=0.1, false_rate=0.05)
    rng = np.random.default_rng(3)
    pose = np.array([6.0, 3.2, 0.0])
    n_vis = int(m.visible(pose[:2]).sum())
    seen = false = 0
    scans = 400
    for _ in range(scans):
        s = simulate_static_scan(g, m, pose, rng=rng)
        seen += int(np.count_nonzero(s.landmark_ids >= 0))
        false += s.n_false
        assert np.all(np.abs(s.bearings) <= np.pi)
    miss_rate = 1.0 - seen / (scans * n_vis)
    assert miss_rate == pytest.approx(0.1, abs=0.02)
    assert false / seen == pytest.approx(0.05, abs=0.015)


def test_reproducible_and_validated() -> None:
    m = builtin_landmark_map()
    g = Goniometer(p_miss=0.2, false_rate=0.1)
    a = simulate_static_scan(g, m, [6.0, 3.0, 0.0], rng=11)
    b = simulate_static_scan(g, m, [6.0, 3.0, 0.0], rng=11)
    np.testing.assert_array_equal(a.bearings, b.bearings)
    np.testing.assert_array_equal(a.landmark_ids, b.landmark_ids)
    for bad in ({"rate_hz": 0.0}, {"bound_alpha": -1.0}, {"p_miss": 1.5}, {"false_rate": -0.1}):
        with pytest.raises(InputError):
            Goniometer(**bad)  # type: ignore[arg-type]
    with pytest.raises(InputError):
        simulate_static_scan(g, m, [1.0, 2.0], rng=0)
    with pytest.raises(InputError):
        simulate_scan(g, m, lambda t: np.zeros((2, 3)), 0.0, rng=0)
