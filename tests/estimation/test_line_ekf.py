"""Line-map EKF: measurement model + Jacobian, matching, gating, kernel = reference, Monte Carlo NEES."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.line_ekf import (
    LineEkfConfig,
    LineEkfModel,
    ObservedLines,
    correct,
    correct_reference,
    map_lines_in_sensor,
    map_segments_in_sensor,
    overlap_rate,
    predict_odometry,
)
from loc2d.features.config import ExtractionConfig
from loc2d.geometry.poses import compose_poses
from loc2d.maps.builtin import builtin_line_map
from loc2d.maps.linemap import LineMap
from loc2d.sensors.odometry import DiffDrive, WheelTick
from loc2d.testing import assert_jacobian, nees

OFFICE = builtin_line_map("office")
MOUNT = np.array([0.1, 0.02, -np.pi / 2])  # an LMS200-like mounting (yaw −π/2), off-centre
R_LINE = np.array([[0.01**2, 2e-6], [2e-6, 0.004**2]])


def _model(**kw: object) -> LineEkfModel:
    return LineEkfModel.create(OFFICE, mounting_pose=MOUNT, sigma_d=0.03, **kw)  # type: ignore[arg-type]


def synth_lines(
    model: LineEkfModel,
    true_pose: np.ndarray,
    rng: np.random.Generator,
    cov: np.ndarray = R_LINE,
    max_dist: float = 8.0,
) -> tuple[ObservedLines, np.ndarray]:
    """Noisy observations of the map lines near the sensor (no occlusion); returns lines + true map ids."""
    r, psi, _ = map_lines_in_sensor(model, true_pose)
    seg = map_segments_in_sensor(model, true_pose)
    mid = seg.mean(axis=1)
    length = np.hypot(*(seg[:, 1] - seg[:, 0]).T)
    ids = np.flatnonzero((np.hypot(mid[:, 0], mid[:, 1]) < max_dist) & (length > 0.6) & (r > 0.3))
    chol = np.linalg.cholesky(cov)
    noise = rng.normal(size=(ids.size, 2)) @ chol.T
    end = seg[ids].copy()
    # shrink the observed segment a little inside the map segment
    end = end + 0.1 * (end[:, ::-1] - end)
    lines = ObservedLines.from_arrays(
        r[ids] + noise[:, 0], psi[ids] + noise[:, 1], np.broadcast_to(cov, (ids.size, 2, 2)), end
    )
    return lines, ids


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-3, 30),
    st.floats(-3, 16),
    st.floats(-np.pi, np.pi),
    st.floats(-0.3, 0.3),
    st.floats(-0.3, 0.3),
    st.floats(-np.pi, np.pi),
)
def test_measurement_jacobian_finite_differences(
    x: float, y: float, th: float, mx: float, my: float, mth: float
) -> None:
    model = LineEkfModel.create(OFFICE, mounting_pose=[mx, my, mth], sigma_d=0.03)
    pose = np.array([x, y, th])
    _, _, h = map_lines_in_sensor(model, pose)
    r_w, psi_w = OFFICE.r, OFFICE.psi
    sensor = compose_poses(pose, model.mounting_pose)
    c = r_w - sensor[0] * np.cos(psi_w) - sensor[1] * np.sin(psi_w)
    for j in np.flatnonzero(np.abs(c) > 1e-3)[:12]:  # away from the sign flip's kink

        def f(p: np.ndarray, j: int = j) -> np.ndarray:
            rr, pp, _ = map_lines_in_sensor(model, p)
            return np.array([rr[j], pp[j]])

        assert_jacobian(f, h[j], pose, angle_outputs=(1,), eps=1e-7, atol=1e-6)


def test_eq4_paper_form_for_lms200_mounting() -> None:
    """With mounting (0, 0, −π/2), eq. (4): ψ̂ = α − (φ − π/2) + π·[C < 0], r̂ = |C|."""
    model = LineEkfModel.create(OFFICE, mounting_pose=[0, 0, -np.pi / 2], sigma_d=0.03)
    pose = np.array([5.0, 1.3, 0.4])
    r, psi, _ = map_lines_in_sensor(model, pose)
    c = OFFICE.r - pose[0] * np.cos(OFFICE.psi) - pose[1] * np.sin(OFFICE.psi)
    np.testing.assert_allclose(r, np.abs(c))
    expect = OFFICE.psi - (pose[2] - np.pi / 2) + np.where(c < 0, np.pi, 0.0)
    np.testing.assert_allclose(np.angle(np.exp(1j * (psi - expect))), 0.0, atol=1e-12)


def test_overlap_rate_reference() -> None:
    ext = np.array([[[0.0, 1.0], [2.0, 1.0]], [[5.0, 0.0], [6.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]])
    mp = np.array([[[1.0, 0.0], [4.0, 0.0]]])
    np.testing.assert_allclose(overlap_rate(ext, mp)[:, 0], [0.5, 0.0, 0.0])


def test_map_uncertainty_equals_adding_it_to_every_line() -> None:
    rng = np.random.default_rng(5)
    true_pose = np.array([8.0, 1.25, 0.05])
    plain = _model()
    lines, _ = synth_lines(plain, true_pose, rng)
    with_map = _model(config=LineEkfConfig(sigma_map_r=0.02, sigma_map_psi=0.01))
    added = ObservedLines.from_arrays(
        lines.fits.r, lines.fits.psi, lines.fits.cov + np.diag([0.02**2, 0.01**2]), lines.endpoints
    )
    prior = Gaussian(true_pose + np.array([0.01, -0.01, 0.002]), np.diag([0.05, 0.05, 0.02]) ** 2)
    a, b = correct(with_map, prior, lines), correct(plain, prior, added)
    np.testing.assert_array_equal(a.belief.mean, b.belief.mean)
    np.testing.assert_array_equal(a.belief.cov, b.belief.cov)


@pytest.mark.parametrize("seed", range(6))
def test_kernel_equals_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sigma_map = (0.0, 0.0) if seed % 3 == 0 else (0.01, 0.005)  # the map's line uncertainty
    model = _model(
        config=LineEkfConfig(
            line_cov_scale=1.0 + (seed % 2), sigma_map_r=sigma_map[0], sigma_map_psi=sigma_map[1]
        )
    )
    true_pose = np.array([rng.uniform(1, 25), 1.25 + rng.normal(0, 0.1), rng.uniform(-np.pi, np.pi)])
    p0 = np.diag([0.05, 0.05, 0.02]) ** 2
    prior = Gaussian(true_pose + rng.normal(size=3) * np.sqrt(np.diag(p0)), p0)
    lines, _ = synth_lines(model, true_pose, rng)
    # add clutter: a box edge in front of the robot
    clutter = ObservedLines.from_arrays(
        np.r_[lines.fits.r, 0.7],
        np.r_[lines.fits.psi, 1.2],
        np.r_[lines.fits.cov, R_LINE[None]],
        np.r_[lines.endpoints, [[[0.3, 0.6], [0.5, 0.8]]]],
        np.r_[lines.fits.ok, True],
    )
    a = correct(model, prior, clutter)
    b = correct_reference(model, prior, clutter)
    np.testing.assert_array_equal(a.matches, b.matches)
    assert a.n_matched == b.n_matched > 0
    assert a.matches[-1] == -1  # the clutter line is not in the map
    np.testing.assert_allclose(a.belief.mean, b.belief.mean, atol=1e-12)
    np.testing.assert_allclose(a.belief.cov, b.belief.cov, rtol=1e-9, atol=1e-16)
    np.testing.assert_allclose(a.innovations, b.innovations, atol=1e-12)
    np.testing.assert_allclose(a.overlap, b.overlap, atol=1e-12)
    assert a.nis == pytest.approx(b.nis, rel=1e-8)
    finite = np.isfinite(b.nis_lines)
    np.testing.assert_allclose(a.nis_lines[finite], b.nis_lines[finite], rtol=1e-8)


def test_matches_are_the_true_lines() -> None:
    rng = np.random.default_rng(5)
    model = _model()
    true_pose = np.array([8.0, 1.3, 0.05])
    lines, ids = synth_lines(model, true_pose, rng)
    prior = Gaussian(true_pose + np.array([0.03, -0.02, 0.01]), np.diag([0.05, 0.05, 0.02]) ** 2)
    c = correct(model, prior, lines)
    assert c.n_matched == len(ids)
    # a match may be a collinear piece of the same wall: same world line
    np.testing.assert_allclose(OFFICE.r[c.matches], OFFICE.r[ids], atol=1e-9)
    np.testing.assert_allclose(OFFICE.psi[c.matches], OFFICE.psi[ids], atol=1e-9)
    assert np.all(np.linalg.eigvalsh(c.belief.cov) < np.linalg.eigvalsh(prior.cov))
    assert np.linalg.norm(c.belief.mean[:2] - true_pose[:2]) < 0.02


def test_flipped_representation_of_a_line_is_matched() -> None:
    """An observation given as (−r, ψ + π) of the same line matches and gives the same update."""
    rng = np.random.default_rng(9)
    model = _model()
    true_pose = np.array([8.0, 1.3, 0.05])
    lines, _ = synth_lines(model, true_pose, rng)
    prior = Gaussian(true_pose + np.array([0.03, -0.02, 0.01]), np.diag([0.05, 0.05, 0.02]) ** 2)
    f = lines.fits
    flipped = ObservedLines.from_arrays(
        -f.r, f.psi + np.pi, f.cov * np.array([[1.0, -1.0], [-1.0, 1.0]]), lines.endpoints
    )
    a, b = correct(model, prior, lines), correct(model, prior, flipped)
    np.testing.assert_array_equal(a.matches, b.matches)
    np.testing.assert_allclose(a.belief.mean, b.belief.mean, atol=1e-12)
    np.testing.assert_allclose(a.belief.cov, b.belief.cov, atol=1e-15)


def test_single_correction_monte_carlo_nees() -> None:
    """Prior and lines drawn from their covariances: the corrected pose's NEES averages ≈ 3."""
    rng = np.random.default_rng(21)
    model = _model()
    p0 = np.diag([0.05, 0.05, np.deg2rad(2.0)]) ** 2
    l0 = np.linalg.cholesky(p0)
    vals, nis_per_dof = [], []
    for _ in range(600):
        true_pose = np.array([rng.uniform(2, 24), 1.25 + rng.normal(0, 0.2), rng.uniform(-np.pi, np.pi)])
        lines, _ = synth_lines(model, true_pose, rng)
        prior = Gaussian(true_pose + l0 @ rng.normal(size=3), p0)
        c = correct(model, prior, lines)
        assert c.n_matched >= 2
        vals.append(float(nees(c.belief.mean - true_pose, c.belief.cov)))
        nis_per_dof.append(c.nis / c.dof)
    # mean of 600 χ²₃: std 0.1 → a ±0.4 band (4σ) leaves room for the small linearisation error
    assert np.mean(vals) == pytest.approx(3.0, abs=0.4)
    assert np.mean(nis_per_dof) == pytest.approx(1.0, abs=0.1)


