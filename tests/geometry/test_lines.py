import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.geometry import (
    line_from_points,
    line_in_frame,
    line_in_frame_jacobian,
    line_to_points,
    line_to_world,
    normalize_line,
    position_along_line,
    project_points_on_line,
    ray_segment_intersection,
    segment_lengths,
    segment_overlap,
    signed_distance,
    transform_points,
    wrap_angle,
)
from loc2d.testing import assert_jacobian

coord = st.floats(min_value=-20, max_value=20, allow_nan=False)
point = st.tuples(coord, coord).map(np.array)
angle = st.floats(min_value=-np.pi, max_value=np.pi - 1e-9)


@given(point, point)
def test_line_from_points_contains_both(p: np.ndarray, q: np.ndarray) -> None:
    assume(np.linalg.norm(p - q) > 1e-3)
    r, psi = line_from_points(p, q)
    assert r >= 0
    assert -np.pi <= psi < np.pi
    d = signed_distance(np.stack([p, q]), r, psi)
    np.testing.assert_allclose(d, 0.0, atol=1e-9)


@given(st.floats(min_value=0, max_value=30), angle)
def test_normal_form_roundtrip_through_points(r: float, psi: float) -> None:
    seg = line_to_points(r, psi, -2.0, 3.0)
    r2, psi2 = line_from_points(seg[0], seg[1])
    assert abs(r2 - r) < 1e-9
    if r > 1e-6:
        assert abs(wrap_angle(psi2 - psi)) < 1e-9
    else:  # line through the origin: ψ defined up to π
        assert abs(np.sin(psi2 - psi)) < 1e-9
    assert abs(np.linalg.norm(seg[1] - seg[0]) - 5.0) < 1e-9


def test_normalize_line_flips_negative_r() -> None:
    r, psi = normalize_line(-2.0, 0.25)
    assert r == 2.0
    assert abs(psi - (0.25 - np.pi)) < 1e-12


def test_line_through_origin_is_defined() -> None:
    r, psi = line_from_points([-1.0, -1.0], [2.0, 2.0])
    assert r == pytest.approx(0.0, abs=1e-12)
    assert np.isfinite(psi)
    assert abs(np.cos(psi) + np.sin(psi)) < 1e-12  # normal ⟂ (1, 1)


def test_coincident_points_raise() -> None:
    with pytest.raises(InputError, match="coincide"):
        line_from_points([1.0, 1.0], [1.0, 1.0])


@given(st.floats(min_value=0, max_value=30), angle, point)
def test_projection_lies_on_line_and_is_orthogonal(r: float, psi: float, p: np.ndarray) -> None:
    proj = project_points_on_line(p[None], r, psi)[0]
    assert abs(signed_distance(proj[None], r, psi)[0]) < 1e-9
    # p - proj is along the normal
    n = np.array([np.cos(psi), np.sin(psi)])
    resid = p - proj
    assert abs(resid[0] * n[1] - resid[1] * n[0]) < 1e-9
    t = position_along_line(proj[None], psi)[0]
    foot = r * n
    expected = foot + t * np.array([-np.sin(psi), np.cos(psi)])
    np.testing.assert_allclose(expected, proj, atol=1e-9)


@given(st.floats(min_value=0.1, max_value=30), angle, coord, coord, angle)
def test_line_in_frame_matches_transformed_points(
    r: float, psi: float, x: float, y: float, th: float
) -> None:
    pose = np.array([x, y, th])
    seg_world = line_to_points(r, psi, -1.0, 1.0)
    rl, psil = line_in_frame(r, psi, pose)
    assume(rl > 1e-6)
    # points of the world line mapped into the frame satisfy the local line
    from loc2d.geometry import inverse_transform_points

    local = inverse_transform_points(pose, seg_world)
    np.testing.assert_allclose(signed_distance(local, rl, psil), 0.0, atol=1e-8)
    rw, psiw = line_to_world(rl, psil, pose)
    assert abs(rw - r) < 1e-8
    assert abs(wrap_angle(psiw - psi)) < 1e-8
    np.testing.assert_allclose(transform_points(pose, local), seg_world, atol=1e-8)


def test_line_in_frame_teslic_eq4_sign_flip() -> None:
    # world line y = 2 (r = 2, ψ = π/2); robot at y = 3 is beyond it: C = 2 − 3 < 0
    r, psi = line_in_frame(2.0, np.pi / 2, [0.0, 3.0, np.pi / 2])
    assert r == pytest.approx(1.0)
    # eq. (4) with the φ − π/2 of a scanner frame: α − φ + π (sign(C) = −1)
    assert wrap_angle(psi - (np.pi / 2 - np.pi / 2 + np.pi)) == pytest.approx(0.0, abs=1e-12)


def test_line_in_frame_jacobian_by_finite_differences() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        r = rng.uniform(0.5, 10)
        psi = rng.uniform(-np.pi, np.pi)
        pose = rng.uniform(-5, 5, 3)
        jac = line_in_frame_jacobian(r, psi, pose)

        def f(p: np.ndarray, r: float = r, psi: float = psi) -> np.ndarray:
            rl, pl = line_in_frame(r, psi, p)
            return np.array([rl, pl])

        c = r - pose[0] * np.cos(psi) - pose[1] * np.sin(psi)
        if abs(c) > 1e-3:
            assert_jacobian(f, jac, pose, angle_outputs=(1,))


def test_segment_overlap_cases() -> None:
    b = np.array([[0.0, 0.0], [4.0, 0.0]])
    assert segment_overlap(np.array([[1.0, 0.1], [3.0, 0.1]]), b) == pytest.approx(2.0)
    assert segment_overlap(np.array([[3.0, 0.0], [6.0, 0.0]]), b) == pytest.approx(1.0)
    assert segment_overlap(np.array([[5.0, 0.0], [6.0, 0.0]]), b) == 0.0
    assert segment_overlap(np.array([[6.0, 0.0], [-1.0, 0.0]]), b) == pytest.approx(4.0)
    # batched
    many = np.stack([np.array([[1.0, 0.0], [2.0, 0.0]])] * 3)
    assert segment_overlap(many, b).shape == (3,)
    np.testing.assert_allclose(segment_lengths(many), 1.0)


def test_ray_segment_intersection_grid() -> None:
    segs = np.array(
        [
            [[2.0, -1.0], [2.0, 1.0]],  # wall at x = 2
            [[-1.0, 3.0], [1.0, 3.0]],  # wall at y = 3
        ]
    )
    ang = np.array([0.0, np.pi / 2, np.pi, np.pi / 4])
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    t = ray_segment_intersection(np.zeros(2), dirs, segs)
    assert t.shape == (4, 2)
    assert t[0, 0] == pytest.approx(2.0)
    assert t[1, 1] == pytest.approx(3.0)
    assert np.isinf(t[2]).all()  # behind
    assert np.isinf(t[3, 0])  # passes above the wall's end (hits x = 2 at y = 2)
    assert np.isinf(t[0, 1])  # parallel


@given(st.floats(min_value=-np.pi, max_value=np.pi), st.floats(min_value=0.5, max_value=10))
def test_ray_hits_are_on_segment(a: float, dist: float) -> None:
    # a long segment perpendicular to the ray at distance dist
    d = np.array([np.cos(a), np.sin(a)])
    n = np.array([-d[1], d[0]])
    seg = np.stack([dist * d - 5 * n, dist * d + 5 * n])[None]
    t = ray_segment_intersection(np.zeros(2), d[None], seg)
    assert t[0, 0] == pytest.approx(dist, rel=1e-9)
