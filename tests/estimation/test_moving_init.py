"""Motion-aware initialisation (`loc2d.estimation.moving_init`): the exact three-bearing solve with
offsets, the offset-ray model's Jacobian, the fit's covariance (Monte Carlo NEES), the offsets from
dead reckoning, a moving warehouse scan, and refusals (a periodic grid, too few bearings)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation._moving_fit_kernel import fit, offset_bearing
from loc2d.estimation._moving_init_kernel import anchor_family, solve3
from loc2d.estimation.moving_init import MovingInitConfig, initialize_moving, offsets_from_increments
from loc2d.geometry.poses import relative_pose
from loc2d.sets.ellipsoid import Ellipsoid
from loc2d.sim.omni import DeadReckoningModel, simulate_dead_reckoning
from loc2d.sim.warehouse import WarehouseConfig, simulate_warehouse, warehouse_gonio
from loc2d.testing import assert_jacobian

SMALL = WarehouseConfig(n_landmarks=240, n_aisles=4)


def _offset_bearings(pose: np.ndarray, lm: np.ndarray, off: np.ndarray) -> np.ndarray:
    """β_i of landmarks lm (n, 2) from sensors at offsets off (n, 3) of ``pose``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    sx = pose[0] + c * off[:, 0] - s * off[:, 1]
    sy = pose[1] + s * off[:, 0] + c * off[:, 1]
    return np.asarray(np.arctan2(lm[:, 1] - sy, lm[:, 0] - sx) - pose[2], dtype=np.float64)


def test_three_bearing_solve_with_offsets_is_exact() -> None:
    g = np.random.default_rng(0)
    for _ in range(200):
        pose = np.r_[g.uniform(-5, 5, 2), g.uniform(-math.pi, math.pi)]
        lm = pose[:2] + g.uniform(0.5, 4.0, (3, 1)) * np.stack(
            [np.cos(a := g.uniform(0, 2 * math.pi, 3)), np.sin(a)], axis=1
        )
        off = g.uniform(-0.2, 0.2, (3, 2))
        beta = _offset_bearings(pose, lm, np.c_[off, np.zeros(3)])
        ex, ey = np.cos(beta), np.sin(beta)
        cc = off[:, 0] * ey - off[:, 1] * ex
        fam = anchor_family(ex[0], ey[0], cc[0], ex[1], ey[1], cc[1], *lm[0], *lm[1])
        if not fam[-1]:
            continue
        found = []
        for sign in (1.0, -1.0):
            u, v, t1, t2, ok = solve3(*fam[:6], lm[2, 0] * ey[2] - lm[2, 1] * ex[2],
                                      lm[2, 1] * ey[2] + lm[2, 0] * ex[2], ey[2], -ex[2], cc[2], sign)
            if ok:
                found.append(np.array([-(u * t1 - v * t2), -(v * t1 + u * t2), math.atan2(v, u)]))
        err = min(np.hypot(*(f[:2] - pose[:2])) + abs(math.remainder(f[2] - pose[2], 2 * math.pi))
                  for f in found)
        assert err < 1e-7


def test_offset_bearing_jacobian() -> None:
    g = np.random.default_rng(1)
    for _ in range(20):
        pose = np.r_[g.uniform(-3, 3, 2), g.uniform(-3, 3)]
        lx, ly = pose[:2] + g.uniform(1, 3, 2) * g.choice([-1, 1], 2)
        ox, oy = g.uniform(-0.15, 0.15, 2)

        def f(z: np.ndarray, lx: float = lx, ly: float = ly, ox: float = ox, oy: float = oy) -> np.ndarray:
            return np.array([offset_bearing(z[0], z[1], z[2], lx, ly, ox, oy)[0]])

        jac = np.array(offset_bearing(pose[0], pose[1], pose[2], lx, ly, ox, oy)[1:]).reshape(1, 3)
        assert_jacobian(f, jac, pose, angle_outputs=(0,))


def test_fit_covariance_is_consistent_by_monte_carlo_nees() -> None:
    """The stated covariance (Jᵀ W J)⁻¹ / 3, σ_i = e_i / √3 of the bounds, against bearings with
    uniform noise within δα and landmarks moved uniformly within their bound discs."""
    g = np.random.default_rng(2)
    pose = np.array([1.0, 2.0, 0.4])
    ang = np.linspace(0, 2 * math.pi, 9)[:-1] + 0.1
    rng_ = np.array([1.5, 2.5, 3.0, 1.8, 2.2, 3.5, 1.2, 2.8])
    lm = pose[:2] + rng_[:, None] * np.c_[np.cos(ang), np.sin(ang)]
    off = np.c_[np.linspace(-0.1, 0.0, 8), np.zeros(8), np.linspace(-0.01, 0.0, 8)]
    radii = np.full(8, 0.01)
    bound_alpha = math.radians(0.02)
    nees = []
    for _ in range(400):
        rad = 0.01 * np.sqrt(g.uniform(0, 1, 8))
        phi = g.uniform(-math.pi, math.pi, 8)
        true_lm = lm + rad[:, None] * np.c_[np.cos(phi), np.sin(phi)]
        beta = _offset_bearings(pose, true_lm, off) + g.uniform(-bound_alpha, bound_alpha, 8)
        est = pose + np.r_[g.normal(0, 0.01, 2), g.normal(0, 0.005)]
        cov = np.zeros((3, 3))
        e = np.zeros(8)
        assert fit(lm, radii, np.ascontiguousarray(beta), np.ascontiguousarray(off[:, :2]), np.zeros(8),
                   np.zeros(8), np.arange(8), bound_alpha, est, cov, e, 5)
        d = est - pose
        d[2] = math.remainder(d[2], 2 * math.pi)
        nees.append(float(d @ np.linalg.solve(cov / 3.0, d)))
    m = float(np.mean(nees))
    assert 0.5 < m < 3.0 * 1.15  # conservative (bounds summed, not root-sum-squared), not absurdly so


