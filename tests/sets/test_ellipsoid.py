"""`Ellipsoid` validation, its degenerate and unbounded forms (DESIGN.md: P symmetric positive definite)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.sets import Ellipsoid, EllipsoidKind, intersect_strip, minkowski_sum_bound


@pytest.mark.parametrize(
    "shape",
    [
        -np.eye(2),  # negative definite: `contains` said True, `mahalanobis2` −50 before
        np.diag([1.0, -1.0]),  # indefinite
        np.zeros((2, 2)),  # singular: a point needs `Ellipsoid.point`
        np.diag([1.0, 0.0]),  # flat: needs `Ellipsoid.degenerate`
    ],
)
def test_rejects_shapes_that_are_not_positive_definite(shape: np.ndarray) -> None:
    with pytest.raises(InputError, match="not positive definite"):
        Ellipsoid([0.0, 0.0], shape)


def test_rejects_non_symmetric_non_finite_and_mismatched_shapes() -> None:
    with pytest.raises(InputError, match="not symmetric"):
        Ellipsoid([0.0, 0.0], [[1.0, 0.5], [0.0, 1.0]])
    with pytest.raises(InputError, match="finite"):
        Ellipsoid([0.0, 0.0], [[np.nan, 0.0], [0.0, 1.0]])
    with pytest.raises(InputError, match="finite"):
        Ellipsoid([0.0, np.inf], np.eye(2))
    with pytest.raises(InputError, match=r"\(2, 2\)"):
        Ellipsoid([0.0, 0.0], np.eye(3))
    with pytest.raises(InputError, match="numeric"):
        Ellipsoid([0.0, 0.0], [[1.0, 0.0], [0.0]])  # ragged


def test_rounding_asymmetry_is_accepted_and_symmetrised() -> None:
    p = np.array([[2.0, 0.3], [0.3 + 1e-15, 1.0]])
    e = Ellipsoid([0.0, 0.0], p)
    assert e.kind == EllipsoidKind.PROPER
    np.testing.assert_array_equal(e.shape, e.shape.T)


def test_negative_definite_values_no_longer_reach_mahalanobis() -> None:
    e = Ellipsoid([0.0, 0.0], np.eye(2))
    assert float(e.mahalanobis2([5.0, 5.0])) == pytest.approx(50.0)
    assert not bool(e.contains([5.0, 5.0]))


def test_degenerate_and_point() -> None:
    flat = Ellipsoid.degenerate([1.0, 2.0], np.diag([4.0, 0.0]))
    assert flat.kind == EllipsoidKind.DEGENERATE
    assert not flat.is_valid()
    assert bool(flat.contains([2.5, 2.0]))
    assert not bool(flat.contains([1.0, 2.1]))  # off the flat set's line
    assert float(flat.mahalanobis2([3.0, 2.0])) == pytest.approx(1.0)
    assert flat.volume() == 0.0
    p = Ellipsoid.point([1.0, 2.0])
    assert bool(p.contains([1.0, 2.0]))
    assert not bool(p.contains([1.0, 2.001]))
    with pytest.raises(InputError, match="semi-definite"):
        Ellipsoid.degenerate([0.0, 0.0], np.diag([1.0, -1.0]))
    with pytest.raises(InputError):
        p.sample_boundary()
    with pytest.raises(InputError, match="positive definite"):
        intersect_strip(flat, [1.0, 0.0], 0.0)
    # a positive definite shape given to `degenerate` is a proper ellipsoid
    assert Ellipsoid.degenerate([0.0, 0.0], np.eye(2)).kind == EllipsoidKind.PROPER


def test_unbounded_contains_everything() -> None:
    u = Ellipsoid.unbounded([1.0, 2.0, 0.0])
    assert u.kind == EllipsoidKind.UNBOUNDED
    assert not u.bounded
    assert not u.is_valid()
    pts = np.array([[1e9, -1e9, 3.0], [0.0, 0.0, 0.0]])
    assert np.all(u.contains(pts))
    np.testing.assert_array_equal(u.mahalanobis2(pts), [0.0, 0.0])
    assert u.volume() == math.inf
    assert float(u.support([1.0, 0.0, 0.0])) == math.inf
    assert u.project([0, 1]).kind == EllipsoidKind.UNBOUNDED
    assert np.all(u.semi_axes()[0] == math.inf)
    a = Ellipsoid([0.0, 0.0, 0.0], np.eye(3))
    assert not minkowski_sum_bound(a, u).bounded
    with pytest.raises(InputError):
        Ellipsoid.unbounded([np.nan, 0.0])


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4))
def test_random_spd_accepted_and_its_negation_rejected(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n))
    p = a @ a.T + 0.1 * np.eye(n)
    e = Ellipsoid(np.zeros(n), p)
    assert e.is_valid()
    z = rng.normal(size=(5, n))
    np.testing.assert_allclose(e.mahalanobis2(z), np.einsum("ki,ij,kj->k", z, np.linalg.inv(p), z), rtol=1e-9)
    with pytest.raises(InputError):
        Ellipsoid(np.zeros(n), -p)
