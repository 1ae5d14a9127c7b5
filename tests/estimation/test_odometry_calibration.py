"""Heading-bias self-calibration (`loc2d.estimation.odometry_calibration`): the strip (C2) holds for the
true biases, the box keeps them through growth and contraction, the corrected increments stay inside
their new bounds (C3) — each checked by Monte Carlo on dead reckoning with known, drifting biases."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.odometry_calibration import (
    HeadingBiasBounds,
    HeadingBiasBox,
    IncrementSums,
    bias_strip,
    calibrate_increments,
    increment_bounds,
)
from loc2d.geometry.poses import relative_pose
from loc2d.sim.omni import DeadReckoningModel, OmniCourse

MODEL = DeadReckoningModel()
BOUNDS = HeadingBiasBounds.periodic(MODEL.bound_scale_turn, MODEL.bound_drift, MODEL.bound_noise_turn,
                                    MODEL.bias_period)  # fmt: skip
COURSE = OmniCourse.from_waypoints([(0, 0), (8, 0), (8, 3), (0, 3)], speed=2.0, corner_radius=0.5)


def _dead_reckoning(rng: np.random.Generator, n: int = 1500, dt: float = 0.01):  # type: ignore[no-untyped-def]
    """Increments of the model's form (C1) with known sinusoidal biases: (t, meas, shapes, true, β, δ)."""
    t = np.arange(n + 1) * dt + rng.uniform(0, 30)
    poses = COURSE.pose_at(t)
    true = relative_pose(poses[:-1], poses[1:])
    d = np.hypot(true[:, 0], true[:, 1])
    tm = t[1:]

    def bias(bound: float) -> np.ndarray:
        a = rng.uniform(-0.7, 0.7)
        return bound * (
            a + (1 - abs(a)) * 0.999 * np.sin(2 * np.pi * tm / MODEL.bias_period + rng.uniform(0, 7))
        )

    bx, by, beta, delta = (bias(b) for b in (MODEL.bound_scale, MODEL.bound_scale, MODEL.bound_scale_turn,
                                             MODEL.bound_drift))  # fmt: skip
    n_ = rng.uniform(-1, 1, size=(n, 3))
    nu, nu_psi = MODEL.bound_noise, MODEL.bound_noise_turn
    err = np.stack([bx * true[:, 0] + nu * d * n_[:, 0], by * true[:, 1] + nu * d * n_[:, 1],
                    beta * true[:, 2] + delta * d + nu_psi * d * n_[:, 2]], axis=-1)  # fmt: skip
    meas = true + err
    return tm, meas, MODEL.shape_bounds(meas), true, beta, delta


def test_periodic_rates_and_bad_bounds() -> None:
    b = HeadingBiasBounds.periodic(0.01, 0.003, 0.001, 60.0)
    assert b.rate_scale_turn == pytest.approx(2 * math.pi * 0.01 / 60)
    assert b.rate_drift == pytest.approx(2 * math.pi * 0.003 / 60)
    with pytest.raises(InputError, match="drift"):
        HeadingBiasBounds(0.01, -1.0, 0.0, 0.0, 0.0)
    with pytest.raises(InputError, match="period"):
        HeadingBiasBounds.periodic(0.01, 0.0, 0.0, 0.0)


def test_increment_bounds_hold_for_the_true_increments() -> None:
    rng = np.random.default_rng(3)
    for _ in range(5):
        _, meas, shapes, true, _, _ = _dead_reckoning(rng)
        d_hat, e_d, d_up, u, a_psi = increment_bounds(meas, shapes)
        d = np.hypot(true[:, 0], true[:, 1])
        assert np.all(np.abs(d - d_hat) <= e_d)
        assert np.all(d <= d_up)
        assert np.all(np.abs(true[:, 2]) <= u)
        assert np.all(np.abs(meas[:, 2] - true[:, 2]) <= a_psi)
        assert np.allclose(d_hat, np.hypot(meas[:, 0], meas[:, 1]))


