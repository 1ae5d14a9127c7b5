"""Unit, property and bad-input tests of the line-EKF integrity monitor."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats

from loc2d.errors import InputError
from loc2d.estimation._line_integrity_kernel import cast_sorted
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.line_ekf import (
    LineEkfConfig,
    LineEkfModel,
    correct_reference,
    map_lines_in_sensor,
    map_segments_in_sensor,
)
from loc2d.estimation.line_integrity import (
    CORRIDOR_REASON,
    IntegrityConfig,
    IntegrityMonitor,
    IntegrityState,
    IntegrityStatus,
    LineMonitor,
    explained_min,
    integrity_step,
    line_information,
    nis_window_bound,
    protection_k,
)
from loc2d.estimation.line_matching import Correction, ObservedLines
from loc2d.maps.builtin import builtin_line_map
from loc2d.maps.linemap import LineMap
from loc2d.sensors.lrf import LaserScanner, cast_ranges
from loc2d.testing import assert_jacobian

ROOM = np.array([[[0, 0], [6, 0]], [[6, 0], [6, 4]], [[6, 4], [0, 4]], [[0, 4], [0, 0]]], dtype=float)
CORRIDOR = np.array([[[0, 0], [40, 0]], [[0, 2], [40, 2]]], dtype=float)
ANGLES = np.deg2rad(np.arange(-90.0, 90.5, 1.0))


def _model(segments: np.ndarray = ROOM, **cfg: object) -> LineEkfModel:
    config = LineEkfConfig(cov_at_prediction=False, **cfg)  # type: ignore[arg-type]
    return LineEkfModel.create(LineMap.from_segments(segments), sigma_d=0.01, max_range=8.0, config=config)


def _correction(prior: Gaussian | None, post: Gaussian, nis: float, n_matched: int) -> Correction:
    """A correction record; without a prior, one 10× wider in σ (the lines observed every direction)."""
    prior = prior or Gaussian(post.mean, 100.0 * post.cov)
    k = max(n_matched, 1)
    m = np.arange(k) if n_matched else -np.ones(k, dtype=np.intp)
    return Correction(post, prior, m, np.zeros((k, 2)), np.zeros(k), np.ones(k), nis, n_matched, "ok")


def _scanner(model: LineEkfModel) -> LaserScanner:
    return LaserScanner(0.0, 2 * math.pi, math.pi, 8.0, model.mounting_pose)


def test_config_validation_names_the_key() -> None:
    for bad, key in (
        ({"window": 0}, "window"),
        ({"nis_false_alarm": 1.5}, "nis_false_alarm"),
        ({"integrity_risk": 0.0}, "integrity_risk"),
        ({"geometry_sigma_m": -1.0}, "geometry_sigma_m"),
        ({"drift_per_m": math.nan}, "drift_per_m"),
        ({"beam_stride": 1.5}, "beam_stride"),
        ({"sigma_map_m": -0.1}, "sigma_map_m"),
    ):
        with pytest.raises(InputError, match=f"integrity.{key}"):
            IntegrityConfig(**bad)  # type: ignore[arg-type]


def test_protection_k_is_the_rayleigh_quantile() -> None:
    k = protection_k(1e-3)
    assert k == pytest.approx(math.sqrt(-2 * math.log(1e-3)))
    assert stats.chi2.sf(k**2, 2) == pytest.approx(1e-3)
    assert IntegrityConfig(integrity_risk=0.01).protection_k == pytest.approx(protection_k(0.01))


@given(st.floats(0.05, 1.0), st.floats(0.0, math.pi), st.floats(0.01, 0.2))
def test_radius_bounds_a_gaussian_error(ratio: float, angle: float, risk: float) -> None:
    """P(|e| > k·σmax) ≤ risk for any 2-D Gaussian (Monte Carlo, 4 binomial σ of slack)."""
    rng = np.random.default_rng(0)
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    cov = rot @ np.diag([1.0, ratio**2]) @ rot.T
    e = rng.multivariate_normal(np.zeros(2), cov, 20000)
    frac = np.mean(np.hypot(e[:, 0], e[:, 1]) > protection_k(risk) * 1.0)
    assert frac <= risk + 4 * math.sqrt(risk * (1 - risk) / 20000)


def test_information_of_the_update_is_the_lines_information() -> None:
    """P⁺⁻¹ − P⁻⁻¹ of the EKF update equals Σ Hᵀ R⁻¹ H of the matched lines, and the monitor reports
    its heading-marginal eigenvalues."""
    model = _model()
    pose = np.array([2.0, 1.5, 0.3])
    r, psi, _ = map_lines_in_sensor(model, pose)
    seg = np.arange(len(model))
    cov = np.array([[[1e-4, 2e-6], [2e-6, 5e-5]]] * len(model))
    lines = ObservedLines.from_arrays(r, psi, cov, map_segments_in_sensor(model, pose))
    prior = Gaussian(pose, np.diag([0.05, 0.05, 0.02]) ** 2)
    corr = correct_reference(model, prior, lines)
    assert corr.n_matched == len(model)
    info = line_information(model, pose, seg, cov)
    diff = np.linalg.inv(corr.belief.cov) - np.linalg.inv(prior.cov)
    np.testing.assert_allclose(info, diff, rtol=1e-6, atol=1e-3)
    schur = info[:2, :2] - np.outer(info[:2, 2], info[:2, 2]) / info[2, 2]
    mon = IntegrityMonitor(model, IntegrityConfig(window=1), max_range=8.0)
    rep = mon.update(corr, cast_ranges(_scanner(model), model.segments, pose, angles=ANGLES), ANGLES, 0.0)
    np.testing.assert_allclose([rep.info_min, rep.info_max], np.linalg.eigvalsh(schur), rtol=1e-6)


def test_line_jacobian_by_finite_differences() -> None:
    model = _model()
    pose = np.array([2.0, 1.5, 0.3])
    _, _, h = map_lines_in_sensor(model, pose)

    def f(x: np.ndarray) -> np.ndarray:
        r, psi, _ = map_lines_in_sensor(model, x)
        return np.stack([r, psi], axis=-1).reshape(-1)

    assert_jacobian(f, h.reshape(-1, 3), pose, angle_outputs=tuple(range(1, 2 * len(model), 2)))


def test_explained_counts_beams_and_skips_no_returns() -> None:
    model = _model()
    pose = np.array([2.0, 1.5, 0.3])
    truth = cast_ranges(_scanner(model), model.segments, pose, angles=ANGLES)
    ranges = truth.copy()
    ranges[:40] += 1.0  # seen through a wall: unexplained
    ranges[40:60] = np.inf  # no return: not counted
    g = Gaussian(pose, np.diag([1e-3, 1e-3, 1e-4]) ** 2)
    cfg = IntegrityConfig(beam_stride=1, beams_every=1)
    rep = IntegrityMonitor(model, cfg, max_range=8.0).update(
        _correction(None, g, 2.0, 2), ranges, ANGLES, 0.0
    )
    n = ANGLES.size
    assert rep.n_no_return == 20
    assert rep.n_beams == n - 20
    assert rep.explained == pytest.approx((n - 60) / (n - 20))
    k_min = stats.binom.ppf(cfg.explained_false_alarm, n - 20, cfg.explained_prob)
    assert rep.explained_min == pytest.approx(k_min / (n - 20))


@given(st.floats(-3.0, 25.0), st.floats(-3.0, 12.0), st.floats(-math.pi, math.pi), st.sampled_from([1, 2, 5]))
def test_nearest_first_cast_equals_cast_ranges(x: float, y: float, heading: float, stride: int) -> None:
    """The monitor's ray cast (nearest wall first, hidden walls skipped) is `cast_ranges`."""
    line_map = builtin_line_map("office")
    mount = np.array([0.1, -0.05, -math.pi / 2])
    scanner = LaserScanner(0.0, 2 * math.pi, math.pi, 8.0, mount)
    angles = np.ascontiguousarray(np.deg2rad(np.arange(0.0, 180.5, 0.5))[::stride])
    pose = np.array([x, y, heading])
    want = cast_ranges(scanner, line_map, pose, angles=angles)
    c, s = math.cos(heading), math.sin(heading)
    sensor = (x + c * mount[0] - s * mount[1], y + s * mount[0] + c * mount[1], heading + mount[2])
    got = np.empty(angles.size)
    hit = np.empty(angles.size, dtype=np.int64)
    no_cull = (np.zeros(0), 1.0, 0.0, 1.0)  # k2 · var_turn ≥ 1: nothing left out
    assert cast_sorted(*sensor, angles, line_map.segments, 8.0, *no_cull, got, hit, 0.0)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    # the segment index hit: -1 exactly where nothing is hit, else a segment through the hit point
    assert np.array_equal(hit < 0, ~np.isfinite(got))
    for i in np.flatnonzero(hit >= 0):
        a, b = line_map.segments[hit[i]]
        p = np.array(sensor[:2]) + got[i] * np.array(
            [math.cos(sensor[2] + angles[i]), math.sin(sensor[2] + angles[i])]
        )
        d = b - a
        assert abs(d[0] * (p - a)[1] - d[1] * (p - a)[0]) / np.linalg.norm(d) < 1e-6
    assert not cast_sorted(*sensor, angles[::-1].copy(), line_map.segments, 8.0, *no_cull, got, hit, 0.0)
    # leaving out the walls beyond the farthest return changes no beam the gate could explain
    rng = np.random.default_rng(int(1e3 * (x + y)) % 2**31)
    measured = np.where(rng.random(angles.size) < 0.7, want + rng.normal(0, 0.02, angles.size), np.inf)
    measured[rng.random(angles.size) < 0.2] *= 0.5
    k2, base, var_turn = 9.0, 0.02**2 + 0.01**2, 1e-4
    assert cast_sorted(*sensor, angles, line_map.segments, 8.0, measured, k2, base, var_turn, got, hit, 0.0)

    def explained(c: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            return (
                np.isfinite(measured)
                & np.isfinite(c)
                & ((measured - c) ** 2 <= k2 * (base + c**2 * var_turn))
            )

    np.testing.assert_array_equal(explained(got), explained(want))


def test_windowed_nis_sums_the_last_w_scans() -> None:
    model = _model()
    pose = np.array([2.0, 1.5, 0.3])
    ranges = cast_ranges(_scanner(model), model.segments, pose, angles=ANGLES)
    g = Gaussian(pose, np.diag([1e-2, 1e-2, 1e-3]) ** 2)
    cfg = IntegrityConfig(window=3, lost_after_s=100.0)
    mon = IntegrityMonitor(model, cfg, max_range=8.0)
    values = [1.0, 2.0, 3.0, 40.0, 5.0]
    for i, v in enumerate(values):
        rep = mon.update(_correction(None, g, v, 2), ranges, ANGLES, float(i))
        assert rep.nis_window == pytest.approx(sum(values[max(0, i - 2) : i + 1]))
        assert rep.nis_dof == 4 * min(i + 1, 3)
        assert rep.nis_bound == pytest.approx(stats.chi2.ppf(1 - cfg.nis_false_alarm, rep.nis_dof))
    assert rep.status is IntegrityStatus.DEGRADED
    assert any(r.startswith("NIS") for r in rep.reasons)
    assert rep.inflation == pytest.approx(48.0 / 12.0)
    assert rep.protection_m == pytest.approx(cfg.protection_k * math.sqrt(4.0 * 1e-4))


def _corridor_run(cfg: IntegrityConfig, n: int = 60) -> list:
    """Only the two corridor walls matched (their information along y), moving 0.1 m per scan along x."""
    model = _model(CORRIDOR)
    mon = IntegrityMonitor(model, cfg, max_range=8.0)
    prior_cov = np.diag([0.05, 0.05, 0.01]) ** 2
    reps = []
    for i in range(n):
        pose = np.array([1.0 + 0.1 * i, 1.0, 0.0])
        info = np.diag([0.0, 2 / 0.01**2, 2 / 0.005**2])
        post = Gaussian(pose, np.linalg.inv(np.linalg.inv(prior_cov) + info))
        ranges = cast_ranges(_scanner(model), model.segments, pose, angles=ANGLES)
        reps.append(mon.update(_correction(Gaussian(pose, prior_cov), post, 4.0, 2), ranges, ANGLES, 0.1 * i))
    return reps


def test_corridor_is_degraded_with_the_along_track_direction() -> None:
    """A corridor says which direction is unobserved at once; it keeps ``tracking`` while the radius
    (with the bias bound grown by the drift) is within the alert limit, then is ``degraded``."""
    cfg = IntegrityConfig(alert_limit_m=0.3, drift_per_m=0.05)
    reps = _corridor_run(cfg)
    early, late = reps[5], reps[-1]
    assert early.status is IntegrityStatus.TRACKING
    assert early.unobserved is not None
    assert early.protection_m <= cfg.alert_limit_m
    assert late.status is IntegrityStatus.DEGRADED
    assert any(r.startswith(CORRIDOR_REASON) for r in late.reasons)
    assert late.unobserved is not None
    assert abs(late.unobserved[0]) == pytest.approx(1.0, abs=1e-6)
    assert late.protection_m > cfg.alert_limit_m
    # the bias bound grows with the distance moved (5.9 m after 60 scans); the updates leave the
    # along-track bias whole (they carry no information along the corridor), so it is drift · s
    assert late.unobserved_m == pytest.approx(5.9)
    assert late.drift_m == pytest.approx(0.05 * 5.9, rel=0.02)
    assert late.protection_m > late.drift_m
    # the status is the alert limit's verdict (the radius only grows here)
    for r in reps:
        assert (r.status is IntegrityStatus.TRACKING) == (r.protection_m <= cfg.alert_limit_m)


def test_lost_after_the_hold_and_recovery_hold() -> None:
    model = _model()
    pose = np.array([2.0, 1.5, 0.3])
    truth = cast_ranges(_scanner(model), model.segments, pose, angles=ANGLES)
    g = Gaussian(pose, np.diag([1e-3, 1e-3, 1e-4]) ** 2)
    cfg = IntegrityConfig(lost_after_s=1.0, recover_after_s=0.5, beams_every=1)
    mon = IntegrityMonitor(model, cfg, max_range=8.0)
    status = []
    for i in range(30):
        bad = 5 <= i < 20
        ranges = truth + (2.0 if bad else 0.0)
        status.append(mon.update(_correction(None, g, 2.0, 2), ranges, ANGLES, 0.1 * i).status)
    assert status[4] is IntegrityStatus.TRACKING
    assert status[5] is IntegrityStatus.DEGRADED
    assert status[14] is IntegrityStatus.DEGRADED
    assert status[15] is IntegrityStatus.LOST
    assert status[19] is IntegrityStatus.LOST
    assert status[20] is IntegrityStatus.DEGRADED
    assert status[23] is IntegrityStatus.DEGRADED
    assert status[26] is IntegrityStatus.TRACKING


def test_diverged_is_lost_at_once() -> None:
    model = _model()
    g = Gaussian(np.array([2.0, 1.5, 0.3]), np.diag([2.0, 2.0, 0.1]) ** 2)
    rep = IntegrityMonitor(model, max_range=8.0).update(_correction(None, g, 2.0, 2), [1.0], [0.0], 0.0)
    assert rep.status is IntegrityStatus.LOST
    assert any(r.startswith("diverged") for r in rep.reasons)


def test_step_is_pure() -> None:
    model = _model()
    cfg = IntegrityConfig()
    state = IntegrityState.initial(cfg)
    g = Gaussian(np.array([2.0, 1.5, 0.3]), np.diag([1e-2, 1e-2, 1e-3]) ** 2)
    ranges = cast_ranges(_scanner(model), model.segments, g.mean, angles=ANGLES)
    corr = _correction(None, g, 3.0, 2)
    s1, r1 = integrity_step(cfg, state, corr, model, ranges, ANGLES, 0.0, max_range=8.0)
    assert state.n_scans == 0
    assert not state.ring.any()
    assert state.last_mean is None
    s2, r2 = integrity_step(cfg, state, corr, model, ranges, ANGLES, 0.0, max_range=8.0)
    assert r1 == r2 or (r1.protection_m == r2.protection_m and r1.status == r2.status)
    assert s1.n_scans == s2.n_scans == 1


def test_no_lines_and_no_returns_are_reported() -> None:
    model = _model()
    g = Gaussian(np.array([2.0, 1.5, 0.3]), np.diag([1e-2, 1e-2, 1e-3]) ** 2)
    rep = IntegrityMonitor(model, max_range=8.0).update(
        _correction(None, g, 0.0, 0), np.full(ANGLES.size, np.inf), ANGLES, 0.0
    )
    assert rep.status is IntegrityStatus.DEGRADED
    assert "geometry: no matched lines" in rep.reasons
    assert "explained: no beam returned" in rep.reasons
    assert math.isnan(rep.explained)
    assert rep.n_no_return == ANGLES[:: IntegrityConfig().beam_stride].size


def test_line_monitor_takes_the_model_per_scan_and_resets() -> None:
    model = _model()
    g = Gaussian(np.array([2.0, 1.5, 0.3]), np.diag([1e-2, 1e-2, 1e-3]) ** 2)
    ranges = cast_ranges(_scanner(model), model.segments, g.mean, angles=ANGLES)
    mon = LineMonitor(IntegrityConfig(window=3))
    direct = IntegrityMonitor(model, IntegrityConfig(window=3))
    assert direct.max_range == 8.0  # the model's segmentation range
    for i, v in enumerate([1.0, 2.0, 3.0]):
        a = mon.update(model, _correction(None, g, v, 2), ranges, ANGLES, float(i))
        b = direct.update(_correction(None, g, v, 2), ranges, ANGLES, float(i))
        assert a.nis_window == b.nis_window
        assert a.status == b.status
    mon.reset()
    assert mon.update(model, _correction(None, g, 5.0, 2), ranges, ANGLES, 3.0).nis_window == 5.0
    assert (
        mon.update(_model(), _correction(None, g, 7.0, 2), ranges, ANGLES, 4.0).nis_window == 7.0
    )  # new model


def test_bad_input() -> None:
    model = _model()
    g = Gaussian(np.array([2.0, 1.5, 0.3]), np.diag([1e-2, 1e-2, 1e-3]) ** 2)
    mon = IntegrityMonitor(model, max_range=8.0)
    with pytest.raises(InputError, match="same length"):
        mon.update(_correction(None, g, 1.0, 1), [1.0, 2.0], [0.0], 0.0)
    with pytest.raises(InputError, match="stamp"):
        mon.update(_correction(None, g, 1.0, 1), [1.0], [0.0], math.nan)
    bad = Gaussian(np.array([np.nan, 0.0, 0.0]), g.cov)
    with pytest.raises(InputError, match="not finite"):
        mon.update(_correction(None, bad, 1.0, 1), [1.0], [0.0], 0.0)
    with pytest.raises(InputError, match="LineEkfModel"):
        IntegrityMonitor("map")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="max_range"):
        IntegrityMonitor(model, max_range=0.0)
    with pytest.raises(InputError, match="out of range"):
        line_information(model, g.mean, [7], np.eye(2)[None])


