"""A sensor mounted at an offset (`loc2d.geometry.sensor_offset`): poses and conjugated increments."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import compose_poses
from loc2d.geometry.sensor_offset import from_sensor, sensor_increment_jacobian, sensor_increments, to_sensor
from loc2d.testing import assert_jacobian


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(-0.5, 0.5),
    st.floats(-0.5, 0.5),
    st.floats(-1.5, 1.5),
    st.floats(-0.3, 0.3),
    st.floats(-0.3, 0.3),
)
def test_sensor_increments_move_the_sensor_pose(
    x: float, y: float, th: float, ux: float, uy: float, uth: float, ox: float, oy: float
) -> None:
    off = np.array([ox, oy])
    p = np.array([[x, y, th]])
    u = np.array([[ux, uy, uth]])
    q = np.diag([0.01, 0.02, 0.03])[None]
    b = np.array([[0.1, 0.2, 0.3]])
    out = sensor_increments(u, q, b, off)
    # the sensor pose moves by u_c exactly when the robot moves by u
    after = compose_poses(p, u)
    np.testing.assert_allclose(
        compose_poses(to_sensor(p, off), out.increments)[0, :2], to_sensor(after, off)[0, :2], atol=1e-12
    )
    assert float(wrap_angle(out.increments[0, 2] - uth)) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(from_sensor(to_sensor(p, off), off), p, atol=1e-12)
    # covariance J Q Jᵀ with J checked by finite differences; the box contains the linearised error box
    jac = sensor_increment_jacobian(u, off)[0]
    assert_jacobian(
        lambda v: sensor_increments(v[None], q, b, off).increments[0],
        jac,
        u[0],
        atol=1e-6,
        angle_outputs=(2,),
    )
    np.testing.assert_allclose(out.covariances[0], jac @ q[0] @ jac.T, atol=1e-12)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * b[0]
    assert np.all(np.abs(corners @ jac.T) <= out.bounds[0] + 1e-9)


def test_zero_offset_is_the_identity_and_bad_offsets_are_rejected() -> None:
    u = np.array([[0.3, -0.1, 0.4]])
    out = sensor_increments(u, np.eye(3)[None], np.ones((1, 3)), (0.0, 0.0))
    np.testing.assert_allclose(out.increments, u, atol=1e-15)
    np.testing.assert_allclose(out.covariances[0], np.eye(3))
    with pytest.raises(InputError, match="offset"):
        to_sensor(u, (0.1, math.nan))
    with pytest.raises(InputError, match="offset"):
        to_sensor(u, (0.1,))
    with pytest.raises(InputError, match="covariances"):
        sensor_increments(u, np.eye(3), np.ones((1, 3)), (0.1, 0.0))
