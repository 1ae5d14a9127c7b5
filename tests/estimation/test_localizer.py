"""The streaming localizer (`loc2d.estimation.localizer.Localizer`): call by call it gives the batch
pipeline's poses on the Intel bag; no future data; reset; odometry composed; bad input."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.estimation.localizer import Estimate, Localizer
from loc2d.estimation.localizer_config import LocalizeConfig, LocalizerStatus, StampPolicy, StartMode
from loc2d.geometry.poses import compose_poses, relative_pose
from loc2d.maps.linemap import LineMap

MOUNT = (0.0, 0.0, -math.pi / 2)  # the simulated LMS200's 0…180° scan, robot heading along 90°
CFG = LocalizeConfig(mounting_pose=MOUNT)
#: The map frame is the odometry frame (the pinned Intel head run starts at the odometry pose).
ODOMETRY_START = LocalizeConfig(start=StartMode.ODOMETRY)


def _office(n: int, seed: int) -> tuple[LineMap, list[tuple[np.ndarray, np.ndarray]], np.ndarray, np.ndarray]:
    """A simulated run along the office corridor: the map, n scans (ranges, angles), the true poses
    (n, 3), and odometry poses (n, 3) from the origin with a 3 % scale and 0.05 rad/m turn error."""
    from loc2d.maps.builtin import builtin_line_map
    from loc2d.sensors.lrf import LaserScanner, simulate

    rng = np.random.default_rng(seed)
    office = builtin_line_map("office")
    sc = LaserScanner.lms200(resolution_deg=1.0, mode="cm", sigma_d=0.01)
    x = np.linspace(3.0, 3.0 + 0.1 * (n - 1), n)
    truth = np.stack([x, 1.25 + 0.2 * np.sin(x / 2), 0.1 * np.cos(x / 2)], axis=-1)
    scans = []
    for p in truth:
        s = simulate(sc, office, p, rng=rng)
        scans.append((np.where(s.no_return, np.inf, s.ranges), np.asarray(s.angles)))
    inc = relative_pose(truth[:-1], truth[1:])
    inc[:, :2] *= 1.03
    inc[:, 2] += 0.05 * np.hypot(inc[:, 0], inc[:, 1])
    odo = [np.zeros(3)]
    for d in inc:
        odo.append(compose_poses(odo[-1], d))
    return office, scans, truth, np.array(odo)


def _feed(loc: Localizer, scans: list[tuple[np.ndarray, np.ndarray]], odo: np.ndarray) -> list[Estimate]:
    out = []
    for k, ((r, a), o) in enumerate(zip(scans, odo, strict=True)):
        loc.add_odometry(float(k), o)
        out.append(loc.add_scan(float(k), r, a, max_range=80.0))
    return out


@pytest.fixture(scope="module")
def office_run() -> tuple[LineMap, list[tuple[np.ndarray, np.ndarray]], np.ndarray, np.ndarray]:
    return _office(40, 11)


# ------------------------------------------------------------------------- Intel: batch = streaming
def _intel_records(datasets_dir: Path, max_scans: int | None) -> list:
    from loc2d.io.scanlog import open_scan_log

    with open_scan_log(
        datasets_dir / "intel_lab" / "intel.orig.bag", beam_angles="carmen", max_scans=max_scans
    ) as s:
        return list(s)


def _call_by_call(records: list, line_map: LineMap) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """The way a live loop uses the API: each record's odometry, then its scan."""
    loc = Localizer(line_map, ODOMETRY_START)
    poses, covs, matches = [], [], []
    for rec in records:
        loc.add_odometry(rec.stamp, rec.pose_odometry)
        est = loc.add_scan(rec.stamp, rec.ranges, rec.angles, max_range=rec.max_range)
        poses.append(est.pose)
        covs.append(est.cov)
        matches.append(est.matches)
    return np.array(poses), np.array(covs), matches