def test_prefix_sums_equal_direct_sums() -> None:
    rng = np.random.default_rng(4)
    t, meas, shapes, _, _, _ = _dead_reckoning(rng, n=200)
    s = IncrementSums.build(meas, shapes, t)
    _, _, d_up, u, _ = increment_bounds(meas, shapes)
    i, j = 17, 150
    assert s.psi[j + 1] - s.psi[i + 1] == pytest.approx(meas[i + 1 : j + 1, 2].sum())
    assert s.t_u[j + 1] - s.t_u[i + 1] == pytest.approx((t[i + 1 : j + 1] * u[i + 1 : j + 1]).sum())
    assert s.d_up[j + 1] - s.d_up[i + 1] == pytest.approx(d_up[i + 1 : j + 1].sum())
    with pytest.raises(InputError):
        IncrementSums.build(meas, shapes, t[:-1])


def _true_headings(true: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(true[:, 2])])[1:]


def test_strip_holds_for_the_true_biases_monte_carlo() -> None:
    """(C2) contains (β_j, δ_j) whenever the two heading intervals contain the truth; and is not vacuous."""
    rng = np.random.default_rng(5)
    slack = []
    for _ in range(60):
        t, meas, shapes, true, beta, delta = _dead_reckoning(rng)
        s = IncrementSums.build(meas, shapes, t)
        psi = _true_headings(true)
        for _ in range(10):
            i = int(rng.integers(0, 1000))
            j = int(i + rng.integers(20, 499))
            h_i, h_j = rng.uniform(0.0, 0.01, size=2)
            c_i = psi[i] + rng.uniform(-h_i, h_i)
            c_j = psi[j] + rng.uniform(-h_j, h_j) + 2 * math.pi * rng.integers(-2, 3)  # wrapped or not
            m, dist, y, e = bias_strip(s, i, j, (c_i, h_i), (c_j, h_j), BOUNDS)
            r = abs(m * beta[j] + dist * delta[j] - y)
            assert r <= e
            slack.append(r / e)
    assert max(slack) > 0.2  # the bound is not absurdly loose somewhere


def test_box_keeps_the_true_biases_through_growth_and_strips() -> None:
    rng = np.random.default_rng(6)
    widths = []
    for _ in range(20):
        t, meas, shapes, true, beta, delta = _dead_reckoning(rng)
        s = IncrementSums.build(meas, shapes, t)
        psi = _true_headings(true)
        box = HeadingBiasBox(BOUNDS, float(t[0]))
        anchors = list(range(0, 1500, 50))
        for a_prev, j in itertools.pairwise(anchors):
            box.advance(float(t[j]))
            for i in (a_prev, max(a_prev - 150, 0)):
                if i == j:
                    continue
                h = 0.002
                head_i, head_j = (psi[i] + rng.uniform(-h, h), h), (psi[j] + rng.uniform(-h, h), h)
                strip = bias_strip(s, i, j, head_i, head_j, BOUNDS)
                assert box.contract(*strip)
            assert box.lo[0] <= beta[j] <= box.hi[0]
            assert box.lo[1] <= delta[j] <= box.hi[1]
            lo, hi = box.at(float(t[j]) + 1.0)  # the grown box is valid a second later too
            assert np.all(lo <= box.lo)
            assert np.all(hi >= box.hi)
            assert np.all(lo >= -box.prior)
            assert np.all(hi <= box.prior)
        widths.append((box.hi - box.lo) / (2 * box.prior))
    assert np.median(np.asarray(widths)[:, 1]) < 0.8  # the drift is calibrated: the box shrinks
    assert box.resets == 0


def test_empty_intersection_resets_to_the_prior() -> None:
    box = HeadingBiasBox(BOUNDS, 0.0)
    assert box.contract(1.0, 0.0, 0.5 * BOUNDS.scale_turn, 1e-4)
    assert box.hi[0] - box.lo[0] == pytest.approx(2e-4, rel=1e-6)
    assert not box.contract(1.0, 0.0, -0.5 * BOUNDS.scale_turn, 1e-4)
    assert box.resets == 1
    assert np.allclose(box.hi, box.prior)
    assert np.allclose(box.lo, -box.prior)
    est, eps = box.estimate(3.0)
    assert np.allclose(est, 0.0)
    assert np.allclose(eps, box.prior)


