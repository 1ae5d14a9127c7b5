"""Scoring a global-start window: lock, wrong lock, held, protection exceedance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.experiments.global_scoring import LockCriteria, Trace, score_window


def _trace(status: list[str], err_m: list[float], prot: float = 0.5) -> tuple[Trace, np.ndarray]:
    n = len(status)
    ref = np.zeros((n, 3))
    ref[:, 0] = np.arange(n) * 0.1
    poses = ref.copy()
    poses[:, 1] += np.asarray(err_m)
    t = np.arange(n) * 1.0
    return Trace(t, poses, np.array(status), np.full(n, prot)), ref


def test_lock_after_initializing_is_found_and_timed() -> None:
    status = ["initializing"] * 4 + ["tracking"] * 20
    tr, ref = _trace(status, [5.0] * 4 + [0.1] * 20)
    s = score_window(tr, ref, np.ones(24, dtype=bool))
    assert s.locked
    assert s.lock_time == 4.0
    assert not s.wrong_lock
    assert s.status_share["initializing"] == pytest.approx(4 / 24)
    assert s.errors_m.shape == (20,)
    assert s.exceed_share == 0.0


def test_tracking_far_off_is_a_wrong_lock_and_no_success() -> None:
    tr, ref = _trace(["tracking"] * 10, [2.0] * 10, prot=3.0)
    s = score_window(tr, ref, np.ones(10, dtype=bool))
    assert s.wrong_lock
    assert s.wrong_lock_position
    assert not s.locked
    assert math.isinf(s.lock_time)
    assert s.exceed_share == 0.0  # inside its (large) protection radius


def test_a_lock_that_is_not_held_does_not_count() -> None:
    err = [0.1, 0.1, 0.8, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
    tr, ref = _trace(["tracking"] * 12, err)
    s = score_window(tr, ref, np.ones(12, dtype=bool), LockCriteria(hold_s=3.0))
    assert s.lock_time == 3.0
    assert s.exceed_share == pytest.approx(1 / 12)


def test_lock_later_than_the_window_is_not_a_success() -> None:
    tr, ref = _trace(["initializing"] * 40 + ["tracking"] * 10, [0.0] * 50)
    s = score_window(tr, ref, np.ones(50, dtype=bool), LockCriteria(within_s=30.0, hold_s=2.0))
    assert s.lock_time == 40.0
    assert not s.locked


def test_kidnap_origin_times_leaving_tracking() -> None:
    status = ["tracking"] * 10 + ["tracking", "degraded", "lost"] + ["tracking"] * 10
    err = [0.0] * 10 + [3.0, 3.0, 3.0] + [0.05] * 10
    tr, ref = _trace(status, err, prot=0.2)
    s = score_window(tr, ref, np.ones(23, dtype=bool), LockCriteria(hold_s=3.0), origin=10)
    assert s.left_tracking_s == 1.0
    assert s.lock_time == 3.0
    assert not s.wrong_lock  # scan 10 is tracking 3 m off, but that is the detection delay
    late = list(status)
    late[15] = "tracking"
    err2 = list(err)
    err2[15] = 2.0
    tr2, ref2 = _trace(late, err2, prot=0.2)
    s2 = score_window(tr2, ref2, np.ones(23, dtype=bool), LockCriteria(hold_s=3.0), origin=10)
    assert s2.wrong_lock
    assert s2.wrong_lock_position


def test_scans_without_reference_are_not_judged() -> None:
    tr, ref = _trace(["tracking"] * 6, [2.0, 0.1, 0.1, 0.1, 0.1, 0.1])
    ok = np.array([False, True, True, True, True, True])
    s = score_window(tr, ref, ok, LockCriteria(hold_s=2.0))
    assert not s.wrong_lock
    assert s.lock_time == 1.0


def test_bad_inputs() -> None:
    tr, ref = _trace(["tracking"] * 3, [0.0] * 3)
    with pytest.raises(InputError):
        score_window(tr, ref[:2], np.ones(3, dtype=bool))
    with pytest.raises(InputError):
        LockCriteria(correct_m=-1.0)
