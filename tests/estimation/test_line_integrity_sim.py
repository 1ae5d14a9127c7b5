"""The integrity monitor on simulated runs: a long corridor with an odometry scale error (the failure
it must catch) and Monte-Carlo false-alarm and protection rates on the office map."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.line_ekf import LineEkfConfig, LineEkfModel, correct, extract, predict_odometry
from loc2d.estimation.line_integrity import (
    CORRIDOR_REASON,
    IntegrityConfig,
    IntegrityMonitor,
    IntegrityReport,
)
from loc2d.features.config import ExtractionConfig
from loc2d.maps.builtin import builtin_line_map, office_waypoints
from loc2d.maps.linemap import LineMap
from loc2d.sensors.lrf import LaserScanner, simulate
from loc2d.sensors.odometry import IncrementNoise, PoseIncrement, increment_covariance, increment_from_poses
from loc2d.sim.trajectory import waypoint_trajectory

RATE_HZ = 10.0
#: A monitor whose alert limit the featureless stretch of the corridor passes.
CORRIDOR_LIMIT = IntegrityConfig(alert_limit_m=0.5)


def corridor_map(length: float = 40.0, width: float = 2.0, depth: float = 2.0) -> LineMap:
    """A 40 m × 2 m corridor: two cross corridors (1.2 m) near the start, a featureless stretch from
    7 m to 16 m, then cross openings (0.75 m wide, 2 m deep, both sides) every 1.5 m to the end."""
    openings = [(3.0, 1.2), (6.0, 1.2)] + [(16.0 + 1.5 * i, 0.75) for i in range(15)]
    segs = []
    for y0, y1 in ((0.0, -depth), (width, width + depth)):
        cur = 0.0
        for a, w in openings:
            segs += [[[cur, y0], [a, y0]], [[a, y0], [a, y1]]]
            segs += [[[a, y1], [a + w, y1]], [[a + w, y1], [a + w, y0]]]
            cur = a + w
        segs.append([[cur, y0], [length, y0]])
    segs += [[[0, 0], [0, width]], [[length, 0], [length, width]]]
    return LineMap.from_segments(np.array(segs), name="corridor")


@dataclass
class Run:
    truth: np.ndarray  # (N, 3)
    means: np.ndarray  # (N, 3)
    covs: np.ndarray  # (N, 3, 3)
    reports: list[list[IntegrityReport]]  # per monitor config, (N,)

    def error(self) -> np.ndarray:
        return np.asarray(np.hypot(*(self.means[:, :2] - self.truth[:, :2]).T))

    def status(self, i: int = 0) -> np.ndarray:
        return np.array([r.status.value for r in self.reports[i]])

    def protection(self, i: int = 0) -> np.ndarray:
        return np.array([r.protection_m for r in self.reports[i]])


def simulate_run(
    line_map: LineMap,
    truth: np.ndarray,
    stamps: np.ndarray,
    configs: list[IntegrityConfig],
    *,
    seed: int,
    scale_error: float = 0.0,
    noise: IncrementNoise,
    scanner: LaserScanner,
    min_points: int,
) -> Run:
    """The line EKF over scans of ``truth`` (N, 3) with odometry increments whose translation is off by
    ``scale_error`` plus noise drawn from ``noise`` (what the filter assumes); one monitor per config,
    each only observing the same corrections."""
    rng = np.random.default_rng(seed)
    ext = ExtractionConfig.refined(min_points=min_points)
    model = LineEkfModel.for_scanner(line_map, scanner, config=LineEkfConfig(extraction=ext))
    monitors = [IntegrityMonitor(model, c, max_range=scanner.max_range) for c in configs]
    p0 = np.diag([0.02, 0.02, math.radians(1.0)]) ** 2
    belief = Gaussian(truth[0] + np.sqrt(np.diag(p0)) * rng.standard_normal(3), p0)
    means, covs = np.empty_like(truth), np.empty((len(truth), 3, 3))
    reports: list[list[IntegrityReport]] = [[] for _ in configs]
    for k in range(len(truth)):
        if k:
            d = increment_from_poses(truth[k - 1], truth[k])
            d[:2] *= 1.0 + scale_error
            cov = increment_covariance(d, noise)
            d = d + rng.multivariate_normal(np.zeros(3), cov)
            belief = predict_odometry(belief, PoseIncrement(d, cov))
        scan = simulate(scanner, line_map, truth[k], rng)
        corr = correct(model, belief, extract(model, scan.ranges, scan.angles))
        belief = corr.belief
        means[k], covs[k] = belief.mean, belief.cov
        for mon, out in zip(monitors, reports, strict=True):
            out.append(mon.update(corr, scan.ranges, scan.angles, float(stamps[k])))
    return Run(truth, means, covs, reports)


@pytest.fixture(scope="module")
def corridor_run() -> Run:
    """0.5 m/s along the corridor's middle from x = 1 m to 39 m, odometry +5 % along track."""
    n = int(38.0 / 0.5 * RATE_HZ)
    x = 1.0 + 0.05 * np.arange(n)
    truth = np.stack([x, np.ones(n), np.zeros(n)], axis=-1)
    noise = IncrementNoise(sigma_trans_per_m=0.10, sigma_rot_per_rad=0.05, sigma_rot_per_m=0.01,
                           sigma_trans_floor=1e-4, sigma_rot_floor=1e-4)  # fmt: skip
    scanner = LaserScanner.lms200(180.0, 1.0, "mm", sigma_d=0.02)
    configs = [IntegrityConfig(), CORRIDOR_LIMIT]
    return simulate_run(corridor_map(), truth, np.arange(n) / RATE_HZ, configs, seed=0,
                        scale_error=0.05, noise=noise, scanner=scanner, min_points=8)  # fmt: skip


