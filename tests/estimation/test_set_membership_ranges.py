"""The range strip of the set-membership tracker (`loc2d.estimation.set_membership.range_strip`,
`fuse_range`): its linearisation, containment of every compatible posture by Monte Carlo (the exact
one-sided remainder of the norm), and a fused set that keeps the truth and shrinks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.estimation.set_membership import TrackerConfig, fuse_bearing, fuse_range, range_strip
from loc2d.sets import Ellipsoid
from loc2d.testing import assert_jacobian


def _ball(rng: np.random.Generator, e: Ellipsoid, k: int) -> np.ndarray:
    u = rng.normal(size=(k, e.dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u *= rng.uniform(size=(k, 1)) ** (1.0 / e.dim)
    return e.center + u @ np.linalg.cholesky(e.shape).T


def test_range_strip_linearisation() -> None:
    """Without the margin: A·e_max = ∇|L − p| (ψ column zero), e_max = δρ + √(ûᵀCû), and the exact
    range at the centre lies on the strip's mid-plane."""
    z = np.array([1.0, -0.5, 0.3])
    lm = np.array([4.0, 2.0])
    c_lm = np.diag([0.02**2, 0.01**2])
    rho = float(np.hypot(*(lm - z[:2])))
    strip = range_strip(Ellipsoid(z, np.eye(3) * 1e-12), rho, lm, c_lm, 0.1, linearization_margin=False)
    u = (lm - z[:2]) / rho
    e_max = 0.1 + math.sqrt(u @ c_lm @ u)
    assert_jacobian(lambda x: float(np.hypot(*(lm - x[:2]))), strip.normal * e_max, z)
    assert strip.normal[2] == 0.0
    assert abs(strip.normal @ z - strip.offset) < 1e-12
    assert float(np.linalg.norm(strip.normal)) == pytest.approx(1.0 / e_max)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), w=st.sampled_from([0.01, 0.1, 0.5, 1.5]))
def test_range_strip_contains_every_compatible_posture(seed: int, w: float) -> None:
    """Every posture of the set that could have produced the range (landmark in its bound, |e| ≤ δρ)
    lies in the strip, for sets from 1 cm to beyond the landmark's distance (remainder 2|δ|)."""
    rng = np.random.default_rng(seed)
    s = Ellipsoid([0.5, 0.2, 0.1], np.diag([w**2, (0.6 * w) ** 2, 0.05**2]))
    lm_hat = np.array([rng.uniform(1.5, 5.0), rng.uniform(-2.0, 2.0)])
    c_lm = np.eye(2) * 0.03**2
    bound = 0.05
    zs = _ball(rng, s, 400)
    dl = _ball(rng, Ellipsoid([0.0, 0.0], c_lm), 400)
    e = rng.uniform(-bound, bound, 400)
    rho = np.hypot(*(lm_hat + dl - zs[:, :2]).T) + e
    for k in range(0, 400, 20):
        strip = range_strip(s, float(rho[k]), lm_hat, c_lm, bound)
        assert strip.contains(zs[k], tol=1e-9)


def test_fuse_range_keeps_the_truth_and_shrinks() -> None:
    """A bearing then a range from the same landmark: the set keeps the true pose, and the range cuts
    the position along the line of sight (the bearing cuts across it); 200 noisy draws."""
    rng = np.random.default_rng(7)
    truth = np.array([1.0, 1.0, 0.2])
    lm = np.array([4.0, 1.5])
    c_lm = np.eye(2) * 0.01**2
    prior = Ellipsoid(truth + np.array([0.05, -0.04, 0.01]), np.diag([0.2**2, 0.2**2, 0.05**2]))
    cfg = TrackerConfig(n_iterations=2)
    d = lm - truth[:2]
    for _ in range(200):
        alpha = math.atan2(d[1], d[0]) - truth[2] + rng.uniform(-0.01, 0.01)
        rho = float(np.hypot(*d)) + rng.uniform(-0.05, 0.05)
        b = fuse_bearing(prior, alpha, lm, c_lm, 0.01, cfg)
        assert b
        assert b.contains(truth)
        r = fuse_range(Ellipsoid(b.center, b.shape), rho, lm, c_lm, 0.05, cfg)
        assert r
        assert r.contains(truth)
        u = d / np.hypot(*d)
        assert u @ r.shape[:2, :2] @ u < 0.5 * (u @ b.shape[:2, :2] @ u)