def test_spurious_segments_are_gated_out() -> None:
    """Clutter boxes not in the map produce segments that match nothing; the pose stays right."""
    rng = np.random.default_rng(4)
    model = _model()
    true_pose = np.array([12.0, 1.25, 0.0])
    lines, ids = synth_lines(model, true_pose, rng)
    # box faces 0.5–1.5 m in front of the sensor, in the middle of the corridor
    boxes = []
    for cx, cy in [(0.2, 1.0), (-0.4, 2.0), (0.3, 3.0)]:
        boxes.append([[cx - 0.2, cy - 0.2], [cx + 0.2, cy - 0.2]])
        boxes.append([[cx - 0.2, cy - 0.2], [cx - 0.2, cy + 0.2]])
    boxes_a = np.array(boxes)
    rb, pb = [], []
    for s in boxes_a:
        lm = LineMap.from_segments(s[None])
        rb.append(lm.r[0])
        pb.append(lm.psi[0])
    k = len(boxes)
    all_lines = ObservedLines.from_arrays(
        np.r_[lines.fits.r, rb], np.r_[lines.fits.psi, pb],
        np.r_[lines.fits.cov, np.broadcast_to(R_LINE, (k, 2, 2))], np.r_[lines.endpoints, boxes_a],
    )  # fmt: skip
    prior = Gaussian(true_pose + np.array([0.02, 0.02, 0.005]), np.diag([0.05, 0.05, 0.02]) ** 2)
    c = correct(model, prior, all_lines)
    assert np.all(c.matches[-k:] == -1)
    assert c.n_matched == len(ids)
    assert c.n_unmatched == k
    assert np.linalg.norm(c.belief.mean[:2] - true_pose[:2]) < 0.02


