import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from loc2d.errors import InputError
from loc2d.geometry import (
    compose_poses,
    compose_poses_jacobians,
    inverse_pose,
    inverse_transform_points,
    polar_to_points,
    relative_pose,
    rotation_matrix,
    transform_points,
    wrap_angle,
)
from loc2d.testing import assert_jacobian

coord = st.floats(min_value=-50, max_value=50, allow_nan=False)
pose_st = st.tuples(coord, coord, st.floats(min_value=-np.pi, max_value=np.pi - 1e-9)).map(np.array)


def _close_pose(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(a[..., :2], b[..., :2], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(a[..., 2] - b[..., 2]), 0.0, atol=1e-9)


@given(pose_st, pose_st, pose_st)
def test_compose_is_associative(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> None:
    _close_pose(compose_poses(compose_poses(a, b), c), compose_poses(a, compose_poses(b, c)))


@given(pose_st)
def test_inverse_gives_identity(a: np.ndarray) -> None:
    _close_pose(compose_poses(a, inverse_pose(a)), np.zeros(3))
    _close_pose(compose_poses(inverse_pose(a), a), np.zeros(3))


@given(pose_st, pose_st)
def test_relative_pose_roundtrip(a: np.ndarray, b: np.ndarray) -> None:
    _close_pose(compose_poses(a, relative_pose(a, b)), b)


@given(pose_st, arrays(np.float64, (5, 2), elements=coord))
def test_transform_points_roundtrip_and_matches_compose(pose: np.ndarray, pts: np.ndarray) -> None:
    world = transform_points(pose, pts)
    np.testing.assert_allclose(inverse_transform_points(pose, world), pts, atol=1e-9)
    as_poses = np.concatenate([pts, np.zeros((5, 1))], axis=1)
    np.testing.assert_allclose(compose_poses(pose, as_poses)[:, :2], world, atol=1e-9)
    # rigid: distances preserved
    d0 = np.linalg.norm(pts[0] - pts[1])
    d1 = np.linalg.norm(world[0] - world[1])
    assert abs(d0 - d1) < 1e-9


def test_batched_compose_broadcasts() -> None:
    a = np.array([[1.0, 2.0, 0.5], [0.0, 0.0, np.pi / 2]])
    b = np.array([1.0, 0.0, 0.0])
    out = compose_poses(a, b)
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out[1], [0.0, 1.0, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(out[0, :2], [1 + np.cos(0.5), 2 + np.sin(0.5)])


def test_compose_jacobians_by_finite_differences() -> None:
    rng = np.random.default_rng(1)
    for _ in range(10):
        a = rng.uniform(-3, 3, 3)
        b = rng.uniform(-3, 3, 3)
        ja, jb = compose_poses_jacobians(a, b)
        assert_jacobian(lambda x, b=b: compose_poses(x, b), ja, a, angle_outputs=(2,))
        assert_jacobian(lambda x, a=a: compose_poses(a, x), jb, b, angle_outputs=(2,))


def test_rotation_matrix_is_orthonormal() -> None:
    r = rotation_matrix(np.linspace(-4, 4, 9))
    eye = np.einsum("kij,kil->kjl", r, r)
    np.testing.assert_allclose(eye, np.broadcast_to(np.eye(2), eye.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0)


def test_polar_to_points_eq9() -> None:
    pts = polar_to_points([2.0, 1.0], [np.pi / 2, 0.0])
    np.testing.assert_allclose(pts, [[0.0, 2.0], [1.0, 0.0]], atol=1e-12)


def test_bad_shapes_raise_input_error() -> None:
    with pytest.raises(InputError, match=r"\(\.\.\., 3\)"):
        compose_poses([1.0, 2.0], [0.0, 0.0, 0.0])
    with pytest.raises(InputError):
        transform_points([0.0, 0.0, 0.0], [1.0, 2.0, 3.0])
