"""The global evaluation loop on synthetic logs with stand-in methods of known behaviour."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian
from loc2d.experiments.global_eval import EvalWindows, evaluate_methods, reference_for
from loc2d.experiments.global_scoring import Trace
from loc2d.io.records import LaserRecord
from loc2d.sensors.odometry import increment_from_poses


def _log(n: int = 3000) -> tuple[list[LaserRecord], np.ndarray, np.ndarray]:
    t = 1000.0 + np.arange(n) * 0.2
    truth = np.stack([10 * np.cos(0.01 * t), 10 * np.sin(0.013 * t), 0.01 * t], axis=-1)
    frame = np.array([1.0, 2.0, 0.5])
    c, s = math.cos(frame[2]), math.sin(frame[2])
    x = frame[0] + c * truth[:, 0] - s * truth[:, 1]
    y = frame[1] + s * truth[:, 0] + c * truth[:, 1]
    odo = np.stack([x, y, truth[:, 2] + frame[2]], axis=-1)
    recs = [LaserRecord(float(ti), np.ones(3), np.zeros(3), 10.0, None, o, i)
            for i, (ti, o) in enumerate(zip(t, odo, strict=True))]  # fmt: skip
    return recs, t, truth


def _truth_at(truth: np.ndarray, t_all: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    return truth[np.searchsorted(t_all, stamps)]


def test_a_perfect_method_and_a_wrong_one_score_as_they_should() -> None:
    recs, t, truth = _log()
    ref = reference_for(recs, t[::10], truth[::10])

    def perfect(win: Sequence[LaserRecord], prior: Gaussian | None) -> Trace:
        st = np.array([r.stamp for r in win])
        # a perfect localizer: lost at the kidnap for 3 scans, then right; initializing for 2 s
        n = len(win)
        status = np.array(["tracking"] * n, dtype=object)
        if prior is None:
            status[st - st[0] < 2.0] = "initializing"
        poses = np.array([truth[np.argmin(np.abs(t - s))] for s in st])
        return Trace(st, poses, status.astype(str), np.full(n, 1.0), np.array([0.01]), 0.001 * n)

    def wrong(win: Sequence[LaserRecord], prior: Gaussian | None) -> Trace:
        st = np.array([r.stamp for r in win])
        n = len(win)
        poses = np.array([truth[np.argmin(np.abs(t - s))] for s in st]) + np.array([3.0, 0.0, 0.0])
        return Trace(st, poses, np.array(["tracking"] * n), np.full(n, 0.5), np.zeros(0), 0.0)

    res = evaluate_methods(recs, ref, {"perfect": perfect, "wrong": wrong},
                           EvalWindows(starts=10, window_s=40.0, kidnaps=0), seed=3)  # fmt: skip
    s = res.summary()["methods"]
    assert s["perfect"]["success_rate"] == 1.0
    assert s["perfect"]["wrong_lock_rate"] == 0.0
    assert s["perfect"]["time_to_lock_median_s"] == pytest.approx(2.0, abs=0.21)
    assert s["perfect"]["tracking_error_median_m"] < 1e-9
    assert s["perfect"]["global_attempt_cpu_median_ms"] == pytest.approx(10.0)
    assert s["wrong"]["success_rate"] == 0.0
    assert s["wrong"]["wrong_lock_rate"] == 1.0
    assert s["wrong"]["exceed_protection_share"] == 1.0
    assert res.tables()[0].rows


def test_kidnap_windows_give_the_method_a_prior_and_jump() -> None:
    recs, t, truth = _log()
    ref = reference_for(recs, t[::10], truth[::10])
    seen: list[tuple[bool, int]] = []

    def stay(win: Sequence[LaserRecord], prior: Gaussian | None) -> Trace:
        assert prior is not None
        st = np.array([r.stamp for r in win])
        odo = np.array([r.pose_odometry for r in win])
        inc = increment_from_poses(odo[:-1], odo[1:])
        jumps = np.flatnonzero(np.all(np.abs(inc) < 1e-9, axis=1))
        seen.append((prior is not None, int(jumps.size)))
        n = len(win)
        poses = np.tile(prior.mean, (n, 1))
        return Trace(st, poses, np.array(["tracking"] * n), np.full(n, 0.1), np.zeros(0), 0.0)

    windows = EvalWindows(starts=0, kidnaps=5, min_jump_m=3.0)
    res = evaluate_methods(recs, ref, {"stay": stay}, windows, seed=1, warm_up=False)
    s = res.summary()["methods"]["stay"]
    assert s["kidnaps"] == 5
    assert all(p and j == 1 for p, j in seen)  # one scan pair without odometry motion: the jump
    assert s["kidnap_left_tracking_rate"] == 0.0
    assert s["kidnap_recovered_rate"] == 0.0


def test_bad_windows_and_logs() -> None:
    with pytest.raises(InputError):
        EvalWindows(window_s=0.0)
    recs, t, truth = _log(10)
    ref = reference_for(recs, t, truth)
    with pytest.raises(InputError):
        evaluate_methods([], ref, {}, EvalWindows())


def test_windows_keep_the_logs_order_when_a_stamp_jumps_back() -> None:
    """A bag's stamp glitches (the Intel bag has hundreds) must not reorder the scans a method sees."""
    recs, t, truth = _log(600)
    glitched = list(range(5, 600, 37))

    for i in glitched:
        recs[i] = replace(recs[i], stamp=recs[i].stamp - 0.5)  # stamped before two earlier scans
    ref = reference_for(recs, t[::10], truth[::10])
    seen: list[list[int]] = []

    def record(win: Sequence[LaserRecord], prior: Gaussian | None) -> Trace:
        seen.append([r.seq for r in win])
        st = np.array([r.stamp for r in win])
        n = len(win)
        return Trace(st, np.zeros((n, 3)), np.array(["lost"] * n), np.full(n, 1.0), np.zeros(0), 0.0)

    evaluate_methods(recs, ref, {"m": record}, EvalWindows(starts=5, window_s=20.0, kidnaps=0), seed=1)
    assert len(seen) == 6  # the unscored warm-up on the first 60 scans, then the 5 windows
    assert seen[0] == list(range(60))
    seen.clear()
    evaluate_methods(recs, ref, {"m": record}, EvalWindows(starts=5, window_s=20.0, kidnaps=0), seed=1,
                     warm_up=False)  # fmt: skip
    assert len(seen) == 5
    for seqs in seen:
        assert seqs == sorted(seqs)  # the log's order
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # contiguous: no scan dropped


def test_repaired_clock_runs_forward_and_keeps_good_stamps() -> None:
    from loc2d.experiments.global_runs import repaired_clock

    recs, t, _ = _log(50)
    bad = [replace(r, stamp=r.stamp - 3.0) if i in (10, 30) else r for i, r in enumerate(recs)]
    fixed = repaired_clock(bad)
    st = np.array([r.stamp for r in fixed])
    assert np.all(np.diff(st) >= 0)
    np.testing.assert_array_equal(np.delete(st, [10, 30]), np.delete(t, [10, 30]))
    np.testing.assert_allclose(st[[10, 30]], t[[10, 30]])  # interpolated between its neighbours
    assert [r.seq for r in fixed] == list(range(50))
    assert repaired_clock(recs) == recs