def test_empty_scan_and_failed_fits_keep_the_prior() -> None:
    model = _model()
    prior = Gaussian(np.array([8.0, 1.3, 0.05]), np.diag([0.05, 0.05, 0.02]) ** 2)
    empty = ObservedLines.from_arrays(np.zeros(0), np.zeros(0), np.zeros((0, 2, 2)), np.zeros((0, 2, 2)))
    c = correct(model, prior, empty)
    assert not c
    assert c.reason == "no lines"
    assert c.belief is prior
    rng = np.random.default_rng(1)
    lines, _ = synth_lines(model, prior.mean, rng)
    bad = ObservedLines.from_arrays(
        lines.fits.r, lines.fits.psi, lines.fits.cov, lines.endpoints, np.zeros(len(lines), bool)
    )
    c = correct(model, prior, bad)
    assert c.reason == "no matches"
    assert np.all(c.matches == -1)
    np.testing.assert_array_equal(c.belief.mean, prior.mean)


def test_no_matches_for_a_stretch_grows_covariance_without_nan() -> None:
    drive = DiffDrive.create()
    model = _model(drive=drive)
    g = Gaussian(np.array([8.0, 1.3, 0.0]), np.diag([0.01, 0.01, 0.005]) ** 2)
    tick = WheelTick(np.array([5.0, 5.2]), 1 / 75)
    empty = ObservedLines.from_arrays(np.zeros(0), np.zeros(0), np.zeros((0, 2, 2)), np.zeros((0, 2, 2)))
    traces = []
    for _ in range(300):
        g = predict_odometry(g, tick, drive)
        g = correct(model, g, empty).belief
        traces.append(np.trace(g.cov))
    assert np.all(np.isfinite(g.mean))
    assert np.all(np.isfinite(g.cov))
    assert np.all(np.diff(traces) > 0)
    # far from any wall's overlap now? the belief is still usable: a correction from the truth works
    rng = np.random.default_rng(0)
    lines, _ = synth_lines(model, g.mean, rng)
    c = correct(model, g, lines)
    assert c.n_matched > 0
    assert np.trace(c.belief.cov) < np.trace(g.cov)


