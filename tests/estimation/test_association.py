"""Interpretation-tree initialisation (Hanebeck & Schmidt §3) on the built-in office."""

from __future__ import annotations

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.association import (
    InitConfig,
    Initialization,
    initialize_pose,
    prepare_grid,
    visibility_matrix,
)
from loc2d.estimation.bearings import predict_bearings
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.landmarks import LandmarkMap, builtin_landmark_map, hanebeck_course
from loc2d.sensors.goniometer import Goniometer, simulate_scan, simulate_static_scan
from loc2d.sets.ellipsoid import Ellipsoid

GONIO = Goniometer(p_miss=0.1, false_rate=0.05)
GLOBAL_PRIOR = Ellipsoid([6.0, 3.25, 0.0], np.diag([8.5**2, 4.6**2, (2 * np.pi) ** 2]))


@pytest.fixture(scope="module")
def office() -> LandmarkMap:
    return builtin_landmark_map()


@pytest.fixture(scope="module")
def global_grid(office: LandmarkMap):  # type: ignore[no-untyped-def]
    return prepare_grid(office, GLOBAL_PRIOR, GONIO.bound_alpha, max_range=GONIO.max_range)


def _course_pose(rng: np.random.Generator) -> np.ndarray:
    c = hanebeck_course()
    k = int(rng.integers(len(c)))
    a, b = c[k], c[(k + 1) % len(c)]
    return np.r_[a + (b - a) * rng.uniform(), rng.uniform(-np.pi, np.pi)]


def _association_ok(
    res: Initialization,
    scan_ids: np.ndarray,
    bearings: np.ndarray,
    true_map: LandmarkMap,
    pose: np.ndarray,
    bound: float,
) -> bool:
    """Every real bearing gets its landmark; a false bearing is −1 or lies within the bounds of the
    landmark it was paired with (then it is indistinguishable from a detection)."""
    real = scan_ids >= 0
    if not np.array_equal(res.association[real], scan_ids[real]):
        return False
    for i in np.flatnonzero(~real & (res.association >= 0)):
        j = res.association[i]
        pred = predict_bearings(pose, true_map.positions[j : j + 1])[0]
        d = np.linalg.norm(true_map.positions[j] - pose[:2])
        if abs(wrap_angle(bearings[i] - pred)) > bound + 0.02 / d:
            return False
    return True


def _inside(res: Initialization, pose: np.ndarray) -> bool:
    z = pose.copy()
    z[2] = res.pose_set.center[2] + wrap_angle(pose[2] - res.pose_set.center[2])
    return bool(res.pose_set.contains(z))


def test_global_localization_with_false_and_missed_bearings(office: LandmarkMap, global_grid) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(2024)
    n_false_total = 0
    for _ in range(6):
        truth = office.perturbed(rng)
        pose = _course_pose(rng)
        scan = simulate_static_scan(GONIO, truth, pose, rng=rng)
        n_false_total += scan.n_false
        res = initialize_pose(scan.bearings, office, GLOBAL_PRIOR, GONIO.bound_alpha, grid=global_grid)
        assert res, getattr(res, "reason", "")
        assert isinstance(res, Initialization)
        assert _association_ok(res, scan.landmark_ids, scan.bearings, truth, pose, GONIO.bound_alpha)
        assert np.linalg.norm(res.pose[:2] - pose[:2]) < 0.02
        assert abs(wrap_angle(res.pose[2] - pose[2])) < np.deg2rad(0.5)
        assert _inside(res, pose)
        assert res.nodes_visited > 0
        assert res.leaves_checked >= 1
        assert res.visibility.shape == (len(scan), len(office))
    assert n_false_total >= 1  # the seed exercises false bearings


