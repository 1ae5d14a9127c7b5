"""Warehouse world: deterministic, the stated geometry and sensor, initialisable or a reported failure."""

from __future__ import annotations

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.association import Initialization, initialize_pose
from loc2d.sensors.goniometer import Goniometer, simulate_scan
from loc2d.sets.ellipsoid import Ellipsoid
from loc2d.sim.warehouse import (
    WarehouseConfig,
    simulate_local_scans,
    simulate_warehouse,
    warehouse_course,
    warehouse_gonio,
    warehouse_map,
)

CFG = WarehouseConfig(n_landmarks=200, n_aisles=4)


def test_map_is_deterministic_and_sized() -> None:
    a = warehouse_map(CFG, np.random.default_rng(1))
    b = warehouse_map(CFG, np.random.default_rng(1))
    c = warehouse_map(CFG, np.random.default_rng(2))
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not np.array_equal(a.positions, c.positions)
    assert len(a) == 200
    assert a.walls.shape[0] % 4 == 0
    assert a.walls.shape[0] > 0
    _lo, _hi = a.bounds
    density = len(a) / ((CFG.length) * CFG.n_aisles * CFG.period_y)
    assert 0.2 < density < 0.35


def test_reflectors_are_visible_from_their_aisle_and_hidden_behind_racks() -> None:
    m = warehouse_map(CFG, np.random.default_rng(3))
    y0 = 0.5 * CFG.aisle_width  # centreline of aisle 0
    here = np.array([CFG.cross_aisle + 0.5 * CFG.length, y0])
    vis = m.visible(here, max_range=CFG.max_range)
    assert 6 <= np.count_nonzero(vis) <= 16
    # every visible reflector lies in this aisle (the rack hides the next one)
    assert np.all(np.abs(m.positions[vis, 1] - y0) < 0.5 * CFG.aisle_width)


def test_course_drives_the_aisles_at_two_metres_per_second() -> None:
    course = warehouse_course(CFG)
    t = np.linspace(1.0, 3.0, 5)
    s = course.arc_length_at(t)
    assert np.allclose(np.diff(s), 2.0 * np.diff(t), rtol=0.02)
    assert course.length > CFG.n_aisles * CFG.length


def test_simulated_scans_have_the_stated_error_rates() -> None:
    run = simulate_warehouse(CFG, 4.0, np.random.default_rng(5))
    again = simulate_warehouse(CFG, 4.0, np.random.default_rng(5))
    np.testing.assert_array_equal(run.bearings, again.bearings)
    assert len(run.scans) == 80
    assert run.true_poses.shape == (80, 3)
    ids = run.landmark_ids
    assert 0.01 < np.mean(ids < 0) < 0.12  # ≈ 5 % false bearings
    gonio = warehouse_gonio(CFG)
    assert gonio.p_miss == 0.1
    assert gonio.rate_hz == 20.0
    assert gonio.max_range == CFG.max_range
    assert np.all(np.diff(run.stamps) >= 0)


def test_initialisation_in_the_warehouse_never_returns_a_wrong_pose() -> None:
    m = warehouse_map(CFG, np.random.default_rng(7))
    run = simulate_warehouse(CFG, 3.0, np.random.default_rng(7))
    lo, hi = m.bounds
    c = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo) * 1.5 + 1.0
    prior = Ellipsoid(np.r_[c, 0.0], np.diag([half[0] ** 2, half[1] ** 2, (2 * np.pi) ** 2]))
    gonio = warehouse_gonio(CFG)
    right = 0
    for q in range(0, 60, 6):
        scan = run.scans[q]
        pose = run.course.pose_at(np.array([scan.t_end]))[0]
        res = initialize_pose(
            scan.bearings,
            run.nominal_map,
            prior,
            gonio.bound_alpha,
            max_range=gonio.max_range,
            method="index",
            config=None,
        )
        if isinstance(res, Initialization):
            # the robot moves 10 cm during a scan: compare with the scan's end within that
            assert np.linalg.norm(res.pose[:2] - pose[:2]) < 0.3
            right += 1
        else:
            assert res.reason
    assert right >= 3


def test_end_reflectors_face_the_cross_aisles() -> None:
    cfg = WarehouseConfig(n_landmarks=200, n_aisles=4, end_reflectors=2)
    m = warehouse_map(cfg, np.random.default_rng(3))
    blocks = len(np.arange(cfg.cross_aisle, cfg.cross_aisle + cfg.length, cfg.block_length + cfg.cross_aisle))
    assert len(m) == 200 + 2 * 2 * blocks * (cfg.n_aisles - 1)
    # from the end cross aisle, beside rack 0's end face, its two end reflectors are in view
    x_end = cfg.cross_aisle + cfg.length
    here = np.array([x_end + 0.5 * cfg.cross_aisle, cfg.aisle_width + 0.5 * cfg.rack_depth])
    vis = m.visible(here, max_range=cfg.max_range)
    ends = np.abs(m.positions[:, 0] - (x_end + cfg.inset)) < 1e-9
    assert np.count_nonzero(vis & ends) >= 2
    none = warehouse_map(CFG, np.random.default_rng(3))
    assert np.count_nonzero(none.visible(here, max_range=CFG.max_range)
                            & (np.abs(none.positions[:, 0] - (x_end + CFG.inset)) < 1e-9)) == 0


def test_bad_config() -> None:
    with pytest.raises(InputError):
        WarehouseConfig(jitter=1.0)
    with pytest.raises(InputError):
        WarehouseConfig(n_landmarks=3, n_aisles=4)
    with pytest.raises(InputError):
        WarehouseConfig(end_reflectors=-1)
    with pytest.raises(InputError):
        simulate_warehouse(CFG, 0.0)


def test_local_scans_see_what_the_whole_map_shows() -> None:
    """Without misses, false bearings or noise, the local-map scans name the same landmarks at the
    same bearings as `simulate_scan` on the whole map."""
    m = warehouse_map(CFG, np.random.default_rng(3))
    course = warehouse_course(CFG)
    gonio = Goniometer(max_range=CFG.max_range, bound_alpha=1e-12)
    starts = 17.0 + np.arange(30) * gonio.period
    local = simulate_local_scans(gonio, m, course.pose_at, starts, np.random.default_rng(1), chunk=7)
    assert len(local) == starts.size
    for t, scan in zip(starts, local, strict=True):
        whole = simulate_scan(gonio, m, course.pose_at, float(t), np.random.default_rng(2))
        assert np.array_equal(np.sort(scan.landmark_ids), np.sort(whole.landmark_ids))
        a = scan.bearings[np.argsort(scan.landmark_ids)]
        b = whole.bearings[np.argsort(whole.landmark_ids)]
        np.testing.assert_allclose(np.angle(np.exp(1j * (a - b))), 0.0, atol=1e-6)