def test_time_gap_in_odometry_inflates_covariance() -> None:
    """One tick over a 1 s gap carries the uncertainty of 75 ticks of 1/75 s (wheel angle variance adds)."""
    drive = DiffDrive.create()
    g0 = Gaussian(np.array([8.0, 1.3, 0.0]), np.diag([0.01, 0.01, 0.005]) ** 2)
    rates = np.array([5.0, 5.0])
    one = predict_odometry(g0, WheelTick(rates, 1.0), drive)
    many = predict_odometry(g0, [WheelTick(rates, 1 / 75)] * 75, drive)
    np.testing.assert_allclose(one.mean, many.mean, atol=1e-9)
    # heading variance is exactly additive; position differs only by the lever-arm correlation
    assert one.cov[2, 2] == pytest.approx(many.cov[2, 2], rel=1e-9)
    # Δvar(θ) = (r/L)² Σ_wheels (σ² T + k |ω| T) = 0.04 · 2 · (0.02² + 2e-4 · 5)
    assert one.cov[2, 2] - g0.cov[2, 2] == pytest.approx(0.04 * 2 * (0.02**2 + 2e-4 * 5.0), rel=1e-9)


def test_model_validation() -> None:
    with pytest.raises(InputError):
        LineEkfConfig(extraction=ExtractionConfig(method="foo"))  # type: ignore[arg-type]
    with pytest.raises(InputError):
        LineEkfConfig(overlap_min=2.0)
    with pytest.raises(InputError):
        LineEkfModel.create(OFFICE, sigma_d=0.0, sigma_theta=0.0)
    with pytest.raises(InputError):
        correct(_model(), Gaussian(np.zeros(2), np.eye(2)), ObservedLines.from_arrays([], [], [], []))


