"""DESIGN.md's public contract: the names users and outside checks call, with their documented behaviour."""

import numpy as np

import loc2d.estimation
import loc2d.features
import loc2d.geometry
import loc2d.sets


def test_wrap_angle_contract() -> None:
    assert loc2d.geometry.wrap_angle(np.pi) == -np.pi


def test_fit_line_contract_shapes_and_order() -> None:
    rng = np.random.default_rng(0)
    t = np.linspace(-1.0, 1.0, 20)
    # batch of 4 segments on the line y = 3 (r = 3, ψ = π/2), sensor at the origin
    x = np.broadcast_to(t, (4, 20)).copy()
    y = 3.0 + 0.001 * rng.standard_normal((4, 20))
    for method in ("clsq", "olsq"):
        fit = loc2d.features.fit_line(x, y, method=method, sigma_d=0.001, sigma_theta=0.0)
        assert fit.r.shape == (4,)
        assert fit.psi.shape == (4,)
        assert fit.cov.shape == (4, 2, 2)
        np.testing.assert_allclose(fit.r, 3.0, atol=0.01)
        np.testing.assert_allclose(fit.psi, np.pi / 2, atol=0.01)
        assert np.all(fit.cov[:, 0, 0] > 0)  # (r, ψ) order: var(r) first
        # without sigmas: residual-based covariance (eq. 17 / eq. 31)
        assert np.all(np.isfinite(loc2d.features.fit_line(x, y, method=method).cov))


def test_extract_lines_contract() -> None:
    angles = np.linspace(0.0, np.pi, 181)
    # a wall y = 2 in front of the sensor: range = 2 / sin θ where it is within 8 m
    with np.errstate(divide="ignore"):
        ranges = np.where(np.sin(angles) > 0.25, 2.0 / np.sin(angles), np.inf)
    lines = loc2d.features.extract_lines(ranges, angles)
    assert len(lines) == 1
    assert abs(lines.fits.r[0] - 2.0) < 1e-6


def test_sets_contract() -> None:
    disc = loc2d.sets.Ellipsoid(np.zeros(2), np.eye(2))
    s = loc2d.sets.minkowski_sum_bound(disc, disc, size="trace")
    assert s.contains(np.array([1.99, 0.0]))
    cut = loc2d.sets.intersect_strip(disc, np.array([1.0 / 0.3, 0.0]), 0.0)
    e = getattr(cut, "ellipsoid", cut)
    assert e.volume() < disc.volume()


def test_position_from_bearings_contract() -> None:
    landmarks = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])
    pose = np.array([1.5, 1.0, 0.3])
    d = landmarks - pose[:2]
    bearings = np.arctan2(d[:, 1], d[:, 0]) - pose[2]
    out = loc2d.estimation.position_from_bearings(landmarks, bearings)
    np.testing.assert_allclose(out, pose, atol=1e-9)
    batched = loc2d.estimation.position_from_bearings(
        np.broadcast_to(landmarks, (5, 4, 2)), np.broadcast_to(bearings, (5, 4))
    )
    assert batched.shape == (5, 3)
