"""Bearing association with an ambiguity margin and the tracker loops built on it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.estimation.bearing_tracking import (
    AMBIGUOUS,
    NO_CANDIDATE,
    AssociationConfig,
    associate_nearest,
    intersect_strip_projection,
    predicted_bearings,
    track_ekf,
    track_set_membership,
)
from loc2d.estimation.set_membership import TrackerConfig
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import compose_poses, relative_pose
from loc2d.testing import assert_jacobian


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-3.0, 3.0), min_size=1, max_size=8),
    st.floats(0.01, 0.5),
    st.floats(0.0, 0.2),
)
def test_associate_nearest_properties(nu: list[float], width: float, margin: float) -> None:
    innov = np.array(nu)
    w = np.full(innov.shape, width)
    j, n_cand = associate_nearest(innov, w, margin=margin)
    a = np.abs(wrap_angle(innov))
    assert n_cand == int(np.count_nonzero(a <= w))
    if n_cand == 0:
        assert j == NO_CANDIDATE
    elif j >= 0:
        # the accepted landmark is a candidate, the nearest, and every other is ≥ margin further
        assert a[j] <= width
        assert a[j] == a.min()
        others = np.delete(a, j)
        assert np.all(others - a[j] >= margin - 1e-12)
    else:
        assert j == AMBIGUOUS
        others = np.delete(a, int(np.argmin(a)))
        assert others.size > 0
        assert float(others.min()) - a.min() < margin


def test_associate_nearest_cases() -> None:
    assert associate_nearest([0.01, 0.3], [0.05, 0.05], margin=0.05) == (0, 1)
    assert associate_nearest([0.01, 0.03], [0.05, 0.05], margin=0.05) == (AMBIGUOUS, 2)
    # an invalid landmark neither competes nor is chosen
    assert associate_nearest([0.01, 0.03], [0.05, 0.05], [True, False], margin=0.05) == (0, 1)
    assert associate_nearest([0.2, 0.3], [0.05, 0.05]) == (NO_CANDIDATE, 0)
    # wrapping: 2π − 0.01 is 0.01 away
    assert associate_nearest([2 * math.pi - 0.01, 1.0], [0.05, 0.05])[0] == 0
    with pytest.raises(InputError):
        associate_nearest([0.0], [0.0])
    with pytest.raises(InputError):
        associate_nearest([0.0, 1.0], [0.1])
    with pytest.raises(InputError):
        AssociationConfig(margin=-1.0)


def test_predicted_bearings_jacobian() -> None:
    lm = np.array([[3.0, 1.0], [-2.0, 4.0], [0.5, -3.0]])
    pose = np.array([0.3, -0.2, 0.7])
    h, rho, jac = predicted_bearings(pose, lm)
    np.testing.assert_allclose(rho, np.hypot(*(lm - pose[:2]).T))
    np.testing.assert_allclose(h, wrap_angle(np.arctan2(lm[:, 1] - pose[1], lm[:, 0] - pose[0]) - pose[2]))
    assert_jacobian(lambda z: predicted_bearings(z, lm)[0], jac, pose, angle_outputs=(0, 1, 2))


def _course(rng: np.random.Generator, n: int = 240) -> tuple[np.ndarray, ...]:
    """A robot on a circle inside a ring of landmarks; one bearing per event to a random visible one."""
    lm = np.array([[np.cos(a) * 6.0, np.sin(a) * 6.0] for a in np.linspace(0, 2 * np.pi, 9)[:-1]])
    t = np.arange(n) * 0.25
    truth = np.stack([2.0 * np.cos(0.1 * t), 2.0 * np.sin(0.1 * t), 0.1 * t + np.pi / 2], axis=-1)
    inc_true = relative_pose(np.vstack([truth[:1], truth[:-1]]), truth)
    inc_true[:, 2] = np.diff(truth[:, 2], prepend=truth[0, 2])
    b_inc = np.array([0.01, 0.01, 0.01])
    inc = inc_true + rng.uniform(-1, 1, (n, 3)) * b_inc
    bound_alpha = 0.01
    bearings = np.zeros(n)
    ids = np.zeros(n, dtype=np.intp)
    for k in range(n):
        h, _, _ = predicted_bearings(truth[k], lm)
        vis = np.flatnonzero(np.abs(h) < 0.9)
        ids[k] = rng.choice(vis)
        bearings[k] = wrap_angle(h[ids[k]] + rng.uniform(-bound_alpha, bound_alpha))
    return lm, truth, inc, b_inc, bearings, ids, np.array(bound_alpha)


def test_trackers_on_a_synthetic_course() -> None:
    rng = np.random.default_rng(7)
    lm, truth, inc, b_inc, bearings, ids, bound_alpha = _course(rng)
    n = truth.shape[0]
    x0 = compose_poses(truth[0], np.array([0.05, -0.05, 0.03]))
    shape0 = np.diag([0.15**2, 0.15**2, 0.08**2])
    cfg = AssociationConfig(fov=1.0, margin=0.05)
    shapes = np.tile(3.0 * np.diag(b_inc**2), (n, 1, 1))
    tcfg = TrackerConfig(linearization_margin=False)
    sm = track_set_membership(
        x0, shape0, bearings, inc, shapes, lm, 0.0, float(bound_alpha), config=cfg, tracker=tcfg
    )
    ekf = track_ekf(
        x0, shape0 / 4, bearings, inc, shapes / 9, lm, 0.0, float(bound_alpha) / math.sqrt(3), config=cfg
    )
    for tr in (sm, ekf):
        used = tr.landmarks >= 0
        assert np.count_nonzero(used) > 0.8 * n
        assert np.all(tr.landmarks[used] == ids[used])
        err = np.hypot(*(tr.centers[n // 4 :, :2] - truth[n // 4 :, :2]).T)
        assert np.median(err) < (0.1 if tr is sm else 0.05)
    # the sets contain the truth (the bounds hold by construction)
    d = truth - sm.centers
    d[:, 2] = wrap_angle(d[:, 2])
    m2 = np.einsum("ki,ki->k", d, np.linalg.solve(sm.shapes, d[..., None])[..., 0])
    assert np.mean(m2 <= 1.0) >= 0.95


def test_trackers_reinitialise_when_lost() -> None:
    rng = np.random.default_rng(8)
    lm, truth, inc, b_inc, bearings, _ids, _alpha = _course(rng, 120)
    n = truth.shape[0]
    wrong = truth[0] + np.array([3.0, 0.0, 2.0])  # far off: no bearing fits
    calls: list[int] = []

    def reinit(k: int) -> tuple[np.ndarray, np.ndarray, int]:
        calls.append(k)
        return truth[k + 1], np.diag([0.1**2, 0.1**2, 0.05**2]) / 4, k + 1

    cfg = AssociationConfig(fov=1.0, max_rejected=3)
    ekf = track_ekf(
        wrong, np.diag([0.01, 0.01, 0.001]), bearings, inc, np.tile(np.diag(b_inc**2) / 3, (n, 1, 1)),
        lm, 0.0, 0.006, config=cfg, reinitialize=reinit,
    )  # fmt: skip
    assert calls
    assert calls[0] <= 5
    assert ekf.reinit_events[0] == calls[0]
    assert np.hypot(*(ekf.centers[-1, :2] - truth[-1, :2])) < 0.1
    with pytest.raises(InputError):
        track_ekf(wrong, np.eye(3), bearings[:5], inc, np.eye(3)[None].repeat(5, 0), lm, 0.0, 0.01)


def test_intersect_strip_projection_contains_the_intersection() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        a_mat = rng.normal(size=(3, 3))
        p = a_mat @ a_mat.T + 0.1 * np.eye(3)
        c = rng.normal(size=3)
        normal = rng.normal(size=3) * 2.0
        offset = float(normal @ c + rng.uniform(-1.5, 1.5))
        got = intersect_strip_projection(c, p, normal, offset)
        # Monte Carlo: points of the ellipsoid inside the strip lie in the new ellipsoid
        u = rng.normal(size=(4000, 3))
        u *= (rng.uniform(size=(4000, 1)) ** (1 / 3)) / np.linalg.norm(u, axis=1, keepdims=True)
        z = c + u @ np.linalg.cholesky(p).T
        keep = np.abs(z @ normal - offset) <= 1.0
        if got is None:
            assert not np.any(keep)
            continue
        c2, p2 = got
        d = z[keep] - c2
        assert np.all(np.einsum("ki,ki->k", d, np.linalg.solve(p2, d.T).T) <= 1.0 + 1e-9)
        # never larger than the input in the position projection
        assert np.trace(p2[:2, :2]) <= np.trace(p[:2, :2]) + 1e-12
    # a strip that misses the ellipsoid: inconsistent
    assert intersect_strip_projection(np.zeros(3), np.eye(3), np.array([1.0, 0, 0]), 5.0) is None