def _check_against_batch(records: list, line_map: LineMap, map_path: Path, datasets_dir: Path) -> None:
    from loc2d.experiments.logs import LogLocalizeConfig, run
    from loc2d.io.scanlog import LogSource

    poses, covs, matches = _call_by_call(records, line_map)
    src = LogSource(
        str(datasets_dir / "intel_lab" / "intel.orig.bag"), beam_angles="carmen", max_scans=len(records)
    )
    batch = run(LogLocalizeConfig(src, str(map_path), ODOMETRY_START)).run
    assert len(batch) == len(records)
    np.testing.assert_allclose(poses, batch.poses, rtol=0, atol=1e-9)
    np.testing.assert_allclose(covs, batch.covs, rtol=0, atol=1e-9)
    for k in range(len(batch)):
        np.testing.assert_array_equal(matches[k], batch.line_matches(k))
    assert int(batch.n_matched.sum()) > 2 * len(batch)  # the run tracks: lines match in most scans


def test_intel_head_call_by_call_equals_batch(datasets_dir: Path, test_data_dir: Path) -> None:
    """The first 300 scans of the Intel bag (raw odometry, start at the odometry pose): every pose and
    covariance of the call-by-call loop equals the batch command's (``loc2d localize --bag``) and the
    batch run recorded before the pipeline was rebuilt on the streaming API (tests/data/intel), on
    the map of that time (``intel-map-nocarve.json``: `loc2d map build --no-carve`)."""
    from loc2d.io.linemaps import load_line_map

    map_path = test_data_dir / "intel" / "intel-map-nocarve.json"
    line_map = load_line_map(map_path)
    records = _intel_records(datasets_dir, 300)
    _check_against_batch(records, line_map, map_path, datasets_dir)
    pin = np.load(test_data_dir / "intel" / "intel-bag-head300.npz")
    poses, covs, _ = _call_by_call(records, line_map)
    np.testing.assert_array_equal(np.array([r.stamp for r in records]), pin["stamps"])
    np.testing.assert_allclose(poses, pin["poses"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(covs, pin["covs"], rtol=0, atol=1e-9)


@pytest.mark.skipif(not os.environ.get("LOC2D_SLOW"), reason="the whole Intel bag (~1 min): set LOC2D_SLOW=1")
def test_intel_whole_bag_call_by_call_equals_batch(datasets_dir: Path, test_data_dir: Path) -> None:
    from loc2d.io.linemaps import load_line_map

    map_path = test_data_dir / "intel" / "intel-map.json"
    records = _intel_records(datasets_dir, None)
    assert len(records) == 13631
    _check_against_batch(records, load_line_map(map_path), map_path, datasets_dir)


# ------------------------------------------------------------------------------------ properties
def test_tracks_the_simulated_office(office_run: tuple) -> None:
    office, scans, truth, odo = office_run
    est = _feed(Localizer(office, CFG, initial_pose=truth[0]), scans, odo)
    poses = np.array([e.pose for e in est])
    assert np.median(np.abs(poses[:, 1] - truth[:, 1])) < 0.03
    assert all(e.status == LocalizerStatus.TRACKING for e in est)
    assert np.median([e.n_matched for e in est]) >= 2
    for e in est:
        assert e.matches.shape == (e.n_lines,)
        assert e.matched_segments().shape == (e.n_matched,)
        assert np.all(e.matches < len(office))
        assert e.sigma_position == pytest.approx(math.sqrt(np.linalg.eigvalsh(e.cov[:2, :2])[-1]), rel=1e-9)
        assert not e.pose.flags.writeable
        assert not e.cov.flags.writeable


def test_no_future_data(office_run: tuple) -> None:
    """Estimates up to scan k do not change when later scans (any) are appended."""
    office, scans, truth, odo = office_run
    full = _feed(Localizer(office, CFG, initial_pose=truth[0]), scans, odo)
    for k in (1, 7, 25):
        head = _feed(Localizer(office, CFG, initial_pose=truth[0]), scans[:k], odo[:k])
        for a, b in zip(head, full[:k], strict=True):
            np.testing.assert_array_equal(a.pose, b.pose)
            np.testing.assert_array_equal(a.cov, b.cov)
            np.testing.assert_array_equal(a.matches, b.matches)
    # the other way round: later scans replaced by junk leave the earlier estimates as they were
    junk = [(np.full_like(r, 0.3), a) for r, a in scans[20:]]
    mixed = _feed(Localizer(office, CFG, initial_pose=truth[0]), scans[:20] + junk, odo)
    for a, b in zip(mixed[:20], full[:20], strict=True):
        np.testing.assert_array_equal(a.pose, b.pose)
    assert not np.array_equal(mixed[-1].pose, full[-1].pose)


def test_odometry_between_scans_is_composed(office_run: tuple) -> None:
    """Several odometry poses between two scans: the prediction's mean is the composed increment,
    its covariance the chain of the increments' predictions (each adds its noise)."""
    from loc2d.estimation.ekf import Gaussian
    from loc2d.estimation.line_ekf import predict_odometry
    from loc2d.sensors.odometry import PoseIncrement

    office, _, truth, odo = office_run
    blind = (np.full(181, np.inf), np.radians(np.arange(181.0)))  # no returns: the prediction is kept
    x0 = truth[0]
    loc = Localizer(office, CFG, initial_pose=x0)
    for k in range(6):
        loc.add_odometry(0.1 * k, odo[k])
    est = loc.add_scan(1.0, *blind, max_range=80.0)
    assert est.n_lines == 0
    assert est.n_matched == 0
    np.testing.assert_allclose(est.pose, compose_poses(x0, relative_pose(odo[0], odo[5])), atol=1e-12)
    g = Gaussian(x0, np.diag([0.1**2, 0.1**2, math.radians(3.0) ** 2]))  # the config's initial σ
    for k in range(1, 6):
        g = predict_odometry(g, PoseIncrement.from_odometry_poses(odo[k - 1], odo[k], CFG.odometry))
    np.testing.assert_array_equal(est.cov, g.cov)
    one = Localizer(office, CFG, initial_pose=x0)
    one.add_odometry(0.0, odo[0])
    one.add_odometry(0.5, odo[5])
    single = one.add_scan(1.0, *blind, max_range=80.0)
    np.testing.assert_allclose(single.pose, est.pose, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(single.cov) > 0)
    # a scan without odometry since the previous one is not predicted
    again = loc.add_scan(2.0, *blind, max_range=80.0)
    np.testing.assert_array_equal(again.pose, est.pose)
    np.testing.assert_array_equal(again.cov, est.cov)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.floats(-50, 50), min_size=3, max_size=3),
    st.lists(st.floats(-50, 50), min_size=3, max_size=3),
    st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
    st.floats(1e-4, 1.0),
    st.floats(-0.9, 0.9),
)
def test_prediction_bit_equal_to_the_odometry_model(
    pose: list[float], odom_a: list[float], step: list[float], var: float, corr: float
) -> None:
    """The localizer's prediction gives exactly ``predict_odometry`` of the `PoseIncrement` between
    two odometry poses (the same float operations, without the per-call checks)."""
    from loc2d.estimation.ekf import Gaussian
    from loc2d.estimation.line_ekf import predict_odometry
    from loc2d.maps.builtin import builtin_line_map
    from loc2d.sensors.odometry import PoseIncrement

    a = np.array(odom_a)
    b = a + np.array(step)
    cov = var * np.array([[1.0, corr, 0.1 * corr], [corr, 1.0, 0.0], [0.1 * corr, 0.0, 0.5]])
    loc = Localizer(builtin_line_map("office"), CFG, initial_pose=pose, initial_cov=cov)
    loc.add_odometry(0.0, a)
    loc.add_odometry(1.0, b)
    est = loc.add_scan(1.0, np.full(5, np.inf), np.linspace(0.0, 1.0, 5))
    increment = PoseIncrement.from_odometry_poses(a, b, CFG.odometry)
    ref = predict_odometry(Gaussian(np.array(pose), cov), increment)
    np.testing.assert_array_equal(est.pose, ref.mean)
    np.testing.assert_array_equal(est.cov, ref.cov)


