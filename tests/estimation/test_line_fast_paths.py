"""The fast paths of the line pipeline give bit for bit what the reference paths give.

Each compiled or scalar shortcut (precomputed cos/sin, a skipped ``hypot``, scalar angle wraps,
the localizer's scalar odometry increment) is checked against the function it stands in for, on
random inputs and on inputs placed at the thresholds where a shortcut could decide differently.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.estimation._global_lines_terms import (
    cos_sin_into,
    end_reach,
    foot_shift_sc,
    overlap_below,
    overlap_rotated,
    overlap_surely_below,
    overlap_world,
    psi_sin_cos,
    two_line_sensor_pose,
    two_line_sensor_pose_cs,
)
from loc2d.estimation._line_ekf_kernel import AX, AY, LEN, UX, UY, foot_shift
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.line_ekf import predict_odometry
from loc2d.estimation.localizer import _increment_terms, _predict_terms, _wrap
from loc2d.geometry.angles import wrap_angle
from loc2d.sensors.odometry import IncrementNoise, PoseIncrement

finite = st.floats(-50.0, 50.0, allow_nan=False)


def _map_row(ax: float, ay: float, angle: float, length: float) -> np.ndarray:
    row = np.zeros((1, 9))
    row[0, AX], row[0, AY] = ax, ay
    row[0, UX], row[0, UY] = math.cos(angle), math.sin(angle)
    row[0, LEN] = length
    return row


@settings(max_examples=300, deadline=None)
@given(finite, finite, st.floats(-math.pi, math.pi), finite, finite, finite, finite,
       st.floats(-math.pi, math.pi), st.floats(0.05, 20.0), st.floats(0.0, 1.0))  # fmt: skip
def test_overlap_below_matches_the_exact_overlap(
    xs: float, ys: float, th: float, e0x: float, e0y: float, e1x: float, e1y: float, angle: float,
    length: float, ov_min: float,
) -> None:
    mapd = _map_row(0.5, -0.3, angle, length)
    z_end = np.array([[[e0x, e0y], [e1x, e1y]]])
    len_k = float(np.hypot(e1x - e0x, e1y - e0y))
    cs, ss = math.cos(th), math.sin(th)
    exact = overlap_world(mapd, 0, 0, xs, ys, th, z_end, 0.2)
    assert overlap_rotated(mapd, 0, 0, xs, ys, cs, ss, z_end, 0.2) == exact
    assert overlap_below(mapd, 0, 0, xs, ys, cs, ss, z_end, 0.2, ov_min, len_k) == (exact < ov_min)


@pytest.mark.parametrize("rel", [-1e-3, -1e-4, -1e-9, 0.0, 1e-9, 1e-4, 1e-3])
def test_overlap_below_at_the_threshold(rel: float) -> None:
    """A segment whose covered share sits at ``ov_min`` within ±1e-3 (where the shortcut must
    compute the length) answers as the exact overlap does."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        th = rng.uniform(-math.pi, math.pi)
        xs, ys = rng.uniform(-30, 30, 2)
        ov_min = rng.uniform(0.1, 0.9)
        z0 = rng.uniform(-8, 8, 2)
        d = rng.normal(size=2)
        d *= rng.uniform(0.3, 5.0) / np.hypot(*d)
        z_end = np.array([[z0, z0 + d]])
        cs, ss = math.cos(th), math.sin(th)
        w0 = np.array([xs + cs * z0[0] - ss * z0[1], ys + ss * z0[0] + cs * z0[1]])
        ang = math.atan2(ss * d[0] + cs * d[1], cs * d[0] - ss * d[1])
        length = float(np.hypot(*d))
        # the map segment starts on the observed one so that the covered share is ov_min (1 + rel)
        start = w0 + (1.0 - ov_min * (1.0 + rel)) * length * np.array([math.cos(ang), math.sin(ang)])
        mapd = _map_row(float(start[0]), float(start[1]), ang, 2.0 * length)
        exact = overlap_world(mapd, 0, 0, xs, ys, th, z_end, 0.0)
        assert overlap_below(mapd, 0, 0, xs, ys, cs, ss, z_end, 0.0, ov_min, length) == (exact < ov_min)


@settings(max_examples=300, deadline=None)
@given(finite, st.floats(-math.pi, math.pi), st.floats(1e-6, 1.0), finite,
       st.floats(-math.pi, math.pi), st.floats(1e-6, 1.0), finite, st.floats(-math.pi, math.pi), finite,
       st.floats(-math.pi, math.pi))  # fmt: skip