def test_line_monitor_drives_the_line_tracker() -> None:
    """`LineMonitor` is the line tracker's integrity monitor: its status and radius come through."""
    from loc2d.estimation.line_ekf import extract
    from loc2d.estimation.line_tracker import LineTracker
    from loc2d.sensors.lrf import simulate

    model = _model()
    scanner = LaserScanner(-math.pi / 2, math.pi, math.radians(1.0), 8.0, model.mounting_pose, sigma_d=0.01)
    pose = np.array([2.0, 1.5, 0.3])
    prior = Gaussian(pose, np.diag([0.02, 0.02, 0.01]) ** 2)
    mon = LineMonitor()
    tracker = LineTracker(model, lambda *_: [], mon, prior=prior)
    rng = np.random.default_rng(0)
    for i in range(20):
        scan = simulate(scanner, model.segments, pose, rng)
        out = tracker.step(0.1 * i, None, extract(model, scan.ranges, scan.angles), scan.ranges, scan.angles)
    assert out.status == "tracking"
    assert math.isfinite(out.protection_m)
    assert out.protection_m > 0
    assert 0.9 <= out.explained <= 1.0


def test_step_figures_follow_the_kernel_layout() -> None:
    from loc2d.estimation import _line_integrity_kernel as k

    for i, name in enumerate(k.StepFigures._fields):
        assert getattr(k, f"O_{name.upper()}") == i
    assert len(k.StepFigures._fields) == k.N_OUT


