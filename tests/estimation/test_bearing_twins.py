"""Look-alike poses of a landmark map (`loc2d.estimation.bearing_twins`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.bearing_twins import apply_twin, bearing_log_likelihood, map_twins, twin_evidence

SIGMA, LOG_CLUTTER, FOV, MAX_RANGE = 0.02, math.log(0.2 / 1.4), 0.7, 10.0


def _symmetric(rng: np.random.Generator, centre: np.ndarray, n: int = 6) -> np.ndarray:
    """2n landmarks symmetric under the half turn about ``centre``."""
    half = centre + rng.uniform(-4.0, 4.0, (n, 2))
    return np.vstack([half, 2.0 * centre - half])


def _half_turn(centre: np.ndarray) -> np.ndarray:
    # R(π) p + t = 2c − p
    return np.array([math.pi, 2.0 * centre[0], 2.0 * centre[1]])


@pytest.mark.parametrize("seed", range(5))
def test_a_half_turn_symmetric_map_has_the_half_turn_as_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    c = rng.uniform(-2.0, 2.0, 2)
    lm = _symmetric(rng, c)
    twins = map_twins(lm, 0.05)
    assert twins.shape[0] >= 1
    best = twins[0]
    assert abs(math.remainder(best[0] - math.pi, 2 * math.pi)) < 1e-6
    np.testing.assert_allclose(best[1:], 2.0 * c, atol=1e-6)


def test_a_generic_map_has_no_twins_and_the_identity_is_never_one() -> None:
    rng = np.random.default_rng(7)
    lm = rng.uniform(-5.0, 5.0, (12, 2))
    assert map_twins(lm, 0.05).shape == (0, 3)
    # a twin must move the landmarks by min_shift: clusters do not make near-identity twins
    pairs = np.vstack([lm, lm + np.array([0.1, 0.0])])
    tw = map_twins(pairs, 0.15)
    moved = [apply_twin(t, np.c_[pairs, np.zeros(len(pairs))])[:, :2] for t in tw]
    assert all(np.sqrt(np.mean(np.sum((m - pairs) ** 2, axis=1))) >= 1.0 for m in moved)


def test_apply_twin_is_a_rigid_motion_of_poses() -> None:
    rng = np.random.default_rng(1)
    tr = np.array([0.7, 1.0, -2.0])
    p = rng.uniform(-3, 3, (20, 3))
    q = apply_twin(tr, p)
    d0 = np.hypot(*(p[1:, :2] - p[:-1, :2]).T)
    d1 = np.hypot(*(q[1:, :2] - q[:-1, :2]).T)
    np.testing.assert_allclose(d0, d1, atol=1e-12)
    turn = np.remainder(q[:, 2] - p[:, 2] - 0.7 + math.pi, 2 * math.pi) - math.pi
    np.testing.assert_allclose(turn, 0, atol=1e-12)
    # the inverse motion brings the poses back
    rot_inv = np.array([[math.cos(0.7), math.sin(0.7)], [-math.sin(0.7), math.cos(0.7)]])
    inv = np.array([-0.7, *(-(rot_inv @ tr[1:]))])
    np.testing.assert_allclose(apply_twin(inv, q)[:, :2], p[:, :2], atol=1e-12)


def _bearings(poses: np.ndarray, lm: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One noisy bearing per pose to a landmark in view (poses that see none are dropped by the caller)."""
    out = np.full(poses.shape[0], np.nan)
    for i, p in enumerate(poses):
        h = np.remainder(np.arctan2(lm[:, 1] - p[1], lm[:, 0] - p[0]) - p[2] + math.pi, 2 * math.pi) - math.pi
        view = np.flatnonzero(np.abs(h) <= FOV)
        if view.size:
            out[i] = h[rng.choice(view)] + rng.normal(0.0, SIGMA)
    return out


def test_evidence_is_nil_on_a_symmetric_map_and_grows_when_the_symmetry_breaks() -> None:
    rng = np.random.default_rng(3)
    c = np.array([0.5, -0.5])
    lm = _symmetric(rng, c)
    tr = _half_turn(c)[None, :]
    poses = np.c_[rng.uniform(-3, 3, (60, 2)), rng.uniform(-math.pi, math.pi, 60)]
    b = _bearings(poses, lm, rng)
    keep = np.isfinite(b)
    ev = twin_evidence(poses[keep], b[keep], lm, tr, SIGMA, LOG_CLUTTER, FOV, MAX_RANGE)
    assert abs(float(ev[0])) < 1e-9  # the twin trajectory sees the same bearings exactly
    extra = np.vstack([lm, c + np.array([3.0, 3.5])])  # one landmark without a mirror image
    b2 = _bearings(poses, extra, rng)
    keep = np.isfinite(b2)
    ev2 = twin_evidence(poses[keep], b2[keep], extra, tr, SIGMA, LOG_CLUTTER, FOV, MAX_RANGE)
    assert ev2[0] > math.log(1000.0)


def test_log_likelihood_is_the_best_explanation() -> None:
    lm = np.array([[2.0, 0.0], [0.0, 2.0]])
    pose = np.zeros((1, 3))
    ll = bearing_log_likelihood(pose, np.array([0.01]), lm, SIGMA, LOG_CLUTTER, FOV, MAX_RANGE)
    expect = -0.5 * (0.01 / SIGMA) ** 2 - math.log(math.sqrt(2 * math.pi) * SIGMA)
    assert ll[0] == pytest.approx(expect)
    # landmark 2 lies out of view: a bearing at it is clutter
    ll2 = bearing_log_likelihood(pose, np.array([math.pi / 2]), lm, SIGMA, LOG_CLUTTER, FOV, MAX_RANGE)
    assert ll2[0] == pytest.approx(LOG_CLUTTER)


def test_map_twins_rejects_bad_input() -> None:
    with pytest.raises(InputError, match="tol"):
        map_twins(np.zeros((4, 2)), 0.0)
    with pytest.raises(InputError, match="landmarks"):
        map_twins(np.zeros((4, 3)), 0.1)


def test_refine_window_pose_recovers_the_pose_from_noise_free_bearings() -> None:
    from loc2d.estimation.window_init import predicted_bearings, refine_window_pose

    rng = np.random.default_rng(2)
    lm = rng.uniform(-5.0, 5.0, (10, 2))
    start = np.array([0.3, -0.2, 0.4])
    rel = np.c_[np.linspace(0, 1.0, 12), np.zeros(12), np.linspace(0, 0.6, 12)]
    pred, _ = predicted_bearings(start, rel, lm)
    # each pose sees the three landmarks nearest its optical axis
    seen = [(k, int(j)) for k, p in enumerate(pred) for j in np.argsort(np.abs(p))[:3]]
    rows = np.array([k for k, _ in seen])
    b = np.array([pred[k, j] for k, j in seen])
    out = refine_window_pose(start + np.array([0.05, -0.04, 0.02]), b, rel[rows], lm, 0.1)
    assert out is not None
    np.testing.assert_allclose(out, start, atol=1e-6)