def test_corridor_reproduces_the_failure(corridor_run: Run) -> None:
    """The filter's along-track σ stays small while the along-track error grows, then the filter
    jumps to a wrong cross feature and stays there, confident."""
    run = corridor_run
    ex = run.means[:, 0] - run.truth[:, 0]
    sx = np.sqrt(run.covs[:, 0, 0])
    lag = np.flatnonzero((ex > 0.4) & (ex < 0.6))
    assert lag.size > 20
    assert np.all(sx[lag] < 0.1)  # 0.4–0.6 m off at σ < 0.1 m: ≥ 4σ
    jumps = np.flatnonzero(np.abs(np.diff(ex)) > 0.1)  # > 0.1 m in one scan (0.05 m driven)
    assert jumps.size >= 1
    after = jumps[0] + 5
    assert ex[after] > 0.6
    assert sx[after] < 0.01  # locked to the wrong cross feature, confident


def test_corridor_monitor_never_tracks_outside_the_radius(corridor_run: Run) -> None:
    run = corridor_run
    status, prot, err = run.status(), run.protection(), run.error()
    outside = err > prot
    assert outside.any()  # the radius does not simply cover everything ...
    frac = np.mean(outside & (status == "tracking"))
    assert frac == 0.0  # ... but never while tracking (stated: 0 of 760 scans)
    assert np.mean(outside & (run.status(1) == "tracking")) == 0.0  # nor at a tighter alert limit
    assert np.mean(status[: int(4.0 / 0.5 * RATE_HZ)] == "tracking") > 0.8  # cross corridors in view


def test_corridor_is_reported_as_degraded_geometry(corridor_run: Run) -> None:
    """In the featureless stretch every report names the along-track direction as unobserved; the
    radius grows with the distance driven (the drift bound), so the lag stays inside it; the status
    is ``degraded`` for the corridor exactly when the radius passes the alert limit."""
    run = corridor_run
    x = run.truth[:, 0]
    stretch = np.flatnonzero((x > 9.0) & (x < 15.0))  # the featureless part, > 1 m without cross lines
    limit = CORRIDOR_LIMIT.alert_limit_m
    crossed = 0
    for k in stretch:
        rep = run.reports[1][k]
        assert rep.unobserved is not None
        assert abs(rep.unobserved[0]) > 0.99  # along the corridor
        if rep.protection_m > limit:
            crossed += 1
            assert rep.status.value != "tracking"
            assert any(r.startswith(CORRIDOR_REASON) for r in rep.reasons)
    assert 0 < crossed < stretch.size  # tracking at first, degraded once the radius is too large
    ex = np.abs(run.means[stretch, 0] - x[stretch])
    assert np.all(ex <= run.protection(1)[stretch])
    flat = np.flatnonzero((x > 9.0) & (x < 13.0))  # no cross feature in view: the radius only grows
    assert np.all(np.diff(run.protection(1)[flat]) > -0.05)