def test_prediction_bit_equal_where_squaring_rounds_differently() -> None:
    """A step of the Intel run where the odometry model's ``σ**2`` (pow) and ``σ * σ`` differ by 1 ulp:
    the localizer's prediction still equals the model's exactly."""
    from loc2d.estimation.ekf import Gaussian
    from loc2d.estimation.line_ekf import predict_odometry
    from loc2d.maps.builtin import builtin_line_map
    from loc2d.sensors.odometry import PoseIncrement

    pose = np.array([9.615587388088018, -18.956404036849314, -3.1317622268971954])
    cov = np.array([
        [0.000501371896670088, 1.893842732403384e-05, -1.8360202487141922e-05],
        [1.893842732403384e-05, 0.00024256487722103644, -1.6609588564719832e-06],
        [-1.8360202487141922e-05, -1.6609588564719832e-06, 0.00020199288524480483],
    ])  # fmt: skip
    a = np.array([-5.723826687116564, -6.095755322988091, 0.9623889999999999])
    b = np.array([-5.689889703449011, -6.0478414487079535, 0.9623466392308853])
    loc = Localizer(builtin_line_map("office"), initial_pose=pose, initial_cov=cov)
    loc.add_odometry(0.0, a)
    loc.add_odometry(1.0, b)
    est = loc.add_scan(1.0, np.full(5, np.inf), np.linspace(0.0, 1.0, 5))
    increment = PoseIncrement.from_odometry_poses(a, b, LocalizeConfig().odometry)
    ref = predict_odometry(Gaussian(pose, cov), increment)
    np.testing.assert_array_equal(est.pose, ref.mean)
    np.testing.assert_array_equal(est.cov, ref.cov)