@pytest.mark.parametrize("rho", [0.05, 0.12, 0.3])
def test_beta_binomial_beam_test_false_alarm_rate(rho: float) -> None:
    """Monte Carlo of the beam test's null: the explained probability of a scan varies from place to
    place (π ~ Beta with mean p, intra-scan correlation ρ), beams are Bernoulli(π). At α = 5 % the
    beta-binomial threshold fails at most α of the scans (within 3 binomial σ; the count is discrete,
    so the rate is at most α and near it), while the binomial at the same p fails several times α."""
    p, alpha, n, trials = 0.8, 0.05, 90, 20000
    rng = np.random.default_rng(7)
    c = 1.0 / rho - 1.0
    counts = rng.binomial(n, rng.beta(p * c, (1.0 - p) * c, trials))
    tol = 3.0 * math.sqrt(alpha * (1 - alpha) / trials)
    rate = float(np.mean(counts < explained_min(n, p, alpha, rho)))
    assert alpha / 3 <= rate <= alpha + tol
    assert np.mean(counts < explained_min(n, p, alpha)) > 2.0 * alpha  # beams as independent: over-confident
    # independent beams (ρ = 0): the binomial's own rate
    iid = rng.binomial(n, p, trials)
    assert np.mean(iid < explained_min(n, p, alpha)) <= alpha + tol