@pytest.fixture(scope="module")
def office_runs() -> list[Run]:
    """Four 60 s laps of the office at 10 Hz, odometry noise as the filter assumes; monitors at the
    default rates and at 5 % (to test the rates with a few thousand scans)."""
    lm = builtin_line_map("office")
    tr = waypoint_trajectory(office_waypoints(), dt=1.0 / RATE_HZ, duration=60.0)
    noise = IncrementNoise(sigma_trans_per_m=0.05, sigma_rot_per_rad=0.05, sigma_rot_per_m=0.02,
                           sigma_trans_floor=1e-3, sigma_rot_floor=1e-3)  # fmt: skip
    scanner = LaserScanner.lms200(180.0, 0.5, "mm", sigma_d=0.03)
    configs = [IntegrityConfig(), IntegrityConfig(nis_false_alarm=0.05, integrity_risk=0.05)]
    kw = {"noise": noise, "scanner": scanner, "min_points": 15}
    return [simulate_run(lm, tr.poses, tr.stamps, configs, seed=s, **kw) for s in range(4)]  # type: ignore[arg-type]


def _binomial_tol(p: float, n: int) -> float:
    return 3.0 * math.sqrt(p * (1.0 - p) / n)


def test_windowed_nis_false_alarm_rate(office_runs: list[Run]) -> None:
    """At α = 5 %: the alarm rate of disjoint windows (independent tests) is α within 3 binomial σ."""
    alarms = []
    for run in office_runs:
        reps = run.reports[1]
        w = IntegrityConfig().window
        alarms += [r.nis_window > r.nis_bound for r in reps[w - 1 :: w]]
    rate = float(np.mean(alarms))
    assert abs(rate - 0.05) <= _binomial_tol(0.05, len(alarms))
    # at the default 1e-3 almost never
    default = [r.nis_window > r.nis_bound for run in office_runs for r in run.reports[0]]
    assert np.mean(default) <= 1e-3 + _binomial_tol(1e-3, len(default)) * 3


@pytest.mark.parametrize(("index", "risk"), [(0, 1e-3), (1, 0.05)])
def test_error_outside_radius_while_tracking_within_risk(
    office_runs: list[Run], index: int, risk: float
) -> None:
    err = np.concatenate([r.error() for r in office_runs])
    status = np.concatenate([r.status(index) for r in office_runs])
    prot = np.concatenate([r.protection(index) for r in office_runs])
    tracking = status == "tracking"
    assert tracking.mean() > 0.5
    assert np.mean(err > prot) <= 0.5  # not trivially large either: errors are a fraction of it
    frac = np.mean(err[tracking] > prot[tracking])
    assert frac <= risk + _binomial_tol(risk, int(tracking.sum()))


def test_office_beam_test_rarely_fires(office_runs: list[Run]) -> None:
    reasons = [r for run in office_runs for rep in run.reports[0] for r in rep.reasons]
    explained = [r for r in reasons if r.startswith("explained")]
    n = sum(len(run.reports[0]) for run in office_runs)
    assert len(explained) / n <= 0.01


def test_the_monitor_only_observes(corridor_run: Run) -> None:
    """The same run without a monitor gives the bit-equal trajectory."""
    n = len(corridor_run.truth)
    noise = IncrementNoise(sigma_trans_per_m=0.10, sigma_rot_per_rad=0.05, sigma_rot_per_m=0.01,
                           sigma_trans_floor=1e-4, sigma_rot_floor=1e-4)  # fmt: skip
    scanner = LaserScanner.lms200(180.0, 1.0, "mm", sigma_d=0.02)
    bare = simulate_run(corridor_map(), corridor_run.truth, np.arange(n) / RATE_HZ, [], seed=0,
                        scale_error=0.05, noise=noise, scanner=scanner, min_points=8)  # fmt: skip
    np.testing.assert_array_equal(bare.means, corridor_run.means)
    np.testing.assert_array_equal(bare.covs, corridor_run.covs)