def test_inconsistent_range_is_falsy_and_bad_input_raises() -> None:
    s = Ellipsoid([0.0, 0.0, 0.0], np.diag([0.01, 0.01, 0.001]))
    lm = np.array([3.0, 0.0])
    assert not fuse_range(s, 5.0, lm, np.eye(2) * 1e-4, 0.05)
    with pytest.raises(InputError, match="range"):
        range_strip(s, -1.0, lm, np.eye(2) * 1e-4, 0.05)
    with pytest.raises(InputError, match="landmark"):
        range_strip(s, 1.0, lm[:1], np.eye(2) * 1e-4, 0.05)
    with pytest.raises(InputError, match="centre"):
        range_strip(Ellipsoid([3.0, 0.0, 0.0], np.eye(3) * 0.01), 1.0, lm, np.eye(2) * 1e-4, 0.05)


def test_track_with_ranges_contains_the_truth_and_is_tighter() -> None:
    """The office run (3 s, 5 % false and 10 % missed bearings) with a range (uniform error ≤ 1 cm) on
    every true bearing: the true pose stays inside every set, and the sets' mean position area is
    below the bearing-only track's."""
    from loc2d.estimation.set_membership import track
    from loc2d.geometry import angle_diff
    from loc2d.maps.landmarks import builtin_landmark_map
    from loc2d.sensors.goniometer import Goniometer, simulate_scan
    from loc2d.sim.omni import office_course, simulate_dead_reckoning

    rng = np.random.default_rng(3)
    nominal = builtin_landmark_map()
    true_map = nominal.perturbed(rng)
    course = office_course(2.0)
    gonio = Goniometer(false_rate=0.05, p_miss=0.1)
    scans = [simulate_scan(gonio, true_map, course.pose_at, k * gonio.period, rng) for k in range(60)]
    stamps = np.concatenate([s.stamps for s in scans])
    bearings = np.concatenate([s.bearings for s in scans])
    ids = np.concatenate([s.landmark_ids for s in scans])
    dr = simulate_dead_reckoning(course.pose_at, np.concatenate([[0.0], stamps]), rng=rng)
    truth = course.pose_at(stamps)
    d = true_map.positions[np.maximum(ids, 0)] - truth[:, :2]
    rho = np.where(ids >= 0, np.hypot(d[:, 0], d[:, 1]) + rng.uniform(-0.01, 0.01, ids.size), np.nan)
    init = Ellipsoid(truth[0] + np.array([0.02, -0.01, 0.003]), np.diag([0.05**2, 0.05**2, 0.02**2]))
    args = (init, bearings, dr.increments, dr.shape_bounds, nominal, gonio.bound_alpha)
    plain = track(*args, stamps=stamps)
    ranged = track(*args, stamps=stamps, ranges=rho, bound_range=0.01)
    for res in (plain, ranged):
        err = res.centers - truth
        err[:, 2] = angle_diff(res.centers[:, 2], truth[:, 2])
        m2 = np.einsum("ki,ki->k", err, np.linalg.solve(res.shapes, err[..., None])[..., 0])
        assert np.all(m2 <= 1.0 + 1e-9)
        assert res.counts()["lost"] == 0
    area = [float(np.mean(np.sqrt(np.linalg.det(r.shapes[:, :2, :2])))) for r in (plain, ranged)]
    assert area[1] < area[0]
    with pytest.raises(InputError, match="ranges"):
        track(*args, stamps=stamps, ranges=rho[:-1])