def test_explained_min_limits() -> None:
    assert explained_min(0, 0.8, 1e-3, 0.1) == 0
    # a larger ρ (more place-to-place spread) lowers the passing count; ρ → 0 is the binomial
    ks = [explained_min(90, 0.8, 1e-3, r) for r in (0.0, 1e-6, 0.05, 0.12, 0.3)]
    assert ks[0] == ks[1] == int(stats.binom.ppf(1e-3, 90, 0.8))
    assert ks[1] >= ks[2] >= ks[3] >= ks[4]
    with pytest.raises(InputError, match="explained_rho"):
        IntegrityConfig(explained_rho=1.0)
    with pytest.raises(InputError, match="alert_limit_m"):
        IntegrityConfig(alert_limit_m=0.0)


@pytest.mark.parametrize("offset", [0.3, 1.0])
def test_beam_gate_holds_at_grazing_incidence(offset: float) -> None:
    """Monte Carlo of the per-beam gate: a scanner ``offset`` m from a long wall sees it at every
    incidence angle, up to grazing. With the position error drawn from the posterior covariance P,
    range noise σd and the wall σ_map off, the share of beams within the 3σ gate is the Gaussian
    0.997 (≥ 0.98 here: the gate is linearised), at the grazing beams too. A gate without the
    incidence angle (``σ_map² + λmax(P)`` along every beam) drops most grazing beams."""
    wall = np.array([[[-30.0, 0.0], [30.0, 0.0]], [[-30.0, 0.0], [-30.0, 8.0]]])
    sigma_map, sigma_d = 0.03, 0.01
    ekf = LineEkfConfig(cov_at_prediction=False, sigma_map_r=sigma_map)
    model = LineEkfModel.create(LineMap.from_segments(wall), sigma_d=sigma_d, max_range=8.0, config=ekf)
    cfg = IntegrityConfig(beam_stride=1, beams_every=1)
    mon = IntegrityMonitor(model, cfg, max_range=8.0)
    cov = np.diag([0.04, 0.04, math.radians(0.3)]) ** 2
    truth = np.array([0.0, offset, -math.pi / 2])  # facing the wall: beams from normal to grazing
    angles = np.deg2rad(np.arange(-88.0, 88.5, 1.0))
    rng = np.random.default_rng(3)
    shares, grazing = [], []
    graze = np.abs(angles) > np.deg2rad(75.0)
    for i in range(200):
        wall_off = sigma_map * rng.standard_normal()  # the real wall is σ_map from the map's
        real = wall + np.array([0.0, wall_off])
        scan = cast_ranges(_scanner(model), real, truth, angles=angles)
        scan = scan + sigma_d * rng.standard_normal(scan.size)
        est = truth + rng.multivariate_normal(np.zeros(3), cov)
        rep = mon.update(_correction(None, Gaussian(est, cov), 2.0, 1), scan, angles, float(i))
        shares.append(rep.explained)
        cast = cast_ranges(_scanner(model), wall, est, angles=angles)
        ok = np.isfinite(scan) & np.isfinite(cast)
        old_gate = 9.0 * (sigma_d**2 + sigma_map**2 + cov[0, 0] + cast**2 * cov[2, 2])
        with np.errstate(invalid="ignore"):
            grazing.append(np.mean(((scan - cast) ** 2 <= old_gate)[ok & graze]))
    assert np.mean(shares) >= 0.98
    assert np.mean(grazing) < 0.8  # the isotropic gate: an unexplained share far beyond its 0.3 %


