"""Indexed initialisation (`initialize_pose(method="index")`): agreement with the tree, never a wrong
pose, budget, memory of the index, the arc geometry, bad inputs."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from loc2d.errors import InputError, MapFormatError
from loc2d.estimation._association_evidence import expected_coincidences, global_coincidences
from loc2d.estimation._association_index import IndexConfig, search_index
from loc2d.estimation._landmark_index import build_index, landmark_index
from loc2d.estimation._landmark_index_checks import N_PARAMS, quick_fit
from loc2d.estimation._landmark_index_kernel import arc_centre, pseudo_angle, reflect
from loc2d.estimation.association import InitConfig, Initialization, InitMethod, initialize_pose
from loc2d.estimation.bearings import predict_bearings
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.landmarks import LandmarkMap, builtin_landmark_map, hanebeck_course, line_of_sight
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


def test_arc_intersection_is_exact_on_noise_free_bearings() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        lm = rng.uniform(-5, 5, (3, 2))
        pose = np.r_[rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)]
        al = predict_bearings(pose, lm)
        g_ab = np.angle(np.exp(1j * (al[1] - al[0])))
        g_ac = np.angle(np.exp(1j * (al[2] - al[0])))
        o1 = arc_centre(*lm[0], *lm[1], math.cos(g_ab) / math.sin(g_ab))
        o2 = arc_centre(*lm[0], *lm[2], math.cos(g_ac) / math.sin(g_ac))
        # both circles pass through the landmarks and the robot
        for o, other in ((o1, lm[1]), (o2, lm[2])):
            r = math.dist(o, lm[0])
            assert math.dist(o, other) == pytest.approx(r, rel=1e-9)
            assert math.dist(o, pose[:2]) == pytest.approx(r, rel=1e-7)
        px, py, ok = reflect(*lm[0], *o1, *o2)
        assert ok
        np.testing.assert_allclose([px, py], pose[:2], atol=1e-7)


def test_pseudo_angle_is_monotone_in_the_angle() -> None:
    th = np.linspace(-np.pi, np.pi, 2001, endpoint=False)
    p = np.array([pseudo_angle(math.cos(t), math.sin(t)) for t in th])
    p = np.mod(p - p[0], 4.0)
    assert np.all(np.diff(p) > 0)
    assert p.min() >= 0.0
    assert p.max() < 4.0
    slope = np.diff(p) / np.diff(th)
    assert slope.min() >= 0.5 - 1e-6
    assert slope.max() <= 1.0 + 1e-6


def test_quick_fit_converges_to_the_true_pose() -> None:
    rng = np.random.default_rng(5)
    lm = rng.uniform(0, 8, (6, 2))
    pose = np.array([4.0, 4.0, 0.7])
    al = predict_bearings(pose, lm)
    params = np.zeros(N_PARAMS)
    params[3] = 2.0  # slack
    start = pose + np.array([0.05, -0.04, 0.01])
    out = start.copy()
    status = quick_fit(lm, np.full(6, 0.01), al, np.arange(6), np.arange(6), 6, params, out)
    assert status == -1
    np.testing.assert_allclose(out, pose, atol=1e-8)


def test_index_and_tree_agree_on_the_office() -> None:
    office = builtin_landmark_map()
    rng = np.random.default_rng(11)
    course = hanebeck_course()
    agreed = 0
    for _ in range(4):
        k = int(rng.integers(len(course)))
        xy = course[k] + (course[(k + 1) % len(course)] - course[k]) * rng.uniform()
        pose = np.r_[xy, rng.uniform(-3, 3)]
        scan = simulate_static_scan(GONIO, office.perturbed(rng), pose, rng=rng)
        tree = initialize_pose(scan.bearings, office, OFFICE_PRIOR, GONIO.bound_alpha, method="tree")
        idx = initialize_pose(scan.bearings, office, OFFICE_PRIOR, GONIO.bound_alpha, method="index")
        assert tree
        assert tree.method == "tree"
        if not idx:  # the index may decline (reported), never disagree
            continue
        assert idx.method == "index"
        np.testing.assert_allclose(idx.pose[:2], tree.pose[:2], atol=0.02)
        both = (idx.association >= 0) & (tree.association >= 0)
        np.testing.assert_array_equal(idx.association[both], tree.association[both])
        agreed += 1
    assert agreed >= 3


def test_index_and_tree_agree_on_small_random_maps() -> None:
    rng = np.random.default_rng(21)
    gonio = Goniometer()  # no false, no missed bearings
    agreed = 0
    for _ in range(3):
        m = LandmarkMap.from_arrays(rng.uniform(0, 8, (12, 2)))
        pose = np.r_[rng.uniform(2, 6, 2), rng.uniform(-3, 3)]
        scan = simulate_static_scan(gonio, m, pose, rng=rng)
        prior = _prior(m)
        cfg = InitConfig(ordering="none", max_grid_points=1500)
        tree = initialize_pose(scan.bearings, m, prior, gonio.bound_alpha, config=cfg, method="tree")
        idx = initialize_pose(scan.bearings, m, prior, gonio.bound_alpha, method="index")
        assert idx, idx.reason
        np.testing.assert_array_equal(idx.association, scan.landmark_ids)
        if tree:
            np.testing.assert_array_equal(tree.association, idx.association)
            agreed += 1
    assert agreed >= 2


def test_random_trials_right_pose_or_reported_failure() -> None:
    """N = 60 at 0.28 /m², 4 m range, 5 % false, 10 % missed: count right / wrong / failed."""
    rng = np.random.default_rng(60)
    m = LandmarkMap.from_arrays(rng.uniform(0, math.sqrt(60 / 0.28), (60, 2)))
    gonio = Goniometer(max_range=4.0, p_miss=0.1, false_rate=0.05)
    prior = _prior(m)
    lo, hi = m.bounds
    right = wrong = failed = 0
    for _ in range(25):
        pose = np.r_[rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)]
        scan = simulate_static_scan(gonio, m.perturbed(rng), pose, rng=rng)
        res = initialize_pose(scan.bearings, m, prior, gonio.bound_alpha, max_range=4.0, method="index")
        if isinstance(res, Initialization):
            ok = _inside(res, pose)
            right += ok
            wrong += not ok
        else:
            failed += 1
            assert res.reason
    assert wrong == 0
    assert right >= 12, (right, failed)


def test_symmetric_map_is_reported_ambiguous() -> None:
    ang = np.arange(8) * np.pi / 4
    m = LandmarkMap.from_arrays(np.c_[5 + 3 * np.cos(ang), 5 + 3 * np.sin(ang)])
    pose = np.array([5.0, 5.0, 0.3])
    al = predict_bearings(pose, m.positions)
    res = initialize_pose(al, m, _prior(m), 1e-4, method="index")
    assert not res
    assert "ambiguous" in res.reason


def test_budget_is_respected_and_reported() -> None:
    rng = np.random.default_rng(8)
    m = LandmarkMap.from_arrays(rng.uniform(0, 15, (60, 2)))
    pose = np.array([7.0, 7.0, 0.1])
    scan = simulate_static_scan(Goniometer(max_range=4.0), m, pose, rng=rng)
    budget = 2000
    cfg = InitConfig(index=IndexConfig(max_nodes=budget))
    res = initialize_pose(scan.bearings, m, _prior(m), 1e-4, max_range=4.0, config=cfg, method="index")
    assert not res
    assert "budget" in res.reason
    idx = landmark_index(m, 4.0)
    max_deg = int(np.max(np.diff(idx.nb_ptr)))
    assert budget <= res.nodes_visited <= budget + IndexConfig().voters * max_deg


def test_index_memory_is_at_most_quadratic() -> None:
    rng = np.random.default_rng(2)
    for n in (50, 200, 800):
        m = LandmarkMap.from_arrays(rng.uniform(0, math.sqrt(n / 0.28), (n, 2)))
        full = build_index(m, np.inf)
        assert full.n_pairs == n * (n - 1)
        assert full.nbytes <= 24 * n * n + 64 * n + 1024
        local = build_index(m, 4.0)
        # pairs within 2R + margins: ≈ n · ρ π (8.05 m)², far below n² at this density
        assert local.n_pairs <= n * 0.28 * math.pi * 8.1**2 * 1.6 + 1
        assert local.n_pairs <= n * (n - 1)
        assert np.all(np.diff(local.nb_dist[local.nb_ptr[0] : local.nb_ptr[1]]) >= 0)


def test_expected_coincidences_falls_with_evidence() -> None:
    e = [expected_coincidences(10_000, k, 12, 0.004, 2.0) for k in range(4, 12)]
    assert all(b < a for a, b in itertools.pairwise(e))


def test_bad_inputs() -> None:
    m = builtin_landmark_map()
    with pytest.raises(InputError):
        initialize_pose([0.1, np.nan, 0.3, 0.5], m, OFFICE_PRIOR, 1e-3, method="index")
    with pytest.raises(InputError):
        initialize_pose([0.1, 0.2, 0.3, 0.5], m, OFFICE_PRIOR, 1e-3, method="fast")
    with pytest.raises(InputError):
        InitConfig(method="fast")  # type: ignore[arg-type]
    with pytest.raises(InputError):
        IndexConfig(min_votes=9, voters=6)
    with pytest.raises(MapFormatError):
        LandmarkMap.from_arrays(np.zeros((0, 2)))
    few = initialize_pose([0.1, 0.2], m, OFFICE_PRIOR, 1e-3, method="index")
    assert not few
    assert "at least 3" in few.reason
    three = initialize_pose([0.1, 0.2, 1.0], m, OFFICE_PRIOR, 1e-3, method="index")
    assert not three
    assert "at least 4" in three.reason


def test_auto_picks_by_map_size() -> None:
    cfg = InitConfig()
    assert cfg.method == InitMethod.AUTO
    rng = np.random.default_rng(4)
    m = LandmarkMap.from_arrays(rng.uniform(0, 10, (cfg.index.auto_max_landmarks + 20, 2)))
    pose = np.array([5.0, 5.0, 0.2])
    al = predict_bearings(pose, m.positions)
    res = initialize_pose(al, m, _prior(m), 1e-4)
    assert res
    assert res.method == "bnb"  # every landmark in range of the whole map: the branch-and-bound
    seen = np.linalg.norm(m.positions - pose[:2], axis=1) <= 4.0
    res = initialize_pose(al[seen], m, _prior(m), 1e-4, max_range=4.0)
    assert res, res.reason
    assert res.method == "index"


def test_global_coincidences_fall_with_pairings_and_with_the_views_share() -> None:
    e = [global_coincidences(5_000, 12, k, 12, 0.004, 2.0) for k in range(4, 13)]
    assert all(b < a for a, b in itertools.pairwise(e))
    # explaining all of more bearings is rarer than all of fewer
    all12 = global_coincidences(5_000, 12, 12, 12, 0.004, 2.0)
    assert all12 < global_coincidences(5_000, 8, 8, 12, 0.004, 2.0)
    assert math.isinf(global_coincidences(5_000, 5, 6, 12, 0.004, 2.0))
    rng = np.random.default_rng(12)
    m = LandmarkMap.from_arrays(rng.uniform(0, 30, (250, 2)))
    idx = build_index(m, 4.0)
    shares = [idx.visible_share(v) for v in range(0, 40, 3)]
    assert all(b >= a for a, b in itertools.pairwise(shares))
    assert 0.0 < shares[0] < 0.05
    assert shares[-1] == pytest.approx(1.0, abs=0.01)


def test_large_map_stops_early_with_evidence_and_is_right() -> None:
    """N = 250 at 0.28 /m²: a clean scan of ≥ 10 bearings stops its first anchor set early and is
    certified by the map-wide evidence; the pose is right."""
    rng = np.random.default_rng(250)
    m = LandmarkMap.from_arrays(rng.uniform(0, math.sqrt(250 / 0.28), (250, 2)))
    gonio = Goniometer(max_range=4.0)
    lo, hi = m.bounds
    prior = _prior(m)
    checked = 0
    while checked < 3:
        pose = np.r_[rng.uniform(lo + 4, hi - 4), rng.uniform(-np.pi, np.pi)]
        scan = simulate_static_scan(gonio, m.perturbed(rng), pose, rng=rng)
        if len(scan) < 10:
            continue
        al = wrap_angle(scan.bearings)
        s = search_index(np.sort(al), m, prior, gonio.bound_alpha, 4.0, InitConfig())
        assert s.best is not None, s.reason
        assert s.by_evidence
        assert s.anchor_sets == 1
        assert s.expected_false <= IndexConfig().evidence
        res = initialize_pose(scan.bearings, m, prior, gonio.bound_alpha, max_range=4.0, method="index")
        assert isinstance(res, Initialization)
        assert _inside(res, pose)
        checked += 1


def test_a_false_bearing_beside_a_near_landmark_gives_no_wrong_pose() -> None:
    """A false bearing 1–4° beside the bearing of a landmark 1 m away fits that landmark's wide
    gate from a posture a few cm off; the result is the true pose or a reported failure."""
    office = builtin_landmark_map()
    rng = np.random.default_rng(85)
    course = hanebeck_course()
    wrong = 0
    for _ in range(12):
        k = int(rng.integers(len(course)))
        xy = course[k] + (course[(k + 1) % len(course)] - course[k]) * rng.uniform()
        pose = np.r_[xy, rng.uniform(-3, 3)]
        lm = office.positions
        d = np.linalg.norm(lm - xy, axis=1)
        near = int(np.argmin(d))
        al = predict_bearings(pose, lm)
        seen = np.flatnonzero((d < 8.0) & line_of_sight(xy, lm, office.walls))
        bearings = np.r_[al[seen], al[near] + math.radians(rng.uniform(1.0, 4.0)) * rng.choice([-1, 1])]
        res = initialize_pose(bearings, office, OFFICE_PRIOR, GONIO.bound_alpha, method="index")
        if isinstance(res, Initialization):
            wrong += not _inside(res, pose)
    assert wrong == 0
