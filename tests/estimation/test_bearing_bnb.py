"""Branch-and-bound initialisation (`initialize_pose(method="bnb")`): the box bound (no posture in a
box scores above it), agreement with the tree on the office, the symmetric map reported
ambiguous, the budget, right pose or reported failure on random rooms, bad settings."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from loc2d._kernels.core import TWO_PI
from loc2d.errors import InputError
from loc2d.estimation._association_kernel import bound_one
from loc2d.estimation._bearing_bnb_kernel import box_bound, mod_two_pi
from loc2d.estimation._bearing_bnb_leaf_kernel import (
    N_PARAMS,
    P_BOUND_ALPHA,
    P_MAX_RANGE,
    P_SCORE_SLACK,
)
from loc2d.estimation.association import InitConfig, Initialization, initialize_pose
from loc2d.estimation.bearing_bnb import BnbConfig, heading_bins_allowed, search_bnb
from loc2d.estimation.bearings import predict_bearings
from loc2d.maps.landmarks import LandmarkMap, builtin_landmark_map, hanebeck_course
from loc2d.sensors.goniometer import Goniometer, simulate_static_scan
from loc2d.sets.ellipsoid import Ellipsoid

GONIO = Goniometer(p_miss=0.1, false_rate=0.05)
OFFICE_PRIOR = Ellipsoid([6.0, 3.25, 0.0], np.diag([8.5**2, 4.6**2, (2 * np.pi) ** 2]))


def _prior(m: LandmarkMap) -> Ellipsoid:
    lo, hi = m.bounds
    half = 0.5 * (hi - lo) * math.sqrt(2.0) + 0.5
    shape = np.diag([2 * half[0] ** 2, 2 * half[1] ** 2, (2 * np.pi) ** 2])
    return Ellipsoid(np.r_[0.5 * (lo + hi), 0.0], shape)


def _inside(res: Initialization, pose: np.ndarray) -> bool:
    z = pose.copy()
    z[2] = res.pose_set.center[2] + np.angle(np.exp(1j * (pose[2] - res.pose_set.center[2])))
    return bool(res.pose_set.contains(z, tol=1e-6))


def _score(pose: np.ndarray, al: np.ndarray, m: LandmarkMap, bound_alpha: float, slack: float) -> int:
    """Most bearings explained one-to-one by landmarks within slack · e_j (an assignment)."""
    d = m.positions - pose[:2]
    pred = np.arctan2(d[:, 1], d[:, 0]) - pose[2]
    radii = m.bound_radii
    e = [bound_one(d[j, 0], d[j, 1], radii[j], bound_alpha, 0.0, 0.0) for j in range(len(m))]
    tol = slack * np.array(e)
    res = np.abs(np.angle(np.exp(1j * (al[:, None] - pred[None, :]))))
    ok = res <= tol[None, :]
    if not ok.any():
        return 0
    rows, cols = linear_sum_assignment(-ok.astype(float))
    return int(ok[rows, cols].sum())


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), side=st.floats(0.01, 3.0), n_bins=st.sampled_from([64, 512, 1024]))
def test_no_posture_in_a_box_scores_above_its_bound(seed: int, side: float, n_bins: int) -> None:
    rng = np.random.default_rng(seed)
    m = LandmarkMap.from_arrays(rng.uniform(0, 10, (int(rng.integers(4, 30)), 2)))
    x0, y0 = rng.uniform(-2, 10, 2)
    # bearings: a scan from a posture inside the box (so the bound is tested where it is tight),
    # with random bearings mixed in
    truth = np.r_[x0 + side * rng.uniform(), y0 + side * rng.uniform(), rng.uniform(-np.pi, np.pi)]
    al = predict_bearings(truth, m.positions) + rng.uniform(-3e-4, 3e-4, len(m))
    al = np.sort(np.angle(np.exp(1j * np.r_[al, rng.uniform(-np.pi, np.pi, int(rng.integers(0, 6)))])))
    n = al.shape[0]
    p = np.zeros(N_PARAMS)
    p[P_BOUND_ALPHA] = 3.5e-4
    p[P_SCORE_SLACK] = 1.0
    p[P_MAX_RANGE] = np.inf
    b = 2 * np.pi / n_bins
    abin = np.r_[al / b, al / b + n_bins]
    gaps = np.r_[np.diff(abin), abin[0] + n_bins - abin[-1]]
    counts = np.zeros(n_bins, dtype=np.int64)
    allowed = np.ones(n_bins, dtype=bool)
    mm = len(m)
    ms = (np.empty(2 * mm), np.empty(2 * mm), np.empty(n), np.empty(2 * mm),
          np.zeros((4 * n_bins, 4), dtype=np.int64))  # fmt: skip
    bd = box_bound(x0, y0, side, m.positions, m.bound_radii, al, abin, gaps, allowed, p, 0, np.empty(mm),
                   np.empty(mm), np.zeros(n_bins + 1, dtype=np.int64), np.zeros(n_bins, dtype=np.int64),
                   counts, ms, False)  # fmt: skip
    assert bd == counts.max() <= n
    u = rng.uniform(size=(40, 2))
    poses = np.c_[x0 + side * u[:, 0], y0 + side * u[:, 1], rng.uniform(-np.pi, np.pi, 40)]
    poses[0] = truth
    for pose in poses:
        score = _score(pose, al, m, 3.5e-4, 1.0)
        q = int((pose[2] % (2 * np.pi)) / b) % n_bins
        assert score <= counts[q], (pose, score, counts[q])
    assert _score(truth, al, m, 3.5e-4, 1.0) == len(m)  # the posture inside explains every landmark


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-TWO_PI, 2 * TWO_PI, exclude_min=True, exclude_max=True))
def test_mod_two_pi_is_the_float_modulo_bit_for_bit(x: float) -> None:
    got = mod_two_pi(x)
    want = x % TWO_PI
    assert got == want, (x, got, want)
    assert math.copysign(1.0, got) == math.copysign(1.0, want), (x, got, want)
    assert 0.0 <= got <= TWO_PI


def test_mod_two_pi_edges() -> None:
    edges = [-0.0, 0.0, TWO_PI, -1e-300, -5e-324, np.nextafter(TWO_PI, 0.0), np.nextafter(2 * TWO_PI, 0.0),
             np.nextafter(-TWO_PI, 0.0), math.pi, -math.pi]  # fmt: skip
    for x in edges:
        got, want = mod_two_pi(x), x % TWO_PI
        assert got == want, (x, got, want)
        assert math.copysign(1.0, got) == math.copysign(1.0, want), (x, got, want)


def test_heading_bins_follow_the_prior() -> None:
    assert heading_bins_allowed(OFFICE_PRIOR, 64).all()
    narrow = Ellipsoid([6.0, 3.0, 1.0], np.diag([4.0, 4.0, 0.1**2]))
    ok = heading_bins_allowed(narrow, 360)
    mid = (np.flatnonzero(ok) + 0.5) * 2 * np.pi / 360
    assert np.all(np.abs(np.angle(np.exp(1j * (mid - 1.0)))) <= 0.1 + np.pi / 360)
    assert 11 <= ok.sum() <= 14  # 0.2 rad of 2π/360 bins, plus the edge bins


def test_bnb_and_tree_agree_on_the_office() -> None:
    office = builtin_landmark_map()
    rng = np.random.default_rng(12)
    course = hanebeck_course()
    for _ in range(4):
        k = int(rng.integers(len(course)))
        xy = course[k] + (course[(k + 1) % len(course)] - course[k]) * rng.uniform()
        pose = np.r_[xy, rng.uniform(-3, 3)]
        scan = simulate_static_scan(GONIO, office.perturbed(rng), pose, rng=rng)
        tree = initialize_pose(scan.bearings, office, OFFICE_PRIOR, GONIO.bound_alpha, method="tree")
        bnb = initialize_pose(scan.bearings, office, OFFICE_PRIOR, GONIO.bound_alpha, method="bnb")
        assert tree
        assert bnb, bnb.reason
        assert bnb.method == "bnb"
        assert _inside(bnb, pose)
        np.testing.assert_allclose(bnb.pose[:2], tree.pose[:2], atol=0.02)
        both = (bnb.association >= 0) & (tree.association >= 0)
        np.testing.assert_array_equal(bnb.association[both], tree.association[both])
        assert both.sum() >= max(tree.n_paired, bnb.n_paired) - 1


def test_symmetric_maps_are_reported_ambiguous() -> None:
    ang = np.arange(8) * np.pi / 4
    ring = LandmarkMap.from_arrays(np.c_[5 + 3 * np.cos(ang), 5 + 3 * np.sin(ang)])
    pose = np.array([5.0, 5.0, 0.3])
    res = initialize_pose(predict_bearings(pose, ring.positions), ring, _prior(ring), 1e-4, method="bnb")
    assert not res
    assert "ambiguous" in res.reason
    # point symmetry: (x, y, ψ) and (2c − (x, y), ψ + π) see the same bearings
    rng = np.random.default_rng(3)
    half = rng.uniform(0, 4, (7, 2))
    m = LandmarkMap.from_arrays(np.r_[half, 8.0 - half])
    pose = np.array([2.5, 3.0, 0.7])
    al = predict_bearings(pose, m.positions)
    s = search_bnb(al, m, _prior(m), 1e-4, np.inf, InitConfig())
    assert s.best is None
    assert s.rival is not None
    assert "ambiguous" in s.reason
    twin = np.r_[8.0 - pose[:2], pose[2] + np.pi]
    found = [h.pose for h in s.hypotheses if h.k == len(m)]
    for want in (pose, twin):
        assert any(
            np.linalg.norm(f[:2] - want[:2]) < 0.01 and abs(np.angle(np.exp(1j * (f[2] - want[2])))) < 0.01
            for f in found
        )


def test_budget_is_reported() -> None:
    rng = np.random.default_rng(8)
    m = LandmarkMap.from_arrays(rng.uniform(0, 12, (40, 2)))
    al = predict_bearings(np.array([6.0, 5.0, 0.1]), m.positions)
    cfg = InitConfig(bnb=BnbConfig(max_boxes=50))
    res = initialize_pose(al, m, _prior(m), 1e-4, config=cfg, method="bnb")
    assert not res
    assert "budget" in res.reason
    assert 50 <= res.nodes_visited + res.leaves_checked <= 60


@pytest.mark.parametrize("n", [22, 60])
def test_random_rooms_right_pose_or_reported_failure(n: int) -> None:
    """All-visible 12 × 6.5 m rooms, 10 % missed, 5 % false bearings: a right pose or a failure."""
    rng = np.random.default_rng(100 + n)
    m = LandmarkMap.from_arrays(rng.uniform([0.0, 0.0], [12.0, 6.5], (n, 2)))
    prior = _prior(m)
    right = 0
    for _ in range(5):
        pose = np.r_[rng.uniform([0.0, 0.0], [12.0, 6.5]), rng.uniform(-np.pi, np.pi)]
        scan = simulate_static_scan(GONIO, m.perturbed(rng), pose, rng=rng)
        res = initialize_pose(scan.bearings, m, prior, GONIO.bound_alpha, method="bnb")
        if isinstance(res, Initialization):
            assert _inside(res, pose), res.reason
            right += 1
        else:
            assert res.reason
    assert right >= 4


def test_bad_settings() -> None:
    for bad in (
        {"leaf_size": 0.0}, {"heading_bins": 8}, {"max_boxes": 0}, {"min_explained": 1.5},
        {"ambiguity_margin": -1}, {"distinct_position": 0.0}, {"score_slack": 0.5}, {"match_bearings": -1},
    ):  # fmt: skip
        with pytest.raises(InputError, match="init bnb"):
            BnbConfig(**bad)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="'bnb'"):
        initialize_pose([0.0, 1.0, 2.0], builtin_landmark_map(), OFFICE_PRIOR, 1e-4, method="bad")
    with pytest.raises(InputError, match="init bnb must"):
        InitConfig(bnb={"leaf_size": 1.0})  # type: ignore[arg-type]