@pytest.mark.parametrize(("share", "lines"), [(0.0, 3), (0.5, 2), (0.8, 6)])
def test_windowed_nis_bound_with_a_common_map_error(share: float, lines: int) -> None:
    """Monte Carlo of the window NIS when a share f of each line innovation's variance is the map
    line's own error (the same draw in all W scans): `nis_window_bound` fails α = 5 % of the windows
    (within 3 binomial σ, and a fifth of α for Satterthwaite's approximation), while χ²_D, which takes
    the scans as independent, fails several times α once f > 0."""
    w, trials, alpha = 10, 20000, 0.05
    rng = np.random.default_rng(11)
    common = rng.standard_normal((trials, 2 * lines, 1))
    z = math.sqrt(share) * common + math.sqrt(1.0 - share) * rng.standard_normal((trials, 2 * lines, w))
    nis = (z**2).sum(axis=(1, 2))
    dof = 2 * lines * w
    rate = float(np.mean(nis > nis_window_bound(dof, alpha, share, w)))
    assert abs(rate - alpha) <= 3.0 * math.sqrt(alpha * (1 - alpha) / trials) + 0.2 * alpha
    plain = float(np.mean(nis > nis_window_bound(dof, alpha)))
    if share > 0:
        assert plain > 2.5 * alpha
    assert nis_window_bound(dof, alpha, share, 1) == pytest.approx(stats.chi2.ppf(1 - alpha, dof))
    assert nis_window_bound(0, alpha, share, w) == math.inf


