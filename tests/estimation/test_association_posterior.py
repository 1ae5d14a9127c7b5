"""Indexed initialisation: the posterior test against rivals explaining fewer bearings
(`posterior_risk`, `bearing_odds`), the extension of unpaired bearings (`extend`), and failure on
scans no method can decide (periodic maps)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation._association_evidence import bearing_odds, global_coincidences, posterior_risk
from loc2d.estimation._association_extend import extend
from loc2d.estimation._association_index import Hypothesis, IndexConfig, IndexSearch, leaf_check, search_index
from loc2d.estimation._landmark_index import build_index, twin_share
from loc2d.estimation.association import InitConfig, InitFailure, Initialization, initialize_pose
from loc2d.estimation.bearings import predict_bearings
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.landmarks import LandmarkMap
from loc2d.sensors.goniometer import Goniometer, simulate_static_scan
from loc2d.sets.ellipsoid import Ellipsoid

RATES = (0.1, 0.05)


def _hyp(k: int, unseen: int, n: int = 8, bound: float = 0.005) -> Hypothesis:
    assoc = np.full(n, -1, dtype=np.int64)
    assoc[:k] = np.arange(k)
    return Hypothesis(np.zeros(3), assoc, k, unseen, k + unseen, bound)


def _random_map(n: int, seed: int) -> LandmarkMap:
    rng = np.random.default_rng(seed)
    w = math.sqrt(n / 0.28)
    return LandmarkMap.from_arrays(rng.uniform(0.0, w, (n, 2)))


def _prior(m: LandmarkMap) -> Ellipsoid:
    lo, hi = m.bounds
    half = 0.5 * (hi - lo) * math.sqrt(2.0) + 0.5
    shape = np.diag([2 * half[0] ** 2, 2 * half[1] ** 2, (2 * np.pi) ** 2])
    return Ellipsoid(np.r_[0.5 * (lo + hi), 0.0], shape)


def test_bearing_odds_reference_value() -> None:
    # W = (1 - p_miss) 2π / (2 slack ē λ), λ = false_rate · k
    w = bearing_odds(_hyp(6, 0, bound=0.005), RATES, 2.0)
    assert w == pytest.approx(0.9 * 2 * math.pi / (2 * 2.0 * 0.005 * 0.05 * 6), rel=1e-12)
    # tighter bounds, fewer false bearings: one more explained bearing is stronger evidence
    assert bearing_odds(_hyp(6, 0, bound=0.002), RATES, 2.0) > w
    assert bearing_odds(_hyp(6, 0, bound=0.005), (0.1, 0.01), 2.0) > w
    assert bearing_odds(_hyp(6, 0, bound=0.005), (0.5, 0.05), 2.0) < w


def test_posterior_risk_weighs_each_rival_by_its_likelihood_ratio() -> None:
    index = build_index(_random_map(100, 1), 4.0)
    best = _hyp(7, 1)
    out = IndexSearch(triple_postures=50.0, margin=1)
    w = bearing_odds(best, RATES, 2.0)
    base = posterior_risk(out, best, [], RATES, 2.0, index)
    assert 0.0 < base < math.inf
    one = posterior_risk(out, best, [_hyp(6, 1)], RATES, 2.0, index) - base
    assert one == pytest.approx(1.0 / w, rel=1e-9)  # one bearing fewer, as many unseen
    more_unseen = posterior_risk(out, best, [_hyp(6, 3)], RATES, 2.0, index) - base
    assert more_unseen == pytest.approx(RATES[0] ** 2 / w, rel=1e-9)  # each unseen landmark: p_miss
    fewer_unseen = posterior_risk(out, best, [_hyp(6, 0)], RATES, 2.0, index) - base
    assert fewer_unseen == pytest.approx(1.0 / (RATES[0] * w), rel=1e-9)
    two_down = posterior_risk(out, best, [_hyp(5, 1)], RATES, 2.0, index) - base
    assert two_down == pytest.approx(1.0 / w**2, rel=1e-9)


def test_posterior_risk_counts_the_levels_not_enumerated() -> None:
    index = build_index(_random_map(100, 2), 4.0)
    best = _hyp(7, 1)
    w = bearing_odds(best, RATES, 2.0)
    counts, freq = np.unique(index.visible_counts, return_counts=True)

    def level(j: int, t: float) -> float:  # the expected chance term of level k - j, by hand
        k2 = best.k - j
        return sum(
            f / freq.sum() * global_coincidences(t, 8, k2, int(v), best.mean_bound, 2.0)
            * RATES[0] ** (int(v) - k2 - best.unseen) * w ** (-j)
            for v, f in zip(counts, freq, strict=True) if v >= k2
        )

    complete = IndexSearch(triple_postures=50.0, margin=0)
    want = sum(level(j, 50.0) for j in range(1, best.k - 2))
    assert posterior_risk(complete, best, [], RATES, 2.0, index) == pytest.approx(want, rel=1e-9)
    # a margin of one: level k - 1 was enumerated (its rivals count one by one)
    wider = IndexSearch(triple_postures=50.0, margin=1)
    want = sum(level(j, 50.0) for j in range(2, best.k - 2))
    assert posterior_risk(wider, best, [], RATES, 2.0, index) == pytest.approx(want, rel=1e-9)
    # ... unless a full buffer may have dropped a posture of that level
    def risk(out: IndexSearch) -> float:
        return posterior_risk(out, best, [], RATES, 2.0, index)

    assert risk(IndexSearch(triple_postures=50.0, margin=1, dropped_k=6)) > risk(wider)
    # more postures tried by chance: more risk
    assert risk(IndexSearch(triple_postures=5000.0, margin=0)) > risk(complete)


def test_extend_restores_the_pairings_removed_from_a_true_hypothesis() -> None:
    m = _random_map(100, 3)
    prior = _prior(m)
    rng = np.random.default_rng(4)
    done = 0
    for _ in range(40):
        pose = np.r_[rng.uniform(4.0, 15.0, 2), rng.uniform(-np.pi, np.pi)]
        d = np.hypot(*(m.positions - pose[:2]).T)
        ids = np.flatnonzero(d <= 4.0)
        if ids.size < 7:
            continue
        al = wrap_angle(predict_bearings(pose, m.positions[ids]))
        o = np.argsort(al)
        al, ids = np.ascontiguousarray(al[o]), ids[o]
        cfg = InitConfig()
        out = search_index(al, m, prior, 1e-4, 4.0, cfg)
        full = [h for h in out.hypotheses if h.k == ids.size and np.array_equal(h.assoc, ids)]
        if not full:
            continue
        check = leaf_check(al, m, prior, 1e-4, 4.0, cfg)
        cut = full[0].assoc.copy()
        cut[[1, 4]] = -1
        start = check(full[0].pose, cut)
        assert start is not None
        assert start.k == ids.size - 2
        grown = extend([start], al, m, 4.01, 1e-4, 2.0, check)
        assert any(np.array_equal(h.assoc, ids) for h in grown)
        assert all(h.k > start.k for h in grown)
        done += 1
        if done == 3:
            break
    assert done == 3


def _lattice(step: float = 1.9, side: int = 16) -> np.ndarray:
    return np.stack(np.meshgrid(np.arange(side) * step, np.arange(side) * step), axis=-1).reshape(-1, 2)


def test_twin_share_tells_periodic_maps_from_random_ones() -> None:
    rng = np.random.default_rng(7)
    lat = _lattice()
    assert twin_share(lat, 0.04) == 1.0
    assert twin_share(lat + rng.uniform(-0.005, 0.005, lat.shape), 0.04) == 1.0
    assert twin_share(lat + rng.uniform(-0.3, 0.3, lat.shape), 0.04) == 0.0  # the warehouse's jitter
    for n in (100, 1000):
        assert twin_share(_random_map(n, n).positions, 0.04) == 0.0
    # one repeated cluster: its landmarks (and only they) have twins
    cluster = rng.uniform(0.0, 2.0, (8, 2))
    far = np.array([[40.0, 40.0], [60.0, 40.0]])
    pts = np.concatenate([_random_map(200, 8).positions, cluster + far[0], cluster + far[1]])
    assert 0.0 < twin_share(pts, 0.04) < 0.2
    assert build_index(LandmarkMap.from_arrays(lat), 4.0).twin_share == 1.0


def test_periodic_map_is_reported_ambiguous_never_a_pose() -> None:
    # a square lattice (≈ 0.28 /m²): every interior posture has exact twins one period away
    m = LandmarkMap.from_arrays(_lattice())
    prior = _prior(m)
    rng = np.random.default_rng(6)
    for p_miss, false_rate in ((0.0, 0.0), (0.1, 0.05)):
        gonio = Goniometer(max_range=4.0, p_miss=p_miss, false_rate=false_rate)
        for _ in range(4):
            pose = np.r_[rng.uniform(10.0, 18.0, 2), rng.uniform(-np.pi, np.pi)]
            scan = simulate_static_scan(gonio, m.perturbed(rng), pose, rng=rng)
            res = initialize_pose(scan.bearings, m, prior, gonio.bound_alpha, max_range=4.0, method="index")
            assert isinstance(res, InitFailure), "a lattice cannot tell its cells apart"
            assert not isinstance(res, Initialization)


@pytest.mark.parametrize(
    ("field", "value"),
    [("miss_rate", 1.0), ("miss_rate", -0.1), ("false_rate", 0.0), ("risk", 0.0), ("widen", -1),
     ("max_twin_share", -1)],
)
def test_index_config_rejects_bad_sensor_model(field: str, value: float) -> None:
    with pytest.raises(InputError, match="init index"):
        IndexConfig(**{field: value})
