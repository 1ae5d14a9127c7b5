"""Tests of loc2d.features.extract.extract_lines: segmentation + fits + end points."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.features.config import ExtractionConfig, RefineMode
from loc2d.features.extract import ExtractedLines, extract_lines
from loc2d.features.linefit import fit_line
from loc2d.features.segmentation import SegmentationConfig
from loc2d.geometry.lines import line_in_frame, segments_to_lines, signed_distance
from loc2d.geometry.poses import compose_poses
from loc2d.maps.builtin import TESLIC_ROBOT_POSE, TESLIC_TABLE3, builtin_line_map
from loc2d.sensors.lrf import LaserScanner, cast_ranges, simulate

LMS = LaserScanner.lms200(sigma_d=0.03)
ROOM = np.array(  # a 6 m × 4 m room around the robot at the origin (robot x forward)
    [[[-2.0, -2.0], [4.0, -2.0]], [[4.0, -2.0], [4.0, 2.0]], [[4.0, 2.0], [-2.0, 2.0]]]
)


def _points(ranges: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r = np.where(np.isfinite(ranges), ranges, 0.0)  # no-return beams are never indexed
    return r * np.cos(angles), r * np.sin(angles)


@pytest.mark.parametrize("method", ["clsq", "olsq"])
@pytest.mark.parametrize("sigmas", [(None, None), (0.03, None), (0.03, 0.0017)])
def test_extract_fits_equal_fit_line_on_each_segment(
    method: str, sigmas: tuple[float | None, float | None]
) -> None:
    scan = simulate(LMS, ROOM, [0.0, 0.0, 0.0], rng=4)
    sd, st = sigmas
    lines = extract_lines(scan.ranges, scan.angles, method=method, sigma_d=sd, sigma_theta=st)  # type: ignore[arg-type]
    assert isinstance(lines, ExtractedLines)
    assert len(lines) == 3
    assert lines.fits.r.shape == (3,)
    assert lines.fits.cov.shape == (3, 2, 2)
    assert lines.endpoints.shape == (3, 2, 2)
    assert bool(lines.fits)
    assert lines.n_failed == 0
    x, y = _points(scan.ranges, scan.angles)
    for k, idx in enumerate(lines.indices):
        assert lines.n_points[k] == idx.size == lines.fits.n[k]
        ref = fit_line(x[idx], y[idx], method, sigma_d=sd, sigma_theta=st)  # type: ignore[arg-type]
        assert lines.fits.r[k] == pytest.approx(float(ref.r), rel=1e-12, abs=1e-12)
        assert lines.fits.psi[k] == pytest.approx(float(ref.psi), rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(lines.fits.cov[k], ref.cov, rtol=1e-10, atol=1e-18)


def test_extract_lines_match_the_map_and_end_points_lie_on_them() -> None:
    quiet = LMS.with_noise(sigma_d=0.0)
    pose = np.array([0.0, 0.0, 0.0])
    scan = simulate(quiet, ROOM, pose)
    lines = extract_lines(scan.ranges, scan.angles)
    sensor = compose_poses(pose, quiet.mounting_pose)
    r_map, psi_map = line_in_frame(*segments_to_lines(ROOM), sensor)
    for k in range(len(lines)):
        d = signed_distance(lines.endpoints[k], lines.fits.r[k], lines.fits.psi[k])
        np.testing.assert_allclose(d, 0.0, atol=1e-12)
        dpsi = np.abs(np.angle(np.exp(1j * (psi_map - lines.fits.psi[k]))))
        match = np.argmin(np.abs(r_map - lines.fits.r[k]) + dpsi)
        # noise-free: exact up to the corner beam, which may hit the neighbouring wall
        assert lines.fits.r[k] == pytest.approx(r_map[match], abs=1e-3)
        assert dpsi[match] < 1e-3
    # the walls' visible ends: the side walls end where the 0° / 180° beams hit them (2 m to
    # the robot's right and left), and the corners at (4, ±2) in the robot frame
    ends = compose_poses(quiet.mounting_pose, np.c_[lines.endpoints.reshape(-1, 2), np.zeros(6)])[:, :2]
    ends_robot = np.abs(ends)[np.lexsort(np.abs(ends).T[::-1])]
    expect = np.array([[0.0, 2.0], [0.0, 2.0], [4.0, 2.0], [4.0, 2.0], [4.0, 2.0], [4.0, 2.0]])
    assert np.abs(ends_robot - expect).max() < 0.1  # within one beam spacing (8.7 cm at the corner)


def test_extract_line_covariance_is_consistent_monte_carlo() -> None:
    """NEES of (r, ψ) of the wall ahead over 400 noisy scans (σd = 30 mm, σθ = 1.7 mrad) with the
    sensor-model covariance: mean ≈ 2 (χ²(2)); 95 % interval of the mean of 400 is ±0.2."""
    sc = LaserScanner.lms200(sigma_d=0.03, sigma_theta=0.0017)
    wall = np.array([[[3.0, -2.0], [3.0, 2.0]]])
    pose = np.zeros(3)
    r_true, psi_true = line_in_frame(*segments_to_lines(wall), compose_poses(pose, sc.mounting_pose))
    rng = np.random.default_rng(11)
    nees = []
    for _ in range(400):
        scan = simulate(sc, wall, pose, rng)
        lines = extract_lines(scan.ranges, scan.angles, sigma_d=0.03, sigma_theta=0.0017)
        assert len(lines) == 1
        e = np.array(
            [lines.fits.r[0] - r_true[0], math.remainder(lines.fits.psi[0] - psi_true[0], 2 * math.pi)]
        )
        nees.append(e @ np.linalg.solve(lines.fits.cov[0], e))
    assert 1.75 <= np.mean(nees) <= 2.3


@pytest.mark.parametrize(
    ("line", "sigma_r_mm", "sigma_psi_rad"),
    # Teslić 2010 Table 4 (σθ = 0), cLSQ column: σ_ru = 7.8 / 11.9 / 7.9 mm, σ_ψu = 0.012 / 3e-4 / 4e-4
    [(0, 7.8, 0.012), (1, 11.9, 3e-4), (2, 7.9, 4e-4)],
)
def test_extract_reproduces_teslic_table4_spread(line: int, sigma_r_mm: float, sigma_psi_rad: float) -> None:
    """Simulate each Table 3 line (36 beams at 1°, σd = 30 mm, σθ = 0), extract it with the whole
    pipeline and compare the spread of r and ψ over 1500 runs with Table 4's σ_ru, σ_ψu (cLSQ).
    Tolerance 6 % on σ_r (sampling error of a std over 1500 runs ≈ 1.8 %) and the table's rounding
    on σψ (one significant digit)."""
    room = builtin_line_map("teslic_room")
    sc = LaserScanner.lms200(180, 1.0, "cm", sigma_d=0.03)
    seg = room.segments[line : line + 1]
    r_true, psi_deg, _, _ = TESLIC_TABLE3[line]
    rng = np.random.default_rng(100 + line)
    rs, ps, ns = [], [], []
    for _ in range(1500):
        scan = simulate(sc, seg, TESLIC_ROBOT_POSE, rng)
        cfg = ExtractionConfig(segmentation=SegmentationConfig(max_range=80.0))
        lines = extract_lines(scan.ranges, scan.angles, config=cfg)
        assert len(lines) == 1
        rs.append(lines.fits.r[0])
        ps.append(lines.fits.psi[0])
        ns.append(lines.n_points[0])
    # all 36 points, but for the rare end point trimmed at a > 10 cm noise deviation
    assert min(ns) >= 34
    assert np.mean(np.array(ns) == 36) >= 0.99
    sigma_r = math.sqrt(np.mean((np.array(rs) - r_true) ** 2))
    dpsi = np.remainder(np.array(ps) - math.radians(psi_deg) + math.pi, 2 * math.pi) - math.pi
    sigma_psi = math.sqrt(np.mean(dpsi**2))
    assert 1e3 * sigma_r == pytest.approx(sigma_r_mm, rel=0.06)
    assert sigma_psi == pytest.approx(sigma_psi_rad, rel=0.25)


def test_extract_wrapped_segment_is_fitted_in_scan_order() -> None:
    sc = LaserScanner.create(fov_deg=360, resolution_deg=0.5, max_range=8.0, start_angle_deg=-180)
    walls = np.array([[[-2.0, -3.0], [-2.0, 3.0]], [[-2.0, 3.0], [5.0, 3.0]], [[5.0, -3.0], [-2.0, -3.0]]])
    ranges = cast_ranges(sc, walls, np.zeros(3))
    lines = extract_lines(ranges, sc.angles)
    x, y = _points(ranges, sc.angles)
    wrapped = [k for k, idx in enumerate(lines.indices) if 0 in idx and sc.n_beams - 1 in idx]
    assert len(wrapped) == 1
    k = wrapped[0]
    idx = lines.indices[k]
    assert np.all(np.diff(idx) % sc.n_beams == 1)  # contiguous across the wrap
    assert lines.fits.r[k] == pytest.approx(2.0, abs=1e-9)
    ref = fit_line(x[idx], y[idx])
    assert lines.fits.psi[k] == pytest.approx(float(ref.psi), abs=1e-12)


def test_extract_empty_and_bad_input() -> None:
    lines = extract_lines(np.full(361, np.inf), LMS.angles)
    assert len(lines) == 0
    assert lines.endpoints.shape == (0, 2, 2)
    assert lines.fits.r.shape == (0,)
    assert lines.indices == ()
    with pytest.raises(InputError, match="method"):
        extract_lines(np.ones(3), np.ones(3), method="hough")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="sigma_theta needs sigma_d"):
        extract_lines(np.ones(3), np.ones(3), sigma_theta=0.001)
    with pytest.raises(InputError, match="sigma_d"):
        extract_lines(np.ones(3), np.ones(3), sigma_d=-1.0)
    with pytest.raises(InputError, match="equal length"):
        extract_lines(np.ones(3), np.ones(4))


def test_extract_office_scan_sees_non_parallel_walls() -> None:
    office = builtin_line_map("office")
    scan = simulate(LMS, office, [6.0, 1.25, 0.0], rng=0)
    cfg = ExtractionConfig(segmentation=SegmentationConfig(max_range=LMS.max_range))
    lines = extract_lines(scan.ranges, scan.angles, config=cfg)
    assert len(lines) >= 3
    psi = np.mod(lines.fits.psi, np.pi)
    spread = np.abs(np.angle(np.exp(2j * (psi[:, None] - psi[None, :])))) / 2
    assert spread.max() > math.radians(60)
    assert np.all(lines.lengths > 0)


def test_extract_equals_segmentation_plus_public_fit_ranges() -> None:
    """The pipeline's kernel (paper config) equals `segment_scan` + `fit_ranges` + projected ends."""
    from loc2d.features.linefit import fit_ranges
    from loc2d.features.segmentation import segment_scan

    scan = simulate(LMS, ROOM, [0.2, -0.1, 0.3], rng=9)
    for kw in ({}, {"sigma_d": 0.03}, {"method": "olsq", "sigma_d": 0.03, "sigma_theta": 0.001}):
        lines = extract_lines(scan.ranges, scan.angles, **kw)  # type: ignore[arg-type]
        seg = segment_scan(scan.ranges, scan.angles)
        method = str(kw.get("method", "clsq"))
        r, psi, cov, status = fit_ranges(
            seg.x, seg.y, seg.starts, seg.stops, method, kw.get("sigma_d"), kw.get("sigma_theta")
        )
        assert np.all(status == 0)
        np.testing.assert_array_equal(lines.fits.r, r)
        np.testing.assert_array_equal(lines.fits.psi, psi)
        np.testing.assert_array_equal(lines.fits.cov, cov)
        first = np.stack([seg.x[seg.starts], seg.y[seg.starts]], axis=-1)
        normal = np.stack([np.cos(psi), np.sin(psi)], axis=-1)
        d = np.sum(first * normal, axis=-1) - r
        np.testing.assert_allclose(lines.endpoints[:, 0], first - d[:, None] * normal, atol=1e-12)