def test_corrected_increments_stay_inside_their_bounds_monte_carlo() -> None:
    """(C3): any estimate within ε of the true biases gives corrected increments inside the new shapes."""
    rng = np.random.default_rng(7)
    ratios = []
    for _ in range(40):
        _, meas, shapes, true, beta, delta = _dead_reckoning(rng)
        eps = np.array([rng.uniform(0, 2 * BOUNDS.scale_turn), rng.uniform(0, 2 * BOUNDS.drift)])
        # a constant estimate over a stretch on which the drifting biases stay within ±ε of it
        k = slice(200, 260)
        est = np.array([beta[k].mean(), delta[k].mean()]) + rng.uniform(-1, 1, 2) * 0.3 * eps
        ok = (np.abs(beta[k] - est[0]) <= eps[0]) & (np.abs(delta[k] - est[1]) <= eps[1])
        dz, cd = calibrate_increments(meas[k][ok], shapes[k][ok], est, eps, MODEL.bound_noise_turn)
        a_box = np.sqrt(cd[:, 2, 2] / 3.0)
        e = np.abs(dz[:, 2] - true[k][ok][:, 2])
        assert np.all(e <= a_box)
        assert np.allclose(dz[:, :2], meas[k][ok][:, :2])
        assert np.allclose(cd[:, :2, :2], shapes[k][ok][:, :2, :2])
        if e.size:
            ratios.append(np.max(e / a_box))
    assert max(ratios) > 0.1


def test_exact_biases_leave_the_noise_bound_and_the_prior_box_the_model_bound() -> None:
    rng = np.random.default_rng(8)
    _, meas, shapes, true, beta, delta = _dead_reckoning(rng, n=300)
    dz, _cd = calibrate_increments(meas[100:101], shapes[100:101], [beta[100], delta[100]], [0.0, 0.0],
                                  MODEL.bound_noise_turn)  # fmt: skip
    _, _, d_up, _, _ = increment_bounds(meas[100:101], shapes[100:101])
    assert abs(dz[0, 2] - true[100, 2]) <= MODEL.bound_noise_turn * d_up[0] + 1e-9
    # at the prior box (midpoint 0, half-widths B) the bound is the model's, within the looser d⁺, U
    dz0, cd0 = calibrate_increments(meas, shapes, [0.0, 0.0], [BOUNDS.scale_turn, BOUNDS.drift],
                                    MODEL.bound_noise_turn)  # fmt: skip
    assert np.allclose(dz0, meas)
    ratio = np.sqrt(cd0[:, 2, 2] / shapes[:, 2, 2])
    assert np.all(ratio >= 0.99)
    assert np.all(ratio <= 1.2)
    with pytest.raises(InputError):
        calibrate_increments(meas, shapes, [0.0, 0.0], [-1.0, 0.0], 0.0)


def test_per_increment_estimates_equal_calls_per_stretch() -> None:
    rng = np.random.default_rng(9)
    _, meas, shapes, _, _, _ = _dead_reckoning(rng, n=300)
    e1, w1 = np.array([0.004, 0.001]), np.array([0.003, 0.002])
    e2, w2 = np.array([-0.002, -0.0005]), np.array([0.006, 0.0035])
    est = np.r_[np.tile(e1, (120, 1)), np.tile(e2, (180, 1))]
    eps = np.r_[np.tile(w1, (120, 1)), np.tile(w2, (180, 1))]
    dz, cd = calibrate_increments(meas, shapes, est, eps, MODEL.bound_noise_turn)
    dz1, cd1 = calibrate_increments(meas[:120], shapes[:120], e1, w1, MODEL.bound_noise_turn)
    dz2, cd2 = calibrate_increments(meas[120:], shapes[120:], e2, w2, MODEL.bound_noise_turn)
    assert np.array_equal(dz, np.r_[dz1, dz2])
    assert np.array_equal(cd, np.r_[cd1, cd2])
