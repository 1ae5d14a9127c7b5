"""The interpretation tree with range–bearing scans (`initialize_pose(..., ranges=)`): the same answer
as bearings alone, found with fewer nodes (range-consistency pruning), and ranges that contradict
every pairing leave no interpretation."""

from __future__ import annotations

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.association import Initialization, initialize_pose, prepare_grid
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.landmarks import LandmarkMap, builtin_landmark_map
from loc2d.sensors.goniometer import Goniometer, simulate_static_scan
from loc2d.sets.ellipsoid import Ellipsoid

GONIO = Goniometer(p_miss=0.1, false_rate=0.05)
#: a prior around the lower corridor of the office, any heading (step 1's grid stays small)
LOCAL = Ellipsoid([3.0, 1.4, 0.0], np.diag([1.5**2, 1.0**2, (2 * np.pi) ** 2]))
BOUND_RANGE = 0.02


@pytest.fixture(scope="module")
def office() -> LandmarkMap:
    return builtin_landmark_map()


@pytest.fixture(scope="module")
def grid(office: LandmarkMap):  # type: ignore[no-untyped-def]
    return prepare_grid(office, LOCAL, GONIO.bound_alpha, max_range=GONIO.max_range)


def _ranges(rng: np.random.Generator, office: LandmarkMap, pose: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Ranges of the scan's bearings (uniform error ≤ BOUND_RANGE; false bearings get a random range)."""
    d = np.hypot(*(office.positions[np.maximum(ids, 0)] - pose[:2]).T)
    out = d + rng.uniform(-BOUND_RANGE, BOUND_RANGE, ids.size)
    return np.where(ids >= 0, out, rng.uniform(0.5, 8.0, ids.size))


def test_ranges_give_the_same_answer_with_fewer_nodes(office: LandmarkMap, grid) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(5)
    fewer = 0
    for _ in range(5):
        pose = np.r_[3.0 + rng.uniform(-0.5, 0.5), 1.4 + rng.uniform(-0.3, 0.3), rng.uniform(-np.pi, np.pi)]
        scan = simulate_static_scan(GONIO, office, pose, rng=rng)
        rho = _ranges(rng, office, pose, scan.landmark_ids)
        plain = initialize_pose(scan.bearings, office, LOCAL, GONIO.bound_alpha, grid=grid)
        ranged = initialize_pose(scan.bearings, office, LOCAL, GONIO.bound_alpha, grid=grid, ranges=rho,
                                 bound_range=BOUND_RANGE)  # fmt: skip
        assert isinstance(ranged, Initialization), getattr(ranged, "reason", "")
        assert isinstance(plain, Initialization)
        real = scan.landmark_ids >= 0
        np.testing.assert_array_equal(ranged.association[real], scan.landmark_ids[real])
        assert np.linalg.norm(ranged.pose[:2] - pose[:2]) < 0.02
        assert abs(wrap_angle(ranged.pose[2] - pose[2])) < np.deg2rad(0.5)
        assert ranged.nodes_visited <= plain.nodes_visited
        fewer += ranged.nodes_visited < plain.nodes_visited
    assert fewer >= 3


def test_contradicting_ranges_leave_no_interpretation(office: LandmarkMap, grid) -> None:  # type: ignore[no-untyped-def]
    pose = np.array([3.2, 1.6, 0.4])
    scan = simulate_static_scan(Goniometer(), office, pose, rng=1)
    assert initialize_pose(scan.bearings, office, LOCAL, GONIO.bound_alpha, grid=grid)
    # every range 30 m: the points lie far apart on one circle, no two landmark distances match
    res = initialize_pose(scan.bearings, office, LOCAL, GONIO.bound_alpha, grid=grid,
                          ranges=np.full(len(scan), 30.0), bound_range=BOUND_RANGE)  # fmt: skip
    assert not res
    with pytest.raises(InputError, match="ranges"):
        initialize_pose(scan.bearings, office, LOCAL, GONIO.bound_alpha, grid=grid, ranges=[1.0])
    with pytest.raises(InputError, match="bound_range"):
        initialize_pose(scan.bearings, office, LOCAL, GONIO.bound_alpha, grid=grid,
                        ranges=np.ones(len(scan)), bound_range=-1.0)  # fmt: skip
