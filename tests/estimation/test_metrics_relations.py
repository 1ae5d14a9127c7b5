"""Stamped-trajectory metrics: the Kümmerle relation metric and pose errors by stamp."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.estimation.metrics import Relations, match_stamps, pose_errors, relation_error
from loc2d.geometry.poses import compose_poses, relative_pose


def _random_traj(rng: np.random.Generator, n: int) -> np.ndarray:
    steps = np.c_[rng.uniform(0, 0.3, n), rng.normal(0, 0.02, n), rng.normal(0, 0.2, n)]
    poses = np.zeros((n, 3))
    for i in range(1, n):
        poses[i] = compose_poses(poses[i - 1], steps[i])
    return poses


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3))
def test_metric_zero_for_exact_and_invariant_to_global_frame(
    seed: int, x: float, y: float, th: float
) -> None:
    rng = np.random.default_rng(seed)
    n = 30
    poses = _random_traj(rng, n)
    t = np.arange(n, dtype=float)
    i, j = rng.integers(0, n, 40), rng.integers(0, n, 40)
    rel = Relations(t[i], t[j], relative_pose(poses[i], poses[j]))
    moved = compose_poses(np.array([x, y, th]), poses)  # the metric ignores the global frame
    err = relation_error(t, moved, rel)
    assert err.n_used == 40
    assert err.n_missing == 0
    assert np.max(err.trans) < 1e-9
    assert np.max(err.rot) < 1e-9


def test_metric_reference_value() -> None:
    # two poses; the estimate's relative pose is 0.1 m too long along x and 0.05 rad too far turned
    t = np.array([0.0, 1.0])
    est = np.array([[0.0, 0.0, 0.0], [1.1, 0.0, 0.05]])
    rel = Relations(np.array([0.0, 0.0]), np.array([1.0, 5.0]), np.array([[1.0, 0.0, 0.0], [1.0, 0, 0]]))
    err = relation_error(t, est, rel)
    assert err.n_used == 1
    assert err.n_missing == 1
    assert err.trans[0] == pytest.approx(0.1)
    assert err.rot[0] == pytest.approx(0.05)
    s = err.summary()
    assert s["trans_m_mean"] == pytest.approx(0.1)
    assert s["rot_deg_mean"] == pytest.approx(np.degrees(0.05))


def test_match_stamps_and_pose_errors() -> None:
    idx, found = match_stamps([0.0, 1.05, 7.0], [3.0, 1.0, 0.01], max_dt=0.06)
    assert idx.tolist()[:2] == [2, 1]
    assert found.tolist() == [True, True, False]
    te = np.array([0.0, 1.0, 2.0])
    pe = np.array([[0, 0, 0], [1, 0, 0.1], [2, 0, 0.2]], dtype=float)
    pr = np.array([[0, 0.03, 0], [2.0, 0.04, 0.25]])
    e = pose_errors(te, pe, np.array([0.0, 2.0]), pr)
    np.testing.assert_allclose(e.position, [0.03, 0.04])
    np.testing.assert_allclose(e.heading, [0.0, -0.05])
    ei = pose_errors(te, pe, np.array([0.5]), np.array([[0.5, 0.0, 0.05]]), max_dt=0.6, interpolate=True)
    assert ei.n_used == 1
    assert ei.position[0] == pytest.approx(0.0, abs=1e-12)
    assert pose_errors(te, pe, np.array([9.0]), pr[:1]).n_used == 0
