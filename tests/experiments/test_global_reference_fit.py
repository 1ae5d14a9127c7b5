"""Registering reference scans to the map (`loc2d.experiments.global_reference_fit`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.experiments.global_reference import dense_reference
from loc2d.experiments.global_reference_fit import (
    RegistrationConfig,
    register_reference,
    register_scan,
    wall_field,
)
from loc2d.geometry.angles import wrap_angle
from loc2d.io.records import LaserRecord
from loc2d.maps.builtin import builtin_line_map, office_waypoints
from loc2d.sensors.lrf import LaserScanner, simulate

SCANNER = LaserScanner.create(fov_deg=180.0, resolution_deg=1.0, max_range=15.0, sigma_d=0.01)


def _poses(n: int, rng: np.random.Generator) -> np.ndarray:
    wp = office_waypoints()
    xy = wp[rng.integers(len(wp), size=n)] + rng.normal(0.0, 0.2, (n, 2))
    return np.c_[xy, rng.uniform(-np.pi, np.pi, n)]


def test_register_scan_recovers_pose_from_heading_and_position_offsets() -> None:
    """Scans simulated in the office at known poses; registration started 0.15 m and up to 15° off
    returns the pose within 0.5° and 3 cm in ≥ 90 % (the rest: corridors that leave the position along
    them open, which the check on the position only allows within the search box)."""
    line_map = builtin_line_map("office")
    field = wall_field(line_map)
    rng = np.random.default_rng(4)
    truth = _poses(30, rng)
    good = 0
    kept = 0
    for p in truth:
        s = simulate(SCANNER, line_map, p, rng)
        start = p + np.array([0.1, -0.11, math.radians(rng.uniform(-15, 15))])
        q, fit, ok = register_scan(field, s.ranges, s.angles, start)
        kept += ok
        heading_ok = abs(float(wrap_angle(q[2] - p[2]))) <= math.radians(0.5)
        good += ok and heading_ok and float(np.hypot(*(q[:2] - p[:2]))) <= 0.03
        if ok:
            assert fit >= 0.5
    assert kept >= 27
    assert good >= 27, f"{good} of 30"


def test_register_scan_refuses_a_scan_that_fits_nowhere_near() -> None:
    """A start 40° off is outside the ±20° box: the optimum sits on the box's edge or fits badly,
    and the scan gets no reference; a scan without returns is refused too."""
    line_map = builtin_line_map("office")
    field = wall_field(line_map)
    rng = np.random.default_rng(5)
    p = np.array([*office_waypoints()[3], 0.3])
    s = simulate(SCANNER, line_map, p, rng)
    _q, _fit, ok = register_scan(field, s.ranges, s.angles, p + np.array([0.0, 0.0, math.radians(40)]))
    assert not ok
    _q, fit, ok = register_scan(field, np.full(s.ranges.shape, np.inf), s.angles, p)
    assert not ok
    assert fit == 0.0


def test_register_reference_corrects_a_dense_reference_with_a_heading_error() -> None:
    """The dense reference from odometry with a heading error that grows away from the anchors (as
    odometry interpolated at mistimed stamps in turns does) is corrected to the true poses."""
    line_map = builtin_line_map("office")
    rng = np.random.default_rng(6)
    n = 40
    truth = _poses(1, rng) + np.c_[np.zeros((n, 2)), np.linspace(0.0, 1.5, n)]  # a turn in place
    odo = truth.copy()
    odo[:, 2] += np.radians(12.0) * np.sin(np.linspace(0, np.pi, n))  # heading error, 0 at the anchors
    t = np.arange(n) * 0.2
    ref = dense_reference(t, odo, t[[0, n - 1]], truth[[0, n - 1]], max_gap=10.0)
    recs = []
    for i in range(n):
        s = simulate(SCANNER, line_map, truth[i], rng)
        recs.append(LaserRecord(float(t[i]), s.ranges, s.angles, 15.0, None, odo[i].copy(), i))
    before = np.degrees(np.abs(wrap_angle(ref.poses[:, 2] - truth[:, 2])))
    out = register_reference(ref, recs, line_map)
    after = np.degrees(np.abs(wrap_angle(out.reference.poses[:, 2] - truth[:, 2])))
    assert before.max() > 10.0
    assert out.kept.mean() >= 0.9
    assert np.all(after[out.kept] <= 0.5)
    assert np.all(out.reference.valid == (ref.valid & out.kept))
    turned = np.abs(out.turn_rad[out.kept])
    np.testing.assert_allclose(turned, np.radians(before[out.kept]), atol=np.radians(0.5))


def test_registration_config_and_input_errors() -> None:
    with pytest.raises(InputError, match="sigma"):
        RegistrationConfig(sigma=0.0)
    with pytest.raises(InputError, match="min_fit"):
        RegistrationConfig(min_fit=1.5)
    line_map = builtin_line_map("office")
    t = np.arange(3) * 0.2
    ref = dense_reference(t, np.zeros((3, 3)), t[:1], np.zeros((1, 3)), max_gap=10.0)
    with pytest.raises(InputError, match="records"):
        register_reference(ref, [], line_map)
