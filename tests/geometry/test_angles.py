import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from loc2d.geometry import angle_diff, wrap_angle

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@given(finite)
def test_wrap_angle_range_and_equivalence(a: float) -> None:
    w = float(wrap_angle(a))
    assert -np.pi <= w < np.pi
    # same angle modulo 2π
    assert abs(np.sin(w) - np.sin(a)) < 1e-6
    assert abs(np.cos(w) - np.cos(a)) < 1e-6


def test_wrap_angle_half_open_interval() -> None:
    assert wrap_angle(np.pi) == -np.pi
    assert wrap_angle(-np.pi) == -np.pi
    assert wrap_angle(3 * np.pi) == -np.pi
    # tiny negative numbers must not round to +π
    assert wrap_angle(-1e-17) < np.pi
    assert wrap_angle(-1e-300) <= 0.0


def test_wrap_angle_batched_and_nan() -> None:
    a = np.array([[0.0, 2 * np.pi + 0.1], [np.nan, -7.0]])
    w = wrap_angle(a)
    assert w.shape == (2, 2)
    assert np.isnan(w[1, 0])
    np.testing.assert_allclose(w[0], [0.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(w[1, 1], -7.0 + 2 * np.pi)


@given(finite, finite)
def test_angle_diff_is_smallest_rotation(a: float, b: float) -> None:
    d = float(angle_diff(a, b))
    assert -np.pi <= d < np.pi
    assert abs(np.cos(b + d) - np.cos(a)) < 1e-6
    assert abs(np.sin(b + d) - np.sin(a)) < 1e-6
