"""Global localization from a window of scans joined by odometry (a corridor one scan cannot place)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.global_lines import FailureReason, global_localize
from loc2d.estimation.global_lines_window import (
    global_localize_window,
    inverse_pose_jacobian,
    lines_in_frame,
    stack_window,
)
from loc2d.estimation.line_ekf import LineEkfModel, extract
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import inverse_pose, relative_pose
from loc2d.maps.linemap import LineMap
from loc2d.sensors.lrf import LaserScanner, simulate
from loc2d.sensors.odometry import PoseIncrement
from loc2d.testing import assert_jacobian, numerical_jacobian

SCANNER = LaserScanner.create(fov_deg=360.0, resolution_deg=0.5, max_range=4.0, sigma_d=0.01)


def _corridor() -> LineMap:
    """A 30 m × 2.5 m corridor with one door niche (1.5 m wide, 0.5 m deep) in its south wall at x = 10."""
    segs = [
        [[0.0, 0.0], [9.25, 0.0]], [[9.25, 0.0], [9.25, -0.5]], [[9.25, -0.5], [10.75, -0.5]],
        [[10.75, -0.5], [10.75, 0.0]], [[10.75, 0.0], [30.0, 0.0]],
        [[0.0, 2.5], [30.0, 2.5]], [[0.0, 0.0], [0.0, 2.5]], [[30.0, 0.0], [30.0, 2.5]],
    ]  # fmt: skip
    return LineMap.from_segments(segs, name="corridor")


def test_window_places_the_robot_where_one_scan_cannot() -> None:
    line_map = _corridor()
    model = LineEkfModel.for_scanner(line_map, SCANNER)
    rng = np.random.default_rng(4)
    poses = np.array([[10.5 + k, 1.25 + 0.05 * math.sin(k), 0.02 * k] for k in range(6)])
    scans = [simulate(SCANNER, line_map, p, rng) for p in poses]
    lines = [extract(model, s.ranges, s.angles) for s in scans]
    last = (scans[-1].ranges, scans[-1].angles)
    single = global_localize(lines[-1], model, scan=last)
    assert not single
    assert single.reason == FailureReason.NO_PAIR
    cov = np.diag([0.01**2, 0.01**2, 0.003**2])
    incs = [PoseIncrement(relative_pose(poses[k], poses[k + 1]), cov) for k in range(5)]
    res = global_localize_window(lines, incs, model, scan=last)
    assert res
    best = res.best.pose
    assert np.hypot(*(best[:2] - poses[-1, :2])) < 0.1
    assert abs(float(wrap_angle(best[2] - poses[-1, 2]))) < math.radians(1.0)
    # the along-corridor uncertainty comes from the old scans through the odometry: larger than across
    assert res.best.cov[0, 0] > res.best.cov[1, 1]


def test_stack_of_one_scan_is_the_scan() -> None:
    line_map = _corridor()
    model = LineEkfModel.for_scanner(line_map, SCANNER)
    s = simulate(SCANNER, line_map, np.array([10.0, 1.0, 0.3]), 0)
    lines = extract(model, s.ranges, s.angles)
    st = stack_window([lines], [], model.mounting_pose)
    np.testing.assert_allclose(st.fits.r, lines.fits.r, atol=1e-12)
    np.testing.assert_allclose(wrap_angle(st.fits.psi - lines.fits.psi), 0.0, atol=1e-12)
    np.testing.assert_allclose(st.fits.cov, lines.fits.cov, atol=1e-15)
    with pytest.raises(InputError, match="increments"):
        stack_window([lines, lines], [], model.mounting_pose)


def test_lines_in_frame_jacobians() -> None:
    r = np.array([1.5, 0.3])
    psi = np.array([0.4, -2.0])
    pose = np.array([0.7, -0.4, 0.9])
    cov_line = np.zeros((2, 2, 2))

    def moved(p: np.ndarray) -> np.ndarray:
        rb, sb, _ = lines_in_frame(r, psi, cov_line, p, np.zeros((3, 3)))
        return np.stack([rb, sb], axis=1).reshape(-1)

    # the propagated covariance of a unit pose covariance is J Jᵀ: compare with J from differences
    _, _, cov_b = lines_in_frame(r, psi, cov_line, pose, np.eye(3))
    j = numerical_jacobian(moved, pose, angle_outputs=(1, 3)).reshape(2, 2, 3)
    np.testing.assert_allclose(cov_b, j @ np.swapaxes(j, 1, 2), atol=1e-6)
    assert_jacobian(inverse_pose, inverse_pose_jacobian(pose), pose, angle_outputs=(2,))
    # and with respect to each line: a unit line covariance propagates to J_l J_lᵀ
    _, _, cov_l = lines_in_frame(r, psi, np.tile(np.eye(2), (2, 1, 1)), pose, np.zeros((3, 3)))
    for k in range(2):

        def one(z: np.ndarray, k: int = k) -> np.ndarray:
            rb, sb, _ = lines_in_frame(z[:1], z[1:], np.zeros((1, 2, 2)), pose, np.zeros((3, 3)))
            return np.array([rb[0], sb[0]])

        jl = numerical_jacobian(one, np.array([r[k], psi[k]]), angle_outputs=(1,))
        np.testing.assert_allclose(cov_l[k], jl @ jl.T, atol=1e-6)


def test_hypothesizer_feeds_a_tracker_window() -> None:
    """The tracker-facing adapter returns the window's poses as Gaussians, best first."""
    from loc2d.estimation.global_lines_window import hypothesizer
    from loc2d.estimation.line_tracker import WindowScan

    line_map = _corridor()
    model = LineEkfModel.for_scanner(line_map, SCANNER)
    rng = np.random.default_rng(8)
    poses = np.array([[10.2 + 0.8 * k, 1.2, 0.0] for k in range(5)])
    scans = [simulate(SCANNER, line_map, p, rng) for p in poses]
    cov = np.diag([0.01**2, 0.01**2, 0.003**2])
    window = [WindowScan(extract(model, s.ranges, s.angles),
                         None if k == 0 else PoseIncrement(relative_pose(poses[k - 1], poses[k]), cov))
              for k, s in enumerate(scans)]  # fmt: skip
    attempt = hypothesizer(model)
    got = attempt(window, scans[-1].ranges, scans[-1].angles)
    assert got
    assert np.hypot(*(got[0].mean[:2] - poses[-1, :2])) < 0.1
    assert got[0].cov.shape == (3, 3)
    assert attempt(window[-1:], scans[-1].ranges, scans[-1].angles) == []  # one corridor scan: no pose