def test_an_injected_false_bearing_is_rejected(office: LandmarkMap, global_grid) -> None:  # type: ignore[no-untyped-def]
    pose = np.array([2.2, 1.6, 0.4])
    scan = simulate_static_scan(Goniometer(), office, pose, rng=1)
    pred = predict_bearings(pose, office.positions)
    # a bearing 5° away from every landmark's direction
    cand = np.linspace(-np.pi, np.pi, 721)
    gap = np.min(np.abs(wrap_angle(cand[:, None] - pred[None, :])), axis=1)
    fake = cand[np.argmax(gap)]
    bearings = np.r_[scan.bearings, fake]
    res = initialize_pose(bearings, office, GLOBAL_PRIOR, GONIO.bound_alpha, grid=global_grid)
    assert res
    assert isinstance(res, Initialization)
    assert res.association[-1] == -1
    np.testing.assert_array_equal(res.association[:-1], scan.landmark_ids)
    assert res.n_false == 1


def test_local_prior_is_cheaper_and_the_visibility_matrix_holds_the_truth(office: LandmarkMap) -> None:
    rng = np.random.default_rng(5)
    truth = office.perturbed(rng)
    pose = np.array([9.6, 2.9, 2.0])
    scan = simulate_static_scan(GONIO, truth, pose, rng=rng)
    prior = Ellipsoid(pose + np.array([0.3, -0.2, 0.1]), np.diag([0.6**2, 0.6**2, np.deg2rad(15.0) ** 2]))
    res = initialize_pose(scan.bearings, office, prior, GONIO.bound_alpha, max_range=GONIO.max_range)
    assert res
    assert isinstance(res, Initialization)
    assert _association_ok(res, scan.landmark_ids, scan.bearings, truth, pose, GONIO.bound_alpha)
    assert _inside(res, pose)
    grid = prepare_grid(office, prior, GONIO.bound_alpha)
    v = visibility_matrix(grid, scan.bearings)
    real = np.flatnonzero(scan.landmark_ids >= 0)
    assert np.all(v[real, scan.landmark_ids[real]])
    assert v.sum() < 0.3 * v.size  # the prior prunes


def test_ordering_none_also_finds_the_association(office: LandmarkMap) -> None:
    pose = np.array([5.0, 3.6, -1.0])
    scan = simulate_static_scan(Goniometer(), office, pose, rng=3)
    prior = Ellipsoid(pose + np.array([0.4, 0.3, -0.1]), np.diag([1.0, 1.0, np.deg2rad(20.0) ** 2]))
    res = initialize_pose(scan.bearings, office, prior, GONIO.bound_alpha, config=InitConfig(ordering="none"))
    assert res
    assert isinstance(res, Initialization)
    np.testing.assert_array_equal(res.association, scan.landmark_ids)