def test_two_line_pose_with_given_cos_sin(
    r_a: float, psi_a: float, var_a: float, r_b: float, psi_b: float, var_b: float, r_i: float,
    phi_i: float, r_j: float, phi_j: float,
) -> None:
    phi = np.array([phi_i, phi_j])
    c, s = np.empty(2), np.empty(2)
    cos_sin_into(phi, c, s)
    ref = two_line_sensor_pose(r_a, psi_a, var_a, r_b, psi_b, var_b, r_i, phi_i, r_j, phi_j)
    got = two_line_sensor_pose_cs(r_a, psi_a, var_a, r_b, psi_b, var_b, r_i, phi_i, r_j, phi_j,
                                  c[0], s[0], c[1], s[1])  # fmt: skip
    assert got == ref
    assert c[0] == math.cos(phi_i)
    assert s[1] == math.sin(phi_j)


def test_scalar_wrap_is_wrap_angle_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    x = np.concatenate([
        rng.uniform(-20, 20, 20_000), rng.normal(0.0, 1e-17, 200), rng.uniform(-1e7, 1e7, 2000),
        [math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 0.0, -0.0, np.nextafter(math.pi, 0.0),
         np.nextafter(-math.pi, 0.0), -1e-300],
    ])  # fmt: skip
    got = np.array([_wrap(v) for v in x])
    np.testing.assert_array_equal(got.view(np.int64), wrap_angle(x).view(np.int64))


def test_localizer_increment_is_the_odometry_model_bit_for_bit() -> None:
    """The localizer's scalar increment and prediction equal `PoseIncrement.from_odometry_poses` and
    `predict_odometry` exactly, along a random odometry path with turns across ±π."""
    rng = np.random.default_rng(11)
    noise = IncrementNoise()
    odo = np.cumsum(rng.normal(0.0, [0.1, 0.1, 0.4], size=(400, 3)), axis=0)
    odo[:, 2] = wrap_angle(odo[:, 2])
    g = Gaussian(np.array([3.0, -2.0, 3.1]), np.diag([0.02, 0.03, 0.004]))
    for k in range(1, odo.shape[0]):
        dx, dy, dth, cov = _increment_terms(odo[k - 1], odo[k], noise)
        inc = PoseIncrement.from_odometry_poses(odo[k - 1], odo[k], noise)
        np.testing.assert_array_equal(np.array([dx, dy, dth]), inc.delta)
        np.testing.assert_array_equal(cov, inc.cov)
        ref = predict_odometry(g, inc)
        got = _predict_terms(g, dx, dy, dth, cov)
        np.testing.assert_array_equal(got.mean, ref.mean)
        np.testing.assert_array_equal(got.cov, ref.cov)
        g = ref


def test_overlap_pre_test_never_rejects_what_the_exact_test_keeps() -> None:
    """`overlap_surely_below` with a rotation off by up to ``turn`` says True only where the exact
    test at the true heading rejects; and it rejects most far-off placements (it is worth its cost)."""
    rng = np.random.default_rng(5)
    sure = 0
    for _ in range(20_000):
        th = rng.uniform(-math.pi, math.pi)
        turn = rng.uniform(-0.2, 0.2)
        xs, ys = rng.uniform(-20, 20, 2)
        z0 = rng.uniform(-8, 8, 2)
        d = rng.normal(size=2)
        d *= rng.uniform(0.3, 4.0) / np.hypot(*d)
        z_end = np.array([[z0, z0 + d]])
        len_k = float(np.hypot(*d))
        mapd = _map_row(*rng.uniform(-20, 20, 2), rng.uniform(-math.pi, math.pi), rng.uniform(0.3, 6.0))
        ov_min = rng.uniform(0.2, 0.8)
        cs, ss = math.cos(th), math.sin(th)
        exact = overlap_below(mapd, 0, 0, xs, ys, cs, ss, z_end, 0.2, ov_min, len_k)
        ca, sa = math.cos(th - turn), math.sin(th - turn)
        reach = end_reach(z_end, 0)
        got = overlap_surely_below(mapd, 0, 0, xs, ys, ca, sa, turn, z_end, 0.2, ov_min, len_k, reach)
        assert exact or not got
        sure += got
    assert sure > 10_000


def test_foot_shift_with_precomputed_sin_cos() -> None:
    """`foot_shift_sc` on `psi_sin_cos` gives `foot_shift` bit for bit, either orientation."""
    rng = np.random.default_rng(9)
    z_psi = np.concatenate([rng.uniform(-math.pi, math.pi, 500), [0.0, -0.0, math.pi, -math.pi]])
    z_end = rng.uniform(-10, 10, (z_psi.size, 2, 2))
    sc = psi_sin_cos(z_psi)
    for k in range(z_psi.size):
        pred = float(rng.uniform(-math.pi, math.pi))
        for fl in (False, True):
            ref = foot_shift(z_end, k, z_psi[k] + (math.pi if fl else 0.0), pred)
            q = 2 if fl else 0
            assert foot_shift_sc(z_end, k, sc[k, q], sc[k, q + 1], pred) == ref