# ------------------------------------------------------------------ with real scans (extraction)
def test_extract_equals_extract_lines_without_trimming() -> None:
    from loc2d.estimation.line_ekf import extract
    from loc2d.features.extract import extract_lines
    from loc2d.features.segmentation import SegmentationConfig
    from loc2d.sensors.lrf import LaserScanner, simulate

    scanner = LaserScanner.lms200()
    seg_cfg = SegmentationConfig(max_range=scanner.max_range)
    ext = ExtractionConfig.paper(trim_points=0, min_points=5, segmentation=seg_cfg)
    model = LineEkfModel.for_scanner(OFFICE, scanner, config=LineEkfConfig.paper(extraction=ext))
    assert model.extraction.sigma_d == 0.03
    assert model.extraction.segmentation is seg_cfg
    scan = simulate(scanner, OFFICE, [8.0, 1.25, 0.05], rng=2)
    mine = extract(model, scan.ranges, scan.angles)
    plain = ExtractionConfig(segmentation=seg_cfg)
    ref = extract_lines(scan.ranges, scan.angles, sigma_d=0.03, sigma_theta=0.0, config=plain)
    assert len(mine) == len(ref) > 3
    np.testing.assert_allclose(mine.fits.r, ref.fits.r)
    np.testing.assert_allclose(mine.fits.psi, ref.fits.psi)
    np.testing.assert_allclose(mine.fits.cov, ref.fits.cov)
    np.testing.assert_allclose(mine.endpoints, ref.endpoints, atol=1e-12)
    # the ExtractedLines object works with `correct` too
    prior = Gaussian(np.array([8.01, 1.24, 0.055]), np.diag([0.03, 0.03, 0.01]) ** 2)
    a, b = correct(model, prior, mine), correct(model, prior, ref)
    np.testing.assert_allclose(a.belief.mean, b.belief.mean, atol=1e-12)


def test_step_on_simulated_scans_with_clutter_and_an_empty_scan() -> None:
    from loc2d.estimation.line_ekf import step
    from loc2d.sensors.lrf import LaserScanner, simulate
    from loc2d.sim.lrf_run import clutter_boxes

    scanner = LaserScanner.lms200()
    drive = DiffDrive.create()
    model = LineEkfModel.for_scanner(OFFICE, scanner, drive=drive)
    true_pose = np.array([12.0, 1.25, 0.0])
    # boxes 0.8 m and 1.6 m ahead, slightly to the side: extra segments not in the map
    boxes = clutter_boxes([[12.8, 1.6], [13.6, 0.9]], 0.15)
    world = np.concatenate([OFFICE.segments, boxes])
    scan = simulate(scanner, world, true_pose, rng=5)
    prior = Gaussian(true_pose + np.array([0.03, -0.02, 0.01]), np.diag([0.05, 0.05, 0.02]) ** 2)
    res = step(model, prior, scan.ranges, scan.angles, odometry=WheelTick(np.zeros(2), 1 / 75))
    c = res.correction
    assert c.n_matched >= 3
    assert c.n_unmatched >= 1  # box faces are reported, not used
    unmatched_r = res.lines.fits.r[c.matches < 0]
    assert np.all(unmatched_r < 1.7)  # the unmatched lines are the boxes (close to the sensor)
    assert np.linalg.norm(res.belief.mean[:2] - true_pose[:2]) < 0.02
    # an empty scan (all no-returns) only predicts
    empty = step(model, res.belief, np.full(361, np.inf), scanner.angles, odometry=WheelTick(np.ones(2), 0.1))
    assert empty.correction.reason == "no lines"
    assert np.trace(empty.belief.cov) > np.trace(res.belief.cov)
    assert np.all(np.isfinite(empty.belief.mean))