def test_offsets_from_increments_match_the_course_and_bound_the_error() -> None:
    run = simulate_warehouse(SMALL, 0.2, np.random.default_rng(3), t0=5.0)
    t = np.concatenate([s.stamps for s in run.scans[:2]])
    truth = run.course.pose_at(t)
    exact = relative_pose(truth[-1], truth)
    dr = simulate_dead_reckoning(run.course.pose_at, np.r_[t[0] - 1e-3, t], DeadReckoningModel(),
                                 np.random.default_rng(4))
    off, bounds = offsets_from_increments(dr.increments, dr.shape_bounds)
    assert off.shape == (t.size, 3)
    assert bounds.shape == (t.size, 2)
    np.testing.assert_allclose(off[-1], 0.0, atol=1e-12)
    err = np.hypot(*(off[:, :2] - exact[:, :2]).T)
    assert np.all(err <= bounds[:, 0] + 1e-12)
    assert np.all(np.abs(off[:, 2] - exact[:, 2]) <= bounds[:, 1] + 1e-12)
    assert float(np.max(np.hypot(*exact[:, :2].T))) > 0.1  # the robot really moved
    assert float(np.max(bounds[:, 0])) < 0.01  # the odometry's error over the window is small
    off0, _ = offsets_from_increments(dr.true_increments, dr.shape_bounds)
    np.testing.assert_allclose(off0, exact, atol=1e-9)


def _window(run, q: int, sweeps: int = 2):  # type: ignore[no-untyped-def]
    scans = run.scans[q : q + sweeps]
    t = np.concatenate([s.stamps for s in scans])
    al = np.concatenate([s.bearings for s in scans])
    sw = np.concatenate([np.full(len(s), i) for i, s in enumerate(scans)])
    truth = run.course.pose_at(t)
    return al, relative_pose(truth[-1], truth), sw, truth[-1]


def _global_prior(m) -> Ellipsoid:  # type: ignore[no-untyped-def]
    lo, hi = m.bounds
    half = 0.5 * (hi - lo) + 0.5
    return Ellipsoid(np.r_[0.5 * (lo + hi), 0.0], 3.0 * np.diag([half[0] ** 2, half[1] ** 2, 3.2**2]))


def test_moving_scans_initialise_inside_the_bound_and_never_wrong() -> None:
    run = simulate_warehouse(SMALL, 1.0, np.random.default_rng(5), t0=12.0)
    gonio = warehouse_gonio(SMALL)
    prior = _global_prior(run.nominal_map)
    right = 0
    for q in range(0, 18, 3):
        al, off, sw, truth = _window(run, q)
        res = initialize_moving(al, off, run.nominal_map, prior, gonio.bound_alpha, max_range=SMALL.max_range,
                                sweeps=sw)
        if res:
            assert res.method == "moving"
            assert np.hypot(*(res.pose[:2] - truth[:2])) < 0.02
            d = truth - res.pose_set.center
            d[2] = math.remainder(d[2], 2 * math.pi)
            assert float(d @ np.linalg.solve(res.pose_set.shape, d)) <= 1.0
            right += 1
        else:
            assert res.reason
    assert right >= 3


def test_periodic_grid_without_jitter_is_refused() -> None:
    """Every aisle position repeats with the pitch: a pose would be a guess, so none is given."""
    cfg = WarehouseConfig(n_landmarks=240, n_aisles=4, jitter=0.0)
    run = simulate_warehouse(cfg, 0.6, np.random.default_rng(6), t0=12.0)
    gonio = warehouse_gonio(cfg)
    prior = _global_prior(run.nominal_map)
    for q in range(0, 10, 3):
        al, off, sw, _ = _window(run, q)
        res = initialize_moving(al, off, run.nominal_map, prior, gonio.bound_alpha, max_range=cfg.max_range,
                                sweeps=sw)
        assert not res
        assert "ambiguous" in res.reason or "uniqueness" in res.reason or "enough" in res.reason


def test_too_few_bearings_and_bad_input() -> None:
    run = simulate_warehouse(SMALL, 0.1, np.random.default_rng(7), t0=12.0)
    prior = _global_prior(run.nominal_map)
    res = initialize_moving(np.zeros(3), np.zeros((3, 3)), run.nominal_map, prior, 1e-4, max_range=4.0)
    assert not res
    assert "at least" in res.reason
    with pytest.raises(InputError):
        initialize_moving(np.zeros(6), np.zeros((5, 3)), run.nominal_map, prior, 1e-4, max_range=4.0)
    with pytest.raises(InputError):
        initialize_moving(np.zeros(6), np.zeros((6, 3)), run.nominal_map, prior, 1e-4, max_range=4.0,
                          offset_bounds=-np.ones((6, 2)))
    with pytest.raises(InputError):
        MovingInitConfig(min_votes=5, voters=4)
    with pytest.raises(InputError):
        MovingInitConfig(residual_slack=0.5)
