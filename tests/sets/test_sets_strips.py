"""Ellipsoid ∩ strip (Hanebeck & Schmidt eqs. (21)–(30)): containment, minimal λ, the four cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from loc2d.errors import InputError
from loc2d.sets import (
    Ellipsoid,
    FusionCase,
    Strip,
    consistency_measure,
    fusion_case,
    intersect_strip,
    logistic_weight,
)


def _random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return a @ a.T + 0.05 * np.eye(n)


def _interior_samples(rng: np.random.Generator, e: Ellipsoid, k: int) -> np.ndarray:
    u = rng.normal(size=(k, e.dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u *= rng.uniform(size=(k, 1)) ** (1.0 / e.dim)
    return e.center + u @ np.linalg.cholesky(e.shape).T


def _shape_at(e: Ellipsoid, a: np.ndarray, b: float, lam: float) -> np.ndarray:
    """Eq. (24) evaluated directly."""
    p = e.shape
    g = a @ p @ a
    eps = b - a @ e.center
    c0 = p - lam * np.outer(p @ a, p @ a) / (1 + lam * g)
    return (1 + lam - lam * eps**2 / (1 + lam * g)) * c0


def test_unit_disc_and_strip_area_ratio_0_5724() -> None:
    # DESIGN.md (notes on eq. (26)): unit disc ∩ |x| ≤ 0.3, minimum-area bounding ellipse → area ratio 0.5724
    disc = Ellipsoid([0.0, 0.0], np.eye(2))
    out = intersect_strip(disc, [1 / 0.3, 0.0], 0.0)
    assert out.case == FusionCase.CONSISTENT
    assert out.volume() / disc.volume() == pytest.approx(0.5724, abs=5e-5)
    np.testing.assert_allclose(out.shape, np.diag([0.18, 1.82]), atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.sampled_from([2, 3]),
    criterion=st.sampled_from(["volume", "projection"]),
    weighting=st.sampled_from(["none", "logistic"]),
    clip=st.booleans(),
)
def test_bound_contains_sampled_intersection(
    seed: int, n: int, criterion: str, weighting: str, clip: bool
) -> None:
    rng = np.random.default_rng(seed)
    e = Ellipsoid(rng.normal(size=n), _random_spd(rng, n))
    a = rng.normal(size=n) * rng.uniform(0.5, 4.0)
    b = float(a @ e.center + rng.uniform(-1.5, 1.5) * math.sqrt(a @ e.shape @ a))
    out = intersect_strip(
        e,
        a,
        b,
        criterion=criterion,
        axes=(0, 1),
        weighting=weighting,
        clip=clip,  # type: ignore[arg-type]
    )
    pts = _interior_samples(rng, e, 4000)
    inside = pts[np.abs(pts @ a - b) <= 1.0]
    if out:
        assert np.all(out.contains(inside, tol=1e-8))
        if criterion == "volume":
            assert out.volume() <= e.volume() * (1 + 1e-9)
        else:  # minimal shadow on (x, y): the projection shrinks, the full volume may grow (§4.3)
            assert out.ellipsoid.project([0, 1]).volume() <= e.project([0, 1]).volume() * (1 + 1e-9)
    else:
        assert inside.shape[0] == 0


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.sampled_from([2, 3, 4]))
def test_volume_lambda_is_minimal_against_numeric_search(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    e = Ellipsoid(rng.normal(size=n), _random_spd(rng, n))
    a = rng.normal(size=n) * rng.uniform(1.0, 4.0)
    b = float(a @ e.center + rng.uniform(-0.9, 0.9) * math.sqrt(a @ e.shape @ a))
    out = intersect_strip(e, a, b)
    if out.case not in (FusionCase.CONSISTENT, FusionCase.PARTIAL) or out.lam_opt == 0.0:
        return
    f = lambda lam: np.linalg.slogdet(_shape_at(e, a, b, lam))[1]  # noqa: E731
    res = minimize_scalar(f, bounds=(0.0, 50 * out.lam_opt + 10), method="bounded", options={"xatol": 1e-12})
    assert f(out.lam) <= res.fun + 1e-9
    np.testing.assert_allclose(out.shape, _shape_at(e, a, b, out.lam), rtol=1e-9, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_projection_lambda_is_minimal_against_numeric_search(seed: int) -> None:
    rng = np.random.default_rng(seed)
    e = Ellipsoid(rng.normal(size=3), _random_spd(rng, 3))
    a = rng.normal(size=3) * rng.uniform(1.0, 4.0)
    b = float(a @ e.center + rng.uniform(-0.9, 0.9) * math.sqrt(a @ e.shape @ a))
    out = intersect_strip(e, a, b, criterion="projection", axes=(0, 1))
    if out.case not in (FusionCase.CONSISTENT, FusionCase.PARTIAL) or out.lam_opt == 0.0:
        return
    f = lambda lam: np.linalg.slogdet(_shape_at(e, a, b, lam)[:2, :2])[1]  # noqa: E731
    res = minimize_scalar(f, bounds=(0.0, 50 * out.lam_opt + 10), method="bounded", options={"xatol": 1e-12})
    assert f(out.lam) <= res.fun + 1e-8
    # the projection criterion never gives a larger xy shadow than the volume criterion
    vol = intersect_strip(e, a, b)
    assert np.linalg.det(out.shape[:2, :2]) <= np.linalg.det(vol.shape[:2, :2]) * (1 + 1e-9)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), lam_scale=st.sampled_from([0.3, 1.0, 3.0]))
def test_bound_lies_in_the_union_eq_25(seed: int, lam_scale: float) -> None:
    """Eq. (25): Ω^M ∩ Ω^P ⊂ Ω^E ⊂ Ω^M ∪ Ω^P for every λ ≥ 0."""
    rng = np.random.default_rng(seed)
    e = Ellipsoid(rng.normal(size=3), _random_spd(rng, 3))
    a = rng.normal(size=3) * 2.0
    b = float(a @ e.center + rng.uniform(-0.9, 0.9) * math.sqrt(a @ e.shape @ a))
    opt = intersect_strip(e, a, b)
    out = intersect_strip(e, a, b, lam=max(opt.lam_opt, 0.1) * lam_scale)
    pts = _interior_samples(rng, out.ellipsoid, 3000)
    in_union = e.contains(pts, tol=1e-9) | (np.abs(pts @ a - b) <= 1.0 + 1e-9)
    assert np.all(in_union)


def test_four_cases_of_fig_1_1() -> None:
    disc = Ellipsoid([0.0, 0.0], np.eye(2))
    # (a) the strip |x| ≤ 2 contains the disc: no uncertainty reduction, λ = 0, set unchanged
    a = intersect_strip(disc, [0.5, 0.0], 0.0)
    assert a.case == FusionCase.NO_REDUCTION
    assert fusion_case(disc, [0.5, 0.0], 0.0) == a.case
    assert a.lam == 0.0
    assert np.array_equal(a.shape, disc.shape)
    assert bool(a)
    # (b) both planes x = ±0.3 cut the disc
    b = intersect_strip(disc, [1 / 0.3, 0.0], 0.0)
    assert b.case == FusionCase.CONSISTENT
    assert b.volume() < disc.volume()
    # (c) only the plane x = 0.5 cuts it (strip 0.5 ≤ x ≤ 1.5)
    c = intersect_strip(disc, [1.0, 0.0], 1.0)
    assert c.case == FusionCase.PARTIAL
    assert c.volume() < disc.volume()
    assert c.center[0] > 0.0
    # (d) strip 2 ≤ x ≤ 3 misses the disc: falsy with a reason, input returned
    d = intersect_strip(disc, [2.0, 0.0], 5.0)
    assert d.case == FusionCase.INCONSISTENT
    assert not d
    assert "inconsistent" in d.reason
    assert d.ellipsoid is disc


def test_consistency_measure_eq_29() -> None:
    disc = Ellipsoid([0.0, 0.0], np.eye(2))
    # W_E = 0.6, W_P = 2, W_M = 0.6
    assert consistency_measure(disc, [1 / 0.3, 0.0], 0.0) == pytest.approx(0.6 / math.sqrt(1.2))
    # partial: W_E = 0.5, W_P = 2, W_M = 1
    assert consistency_measure(disc, [2.0, 0.0], 2.0) == pytest.approx(0.5 / math.sqrt(2.0))
    assert consistency_measure(disc, [2.0, 0.0], 5.0) == 0.0
    # identical widths and centred: CM = 1
    assert consistency_measure(disc, [1.0, 0.0], 0.0) == pytest.approx(1.0)


def test_logistic_weighting_eq_30() -> None:
    assert logistic_weight(0.5) == pytest.approx(0.5)  # M = 0.5 is the midpoint
    w = logistic_weight(np.linspace(0, 1, 11))
    assert np.all(np.diff(w) > 0)
    assert w[0] < 0.01
    assert w[-1] > 0.99
    disc = Ellipsoid([0.0, 0.0], np.eye(2))
    plain = intersect_strip(disc, [1.0, 0.0], 1.0)
    robust = intersect_strip(disc, [1.0, 0.0], 1.0, weighting="logistic")
    cm = consistency_measure(disc, [1.0, 0.0], 1.0)
    assert robust.lam == pytest.approx(plain.lam_opt * float(logistic_weight(cm)))
    # the weighted set leans towards the prediction: larger than the common scheme's (Fig. 2)
    assert plain.volume() < robust.volume() < disc.volume()


def test_clip_is_tighter_and_valid() -> None:
    disc = Ellipsoid([0.0, 0.0], np.eye(2))
    loose = intersect_strip(disc, [0.8, 0.0], 1.0)  # strip 0 ≤ x ≤ 2.5, partial
    tight = intersect_strip(disc, [0.8, 0.0], 1.0, clip=True)
    assert tight.volume() < loose.volume()
    assert tight.contains([[1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [0.5, 0.8]]).all()


def test_strip_plane_forms_round_trip() -> None:
    s = Strip.from_bound([0.3, -0.4, 2.0], 1.7, 0.05)
    n, t1, t2 = s.planes()
    assert np.linalg.norm(n) == pytest.approx(1.0)
    back = Strip.from_planes(n, t1, t2)
    np.testing.assert_allclose(back.normal, s.normal)
    assert back.offset == pytest.approx(s.offset)
    z = np.array([[0.0, 0.0, 1.7 / 2.0], [10.0, 0.0, 0.0]])
    np.testing.assert_array_equal(s.contains(z), [True, False])
    assert s.width() == pytest.approx(2 * 0.05 / np.linalg.norm([0.3, -0.4, 2.0]))


def test_bad_input() -> None:
    e = Ellipsoid(np.zeros(3), np.eye(3))
    with pytest.raises(InputError):
        intersect_strip(e, [1.0, 0.0], 0.0)
    with pytest.raises(InputError):
        intersect_strip(e, [np.nan, 0.0, 0.0], 0.0)
    with pytest.raises(InputError):
        intersect_strip(e, [0.0, 0.0, 0.0], 0.0)
    with pytest.raises(InputError):
        intersect_strip(e, [1.0, 0.0, 0.0], 0.0, criterion="projection")
    with pytest.raises(InputError):
        intersect_strip(e, [1.0, 0.0, 0.0], 0.0, lam=-1.0)
    with pytest.raises(InputError):
        intersect_strip(Ellipsoid.degenerate(np.zeros(2), np.diag([1.0, 0.0])), [1.0, 0.0], 0.0)
    with pytest.raises(InputError):
        Strip.from_bound([1.0, 0.0], 0.0, 0.0)


def test_projection_onto_full_space_reduces_to_eq_26() -> None:
    """With the subspace = the whole space, H = G and L = n: the cubic (27) has the root of (26)."""
    rng = np.random.default_rng(11)
    for _ in range(20):
        e = Ellipsoid(rng.normal(size=3), _random_spd(rng, 3))
        a = rng.normal(size=3) * 3.0
        b = float(a @ e.center + rng.uniform(-0.8, 0.8) * math.sqrt(a @ e.shape @ a))
        full = intersect_strip(e, a, b, criterion="projection", axes=(0, 1, 2))
        vol = intersect_strip(e, a, b)
        assert full.lam_opt == pytest.approx(vol.lam_opt, rel=1e-9, abs=1e-12)


def test_small_solver_matches_numpy() -> None:
    from loc2d._kernels.linalg import solve_small

    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 5):
        a = rng.normal(size=(n, n)) + n * np.eye(n)
        b = rng.normal(size=(n, 2))
        x, ok = solve_small(a, b)
        assert ok
        np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-10, atol=1e-12)
    _, ok = solve_small(np.zeros((2, 2)), np.ones((2, 1)))
    assert not ok
