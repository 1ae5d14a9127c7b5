"""Global localization on a line map: simulated office scans, symmetric rooms, budget, closed form,
WLS Jacobians, covariance consistency and bad inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.global_lines import (
    FailureReason,
    GlobalConfig,
    global_localize,
    line_residuals,
    two_line_pose,
)
from loc2d.estimation.line_ekf import LineEkfModel, extract
from loc2d.estimation.line_matching import ObservedLines
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.lines import line_in_frame
from loc2d.geometry.poses import compose_poses
from loc2d.maps.builtin import builtin_line_map, office_waypoints
from loc2d.maps.linemap import LineMap
from loc2d.sensors.lrf import LaserScanner, simulate
from loc2d.testing import assert_jacobian, nees

#: A 360° scanner (0.5°, 15 m, σd = 1 cm), mounted 0.2 m ahead of the robot's origin, turned 10°.
SCANNER = LaserScanner.create(fov_deg=360.0, resolution_deg=0.5, max_range=15.0, sigma_d=0.01,
                              mounting_pose=(0.2, 0.0, math.radians(10.0)))  # fmt: skip


def _close(a: np.ndarray, b: np.ndarray, dist: float = 0.3, angle: float = math.radians(5.0)) -> bool:
    return bool(np.hypot(*(a[:2] - b[:2])) <= dist and abs(float(wrap_angle(a[2] - b[2]))) <= angle)


@pytest.fixture(scope="module")
def office() -> LineEkfModel:
    return LineEkfModel.for_scanner(builtin_line_map("office"), SCANNER)


def _scan(model: LineEkfModel, line_map: LineMap, pose: np.ndarray, rng: np.random.Generator):
    s = simulate(SCANNER, line_map, pose, rng)
    return extract(model, s.ranges, s.angles), (s.ranges, s.angles)


def test_office_random_poses_top_hypothesis_is_true(office: LineEkfModel) -> None:
    """Random poses along the office's ring corridor (waypoints ± 0.3 m, any heading): the true pose
    is the top hypothesis in ≥ 95 % — measured 40 of 40 with this seed."""
    rng = np.random.default_rng(7)
    wp = office_waypoints()
    line_map = builtin_line_map("office")
    n, top = 40, 0
    for _ in range(n):
        pose = np.r_[wp[rng.integers(len(wp))] + rng.normal(0.0, 0.3, 2), rng.uniform(-np.pi, np.pi)]
        lines, scan = _scan(office, line_map, pose, rng)
        res = global_localize(lines, office, scan=scan)
        if res:
            assert res.stats.nodes <= res.stats.budget
            top += _close(res.best.pose, pose)
    assert top >= 0.95 * n, f"{top} of {n}"


def test_covariance_is_consistent_nees(office: LineEkfModel) -> None:
    """NEES of the refined pose over 150 noise draws at one pose: mean within the 99 % interval of
    χ²₃ averaged over 150 draws."""
    rng = np.random.default_rng(3)
    line_map = builtin_line_map("office")
    pose = np.array([5.0, 1.3, 0.4])
    vals = []
    for _ in range(150):
        lines, scan = _scan(office, line_map, pose, rng)
        res = global_localize(lines, office, scan=scan)
        assert res
        assert _close(res.best.pose, pose)
        err = res.best.pose - pose
        err[2] = wrap_angle(err[2])
        vals.append(float(nees(err, res.best.cov)))
    lo, hi = (float(v) / 150 for v in stats.chi2.ppf([0.005, 0.995], 3 * 150))
    assert lo <= np.mean(vals) <= hi, np.mean(vals)


def _rectangle(w: float, h: float) -> LineMap:
    c = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
    return LineMap.from_segments([[c[i], c[(i + 1) % 4]] for i in range(4)], name="rectangle")


@pytest.mark.parametrize("maker", ["rectangle", "two_rooms"])
def test_symmetric_map_gives_the_symmetric_poses(maker: str) -> None:
    """A rectangle (180° symmetric) and two identical rooms side by side: ≥ 2 hypotheses with
    near-equal scores, and they are the symmetric poses (never one confident answer)."""
    if maker == "rectangle":
        line_map = _rectangle(8.0, 5.0)
        pose = np.array([2.0, 1.5, 0.3])
        twin = np.array([8.0 - 2.0, 5.0 - 1.5, float(wrap_angle(0.3 + np.pi))])
    else:
        room = _rectangle(6.0, 4.0).segments
        segs = np.concatenate([room, room + np.array([20.0, 0.0])])
        line_map = LineMap.from_segments(segs, name="two rooms")
        pose = np.array([2.0, 1.5, 0.3])
        twin = pose + np.array([20.0, 0.0, 0.0])
    model = LineEkfModel.for_scanner(line_map, SCANNER)
    lines, scan = _scan(model, line_map, pose, np.random.default_rng(1))
    res = global_localize(lines, model, scan=scan)
    assert res
    assert len(res) >= 2
    top2 = res.hypotheses[:2]
    assert abs(top2[0].score - top2[1].score) < 2.0
    assert res.weights[0] < 0.9  # never one confident answer
    assert res.weights.sum() == pytest.approx(1.0)
    found = {_close(h.pose, pose) or 2 * _close(h.pose, twin) for h in top2}
    assert found == {1, 2}


def test_budget_is_respected(office: LineEkfModel) -> None:
    rng = np.random.default_rng(5)
    line_map = builtin_line_map("office")
    lines, scan = _scan(office, line_map, np.array([12.0, 1.2, 2.0]), rng)
    full = global_localize(lines, office, scan=scan)
    assert full
    assert not full.stats.exhausted
    assert full.stats.nodes <= full.stats.budget
    for budget in (1, 50, 2000, full.stats.nodes - 1):
        res = global_localize(lines, office, scan=scan, config=GlobalConfig(budget=budget))
        assert res.stats is not None
        assert res.stats.nodes <= budget
        assert res.stats.exhausted
        if not res:
            assert res.reason in (FailureReason.BUDGET, FailureReason.VERIFICATION)


def test_prior_gates_the_search(office: LineEkfModel) -> None:
    """With a prior around the true pose the search spends fewer nodes and returns the pose."""
    rng = np.random.default_rng(9)
    line_map = builtin_line_map("office")
    pose = np.array([20.0, 11.8, -2.5])
    lines, scan = _scan(office, line_map, pose, rng)
    free = global_localize(lines, office, scan=scan)
    prior = Gaussian(pose + np.array([0.3, -0.2, 0.05]), np.diag([0.5**2, 0.5**2, 0.1**2]))
    gated = global_localize(lines, office, scan=scan, prior=prior)
    assert free
    assert gated
    assert _close(gated.best.pose, pose)
    assert gated.stats.n_candidates < free.stats.n_candidates
    for h in gated.hypotheses:
        assert np.hypot(*(h.pose[:2] - prior.mean[:2])) < 3.0


# ------------------------------------------------------------------------------- closed form
_lines = st.tuples(st.floats(0.5, 10.0), st.floats(-math.pi, math.pi))


@settings(max_examples=60, deadline=None)
@given(
    pose=st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi)),
    mount=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-math.pi, math.pi)),
    li=_lines,
    lj=_lines,
)
def test_two_line_pose_exact_and_order_invariant(pose, mount, li, lj) -> None:
    if abs(math.sin(li[1] - lj[1])) < 0.2:
        return
    mp = np.array([li, lj])
    sensor = compose_poses(np.array(pose), np.array(mount))
    r_obs, psi_obs = line_in_frame(mp[:, 0], mp[:, 1], sensor)
    c = mp[:, 0] - sensor[0] * np.cos(mp[:, 1]) - sensor[1] * np.sin(mp[:, 1])
    sides = (c < 0).astype(int)
    obs = np.stack([r_obs, psi_obs], axis=1)
    var = np.array([1e-4, 3e-4])
    got = two_line_pose(obs, var, mp, sides, mount)
    assert got is not None
    np.testing.assert_allclose(got[:2], pose[:2], atol=1e-7)
    assert abs(float(wrap_angle(got[2] - pose[2]))) < 1e-9
    swapped = two_line_pose(obs[::-1], var[::-1], mp[::-1], sides[::-1], mount)
    assert swapped is not None
    np.testing.assert_allclose(swapped[:2], got[:2], atol=1e-9)
    assert abs(float(wrap_angle(swapped[2] - got[2]))) < 1e-9  # heading ±π is one heading


def test_two_line_pose_parallel_is_none() -> None:
    mp = np.array([[1.0, 0.0], [3.0, 0.0]])
    assert two_line_pose([[1.0, 0.0], [3.0, 0.0]], [1e-4, 1e-4], mp, [0, 0]) is None


def test_wls_jacobian_by_finite_differences(office: LineEkfModel) -> None:
    rng = np.random.default_rng(2)
    line_map = builtin_line_map("office")
    pose = np.array([8.0, 11.7, 2.9])
    lines, scan = _scan(office, line_map, pose, rng)
    res = global_localize(lines, office, scan=scan)
    assert res
    matches = res.best.matches
    assert (matches >= 0).sum() >= 3
    x0 = pose + np.array([0.03, -0.02, 0.01])
    nu, jac, info = line_residuals(x0, lines, office, matches)
    angle_rows = tuple(range(1, nu.size, 2))
    assert_jacobian(lambda x: -line_residuals(x, lines, office, matches)[0], jac, x0,
                    rtol=1e-5, atol=1e-6, angle_outputs=angle_rows)  # fmt: skip
    # the information is Hᵀ R⁻¹ H with the same H: symmetric positive definite
    np.testing.assert_allclose(info, info.T, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(info) > 0)


# ------------------------------------------------------------------------------- bad inputs
def _no_lines() -> ObservedLines:
    return ObservedLines.from_arrays(np.zeros(0), np.zeros(0), np.zeros((0, 2, 2)), np.zeros((0, 2, 2)))


def test_bad_inputs(office: LineEkfModel) -> None:
    res = global_localize(_no_lines(), office)
    assert not res
    assert res.reason == FailureReason.NO_LINES
    # an empty scan (every beam without a return) through the extraction
    blank = np.full(SCANNER.n_beams, np.inf)
    res = global_localize(extract(office, blank, SCANNER.angles), office, scan=(blank, SCANNER.angles))
    assert not res
    assert res.reason == FailureReason.NO_LINES
    empty = LineMap.from_segments(np.zeros((0, 2, 2)), name="empty")
    lines, _ = _scan(office, builtin_line_map("office"), np.array([5.0, 1.3, 0.4]), np.random.default_rng(0))
    res = global_localize(lines, empty)
    assert not res
    assert res.reason == FailureReason.MAP_EMPTY
    far = Gaussian(np.array([500.0, 0.0, 0.0]), np.eye(3))
    res = global_localize(lines, office, prior=far)
    assert not res
    assert res.reason == FailureReason.PRIOR_OUTSIDE_MAP
    assert "outside" in res.detail
    with pytest.raises(InputError, match="prior"):
        global_localize(lines, office, prior=Gaussian(np.zeros(3), -np.eye(3)))
    with pytest.raises(InputError, match="scan"):
        global_localize(lines, office, scan=(np.ones(3), np.ones(4)))
    with pytest.raises(InputError, match="budget"):
        GlobalConfig(budget=0)
    with pytest.raises(InputError, match="overlap_min"):
        GlobalConfig(overlap_min=1.5)
    with pytest.raises(InputError, match="line_map"):
        global_localize(lines, "office")  # type: ignore[arg-type]
    # a scan of only parallel lines (a corridor) has no pair to seed the search
    ends = [[[-2.0, 1.0], [2.0, 1.0]], [[-2.0, -1.2], [2.0, -1.2]]]
    cov = np.tile(np.eye(2) * 1e-4, (2, 1, 1))
    corridor = ObservedLines.from_arrays([1.0, 1.2], [np.pi / 2, -np.pi / 2], cov, ends)
    res = global_localize(corridor, office)
    assert not res
    assert res.reason == FailureReason.NO_PAIR
    assert "window" in res.detail
