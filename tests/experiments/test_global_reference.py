"""Reference makers of the global-localization evaluation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.experiments.global_reference import dense_reference, pose_error, splice, start_times
from loc2d.geometry.poses import compose_poses
from loc2d.io.records import LaserRecord
from loc2d.sensors.odometry import increment_from_poses


def _path(n: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * 0.2
    poses = np.stack([np.cos(0.05 * t) * 5, np.sin(0.07 * t) * 3, 0.03 * t], axis=-1)
    return t, poses


def test_dense_reference_is_exact_with_perfect_odometry_in_another_frame() -> None:
    t, truth = _path(200)
    frame = np.array([3.0, -2.0, 0.7])
    odo = compose_poses(frame, truth)  # the same motion, expressed in an offset odometry frame
    ref_idx = np.arange(0, 200, 15)
    ref = dense_reference(t, odo, t[ref_idx] + 0.005, truth[ref_idx], max_gap=10.0)
    assert ref.valid.all()
    np.testing.assert_allclose(ref.poses[:, :2], truth[:, :2], atol=1e-9)
    np.testing.assert_allclose(np.cos(ref.poses[:, 2] - truth[:, 2]), 1.0, atol=1e-12)
    assert ref.gap.max() <= 7 * 0.2 + 0.01


def test_dense_reference_marks_scans_far_from_any_anchor_invalid() -> None:
    t, truth = _path(100)
    ref = dense_reference(t, truth, t[[0, 99]], truth[[0, 99]], max_gap=1.0)
    assert ref.valid[:6].all()
    assert ref.valid[-6:].all()
    assert not ref.valid[20:80].any()
    poses, ok = ref.at(t[[0, 50]])
    assert ok.tolist() == [True, False]
    np.testing.assert_allclose(poses[0], truth[0], atol=1e-12)


def test_start_times_are_stratified_and_seeded() -> None:
    a = start_times(10.0, 110.0, 20, np.random.default_rng(0))
    b = start_times(10.0, 110.0, 20, np.random.default_rng(0))
    np.testing.assert_array_equal(a, b)
    strata = np.floor((a - 10.0) / 5.0).astype(int)
    np.testing.assert_array_equal(strata, np.arange(20))
    with pytest.raises(InputError):
        start_times(10.0, 10.0, 3, np.random.default_rng(0))
    with pytest.raises(InputError):
        start_times(0.0, 1.0, 0, np.random.default_rng(0))


def _records(t: np.ndarray, odo: np.ndarray) -> list[LaserRecord]:
    return [LaserRecord(float(s), np.ones(3), np.zeros(3), 10.0, None, o.copy(), i) for i, (s, o) in
            enumerate(zip(t, odo, strict=True))]  # fmt: skip


def test_splice_keeps_time_running_and_the_odometry_continuous() -> None:
    t, truth = _path(300)
    recs = _records(t, truth)
    sp = splice(recs, t, 20.0, 45.0, 5.0, 10.0)
    st = np.array([r.stamp for r in sp.records])
    assert np.all(np.diff(st) > 0)
    assert math.isclose(st[sp.jump] - st[sp.jump - 1], 0.2, abs_tol=1e-9)
    odo = np.array([r.pose_odometry for r in sp.records])
    # no odometry motion across the jump; after it, the original increments
    np.testing.assert_allclose(increment_from_poses(odo[sp.jump - 1], odo[sp.jump]), 0.0, atol=1e-12)
    k = np.flatnonzero(t >= 45.0)[0]
    np.testing.assert_allclose(
        increment_from_poses(odo[sp.jump], odo[sp.jump + 3]), increment_from_poses(truth[k], truth[k + 3]),
        atol=1e-12,
    )  # fmt: skip
    np.testing.assert_allclose(sp.original_stamps[sp.jump], 45.0, atol=0.2)
    with pytest.raises(InputError):
        splice(recs, t, 0.1, 45.0, 5.0, 10.0)


def test_pose_error_wraps_heading() -> None:
    d, h = pose_error(np.array([1.0, 1.0, math.pi - 0.01]), np.array([1.0, 2.0, -math.pi + 0.01]))
    assert d == pytest.approx(1.0)
    assert h == pytest.approx(0.02)


def test_same_scans_pairs_by_content_not_by_stamp() -> None:
    from loc2d.experiments.global_reference import same_scans

    rng = np.random.default_rng(4)
    t = np.arange(50) * 0.2
    ranges = [rng.uniform(0.5, 8.0, 30) for _ in t]
    pick = np.array([3, 10, 11, 40])
    # reference stamps off by up to 1 s (a burst in the log's stamps), one reference scan not in the log
    ref_t = np.concatenate([t[pick] + np.array([0.9, -0.6, 0.4, 0.0]), [5.0]])
    ref_r = [ranges[i] for i in pick] + [rng.uniform(0.5, 8.0, 30)]
    got = same_scans(t, ranges, ref_t, ref_r)
    np.testing.assert_array_equal(got, [*pick.tolist(), -1])