def test_run_with_odometry_gap_and_no_scans_recovers() -> None:
    """A 1 s gap (one odometry reading for the whole gap, no scans) then normal operation: recovers."""
    from loc2d.estimation.line_ekf import step
    from loc2d.maps.builtin import office_waypoints
    from loc2d.sensors.lrf import LaserScanner
    from loc2d.sim.lrf_run import simulate_lrf_run
    from loc2d.sim.trajectory import waypoint_trajectory

    drive = DiffDrive.create()
    scanner = LaserScanner.lms200()
    tr = waypoint_trajectory(office_waypoints(), speed=0.5, duration=6.0, dt=1 / 75)
    run = simulate_lrf_run(OFFICE, tr, scanner, drive, scan_every=3, rng=8)
    model = LineEkfModel.for_scanner(OFFICE, scanner, config=LineEkfConfig(line_cov_scale=2.0), drive=drive)
    g = Gaussian(run.true_poses[0] + np.array([0.02, -0.02, 0.01]), np.diag([0.05, 0.05, 0.02]) ** 2)
    gap = range(150, 225)  # ticks 150..224 arrive as one reading of 1 s
    trace_before_gap = trace_after_gap = 0.0
    k_prev = 0
    for s, k in enumerate(run.scan_ticks):
        if s == 0:
            g = step(model, g, run.ranges[0], run.scan_angles(0)).belief
            continue
        if gap.start < k < gap.stop:
            continue  # no scans during the gap
        ticks = []
        i = k_prev
        while i < k:
            if i == gap.start:
                ticks.append(WheelTick(run.wheel_rates[gap.start : gap.stop].mean(axis=0), 1.0))
                i = gap.stop
            else:
                ticks.append(run.tick(i))
                i += 1
        if k_prev <= gap.start < k:
            trace_before_gap = float(np.trace(g.cov))
        res = step(model, g, run.ranges[s], run.scan_angles(s), odometry=ticks)
        if k_prev <= gap.start < k:
            trace_after_gap = float(np.trace(res.predicted.cov))
        g = res.belief
        k_prev = k
    assert trace_after_gap > 2 * trace_before_gap  # the gap's prediction inflated the covariance
    assert np.all(np.isfinite(g.mean))
    err = g.mean - run.true_poses[run.scan_ticks[-1]]
    assert np.hypot(err[0], err[1]) < 0.02
    assert abs(err[2]) < np.deg2rad(0.5)


def test_polar_refinement_removes_the_lsq_bias_and_is_calibrated() -> None:
    """A wall seen from 20° to 70°: the paper's fits are biased by ≈ −0.18 σ_r; the polar ML is not."""
    from loc2d.estimation.line_ekf import extract
    from loc2d.sensors.lrf import LaserScanner, cast_ranges

    scanner = LaserScanner.create(
        fov_deg=50.0, resolution_deg=0.5, max_range=8.0, start_angle_deg=20.0, sigma_d=0.03
    )
    wall = LineMap.from_segments([[[-1.0, 1.25], [6.0, 1.25]]])
    clean = cast_ranges(scanner, wall, [0.0, 0.0, 0.0])
    rng = np.random.default_rng(0)
    noisy = clean + rng.normal(0.0, 0.03, (1500, clean.shape[0]))
    stats_ = {}
    for refine in ("none", "polar"):
        model = LineEkfModel.create(
            wall,
            sigma_d=0.03,
            config=LineEkfConfig.paper(extraction=ExtractionConfig.paper(refine=refine, trim_points=0)),
        )
        err, var = [], []
        for ranges in noisy:
            lines = extract(model, ranges, scanner.angles)
            ends = lines.endpoints
            i = int(np.argmax(np.hypot(*(ends[:, 1] - ends[:, 0]).T)))  # the wall (rarely split by noise)
            dpsi = float(np.angle(np.exp(1j * (lines.fits.psi[i] - np.pi / 2))))
            err.append([lines.fits.r[i] - 1.25, dpsi])
            var.append(np.diag(lines.fits.cov[i]))
        e, v = np.asarray(err), np.asarray(var).mean(axis=0)
        stats_[refine] = (e.mean(axis=0) / np.sqrt(v), e.std(axis=0) / np.sqrt(v))
    bias_none, _ = stats_["none"]
    bias_polar, spread_polar = stats_["polar"]
    # 1500 scans: the standard error of a normalised mean is 0.026
    assert bias_none[0] < -0.1
    assert np.all(np.abs(bias_polar) < 0.08)
    np.testing.assert_allclose(spread_polar, 1.0, atol=0.06)