def test_moving_robot_with_motion_allowance(office: LandmarkMap) -> None:
    def pose_at(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        return np.stack([1.5 + 2.0 * t, 1.1 + 0.0 * t, 0.2 + 0.5 * t], axis=-1)

    scan = simulate_scan(GONIO, office.perturbed(9), pose_at, 0.0, rng=9)
    cfg = InitConfig(bound_position_extra=0.1, bound_heading_extra=0.025)
    prior = Ellipsoid([2.0, 1.5, 0.0], np.diag([1.5**2, 1.5**2, 1.0]))
    res = initialize_pose(scan.bearings, office, prior, GONIO.bound_alpha, config=cfg)
    assert res
    assert isinstance(res, Initialization)
    real = scan.landmark_ids >= 0
    np.testing.assert_array_equal(res.association[real], scan.landmark_ids[real])
    mid = pose_at(np.array([0.025]))[0]
    assert np.linalg.norm(res.pose[:2] - mid[:2]) < 0.1


def test_failures_are_falsy_with_a_reason(office: LandmarkMap) -> None:
    res = initialize_pose([0.1, 0.2], office, GLOBAL_PRIOR, GONIO.bound_alpha)
    assert not res
    assert "at least 3" in res.reason
    # prior outside the building: no landmark can be seen from it
    outside = Ellipsoid([30.0, 30.0, 0.0], np.diag([1.0, 1.0, 1.0]))
    res = initialize_pose(np.linspace(-3, 3, 6), office, outside, GONIO.bound_alpha, method="tree")
    assert not res
    assert "bearings can be caused" in res.reason
    # bearings of a pose that contradicts a tight prior
    scan = simulate_static_scan(Goniometer(), office, [2.0, 1.5, 0.0], rng=0)
    far = Ellipsoid([10.5, 5.0, 0.0], np.diag([0.2**2, 0.2**2, 0.05**2]))
    res = initialize_pose(scan.bearings, office, far, GONIO.bound_alpha)
    assert not res
    assert res.reason


def test_bad_input(office: LandmarkMap) -> None:
    with pytest.raises(InputError, match="finite"):
        initialize_pose([0.0, np.nan, 1.0, 2.0], office, GLOBAL_PRIOR, 1e-4)
    with pytest.raises(InputError, match="3-D"):
        initialize_pose([0.0, 1.0, 2.0], office, Ellipsoid([0.0, 0.0], np.eye(2)), 1e-4)
    with pytest.raises(InputError):
        initialize_pose([0.0, 1.0, 2.0], "map", GLOBAL_PRIOR, 1e-4)  # type: ignore[arg-type]
    with pytest.raises(InputError):
        InitConfig(min_pairings=2)
    with pytest.raises(InputError):
        InitConfig(ordering="sorted")  # type: ignore[arg-type]


def test_pose_set_contains_the_true_pose_monte_carlo(office: LandmarkMap) -> None:
    """The bounding-set claim: the true posture lies in ``pose_set`` whenever the errors respect
    their bounds (landmarks within C^LM, |Δα| ≤ δα)."""
    rng = np.random.default_rng(77)
    gonio = Goniometer()
    inside = 0
    trials = 25
    sizes = []
    for _ in range(trials):
        truth = office.perturbed(rng)
        pose = _course_pose(rng)
        scan = simulate_static_scan(gonio, truth, pose, rng=rng)
        prior = Ellipsoid(
            pose + np.array([0.2, -0.2, 0.05]), np.diag([0.5**2, 0.5**2, np.deg2rad(10.0) ** 2])
        )
        res = initialize_pose(scan.bearings, office, prior, gonio.bound_alpha)
        assert res
        assert isinstance(res, Initialization)
        inside += int(_inside(res, pose))
        sizes.append(np.sqrt(np.max(np.linalg.eigvalsh(res.pose_set.shape[:2, :2]))))
    assert inside == trials
    assert np.median(sizes) < 0.05  # and the set is informative (few cm)


def test_heading_prior_across_the_wrap(office: LandmarkMap) -> None:
    pose = np.array([6.0, 3.2, np.pi - 0.01])
    scan = simulate_static_scan(Goniometer(), office, pose, rng=21)
    prior = Ellipsoid([6.2, 3.0, -np.pi + 0.05], np.diag([0.5**2, 0.5**2, np.deg2rad(8.0) ** 2]))
    res = initialize_pose(scan.bearings, office, prior, GONIO.bound_alpha)
    assert res
    assert isinstance(res, Initialization)
    np.testing.assert_array_equal(res.association, scan.landmark_ids)
    assert abs(wrap_angle(res.pose[2] - pose[2])) < 1e-3
    assert _inside(res, pose)


def test_free_standing_landmarks_without_walls_and_ordering_none() -> None:
    rng = np.random.default_rng(8)
    posts = LandmarkMap.from_arrays(rng.uniform(0.0, 10.0, (12, 2)), bound_radius=0.02, name="posts")
    pose = np.array([5.0, 5.0, 0.3])
    scan = simulate_static_scan(Goniometer(max_range=8.0), posts, pose, rng=8)
    prior = Ellipsoid([5.0, 5.0, 0.0], np.diag([6.0**2, 6.0**2, (2 * np.pi) ** 2]))
    res = initialize_pose(
        scan.bearings, posts, prior, GONIO.bound_alpha, max_range=8.0, config=InitConfig(ordering="none")
    )
    assert res
    assert isinstance(res, Initialization)
    np.testing.assert_array_equal(res.association, scan.landmark_ids)
    assert np.linalg.norm(res.pose[:2] - pose[:2]) < 0.05
