"""Unmapped objects remembered by the bank's hypotheses with ranges
(`loc2d.estimation._bearing_mht_unmapped`): the measured point and its covariance (finite differences,
Monte Carlo), the fused re-sighting (information-form reference), and a parked unmapped object that
no longer lets a wrong pose which calls it a landmark overturn the true one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d._typing import FloatArray
from loc2d.estimation._bearing_mht_nodes import Node
from loc2d.estimation._bearing_mht_ranges import branch_range, log_clutter_range, range_sigma
from loc2d.estimation._bearing_mht_unmapped import (
    MAX_UNMAPPED,
    MOVING,
    STATIC,
    WIDTH,
    measured_point,
    object_covariance,
    remember,
    resighting_children,
)
from loc2d.estimation.bearing_mht import Hypothesis, MhtConfig, track_mht
from loc2d.testing import assert_jacobian


def _cfg(**kw: object) -> MhtConfig:
    return MhtConfig(sigma_bearing=0.01, sigma_range=0.05, sigma_range_relative=0.0, estimate_gain=False,
                     fov=0.7, max_range=8.0, **kw)  # type: ignore[arg-type]  # fmt: skip


def test_measured_point_covariance_is_the_linearised_noise() -> None:
    pose = np.array([0.4, -0.3, 0.7])
    beta, rho, sb, sr = 0.2, 3.0, 0.01, 0.05

    def f(z: FloatArray) -> FloatArray:
        return measured_point(pose, float(z[0]), float(z[1]), sb, sr)[0]

    th = pose[2] + beta
    g = np.array([[-rho * math.sin(th), math.cos(th)], [rho * math.cos(th), math.sin(th)]])
    assert_jacobian(f, g, np.array([beta, rho]))
    pt, cov = measured_point(pose, beta, rho, sb, sr)
    np.testing.assert_allclose(pt, pose[:2] + rho * np.array([math.cos(th), math.sin(th)]))
    rng = np.random.default_rng(3)
    z = np.column_stack([beta + rng.normal(0, sb, 20000), rho + rng.normal(0, sr, 20000)])
    pts = np.array([f(zi) for zi in z])
    np.testing.assert_allclose(np.cov(pts.T), cov, rtol=0.05, atol=1e-6)


def test_resighting_fuses_the_point_and_skips_the_same_frame() -> None:
    cfg = _cfg()
    hyp = Hypothesis.from_pose(np.zeros(3), np.eye(3) * 1e-8, sigma_gain=0.0)
    node = Node(hyp, 0, -1, None, 0)
    mem = remember(node, 0.1, 3.0, 0.0, cfg, 0.05)
    assert mem is not None
    assert mem.shape == (1, WIDTH)
    same = Node(hyp, 0, -1, None, 0, mem)
    assert resighting_children(same, 0.1, 3.0, 0.0, cfg, math.log(0.8), lambda r: range_sigma(r, cfg)) == []
    kids = resighting_children(same, 0.1, 3.02, 0.5, cfg, math.log(0.8), lambda r: range_sigma(r, cfg))
    # the first re-sighting branches into a static and a moving object, each paying its prior once
    assert [k.landmark for k in kids] == [-1, -1]
    assert [float(k.unmapped[0, 5]) for k in kids if k.unmapped is not None] == [STATIC, MOVING]
    pt, cz = measured_point(np.zeros(3), 0.1, 3.02, cfg.sigma_bearing, 0.05)
    q, dt = cfg.unmapped_speed**2, 0.5
    c_pp = object_covariance(mem[0])[:2, :2]
    # the moving object's predicted position: v = 0 ± sqrt(q), white-noise acceleration q
    grown = (q * dt**2 + q * dt**3 / 3.0) * np.eye(2)
    for kid, c0 in zip(kids, (c_pp, c_pp + grown), strict=True):
        # reference: with H = [I 0] the position marginal is the information-form fusion of the
        # predicted position with the measurement's point
        info = np.linalg.inv(c0) + np.linalg.inv(cz)
        want = np.linalg.solve(info, np.linalg.inv(c0) @ mem[0, :2] + np.linalg.inv(cz) @ pt)
        assert kid.unmapped is not None
        row = kid.unmapped[0]
        np.testing.assert_allclose(row[:2], want, atol=1e-9)
        np.testing.assert_allclose(object_covariance(row)[:2, :2], np.linalg.inv(info), atol=1e-12)
        assert row[4] == 0.5
    assert kids[0].unmapped is not None
    np.testing.assert_array_equal(kids[0].unmapped[0, 2:4], 0.0)  # static: no velocity
    # a static object's next re-sighting stays static at no further prior cost
    again = resighting_children(kids[0], 0.1, 3.0, 0.75, cfg, 0.0, lambda r: range_sigma(r, cfg))
    assert len(again) == 1
    assert again[0].unmapped is not None
    assert again[0].unmapped[0, 5] == STATIC
    # a measurement far from the point is not a re-sighting; the point is forgotten after unmapped_forget
    assert resighting_children(same, -0.5, 1.0, 0.5, cfg, 0.0, lambda r: range_sigma(r, cfg)) == []
    late = cfg.unmapped_forget + 0.1
    assert resighting_children(same, 0.1, 3.0, late, cfg, 0.0, lambda r: range_sigma(r, cfg)) == []


def test_a_moving_object_is_followed_by_its_velocity() -> None:
    """An object crossing 2 m ahead at 0.2 m/s, sighted at 4 frames/s without noise: the moving mode's
    velocity converges to the truth and its re-sightings score above the static mode's."""
    cfg = _cfg()
    hyp = Hypothesis.from_pose(np.zeros(3), np.eye(3) * 1e-8, sigma_gain=0.0)
    node = Node(hyp, 0, -1, None, 0)
    node = Node(hyp, 0, -1, None, 0, remember(node, 0.0, 2.0, 0.0, cfg, 0.05))
    moving = static = node
    for i in range(1, 17):
        t = 0.25 * i
        y = 0.2 * t
        b, r = math.atan2(y, 2.0), math.hypot(2.0, y)
        kids_m = resighting_children(moving, b, r, t, cfg, 0.0, lambda z: range_sigma(z, cfg))
        kids_s = resighting_children(static, b, r, t, cfg, 0.0, lambda z: range_sigma(z, cfg))
        moving = next(k for k in kids_m if k.unmapped is not None and k.unmapped[0, 5] == MOVING)
        stat = [k for k in kids_s if k.unmapped is not None and k.unmapped[0, 5] == STATIC]
        if stat:
            static = stat[0]
    assert moving.unmapped is not None
    np.testing.assert_allclose(moving.unmapped[0, 2:4], [0.0, 0.2], atol=0.03)
    assert moving.hyp.log_weight > static.hyp.log_weight