# ------------------------------------------------------------------ line errors that repeat from scan to scan
def _batched_wall(r0: float, psi0: float, theta: np.ndarray, n: int, seed: int) -> tuple[np.ndarray, ...]:
    """``n`` noisy scans (σd = 3 cm) of the line (r0, ψ0) along beams ``theta``, as ragged ranges."""
    rng = np.random.default_rng(seed)
    d = r0 / np.cos(theta - psi0) + 0.03 * rng.standard_normal((n, theta.size))
    x = np.ascontiguousarray((d * np.cos(theta)).ravel())
    y = np.ascontiguousarray((d * np.sin(theta)).ravel())
    starts = np.arange(n, dtype=np.int64) * theta.size
    return x, y, starts, starts + theta.size


def _polar_fits(x, y, starts, stops, debias: bool):  # type: ignore[no-untyped-def]
    from loc2d.features._extract_kernel import debias_polar, refine_polar
    from loc2d.features.linefit import fit_ranges

    r, psi, cov, st = fit_ranges(x, y, starts, stops, "clsq", 0.03, 0.0)
    refine_polar(x, y, starts, stops, r, psi, cov, st, 0.03, 0.0)
    if debias:
        debias_polar(x, y, starts, stops, r, psi, cov, st, 0.03, 0.0)
    assert np.all(st == 0)
    return r, psi, cov


def test_debias_removes_the_second_order_bias_of_a_wall_at_normal_incidence() -> None:
    """35 beams on a wall 2 m ahead: the ML fit is biased by ≈ −r σψ²/2 ≈ −0.15 σ_r; debiased ≈ 0.

    6000 scans: the standard error of a normalised mean is 0.013.
    """
    theta = np.deg2rad(np.arange(-8.5, 8.51, 0.5))
    x, y, a, b = _batched_wall(2.0, 0.0, theta, 6000, seed=1)
    for debias, lo, hi in ((False, -0.2, -0.1), (True, -0.05, 0.05)):
        r, psi, cov = _polar_fits(x, y, a, b, debias)
        z = (r - 2.0) / np.sqrt(cov[:, 0, 0])
        assert lo < float(np.mean(z)) < hi
        assert abs(float(np.mean(psi / np.sqrt(cov[:, 1, 1])))) < 0.05