def test_reset(office_run: tuple) -> None:
    office, scans, truth, odo = office_run
    cov = np.diag([0.05**2, 0.05**2, 0.02**2])
    odometry_start = LocalizeConfig(mounting_pose=MOUNT, start=StartMode.ODOMETRY)
    loc = Localizer(office, odometry_start, initial_pose=truth[0])
    _feed(loc, scans[:10], odo[:10])
    loc.add_odometry(10.0, odo[10])  # pending odometry is dropped by the reset
    loc.reset(truth[15], cov)
    loc.add_odometry(11.0, odo[15])  # the increment from odo[10] to odo[15] is the motion after the reset
    after = loc.add_scan(11.0, *scans[15], max_range=80.0)
    fresh = Localizer(office, odometry_start, initial_pose=truth[15], initial_cov=cov)
    fresh.add_odometry(0.0, odo[10])
    fresh.add_odometry(1.0, odo[15])
    ref = fresh.add_scan(1.0, *scans[15], max_range=80.0)
    np.testing.assert_array_equal(after.pose, ref.pose)
    np.testing.assert_array_equal(after.cov, ref.cov)
    # reset() without a pose: start again at the odometry pose at the next scan, as a new localizer does
    loc.reset()
    assert loc.belief is None
    loc.add_odometry(12.0, odo[16])
    blind = (np.full(181, np.inf), np.radians(np.arange(181.0)))
    est = loc.add_scan(12.0, *blind, max_range=80.0)
    np.testing.assert_array_equal(est.pose, odo[16])
    np.testing.assert_array_equal(est.cov, np.diag([0.1**2, 0.1**2, math.radians(3.0) ** 2]))
    with pytest.raises(InputError, match="positive definite"):
        loc.reset(truth[0], -np.eye(3))
    with pytest.raises(InputError, match="reset: pose"):
        loc.reset([1.0, 2.0])


def test_nan_ranges_are_dropped_like_no_returns(office_run: tuple) -> None:
    office, scans, truth, odo = office_run
    r, a = scans[3]
    holes = r.copy()
    holes[::7] = np.nan
    holes_inf = r.copy()
    holes_inf[::7] = np.inf
    outs = []
    for rr in (holes, holes_inf, np.where(np.isinf(holes_inf), 80.0, holes_inf)):
        loc = Localizer(office, CFG, initial_pose=truth[3])
        loc.add_odometry(0.0, odo[3])
        outs.append(loc.add_scan(0.0, rr, a, max_range=80.0))
    assert outs[0].n_matched >= 2
    for e in outs[1:]:
        np.testing.assert_array_equal(e.pose, outs[0].pose)
        np.testing.assert_array_equal(e.matches, outs[0].matches)


