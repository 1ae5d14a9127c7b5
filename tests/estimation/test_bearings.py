"""Closed-form N-bearing posture (Hanebeck & Schmidt eqs. (3)–(6)) with covariance and conditioning."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.estimation._bearings_kernel import closed_form_numpy
from loc2d.estimation.bearings import (
    STATUS_CIRCLE,
    STATUS_COLLINEAR,
    DegenerateGeometryError,
    position_from_bearings,
    predict_bearings,
    predict_bearings_jacobians,
    solve_bearings,
)
from loc2d.geometry.angles import wrap_angle
from loc2d.testing import assert_jacobian, nees

coord = st.floats(-20.0, 20.0, allow_nan=False)


def _pose_error(est: np.ndarray, ref: np.ndarray) -> np.ndarray:
    err = np.abs(est - ref)
    err[..., 2] = np.abs(wrap_angle(est[..., 2] - ref[..., 2]))
    return err


@settings(max_examples=200, deadline=None)
@given(
    n=st.integers(3, 8),
    data=st.data(),
    px=coord,
    py=coord,
    psi=st.floats(-np.pi, np.pi),
)
def test_exact_on_noise_free_bearings_off_the_degenerate_circle(
    n: int, data: st.DataObject, px: float, py: float, psi: float
) -> None:
    lm = np.array(data.draw(st.lists(st.tuples(coord, coord), min_size=n, max_size=n)))
    pose = np.array([px, py, psi])
    d = np.linalg.norm(lm - pose[:2], axis=1)
    assume(d.min() > 0.5)
    assume(np.min(np.linalg.norm(lm[:, None] - lm[None], axis=-1) + np.eye(n) * 1e9) > 0.5)
    al = predict_bearings(pose, lm)
    sol = solve_bearings(lm, al)
    assume(bool(sol) and sol.conditioning > 1e-2)  # off the degenerate circle / line
    for est in (position_from_bearings(lm, al), closed_form_numpy(lm, al, "pivot")[0], sol.pose):
        err = _pose_error(np.asarray(est), pose)
        assert err[:2].max() <= 1e-9 * max(1.0, float(d.max()))
        assert err[2] <= 1e-9


def test_batched_over_leading_axes_and_broadcast() -> None:
    rng = np.random.default_rng(0)
    lm = rng.uniform(-10, 10, (4, 5, 6, 2))
    pose = np.concatenate([rng.uniform(-3, 3, (4, 5, 2)), rng.uniform(-3, 3, (4, 5, 1))], axis=-1)
    al = predict_bearings(pose, lm)
    est = position_from_bearings(lm, al, on_degenerate="nan")
    assert est.shape == (4, 5, 3)
    ok = np.isfinite(est[..., 0])
    assert ok.mean() > 0.9
    np.testing.assert_allclose(est[ok][:, :2], pose[ok][:, :2], atol=1e-8)
    # one map for a batch of bearing sets (broadcast)
    lm1 = rng.uniform(-10, 10, (5, 2))
    poses = np.c_[rng.uniform(-2, 2, (7, 2)), np.zeros(7)]
    est2 = position_from_bearings(lm1, predict_bearings(poses, lm1))
    np.testing.assert_allclose(est2, poses, atol=1e-8)


def test_surveying_three_point_resection_vector() -> None:
    """Surveying resection: A(1000, 5300), B(2200, 6300), C(3100, 5000); APB = 109.5125°,
    BPC = 115.0889° → P (2128.3903, 5578.1443).

    The surveyed angles are turned clockwise from A to B to C, i.e. CCW bearings 0, −APB, −(APB + BPC).
    """
    lm = np.array([[1000.0, 5300.0], [2200.0, 6300.0], [3100.0, 5000.0]])
    apb, bpc = np.deg2rad(109.5125), np.deg2rad(115.0889)
    al = np.array([0.0, -apb, -(apb + bpc)])
    for rows in ("pivot", "follower"):
        p = position_from_bearings(lm, al, rows=rows)  # type: ignore[arg-type]
        # the published angles have 4 decimals of a degree: ±5e-5° ≈ 1e-6 rad at ~1 km → mm
        np.testing.assert_allclose(p[:2], [2128.3903, 5578.1443], atol=2e-3)
    # reference solution reproduces the published angles
    back = -wrap_angle(predict_bearings(np.r_[p[:2], p[2]], lm) - predict_bearings(np.r_[p[:2], p[2]], lm)[0])
    np.testing.assert_allclose(
        np.rad2deg(wrap_angle(back[1:])), [109.5125, 109.5125 + 115.0889 - 360], atol=1e-3
    )


def test_paper_follower_rows_agree_with_pivot_rows_for_three_bearings() -> None:
    rng = np.random.default_rng(2)
    lm = rng.uniform(-10, 10, (500, 3, 2))
    pose = np.c_[rng.uniform(-3, 3, (500, 2)), rng.uniform(-3, 3, 500)]
    al = predict_bearings(pose, lm)
    good = solve_bearings(lm, al).conditioning > 0.05
    a = position_from_bearings(lm[good], al[good], rows="pivot")
    b = position_from_bearings(lm[good], al[good], rows="follower")
    np.testing.assert_allclose(a, b, atol=1e-7)


def test_degenerate_circle_is_detected() -> None:
    ang = np.deg2rad([10.0, 100.0, 200.0, 300.0])
    circle = 5.0 * np.c_[np.cos(ang), np.sin(ang)]
    lm, robot = circle[:3], np.r_[circle[3], 0.2]
    al = predict_bearings(robot, lm)
    with pytest.raises(DegenerateGeometryError, match="circle"):
        position_from_bearings(lm, al + np.array([0.0, 1e-15, 0.0]))
    sol = solve_bearings(lm, al)
    assert not sol
    assert int(sol.status) == STATUS_CIRCLE
    assert "circle" in sol.reason
    assert np.all(np.isfinite(sol.pose))
    assert np.all(np.isfinite(sol.cov))
    # conditioning falls towards the circle
    conds = []
    for r in (0.0, 2.5, 4.0, 4.9):
        p = np.r_[r * np.cos(ang[3]), r * np.sin(ang[3]), 0.2]
        conds.append(float(solve_bearings(lm, predict_bearings(p, lm)).conditioning))
    assert conds == sorted(conds, reverse=True)
    assert conds[0] > 0.3
    assert conds[-1] < 0.05


def test_collinear_landmarks() -> None:
    lm = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [6.0, 0.0]])
    # robot off their line: a valid, exact solution
    pose = np.array([2.0, 2.5, 0.3])
    np.testing.assert_allclose(position_from_bearings(lm, predict_bearings(pose, lm)), pose, atol=1e-9)
    # robot on their line: degenerate, classified as collinear
    on_line = np.array([2.0, 0.0, 0.3])
    sol = solve_bearings(lm, predict_bearings(on_line, lm))
    assert not sol
    assert int(sol.status) == STATUS_COLLINEAR


def test_bad_input() -> None:
    lm = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(InputError, match="at least 3"):
        position_from_bearings(lm[:2], [0.0, 1.0])
    with pytest.raises(InputError, match="finite"):
        position_from_bearings(lm, [0.0, np.nan, 1.0])
    with pytest.raises(InputError, match="landmarks"):
        position_from_bearings(lm, [0.0, 1.0, 2.0, 3.0])
    with pytest.raises(InputError):
        position_from_bearings(lm, [0.0, 1.0, 2.0], rows="other")  # type: ignore[arg-type]
    with pytest.raises(InputError):
        solve_bearings(lm, [0.0, 1.0, 2.0], sigma_bearing=-1.0)


def test_measurement_jacobians_by_finite_differences() -> None:
    rng = np.random.default_rng(4)
    lm = rng.uniform(-5, 5, (4, 2))
    pose = np.array([0.3, -0.2, 0.7])
    jp, jl = predict_bearings_jacobians(pose, lm)
    assert_jacobian(lambda z: predict_bearings(z, lm), jp, pose, angle_outputs=tuple(range(4)))
    for i in range(4):

        def f(q: np.ndarray, i: int = i) -> np.ndarray:
            moved = lm.copy()
            moved[i] = q
            return predict_bearings(pose, moved)[i : i + 1]

        assert_jacobian(f, jl[i], lm[i], angle_outputs=(0,))


@pytest.mark.parametrize("n", [3, 6])
def test_solution_jacobians_by_finite_differences(n: int) -> None:
    rng = np.random.default_rng(n)
    lm = rng.uniform(-8, 8, (n, 2))
    pose = np.array([0.5, 0.4, -0.3])
    al = predict_bearings(pose, lm)
    sig = np.full(n, 1e-3)
    sol = solve_bearings(lm, al, sigma_bearing=sig, refine=8)
    assert sol

    def pose_of_bearings(a: np.ndarray) -> np.ndarray:
        return solve_bearings(lm, a, sigma_bearing=sig, refine=8).pose

    assert_jacobian(
        pose_of_bearings, sol.jac_bearings, al, eps=1e-6, rtol=1e-4, atol=1e-6, angle_outputs=(2,)
    )

    def pose_of_landmarks(flat: np.ndarray) -> np.ndarray:
        return solve_bearings(flat.reshape(n, 2), al, sigma_bearing=sig, refine=8).pose

    assert_jacobian(
        pose_of_landmarks,
        sol.jac_landmarks.reshape(3, 2 * n),
        lm.ravel(),
        eps=1e-6,
        rtol=1e-4,
        atol=1e-6,
        angle_outputs=(2,),
    )


@pytest.mark.parametrize("n", [3, 5])
def test_covariance_is_consistent_by_monte_carlo_nees(n: int) -> None:
    rng = np.random.default_rng(10 + n)
    lm = np.array([[8.0, 1.0], [-3.0, 7.0], [-6.0, -5.0], [4.0, -7.0], [0.0, 9.0]])[:n]
    pose = np.array([0.4, -0.3, 0.5])
    trials = 4000
    sigma_b = 2e-3
    cov_l = np.array([[4e-4, 1e-4], [1e-4, 2e-4]])
    lm_true = lm + rng.multivariate_normal(np.zeros(2), cov_l, size=(trials, n))
    al = predict_bearings(pose, lm_true) + rng.normal(0.0, sigma_b, (trials, n))
    sol = solve_bearings(lm, al, sigma_bearing=sigma_b, cov_landmarks=cov_l)
    assert sol
    err = sol.pose - pose
    err[:, 2] = wrap_angle(err[:, 2])
    mean_nees = float(np.mean(nees(err, sol.cov)))
    # χ²(3): mean 3; 4000 trials → standard error ≈ 0.04; allow first-order bias
    assert 2.8 <= mean_nees <= 3.25, mean_nees


def test_threaded_n3_batch_equals_serial_and_stays_exact() -> None:
    """The N = 3 batch on numba's thread pool gives the serial loop's result, item by item."""
    from loc2d.estimation.bearings import PARALLEL_MIN_BATCH

    rng = np.random.default_rng(5)
    b = PARALLEL_MIN_BATCH + 17
    lm = rng.uniform(-10, 10, (b, 3, 2))
    pose = np.concatenate([rng.uniform(-3, 3, (b, 2)), rng.uniform(-np.pi, np.pi, (b, 1))], axis=1)
    al = predict_bearings(pose, lm)
    al[::7] += 2 * np.pi  # unwrapped input bearings: the heading still comes out wrapped
    serial = position_from_bearings(lm, al, on_degenerate="nan", threads=False)
    threaded = position_from_bearings(lm, al, on_degenerate="nan", threads=True)
    np.testing.assert_array_equal(serial, threaded)
    ok = np.isfinite(serial[:, 0])
    assert ok.mean() > 0.9
    assert np.all((serial[ok, 2] >= -np.pi) & (serial[ok, 2] < np.pi))
    sol = solve_bearings(lm, al)
    good = ok & (sol.conditioning > 1e-2)
    err = _pose_error(serial[good], pose[good])
    assert err[:, 2].max() <= 1e-8
    # NaN input in one item of a threaded batch is still reported
    al[3, 1] = np.nan
    with pytest.raises(InputError):
        position_from_bearings(lm, al, on_degenerate="nan")


@settings(max_examples=300, deadline=None)
@given(
    x=st.floats(-50.0, 50.0, allow_nan=False),
    y=st.floats(-1e6, 1e6, allow_nan=False),
    z=st.floats(-1e6, 1e6, allow_nan=False),
)
def test_polynomial_sincos_and_atan2_match_libm(x: float, y: float, z: float) -> None:
    """The kernel's libm-free sin/cos and atan2 agree with libm to a few ulp."""
    from loc2d.estimation._bearings_kernel import atan2 as _atan2
    from loc2d.estimation._bearings_kernel import sincos as _sincos

    s, c = _sincos(x)
    assert abs(s - np.sin(x)) <= 4e-16 * max(1.0, abs(x))
    assert abs(c - np.cos(x)) <= 4e-16 * max(1.0, abs(x))
    a = _atan2(y, z)
    if y == 0.0:  # signed zeros: libm gives ±0 or ±π by the zeros' signs, the kernel +0 or π
        assert abs(abs(a) - abs(np.arctan2(y, z))) <= 1e-15 or z == 0.0
    else:
        assert abs(a - np.arctan2(y, z)) <= 1e-15
    for yy, zz in ((0.0, 1.0), (1.0, 0.0), (-1.0, 0.0), (0.0, -1.0), (1.0, 1.0), (-2.0, -2.0), (0.0, 0.0)):
        assert abs(_atan2(yy, zz) - np.arctan2(yy, zz)) <= 1e-15


def test_status_is_a_named_enum() -> None:
    from loc2d.estimation.bearings import BearingStatus

    assert STATUS_COLLINEAR is BearingStatus.COLLINEAR
    assert STATUS_CIRCLE is BearingStatus.CIRCLE
    lm = np.array([[4.0, 0.0], [0.0, 4.0], [-4.0, 0.0]])
    good = solve_bearings(lm, predict_bearings(np.array([0.2, 0.1, 0.3]), lm))
    assert BearingStatus(int(good.status)) is BearingStatus.OK
    assert good.reason == "ok"
