"""Free-space carving of built line maps (`loc2d.maps.carving`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.maps._carving_kernel import carve_counts
from loc2d.maps.carving import CarveConfig, beams_from_scans, carve_map
from loc2d.maps.linemap import LineMap
from loc2d.sensors.lrf import LaserScanner, cast_ranges

ROOM = np.array(
    [[[0, 0], [10, 0]], [[10, 0], [10, 6]], [[10, 6], [0, 6]], [[0, 6], [0, 0]]], dtype=np.float64
)


def _scans(walls: np.ndarray, rng: np.random.Generator, n: int = 40, noise: float = 0.01):
    """Scans cast from the true ``walls`` at random poses inside the room, with range noise."""
    sc = LaserScanner(-math.pi / 2, math.pi, math.radians(1.0), 30.0, np.zeros(3))
    poses = np.c_[rng.uniform(1, 9, n), rng.uniform(1, 5, n), rng.uniform(-math.pi, math.pi, n)]
    z = cast_ranges(sc, walls, poses)
    z = z + noise * rng.standard_normal(z.shape)
    return poses, list(z), [sc.angles] * n


def _slow_counts(seg, n_bins, org, hdg, z, p):
    hits = np.zeros((len(seg), max(1, int(n_bins.max()))))
    cross = np.zeros_like(hits)
    for k in range(len(z)):
        u = np.array([math.cos(hdg[k]), math.sin(hdg[k])])
        for i, s in enumerate(seg):
            d = s[2:] - s[:2]
            a = np.array([[u[0], -d[0]], [u[1], -d[1]]])
            if abs(np.linalg.det(a)) < 1e-12:
                continue
            lam, t = np.linalg.solve(a, s[:2] - org[k])
            if not (0 <= t <= 1 and lam > 0):
                continue
            j = min(int(t * n_bins[i]), n_bins[i] - 1)
            if abs(lam - z[k]) <= p[0] + p[1] * z[k]:
                hits[i, j] += 1
            elif lam < z[k] - (p[2] + p[3] * z[k]):
                cross[i, j] += 1
    return hits, cross


def test_counts_match_a_direct_solve() -> None:
    rng = np.random.default_rng(3)
    seg = rng.uniform(0, 5, (12, 4))
    n_bins = rng.integers(1, 6, 12)
    org = rng.uniform(0, 5, (300, 2))
    hdg = rng.uniform(-math.pi, math.pi, 300)
    z = rng.uniform(0.2, 6, 300)
    p = np.array([0.1, 0.01, 0.15, 0.02])
    hits, cross = carve_counts(seg, n_bins, org, hdg, z, p)
    h_ref, c_ref = _slow_counts(seg, n_bins, org, hdg, z, p)
    np.testing.assert_array_equal(hits, h_ref)
    np.testing.assert_array_equal(cross, c_ref)
    assert hits.sum() + cross.sum() > 0


def test_carving_removes_a_transient_line_and_a_shifted_copy_and_keeps_the_walls() -> None:
    rng = np.random.default_rng(0)
    poses, z, a = _scans(ROOM, rng)
    transient = np.array([[[3, 2.5], [6, 2.5]]])  # a person's line, not in the scans
    copy = np.array([[[2, 5.7], [8, 5.7]]])  # the top wall mapped again 0.3 m inside
    mapped = LineMap.from_segments(np.concatenate([ROOM, transient, copy]), support=np.full(6, 5))
    res = carve_map(mapped, *beams_from_scans(poses, z, a))
    kept = res.line_map
    lengths = kept.lengths
    assert res.cut[4, :30].all()
    assert res.cut[5, :60].all()
    assert not res.cut[:4].any()
    assert len(kept) == 4
    np.testing.assert_allclose(np.sort(lengths), np.sort(mapped.lengths[:4]))
    assert res.removed_m == pytest.approx(3.0 + 6.0)


def test_carving_trims_a_wall_that_runs_across_a_doorway() -> None:
    rng = np.random.default_rng(1)
    # the true right wall has a 1.2 m doorway (y 2.4–3.6) into a far room; the map closes it
    doorway = [[[10, 0], [10, 2.4]], [[10, 3.6], [10, 6]], [[14, -2], [14, 8]]]
    walls = np.concatenate([ROOM[[0, 2, 3]], doorway])
    poses, z, a = _scans(walls, rng, n=60)
    res = carve_map(LineMap.from_segments(ROOM, support=np.full(4, 5)), *beams_from_scans(poses, z, a))
    right = [s for s in res.line_map.segments if abs(s[0, 0] - 10) < 1e-9 and abs(s[1, 0] - 10) < 1e-9]
    assert len(right) == 2
    gap_lo = min(max(s[0, 1], s[1, 1]) for s in right)
    gap_hi = max(min(s[0, 1], s[1, 1]) for s in right)
    assert 2.3 <= gap_lo <= 2.5
    assert 3.5 <= gap_hi <= 3.7
    assert res.removed_m == pytest.approx(1.2, abs=0.21)


def test_disabled_carving_changes_nothing_and_bad_input_is_named() -> None:
    rng = np.random.default_rng(2)
    poses, z, a = _scans(ROOM, rng, n=5)
    mapped = LineMap.from_segments(np.concatenate([ROOM, [[[3, 2.5], [6, 2.5]]]]), support=np.full(5, 5))
    res = carve_map(mapped, *beams_from_scans(poses, z, a), CarveConfig(enabled=False))
    np.testing.assert_array_equal(res.line_map.segments, mapped.segments)
    assert res.crossings[4].sum() > 0
    with pytest.raises(InputError, match="bin_m"):
        CarveConfig(bin_m=0.0)
    with pytest.raises(InputError, match="max_crossing_share"):
        CarveConfig(max_crossing_share=1.0)
    with pytest.raises(InputError, match="2 poses but 1 scans"):
        beams_from_scans(np.zeros((2, 3)), [np.ones(3)], [np.zeros(3), np.zeros(3)])