def test_memory_is_bounded_and_off_when_forget_is_zero() -> None:
    cfg = _cfg()
    hyp = Hypothesis.from_pose(np.zeros(3), np.eye(3) * 1e-6, sigma_gain=0.0)
    node = Node(hyp, 0, -1, None, 0)
    for i in range(MAX_UNMAPPED + 3):
        node = Node(hyp, 0, -1, None, 0, remember(node, 0.05 * i, 2.0, 0.1 * i, cfg, 0.05))
    assert node.unmapped is not None
    assert node.unmapped.shape[0] == MAX_UNMAPPED
    assert node.unmapped[-1, 4] == pytest.approx(0.1 * (MAX_UNMAPPED + 2))
    off = _cfg(unmapped_forget=0.0)
    assert remember(Node(hyp, 0, -1, None, 0), 0.0, 2.0, 0.0, off, 0.05) is None
    lc = log_clutter_range(off)
    kids = branch_range(Node(hyp, 0, -1, None, 0), 0.0, 2.0, 0.0, np.array([[5.0, 5.0]]), off, lc, 0.0)
    assert [k.unmapped for k in kids] == [None]


def _parked_object_run(forget: float) -> tuple[FloatArray, FloatArray]:
    """A robot standing at the origin sees only an unmapped object 2 m ahead for 5 s (4 frames/s),
    then a landmark at (3, 2); the bank holds the truth and a pose 1 m to the left that explains the
    object as the map landmark at (2, 1). Returns the best hypothesis' pose after each event."""
    lm = np.array([[2.0, 1.0], [3.0, 2.0]])
    stamps = np.r_[np.arange(20) * 0.25, 5.0 + np.arange(8) * 0.25]
    bearings = np.r_[np.zeros(20), np.full(8, math.atan2(2.0, 3.0))]
    ranges = np.r_[np.full(20, 2.0), np.full(8, math.hypot(3.0, 2.0))]
    k = stamps.size
    cov0 = np.diag([0.05**2, 0.05**2, 0.01**2])
    wrong = np.array([0.0, 1.0, 0.0])
    hyps = [Hypothesis.from_pose(np.zeros(3), cov0, sigma_gain=0.0),
            Hypothesis.from_pose(wrong, cov0, sigma_gain=0.0, log_weight=-3.0)]  # fmt: skip
    tr = track_mht(hyps, stamps, bearings, np.zeros((k, 3)), np.zeros((k, 3, 3)), lm,
                   _cfg(unmapped_forget=forget), ranges=ranges)  # fmt: skip
    return tr.centers, tr.runner_up