def test_refined_extraction_trims_guards_and_refines() -> None:
    office = builtin_line_map("office")
    scanner = LaserScanner.lms200(sigma_d=0.03, sigma_theta=0.0)
    scan = simulate(scanner, office, [8.0, 1.25, 0.05], rng=3)
    plain_cfg = ExtractionConfig().with_sensor(0.03, 0.0, scanner.max_range)
    refined_cfg = ExtractionConfig.refined().with_sensor(0.03, 0.0, scanner.max_range)
    plain = extract_lines(scan.ranges, scan.angles, config=plain_cfg)
    refined = extract_lines(scan.ranges, scan.angles, config=refined_cfg)
    assert 0 < len(refined) <= len(plain)
    assert np.all(refined.n_points >= 10)
    assert refined.fits.covariance == "ml-polar"
    # every refined line is one of the plain lines, a little shorter (trimmed or guarded ends)
    for k in range(len(refined)):
        dist = np.abs(plain.fits.r - refined.fits.r[k]) + np.abs(plain.fits.psi - refined.fits.psi[k])
        j = int(np.argmin(dist))
        assert refined.n_points[k] < plain.n_points[j]
    # without the refinement steps, the paper preset keeps the LSQ covariance label
    paper_cfg = ExtractionConfig.paper().with_sensor(0.03, 0.0, 8.0)
    paper = extract_lines(scan.ranges, scan.angles, config=paper_cfg)
    assert paper.fits.covariance == "propagated"


def test_extraction_config_validates_and_round_trips() -> None:
    cfg = ExtractionConfig.refined(method="olsq", segmentation=SegmentationConfig(max_range=8.0))
    assert cfg.method == "olsq"
    assert cfg.refine is RefineMode.POLAR
    again = ExtractionConfig.from_dict(cfg.to_dict())
    assert again == cfg
    plain = ExtractionConfig()
    assert ExtractionConfig.from_dict(plain.to_dict()) == plain
    with pytest.raises(InputError, match="method"):
        ExtractionConfig(method="hough")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="min_points"):
        ExtractionConfig(min_points=2)
    with pytest.raises(InputError, match="corner_guard"):
        ExtractionConfig(corner_guard=-1.0)
    with pytest.raises(InputError, match="extraction: unknown key 'foo'"):
        ExtractionConfig.from_dict({"foo": 1})
    with pytest.raises(InputError, match="sigma_d"):  # refinement needs the sensor model
        extract_lines(np.ones(5), np.linspace(0, 1, 5), config=ExtractionConfig.refined())
