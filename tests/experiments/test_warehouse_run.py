"""The warehouse run (`loc2d.experiments.warehouse`): a short run from the global start tracks within
the office run's bounds, the kidnapping's bookkeeping, the result's shape, bad settings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.experiments.warehouse import WarehouseRunConfig, global_prior, recovery_after, run
from loc2d.sim.warehouse import WarehouseConfig, warehouse_map

SMALL = WarehouseConfig(n_landmarks=240, n_aisles=4)


def test_short_run_from_the_global_start_stays_within_the_bounds() -> None:
    res = run(WarehouseRunConfig(warehouse=SMALL, duration=6.0, kidnap_time=None, seed=1))
    assert res.init_reason == "ok"
    m = res.metrics
    assert m["pos_max_m"] <= 0.02
    assert m["head_max_deg"] <= 0.5
    assert m["inside"] == 1.0
    assert res.counts["wrong_associations"] == 0
    assert res.counts["fused"] > 0.5 * res.n_events
    assert res.step_us > 0
    s = res.summary()
    assert s["n_landmarks"] == 240
    assert s["recovery_s"] is None
    (table,) = res.tables()
    assert len(table.rows) == 5


def test_kidnapping_excludes_the_unrecovered_events_from_the_score() -> None:
    res = run(WarehouseRunConfig(warehouse=SMALL, duration=6.0, kidnap_time=3.0, kidnap_shift=20.0, seed=1))
    after = res.stamps >= 3.0
    err = np.hypot(*(res.track.centers[:, :2] - res.true_poses[:, :2]).T)
    if res.recovery_s is None:  # never back within 2 cm: nothing after the kidnapping is scored
        assert res.counts["scored_events"] == int(np.count_nonzero(~after))
    else:
        back = res.stamps >= 3.0 + res.recovery_s
        assert np.all(err[back] <= 0.02 + 1e-9)
    assert res.counts["lost"] >= 1 or res.recovery_s == 0.0
    # the truth jumps by 20 s of driving at the kidnapping
    k = int(np.searchsorted(res.stamps, 3.0))
    assert np.linalg.norm(res.true_poses[k, :2] - res.true_poses[k - 1, :2]) > 1.0


def test_kidnapped_robot_recovers_within_two_seconds_by_the_moving_reinitialisation() -> None:
    res = run(WarehouseRunConfig(warehouse=SMALL, duration=6.0, kidnap_time=2.0, kidnap_shift=3.0, seed=2))
    assert res.recovery_s is not None
    assert res.recovery_s <= 2.0
    assert len(res.reinit_events) >= 1
    assert res.summary()["reinitialisations"]["outcomes"].get("ok", 0) >= 1
    assert res.metrics["inside"] == 1.0
    k = res.reinit_events[-1]
    assert np.hypot(*(res.track.centers[k, :2] - res.true_poses[k, :2])) < 0.02


def test_recovery_needs_the_error_to_stay_within_the_bounds_for_the_hold() -> None:
    t = np.arange(0.0, 10.0, 0.1)
    truth = np.zeros((t.size, 3))
    est = truth.copy()
    est[(t >= 2.0) & (t < 3.0), 0] = 1.0  # lost after the kidnapping at 2 s
    est[(t >= 4.0) & (t < 4.5), 0] = 0.05  # a short excursion after a brief re-lock
    assert recovery_after(t, est, truth, 2.0, 0.5) == pytest.approx(1.0)
    assert recovery_after(t, est, truth, 2.0, 2.0) == pytest.approx(2.5)
    est[t >= 2.0, 0] = 1.0
    assert recovery_after(t, est, truth, 2.0, 2.0) is None


def test_global_prior_contains_the_map() -> None:
    m = warehouse_map(SMALL, np.random.default_rng(0))
    prior = global_prior(m)
    lo, hi = m.bounds
    for x in (lo[0], hi[0]):
        for y in (lo[1], hi[1]):
            assert prior.contains(np.array([x, y, math.pi]))


def test_bad_settings() -> None:
    with pytest.raises(InputError):
        WarehouseRunConfig(duration=0.0)
    with pytest.raises(InputError):
        WarehouseRunConfig(duration=10.0, kidnap_time=12.0)
    with pytest.raises(InputError):
        WarehouseRunConfig(kidnap_shift=-1.0)
    with pytest.raises(InputError):
        WarehouseRunConfig(reinit_sweeps=0)


def test_heading_calibration_keeps_the_run_within_the_bounds() -> None:
    cfg = WarehouseRunConfig(warehouse=SMALL, duration=6.0, kidnap_time=None, seed=1, calibration="heading")
    res = run(cfg)
    assert res.init_reason == "ok"
    assert res.metrics["inside"] == 1.0
    assert res.metrics["pos_max_m"] <= 0.02
    assert res.metrics["head_max_deg"] <= 0.5
    assert res.counts["fused"] > 0.5 * res.n_events
    assert res.summary()["calibration"] == "heading"
    with pytest.raises(InputError, match="calibration"):
        WarehouseRunConfig(calibration="all")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="calibration_chunk"):
        WarehouseRunConfig(calibration_chunk=0.0)
