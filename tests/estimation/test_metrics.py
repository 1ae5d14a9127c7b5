"""Trajectory error and NEES metrics: reference values and Monte Carlo calibration."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from loc2d.errors import InputError
from loc2d.estimation.metrics import (
    P_INSIDE_3SIGMA_2D,
    P_INSIDE_3SIGMA_3D,
    absolute_trajectory_error,
    align_se2,
    consistency,
    effective_sample_size,
    nees_band,
    nees_per_step,
    pose_difference,
)
from loc2d.geometry.poses import compose_poses
from loc2d.testing import nees


def test_ate_reference_values() -> None:
    ref = np.zeros((4, 3))
    est = np.array([[3.0, 4.0, 0.1], [0.0, 0.0, -0.1], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    ate = absolute_trajectory_error(est, ref)
    assert ate.n == 4
    assert ate.position_rms == pytest.approx(np.sqrt(25 / 4))
    assert ate.position_max == pytest.approx(5.0)
    assert ate.heading_rms == pytest.approx(np.sqrt(0.02 / 4))
    assert ate.heading_max == pytest.approx(0.1)
    assert ate.as_dict()["heading_max_deg"] == pytest.approx(np.rad2deg(0.1))


def test_ate_wraps_heading() -> None:
    ref = np.array([[0.0, 0.0, np.pi - 0.01]])
    est = np.array([[0.0, 0.0, -np.pi + 0.01]])
    assert absolute_trajectory_error(est, ref).heading_max == pytest.approx(0.02)


@settings(max_examples=30, deadline=None)
@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(-3, 3), st.integers(0, 1000))
def test_align_recovers_se2_transform(tx: float, ty: float, th: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    ref = np.column_stack([rng.uniform(-10, 10, (20, 2)), rng.uniform(-3, 3, 20)])
    t = np.array([tx, ty, th])
    est = compose_poses(t, ref)  # est = T ⊕ ref → aligning est to ref needs ⊖T
    ate = absolute_trajectory_error(est, ref, align=True)
    assert ate.position_max < 1e-8
    assert ate.heading_max < 1e-8
    a = align_se2(est, ref)
    back = compose_poses(a, t)
    np.testing.assert_allclose(back[:2], 0.0, atol=1e-8)


def test_ate_rejects_bad_input() -> None:
    with pytest.raises(InputError):
        absolute_trajectory_error(np.zeros((3, 3)), np.zeros((4, 3)))
    with pytest.raises(InputError):
        absolute_trajectory_error(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(InputError):
        absolute_trajectory_error(np.full((2, 3), np.nan), np.zeros((2, 3)))


def test_nees_matches_testing_helper_and_wraps() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(5, 3, 3))
    cov = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(3)
    ref = np.zeros((5, 3))
    est = rng.normal(size=(5, 3)) * 0.1
    np.testing.assert_allclose(nees_per_step(est, cov, ref), nees(est, cov))
    est2 = est.copy()
    est2[:, 2] += 2 * np.pi
    np.testing.assert_allclose(nees_per_step(est2, cov, ref), nees(est, cov), rtol=1e-9)
    pos = nees_per_step(est, cov, ref, axes=(0, 1))
    np.testing.assert_allclose(pos, nees(est[:, :2], cov[:, :2, :2]))


def test_nees_rejects_indefinite_covariance() -> None:
    with pytest.raises(InputError, match="positive definite"):
        nees_per_step(np.zeros((1, 3)), -np.eye(3)[None], np.zeros((1, 3)))


def test_nees_band_reference() -> None:
    lo, hi = nees_band(3, 1)
    assert lo == pytest.approx(stats.chi2.ppf(0.025, 3))
    assert hi == pytest.approx(stats.chi2.ppf(0.975, 3))
    lo, hi = nees_band(2, 50)
    # Bar-Shalom et al. 2001 §5.4 example: N = 50 runs, n = 2 → [1.5, 2.6]
    assert lo == pytest.approx(1.5, abs=0.02)
    assert hi == pytest.approx(2.6, abs=0.02)
    with pytest.raises(InputError):
        nees_band(0, 3)


def test_consistency_monte_carlo_calibrated() -> None:
    rng = np.random.default_rng(7)
    k = 4000
    a = rng.normal(size=(k, 3, 3)) * 0.1
    cov = a @ np.swapaxes(a, 1, 2) + 1e-3 * np.eye(3)
    chol = np.linalg.cholesky(cov)
    ref = rng.uniform(-1, 1, (k, 3))
    est = ref + np.einsum("kij,kj->ki", chol, rng.normal(size=(k, 3)))
    c = consistency(est, cov, ref)
    assert c.inside_band
    assert c.nees_mean == pytest.approx(3.0, abs=0.15)
    assert c.nees_position_mean == pytest.approx(2.0, abs=0.12)
    assert c.inside_3sigma == pytest.approx(P_INSIDE_3SIGMA_2D, abs=0.01)
    assert c.inside_3sigma_pose == pytest.approx(P_INSIDE_3SIGMA_3D, abs=0.01)
    # an overconfident filter (covariance 4× too small) falls outside the band
    bad = consistency(est, cov / 4.0, ref)
    assert not bad.inside_band
    assert bad.nees_mean > 10


def test_effective_sample_size() -> None:
    rng = np.random.default_rng(3)
    white = rng.normal(size=5000)
    assert effective_sample_size(white) > 3500
    ar = np.zeros(5000)
    for i in range(1, 5000):
        ar[i] = 0.95 * ar[i - 1] + rng.normal()
    # AR(1) with φ = 0.95: τ = (1 + φ)/(1 − φ) = 39 → about 128 samples
    assert 60 < effective_sample_size(ar) < 260


def test_pose_difference_shape_check() -> None:
    with pytest.raises(InputError):
        pose_difference(np.zeros((2, 2)), np.zeros((2, 2)))
