"""The matching bound of the bearing branch-and-bound (`._bearing_bnb_match_kernel`): never below
the best one-to-one score of a posture in the box (brute force by assignment), never above the
count bound, exact against a brute-force matching of points into intervals on the circle."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from loc2d.estimation._association_kernel import bound_one
from loc2d.estimation._bearing_bnb_kernel import box_bound
from loc2d.estimation._bearing_bnb_leaf_kernel import (
    N_PARAMS,
    P_BOUND_ALPHA,
    P_MAX_RANGE,
    P_SCORE_SLACK,
    associate,
    complete_pairs,
)
from loc2d.estimation._bearing_bnb_match_kernel import match_count, prepare_intervals
from loc2d.estimation.association import InitConfig
from loc2d.estimation.bearing_bnb import BnbConfig, search_bnb
from loc2d.estimation.bearings import predict_bearings
from loc2d.maps.landmarks import LandmarkMap
from loc2d.sensors.goniometer import Goniometer, simulate_static_scan
from loc2d.sets.ellipsoid import Ellipsoid

TWO_PI = 2 * np.pi


def _score(pose: np.ndarray, al: np.ndarray, m: LandmarkMap, bound_alpha: float) -> int:
    """Most bearings explained one-to-one by landmarks within e_j (an assignment)."""
    d = m.positions - pose[:2]
    pred = np.arctan2(d[:, 1], d[:, 0]) - pose[2]
    r = m.bound_radii
    e = np.array([bound_one(d[j, 0], d[j, 1], r[j], bound_alpha, 0.0, 0.0) for j in range(len(m))])
    ok = np.abs(np.angle(np.exp(1j * (al[:, None] - pred[None, :])))) <= e[None, :]
    if not ok.any():
        return 0
    rows, cols = linear_sum_assignment(-ok.astype(float))
    return int(ok[rows, cols].sum())


def _circle_matching(pts: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> int:
    """Brute force: largest matching of points (mod 2π) into arcs [lo, hi] (lo in [0, 2π))."""
    if len(pts) == 0 or len(lo) == 0:
        return 0
    rel = (pts[:, None] - lo[None, :]) % TWO_PI
    ok = rel <= (hi - lo)[None, :]
    rows, cols = linear_sum_assignment(-ok.astype(float))
    return int(ok[rows, cols].sum())


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), wide=st.booleans())
def test_the_sweep_is_a_largest_matching_on_the_circle(seed: int, wide: bool) -> None:
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 25))
    n = int(rng.integers(1, 25))
    lo = np.sort(rng.uniform(0, TWO_PI, k))
    width = rng.uniform(0, 2.5 if wide else 0.4, k)  # wide: the arcs may cover the circle
    hi = lo + width
    al = np.sort(rng.uniform(-np.pi, np.pi, n))
    shift = float(rng.uniform(-2 * np.pi, 2 * np.pi))
    w = float(rng.uniform(0, 0.1))
    s_iv, e_iv = np.empty(2 * k), np.empty(2 * k)
    c, g = prepare_intervals(lo, hi, k, w, s_iv, e_iv)
    assert np.all(np.diff(s_iv[:c]) >= 0)
    assert np.all(s_iv[:c] >= 0)
    assert np.all(e_iv[:c] <= TWO_PI + 1e-12)
    got = match_count(s_iv, e_iv, c, al, shift - g, 0, np.empty(n), np.empty(2 * k))
    want = _circle_matching(al + shift, (lo - w) % TWO_PI, (lo - w) % TWO_PI + width + w)
    covered = c > k  # split pieces: a relaxation, never below
    assert got >= want
    if not covered:
        assert got == want, (got, want)
    # early stop: below the target it is still an upper bound
    t = int(rng.integers(0, n + 2))
    early = match_count(s_iv, e_iv, c, al, shift - g, t, np.empty(n), np.empty(2 * k))
    assert early >= want
    assert early == got or early < t


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), side=st.floats(0.01, 3.0), n_bins=st.sampled_from([64, 512, 1024]))
def test_no_posture_in_a_box_scores_above_its_matching_bound(seed: int, side: float, n_bins: int) -> None:
    rng = np.random.default_rng(seed)
    m = LandmarkMap.from_arrays(rng.uniform(0, 10, (int(rng.integers(4, 30)), 2)))
    x0, y0 = rng.uniform(-2, 10, 2)
    truth = np.r_[x0 + side * rng.uniform(), y0 + side * rng.uniform(), rng.uniform(-np.pi, np.pi)]
    al = predict_bearings(truth, m.positions) + rng.uniform(-3e-4, 3e-4, len(m))
    keep = rng.uniform(size=len(m)) > 0.2  # missed bearings, and false ones
    al = np.sort(np.angle(np.exp(1j * np.r_[al[keep], rng.uniform(-np.pi, np.pi, int(rng.integers(0, 6)))])))
    n = al.shape[0]
    if n == 0:
        return
    p = np.zeros(N_PARAMS)
    p[P_BOUND_ALPHA] = 3.5e-4
    p[P_SCORE_SLACK] = 1.0
    p[P_MAX_RANGE] = np.inf
    b = TWO_PI / n_bins
    abin = np.r_[al / b, al / b + n_bins]
    gaps = np.r_[np.diff(abin), abin[0] + n_bins - abin[-1]]
    allowed = np.ones(n_bins, dtype=bool)
    mm = len(m)
    ms = (np.empty(2 * mm), np.empty(2 * mm), np.empty(n), np.empty(2 * mm),
          np.zeros((4 * n_bins, 4), dtype=np.int64))  # fmt: skip

    def bound(thresh: int, tight: bool) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        counts = np.zeros(n_bins, dtype=np.int64)
        lo, hi = np.empty(mm), np.empty(mm)
        bd = box_bound(x0, y0, side, m.positions, m.bound_radii, al, abin, gaps, allowed, p, thresh, lo, hi,
                       np.zeros(n_bins + 1, dtype=np.int64), np.zeros(n_bins, dtype=np.int64), counts, ms,
                       tight)  # fmt: skip
        return bd, counts, lo, hi

    loose, counts, lo, hi = bound(1, False)
    tight, _, _, _ = bound(1, True)
    assert tight <= loose
    u = rng.uniform(size=(40, 2))
    poses = np.c_[x0 + side * u[:, 0], y0 + side * u[:, 1], rng.uniform(-np.pi, np.pi, 40)]
    poses[0] = truth
    scores = np.array([_score(q, al, m, 3.5e-4) for q in poses])
    assert tight >= scores.max() or (tight < 1 and scores.max() < 1)
    # per bin: the matching of the bin's points into the intervals bounds every posture in it
    k = int(np.count_nonzero(np.isfinite(lo[:mm])))  # every landmark is in range here
    order = np.argsort(lo[:k])
    s_iv, e_iv = np.empty(2 * k), np.empty(2 * k)
    c, g = prepare_intervals(lo[:k][order], hi[:k][order], k, b, s_iv, e_iv)
    for q_pose, sc in zip(poses, scores, strict=True):
        q = int((q_pose[2] % TWO_PI) / b) % n_bins
        mc = match_count(s_iv, e_iv, c, al, q * b - g, 0, np.empty(n), np.empty(2 * k))
        assert sc <= mc, (sc, mc)
        assert mc <= counts[q] or c > k  # the cut splits arcs only when they cover the circle
    # any threshold: a box is reported below it only when no posture in it reaches it
    best = int(scores.max())
    for thresh in {1, best, best + 1, tight, tight + 1, loose}:
        got, _, _, _ = bound(thresh, True)
        assert got >= best or (got < thresh and best < thresh), (thresh, got, best)


def test_the_matching_bound_keeps_the_answer_with_fewer_boxes() -> None:
    """All-visible 12 × 6.5 m room, 60 landmarks: the search bounded by the matching finds the same
    posture as the count bound alone, from fewer boxes."""
    gonio = Goniometer(p_miss=0.1, false_rate=0.05)
    rng = np.random.default_rng(160)
    m = LandmarkMap.from_arrays(rng.uniform([0.0, 0.0], [12.0, 6.5], (60, 2)))
    prior = Ellipsoid([6.0, 3.25, 0.0], np.diag([2 * 4.6**2, 2 * 2.6**2, (2 * np.pi) ** 2]))
    counts_only = InitConfig(bnb=BnbConfig(match_bearings=10**6))
    matched = InitConfig(bnb=BnbConfig(match_bearings=0))
    fewer = 0
    for _ in range(3):
        pose = np.r_[rng.uniform([0.5, 0.5], [11.5, 6.0]), rng.uniform(-np.pi, np.pi)]
        scan = simulate_static_scan(gonio, m.perturbed(rng), pose, rng=rng)
        a = search_bnb(scan.bearings, m, prior, gonio.bound_alpha, np.inf, counts_only)
        b = search_bnb(scan.bearings, m, prior, gonio.bound_alpha, np.inf, matched)
        assert a.best is not None, a.reason
        assert b.best is not None, b.reason
        np.testing.assert_allclose(b.best.pose[:2], a.best.pose[:2], atol=1e-3)
        assert abs(np.angle(np.exp(1j * (b.best.pose[2] - a.best.pose[2])))) < 1e-3
        assert np.linalg.norm(b.best.pose[:2] - pose[:2]) < 0.05
        assert b.best.k >= a.best.k - 1
        fewer += b.boxes < a.boxes / 2
    assert fewer == 3


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_completed_pairings_stay_one_to_one_within_tolerance(seed: int) -> None:
    """`complete_pairs` keeps every pairing of `associate`, adds only pairs within the score's
    tolerance, stays one-to-one and never exceeds the largest assignment."""
    rng = np.random.default_rng(seed)
    # landmarks in close pairs (seen from the posture within a few tolerances of each other)
    base = rng.uniform(1, 9, (int(rng.integers(2, 8)), 2))
    lm = np.r_[base, base + rng.normal(0, 0.002, base.shape)]
    m = LandmarkMap.from_arrays(lm)
    pose = np.r_[rng.uniform(0, 10, 2), rng.uniform(-np.pi, np.pi)]
    al = predict_bearings(pose, m.positions) + rng.uniform(-2e-4, 2e-4, len(m))
    al = np.angle(np.exp(1j * np.r_[al, rng.uniform(-np.pi, np.pi, int(rng.integers(0, 3)))]))
    p = np.zeros(N_PARAMS)
    p[P_BOUND_ALPHA] = 3.5e-4
    p[P_SCORE_SLACK] = 1.0
    p[P_MAX_RANGE] = np.inf
    n, mm = len(al), len(m)
    assoc, owner, ores = np.empty(n, dtype=np.int64), np.empty(mm, dtype=np.int64), np.empty(mm)
    walls = np.ascontiguousarray(m.walls)
    k = associate(pose[0], pose[1], pose[2], 0.0, 0.0, True, m.positions, m.bound_radii, walls, al, p, assoc,
                  owner, ores)  # fmt: skip
    before = assoc.copy()
    added = complete_pairs(pose, m.positions, m.bound_radii, al, p, assoc, owner, ores)
    paired = assoc >= 0
    assert np.count_nonzero(paired) == k + added
    np.testing.assert_array_equal(assoc[before >= 0], before[before >= 0])
    assert len(set(assoc[paired].tolist())) == int(paired.sum())  # one landmark per bearing
    d = m.positions[assoc[paired]] - pose[:2]
    pred = np.arctan2(d[:, 1], d[:, 0]) - pose[2]
    e = np.array([bound_one(v[0], v[1], r, 3.5e-4, 0.0, 0.0) for v, r in zip(d, m.bound_radii[assoc[paired]],
                                                                            strict=True)])  # fmt: skip
    assert np.all(np.abs(np.angle(np.exp(1j * (al[paired] - pred)))) <= e + 1e-12)
    assert k + added <= _score(pose, al, m, 3.5e-4)
