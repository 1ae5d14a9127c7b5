"""The simulated LRF run: seeded, scans at the right instants, wheel readings that reproduce the path."""

from __future__ import annotations

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.maps.builtin import builtin_line_map, office_waypoints
from loc2d.sensors.lrf import LaserScanner, cast_ranges
from loc2d.sensors.odometry import DiffDrive, dead_reckoning
from loc2d.sim.lrf_run import clutter_boxes, simulate_lrf_run
from loc2d.sim.trajectory import waypoint_trajectory

OFFICE = builtin_line_map("office")


def _run(**kw: object):  # type: ignore[no-untyped-def]
    tr = waypoint_trajectory(office_waypoints(), speed=0.5, duration=10.0, dt=1 / 75)
    args = {"rng": 3, **kw}
    return tr, simulate_lrf_run(OFFICE, tr, LaserScanner.lms200(), DiffDrive.create(), **args)  # type: ignore[arg-type]


def test_run_shapes_and_seed() -> None:
    tr, run = _run()
    assert run.n_ticks == len(tr) == 750
    assert run.n_scans == 751
    assert run.ranges.shape == (751, 361)
    np.testing.assert_allclose(run.scan_stamps, tr.stamps)
    _, again = _run()
    np.testing.assert_array_equal(run.ranges, again.ranges)
    np.testing.assert_array_equal(run.wheel_rates, again.wheel_rates)
    _, other = _run(rng=4)
    assert not np.array_equal(run.ranges, other.ranges)
    assert run.seed == 3


def test_scan_noise_is_sigma_d_around_the_true_ranges() -> None:
    _, run = _run(scan_every=5)
    assert run.n_scans == 151
    clean = cast_ranges(run.scanner, OFFICE, run.true_poses[run.scan_ticks])
    ok = np.isfinite(run.ranges) & np.isfinite(clean)
    err = run.ranges[ok] - clean[ok]
    assert np.std(err) == pytest.approx(0.03, rel=0.03)
    assert abs(np.mean(err)) < 0.002


def test_noise_free_readings_reproduce_the_trajectory() -> None:
    drive = DiffDrive.create(sigma_rate_density=0.0, var_slip_per_rad=0.0)
    tr = waypoint_trajectory(office_waypoints(), speed=0.5, duration=30.0, dt=1 / 75)
    run = simulate_lrf_run(OFFICE, tr, LaserScanner.lms200(), drive, rng=0)
    dr = dead_reckoning(tr.poses[0], run.wheel_rates, run.dt, drive)
    # the mid-point model is O(Δs Δθ²) from the exact path; turns in place are exact
    np.testing.assert_allclose(dr[:, :2], tr.poses[:, :2], atol=1e-6)


def test_systematic_bias_makes_dead_reckoning_drift() -> None:
    drive = DiffDrive.create(sigma_rate_density=0.0, var_slip_per_rad=0.0)
    tr = waypoint_trajectory(office_waypoints(), speed=0.5, duration=60.0, dt=1 / 75)
    run = simulate_lrf_run(
        OFFICE, tr, LaserScanner.lms200(), drive, drive_true=drive.biased(radius_left_scale=1.01), rng=0
    )
    dr = dead_reckoning(tr.poses[0], run.wheel_rates, run.dt, drive)
    assert np.max(np.hypot(*(dr[:, :2] - tr.poses[:, :2]).T)) > 0.5


def test_clutter_is_seen_by_the_scanner() -> None:
    tr, clean = _run()
    start = tr.poses[0]
    # a box 1 m ahead of the start
    box = clutter_boxes([start[:2] + np.array([np.cos(start[2]), np.sin(start[2])])])
    assert box.shape == (4, 2, 2)
    _, cluttered = _run(clutter=box)
    assert np.nanmin(cluttered.ranges[0]) < 1.0 < np.nanmin(clean.ranges[0][np.isfinite(clean.ranges[0])])
    with pytest.raises(InputError):
        _run(scan_every=0)


def test_odometry_covariance_matches_the_simulated_wheel_noise() -> None:
    """Dead reckoning alone over 1 s windows (75 ticks) from the true pose is consistent —
    the filter's Q is the simulated wheel noise. 4 seeds × 30 windows = 120 NEES values of χ²₃:
    the standard error of their mean is 0.22."""
    from loc2d.geometry.angles import wrap_angle
    from loc2d.sensors.odometry import WheelTick, predict_wheels_fused

    tr = waypoint_trajectory(office_waypoints(), speed=0.5, duration=60.0, dt=1 / 75)
    drive = DiffDrive.create()
    vals, per_axis = [], []
    for seed in range(4):
        run = simulate_lrf_run(OFFICE, tr, LaserScanner.lms200(), drive, scan_every=100000, rng=seed)
        for k0 in range(0, run.n_ticks - 75, 150):
            x = run.true_poses[k0].copy()
            p = np.zeros((3, 3))
            for k in range(k0, k0 + 75):
                x, p = predict_wheels_fused(x, p, WheelTick(run.wheel_rates[k], float(run.dt[k])), drive)
            e = x - run.true_poses[k0 + 75]
            e[2] = float(wrap_angle(e[2]))
            vals.append(float(e @ np.linalg.solve(p, e)))
            per_axis.append(e**2 / np.diag(p))
    assert len(vals) == 120
    assert np.mean(vals) == pytest.approx(3.0, abs=0.7)
    np.testing.assert_allclose(np.mean(per_axis, axis=0), 1.0, atol=0.35)