def test_parked_object_does_not_overturn_the_true_pose() -> None:
    """Without the memory the wrong pose gains ~7 nats per frame and the truth is pruned before the
    landmark comes into view; with it the truth pays the object's birth once and is best again as
    soon as the landmark is seen."""
    off, _ = _parked_object_run(0.0)
    on, _ = _parked_object_run(5.0)
    assert np.hypot(*off[-1, :2]) > 0.5  # the wrong pose won for good
    assert np.hypot(*on[-1, :2]) < 0.05


def test_carried_objects_keep_their_place_relative_to_the_pose() -> None:
    """`carried` moves the objects rigidly with a pose correction: each object's position and velocity
    in the robot frame are unchanged, the covariance keeps its eigenvalues, and no correction is the
    identity."""
    from loc2d.estimation._bearing_mht_unmapped import carried
    from loc2d.geometry.poses import relative_pose

    cfg = _cfg()
    hyp = Hypothesis.from_pose(np.zeros(3), np.eye(3) * 1e-6, sigma_gain=0.0)
    node = Node(hyp, 0, -1, None, 0)
    for i in range(3):
        node = Node(hyp, 0, -1, None, 0, remember(node, 0.2 * i - 0.2, 2.0 + i, 0.1 * i, cfg, 0.05))
    mem = node.unmapped
    assert mem is not None
    mem = mem.copy()
    mem[:, 2:4] = [[0.1, -0.2], [0.0, 0.3], [0.2, 0.2]]
    old, new = np.array([0.3, -0.2, 0.4]), np.array([0.45, -0.1, 0.55])
    out = carried(mem, old, new)
    assert out is not None
    for a, b in zip(mem, out, strict=True):
        ra = relative_pose(old, np.r_[a[:2], 0.0])
        rb = relative_pose(new, np.r_[b[:2], 0.0])
        np.testing.assert_allclose(ra[:2], rb[:2], atol=1e-12)
        c, s = math.cos(0.15), math.sin(0.15)
        np.testing.assert_allclose(b[2:4], np.array([[c, -s], [s, c]]) @ a[2:4], atol=1e-12)
        np.testing.assert_allclose(np.linalg.eigvalsh(object_covariance(b)),
                                   np.linalg.eigvalsh(object_covariance(a)), atol=1e-12)  # fmt: skip
    same = carried(mem, old, old)
    assert same is not None
    np.testing.assert_allclose(same, mem, atol=1e-12)
    assert carried(None, old, new) is None


def test_static_object_covariance_is_consistent() -> None:
    """Monte Carlo NEES of a static object's fused position after 8 noisy sightings (σ_β = 0.01,
    σ_ρ = 0.05) from a known pose: N = 300 trials, N·NEES̄ ~ χ²(2N): 99 % band [1.79, 2.22]."""
    from scipy.stats import chi2

    cfg = _cfg(range_gate=60.0)  # no sighting gated out: the test is about the covariance
    hyp = Hypothesis.from_pose(np.zeros(3), np.eye(3) * 1e-12, sigma_gain=0.0)
    truth = np.array([2.5, 0.8])
    b0, r0 = math.atan2(truth[1], truth[0]), float(np.hypot(*truth))
    rng = np.random.default_rng(11)
    vals = []
    n = 300
    for _ in range(n):
        first = remember(Node(hyp, 0, -1, None, 0), b0 + rng.normal(0, 0.01), r0 + rng.normal(0, 0.05), 0.0,
                         cfg, 0.05)  # fmt: skip
        node = Node(hyp, 0, -1, None, 0, first)
        for i in range(1, 8):
            b, r = b0 + rng.normal(0, 0.01), r0 + rng.normal(0, 0.05)
            kids = resighting_children(node, b, r, 0.25 * i, cfg, 0.0, lambda z: 0.05 + 0.0 * z)
            node = next(k for k in kids if k.unmapped is not None and k.unmapped[0, 5] == STATIC)
        assert node.unmapped is not None
        e = node.unmapped[0, :2] - truth
        vals.append(float(e @ np.linalg.solve(object_covariance(node.unmapped[0])[:2, :2], e)))
    lo, hi = chi2.ppf(0.005, 2 * n) / n, chi2.ppf(0.995, 2 * n) / n
    assert lo < float(np.mean(vals)) < hi