def test_move_cov_to_prediction_identity_and_monte_carlo() -> None:
    """A 0.5 m segment 2 m away, far from its foot point (a niche side): with the covariance at
    the fitted line the best-determined innovation component is biased by ≈ +0.3 σ; moved to the
    true line (`move_cov_to_prediction`) it is unbiased."""
    from loc2d.estimation.line_ekf import move_cov_to_prediction

    c = np.array([[4e-4, -2e-4], [-2e-4, 2e-4]])
    ends = np.array([[2.0, 1.25], [2.0, 1.75]])
    np.testing.assert_allclose(move_cov_to_prediction(c, ends, 0.1, 0.1), c)
    moved = move_cov_to_prediction(c, ends, 0.0, 0.05)
    assert np.all(np.linalg.eigvalsh(moved) > 0)
    assert np.linalg.det(moved) == pytest.approx(np.linalg.det(c))  # a shear: same volume
    theta = np.arctan(np.linspace(1.25, 1.75, 18) / 2.0)  # 18 beams on x = 2, y ∈ [1.25, 1.75]
    x, y, a, b = _batched_wall(2.0, 0.0, theta, 6000, seed=2)
    r, psi, cov = _polar_fits(x, y, a, b, debias=True)
    ends_all = np.stack([np.stack([x[a], y[a]], -1), np.stack([x[b - 1], y[b - 1]], -1)], axis=1)
    means = {}
    for at_truth in (False, True):
        zs = []
        for k in range(r.shape[0]):
            ck = move_cov_to_prediction(cov[k], ends_all[k], psi[k], 0.0) if at_truth else cov[k]
            g = ck[0, 1] / ck[1, 1]
            zs.append(((r[k] - 2.0) - g * psi[k]) / np.sqrt(ck[0, 0] - g * ck[0, 1]))
        means[at_truth] = float(np.mean(zs))
    assert means[False] > 0.2
    assert abs(means[True]) < 0.08


def test_corner_guard_drops_the_ambiguous_points_of_a_corner() -> None:
    """Two walls meeting at a corner 2 m ahead: no kept point lies where the two walls' ranges
    differ by less than 3 σd, and without the guard such points are kept."""
    from loc2d.estimation.line_ekf import extract
    from loc2d.sensors.lrf import LaserScanner, cast_ranges

    scanner = LaserScanner.create(
        fov_deg=120.0, resolution_deg=0.5, max_range=8.0, start_angle_deg=-60.0, sigma_d=0.03
    )
    corner = LineMap.from_segments([[[2.0, -3.0], [2.0, 0.5]], [[2.0, 0.5], [-1.0, 2.5]]])
    clean = cast_ranges(scanner, corner, [0.0, 0.0, 0.0])
    rng = np.random.default_rng(3)
    ang = scanner.angles

    def gap(th: np.ndarray) -> np.ndarray:  # |range to wall A − range to wall B| along beams th
        da = 2.0 / np.cos(th)
        n = np.array([2.0, 3.0]) / np.hypot(2.0, 3.0)  # wall B: normal n, offset n·(2, 0.5)
        db = (n @ [2.0, 0.5]) / (n[0] * np.cos(th) + n[1] * np.sin(th))
        return np.asarray(np.abs(da - db))

    kept_close = {}
    for guard in (None, 3.0):
        model = LineEkfModel.create(
            corner,
            sigma_d=0.03,
            config=LineEkfConfig(
                extraction=ExtractionConfig.refined(corner_guard=guard, trim_points=0, min_points=5)
            ),
        )
        n_close = 0
        for _ in range(30):
            ranges = clean + rng.normal(0.0, 0.03, clean.shape)
            lines = extract(model, ranges, ang)
            assert len(lines) == 2
            th_ends = np.arctan2(lines.endpoints[..., 1], lines.endpoints[..., 0])  # (2, 2)
            n_close += int(np.sum(gap(th_ends) < 2.0 * 0.03))
        kept_close[guard] = n_close
    assert kept_close[None] > 20
    assert kept_close[3.0] == 0


def test_paper_config_and_defaults() -> None:
    d = LineEkfConfig()
    p = LineEkfConfig.paper(extraction=ExtractionConfig.paper(method="olsq"))
    de, pe = d.extraction, p.extraction
    assert (de.refine, de.corner_guard, de.debias, d.cov_at_prediction) == ("polar", 3.0, True, True)
    assert (pe.refine, pe.corner_guard, pe.debias, p.cov_at_prediction) == ("none", None, False, False)
    assert (de.trim_points, de.min_points) == (pe.trim_points, pe.min_points) == (2, 10)
    assert pe.method == "olsq"
    assert LineEkfConfig.paper().extraction == ExtractionConfig.paper()
    with pytest.raises(InputError):
        ExtractionConfig(corner_guard=-1.0)
    with pytest.raises(InputError, match="sigma_map_r"):
        LineEkfConfig(sigma_map_r=-1.0)
