"""MonteCarloLocalizer on the built-in office with simulated scans: global start, kidnap recovery."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.mcl import LikelihoodField
from loc2d.estimation.mcl_config import MclConfig
from loc2d.estimation.mcl_localizer import MclStatus, MonteCarloLocalizer
from loc2d.geometry.poses import compose_poses, relative_pose
from loc2d.maps.builtin import builtin_line_map, office_waypoints
from loc2d.sensors.lrf import LaserScanner, cast_ranges

SCANNER = LaserScanner.create(fov_deg=180.0, resolution_deg=1.0, max_range=30.0)


@functools.cache
def _field() -> LikelihoodField:
    return LikelihoodField.from_line_map(builtin_line_map("office"), MclConfig().laser)


@functools.cache
def _loop(step: float = 0.1) -> np.ndarray:
    """Poses (N, 3) every ``step`` m along the office's corridor loop, heading along the path."""
    wp = office_waypoints()
    pts = []
    for a, b in zip(wp, np.roll(wp, -1, axis=0), strict=True):
        n = int(np.linalg.norm(b - a) / step)
        pts.extend(a + t * (b - a) for t in np.linspace(0.0, 1.0, n, endpoint=False))
    p = np.array(pts)
    nxt = np.roll(p, -1, axis=0)
    return np.column_stack([p, np.arctan2(nxt[:, 1] - p[:, 1], nxt[:, 0] - p[:, 0])])


def _drive(loc: MonteCarloLocalizer, truth_index: list[int], seed: int) -> tuple[np.ndarray, list, list[int]]:
    """Feed odometry (the true increments with 2 % noise; a jump in ``truth_index`` is a kidnap: the
    odometry keeps moving on as if nothing happened) and scans (1 cm noise) from the true poses.
    Returns the errors (N, 2) [m, rad], the estimates, the injected particles after each scan."""
    truth = _loop()
    rng = np.random.default_rng(seed)
    lm = builtin_line_map("office")
    odo = np.zeros(3)
    errs, ests = [], []
    injected: list[int] = []
    truth_index = [i % len(truth) for i in truth_index]
    for k, i in enumerate(truth_index):
        if k:
            j = truth_index[k - 1]
            inc = relative_pose(truth[j], truth[(j + 1) % len(truth)])
            odo = compose_poses(odo, inc * (1 + 0.02 * rng.standard_normal(3)))
        loc.add_odometry(0.1 * k, odo)
        ranges = cast_ranges(SCANNER, lm, truth[i]) + 0.01 * rng.standard_normal(SCANNER.n_beams)
        est = loc.add_scan(0.1 * k, ranges, SCANNER.angles)
        d = est.pose - truth[i]
        errs.append((math.hypot(d[0], d[1]), abs(math.remainder(d[2], 2 * math.pi))))
        ests.append(est)
        parts = loc.particles
        injected.append(int(parts.injected.sum()) if parts is not None else 0)
    return np.array(errs), ests, injected


def test_global_start_converges_to_the_true_pose():
    loc = MonteCarloLocalizer(_field(), MclConfig(), rng=2, max_range=30.0)
    errs, ests, _ = _drive(loc, list(range(400)), seed=1)
    assert ests[0].status is MclStatus.INITIALIZING
    assert ests[0].n_particles == 5000
    assert errs[0, 0] > 1.0  # one scan does not tell where in the office the robot is
    late = slice(300, 400)
    assert np.all(errs[late, 0] < 0.25)
    assert np.all(errs[late, 1] < math.radians(5))
    assert ests[-1].status is MclStatus.TRACKING
    assert 500 <= ests[-1].n_particles <= 2000
    updated = [e.updated for e in ests]
    assert 0.2 < np.mean(updated) < 0.6  # every 0.25 m (0.1 m per scan) or 0.2 rad


def test_kidnap_injects_random_particles_and_recovers():
    truth = _loop()
    loc = MonteCarloLocalizer(
        _field(),
        MclConfig(),
        rng=5,
        max_range=30.0,
        initial_pose=truth[0],
        initial_cov=np.diag([0.1, 0.1, 0.05]) ** 2,
    )
    jump = 150
    index = list(range(jump)) + list(range(jump + 420, jump + 420 + 400))
    errs, ests, counts = _drive(loc, index, seed=6)
    status = [e.status for e in ests]
    # before: tracking (the loop's 90° corners widen the cloud past the heading bound for a moment)
    assert np.mean([s is MclStatus.TRACKING for s in status[20:jump]]) > 0.8
    assert np.all(errs[:jump, 0] < 0.3)
    assert errs[jump, 0] > 10.0  # the kidnap
    # detected within 2 m of travel: w_fast falls below w_slow, random particles are injected
    assert MclStatus.LOST in status[jump : jump + 20]
    assert max(e.injection for e in ests[jump : jump + 20]) > MclConfig().status.lost_injection
    assert max(e.n_particles for e in ests[jump : jump + 40]) == MclConfig().n_global
    assert max(counts[20:jump]) < 0.05 * 2000  # a few while tracking
    assert max(counts[jump : jump + 40]) > 300  # many uniform particles after the kidnap
    # recovered: right again over the last 100 scans, and mostly tracking
    assert np.all(errs[-100:, 0] < 0.3)
    assert np.mean([s is MclStatus.TRACKING for s in status[-100:]]) > 0.6


def test_pose_between_updates_follows_odometry():
    loc = MonteCarloLocalizer(_field(), MclConfig(), rng=0, max_range=30.0, initial_pose=_loop()[0])
    lm = builtin_line_map("office")
    r = cast_ranges(SCANNER, lm, _loop()[0])
    loc.add_odometry(0.0, [1.0, 2.0, 0.0])
    first = loc.add_scan(0.0, r, SCANNER.angles)
    loc.add_odometry(0.1, [1.1, 2.0, 0.0])  # 0.1 m: below update_min_d
    second = loc.add_scan(0.1, r, SCANNER.angles)
    assert first.updated
    assert not second.updated
    np.testing.assert_allclose(second.pose, compose_poses(first.pose, [0.1, 0.0, 0.0]), atol=1e-12)


def test_bad_localizer_inputs():
    with pytest.raises(InputError, match="initial_pose"):
        MonteCarloLocalizer(_field(), initial_pose=[1.0, 2.0])
    with pytest.raises(InputError, match="positive semi-definite"):
        MonteCarloLocalizer(_field(), initial_pose=[1.0, 2.0, 0.0], initial_cov=-np.eye(3))
    loc = MonteCarloLocalizer(_field(), rng=0)
    with pytest.raises(InputError, match="odometry pose"):
        loc.add_odometry(0.0, [np.nan, 0.0, 0.0])
    with pytest.raises(InputError, match="no beams"):
        loc.add_scan(0.0, [], [], max_range=30.0)