def _lines_matched(post: Gaussian, n_lines: int, n_matched: int) -> Correction:
    m = np.full(n_lines, -1, dtype=np.intp)
    m[:n_matched] = np.arange(n_matched)
    k = n_lines
    prior = Gaussian(post.mean, 100.0 * post.cov)
    return Correction(post, prior, m, np.zeros((k, 2)), np.zeros(k), np.ones(k), 2.0, n_matched, "ok")


@pytest.mark.parametrize(("n_lines", "n_matched", "fails"), [(6, 1, True), (4, 1, True), (6, 2, False),
                                                            (3, 0, False), (8, 2, True)])  # fmt: skip
def test_few_lines_matched_fails_the_scan(n_lines: int, n_matched: int, fails: bool) -> None:
    """A jump of the robot leaves most of a scan's lines unmatched: ≤ 25 % of ≥ 4 lines fails."""
    model = _model()
    pose = np.array([2.0, 1.5, 0.3])
    ranges = cast_ranges(_scanner(model), model.segments, pose, angles=ANGLES)
    g = Gaussian(pose, np.diag([1e-2, 1e-2, 1e-3]) ** 2)
    cfg = IntegrityConfig(beams_every=1)
    rep = IntegrityMonitor(model, cfg, max_range=8.0).update(_lines_matched(g, n_lines, n_matched),
                                                             ranges, ANGLES, 0.0)  # fmt: skip
    hit = [r for r in rep.reasons if r.startswith("matched:")]
    assert bool(hit) is fails
    if fails:
        assert rep.status is not IntegrityStatus.TRACKING
    off = IntegrityConfig(beams_every=1, matched_min_share=0.0)
    rep = IntegrityMonitor(model, off, max_range=8.0).update(_lines_matched(g, n_lines, n_matched),
                                                             ranges, ANGLES, 0.0)  # fmt: skip
    assert not [r for r in rep.reasons if r.startswith("matched:")] or n_matched == 0
    with pytest.raises(InputError, match=r"integrity\.matched_min_share"):
        IntegrityConfig(matched_min_share=1.0)