def test_stamps_going_backwards_counted_or_rejected(office_run: tuple) -> None:
    office, scans, truth, odo = office_run
    loc = Localizer(office, CFG, initial_pose=truth[0])
    loc.add_odometry(5.0, odo[0])
    loc.add_scan(5.0, *scans[0], max_range=80.0)
    loc.add_odometry(4.0, odo[1])  # back in time: processed in arrival order, counted
    est = loc.add_scan(4.5, *scans[1], max_range=80.0)
    assert loc.backward_stamps == 2
    assert est.stamp == 4.5
    assert loc.n_scans == 2
    assert loc.n_odometry == 2
    strict_cfg = LocalizeConfig(
        mounting_pose=MOUNT, backward_stamps=StampPolicy.ERROR, start=StartMode.ODOMETRY
    )
    strict = Localizer(office, strict_cfg)
    strict.add_odometry(5.0, odo[0])
    with pytest.raises(InputError, match=r"add_odometry: stamp 4\.0 is before the previous one \(5\.0\)"):
        strict.add_odometry(4.0, odo[1])
    strict.add_scan(5.0, *scans[0], max_range=80.0)
    with pytest.raises(InputError, match="add_scan: stamp"):
        strict.add_scan(4.9, *scans[1], max_range=80.0)
    assert strict.n_scans == 1


def test_bad_input_one_line_errors(office_run: tuple) -> None:
    office, scans, truth, _odo = office_run
    r, a = scans[0]
    loc = Localizer(office, CFG, initial_pose=truth[0])
    bad = [
        (lambda: loc.add_scan(0.0, r[:-1], a), "one length"),
        (lambda: loc.add_scan(0.0, r.reshape(1, -1), a.reshape(1, -1)), "1-D"),
        (lambda: loc.add_scan(float("nan"), r, a), "stamp must be finite"),
        (lambda: loc.add_scan("soon", r, a), "stamp must be a number"),  # type: ignore[arg-type]
        (lambda: loc.add_scan(0.0, r, a, max_range=0.0), "max_range must be positive"),
        (lambda: loc.add_odometry(0.0, [1.0, 2.0]), "pose_odometry must be 3 finite"),
        (lambda: loc.add_odometry(0.0, [1.0, np.nan, 0.0]), "pose_odometry must be 3 finite"),
        (lambda: Localizer(LineMap.from_segments(np.zeros((0, 2, 2)))), "no segments"),
        (lambda: Localizer(office, initial_pose=[0.0, 0.0]), "must be 3 finite"),
        (lambda: Localizer(office, "lines"), "config must be a LocalizeConfig"),  # type: ignore[arg-type]
        (lambda: LocalizeConfig(sigma_xy0=0.0), "localize.sigma_xy0 must be positive"),
        (lambda: LocalizeConfig(backward_stamps="drop"), "backward_stamps must be one of count, error"),  # type: ignore[arg-type]
        (lambda: LocalizeConfig(mounting_pose=(0.0, 0.0)), "mounting_pose must be 3"),  # type: ignore[arg-type]
    ]
    for call, message in bad:
        with pytest.raises(InputError, match=message) as info:
            call()
        assert "\n" not in str(info.value)
    assert loc.n_scans == 0
    assert loc.belief is not None


def test_status_lost_above_the_sigma_rule(office_run: tuple) -> None:
    office, *_ = office_run
    loc = Localizer(office, CFG, initial_pose=(3.0, 1.25, 0.0), initial_cov=np.diag([4.0, 4.0, 0.1]))
    blind = (np.full(181, np.inf), np.radians(np.arange(181.0)))
    est = loc.add_scan(0.0, *blind, max_range=80.0)
    assert est.status == LocalizerStatus.LOST == "lost"
    assert est.sigma_position == pytest.approx(2.0)
    assert loc.last_correction is not None
    assert loc.last_correction.reason == "no lines"
