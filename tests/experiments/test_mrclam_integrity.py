"""Integrity of the MRCLAM trackers (`loc2d.experiments.mrclam_integrity`) on simulated runs of the
office course (`tests/experiments/mrclam_sim.py`: `loc2d.sim.omni` dead reckoning, a ±0.6 rad camera
with 10 % false bearings)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from loc2d.estimation.bearing_mht import Hypothesis
from loc2d.experiments.mrclam_integrity import integrity_scores
from loc2d.experiments.mrclam_result import EstimatorResult
from loc2d.experiments.mrclam_trackers import Reseeder, Scorer, bank_result, set_membership_result
from loc2d.io.records import interpolate_poses

sys.path.insert(0, str(Path(__file__).parent))
from mrclam_sim import config, run_bank, simulate

#: Failed tests that say "the estimate is inconsistent with the data" (not the weights' ambiguity).
CONSISTENCY = {"nis", "explained", "explained_lost", "consistency", "inconsistent", "contradicted", "spread"}


def _run(
    seed: int, *, start: np.ndarray | None = None, **kw: float
) -> tuple[EstimatorResult, EstimatorResult]:
    data = simulate(np.random.default_rng(seed), **kw)
    cfg = config(reseed=False)
    track = run_bank(data, cfg, start)
    scorer = Scorer(data, 0, "")
    return bank_result(data, track, scorer, cfg, 0.0), set_membership_result(data, 0, track, scorer, cfg)


def _rows(e: EstimatorResult, after: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    assert e.integrity is not None
    rows = e.frame_rows()
    rows = rows[e.stamps[rows] >= after]
    return rows, np.array(e.integrity.names())[rows], e.position_error[rows]


def test_false_alarm_rates_by_monte_carlo() -> None:
    """Correct runs (true start, the trackers never more than 0.15 m off), 4 runs of 40 s: the
    consistency tests (NIS, share associated / fused, CM, empty intersections) raise `degraded` /
    `lost` on ≤ 5 % of the frames (measured 0 %); the weight test calls ≤ 30 % `ambiguous` (measured
    3–15 %: a false bearing next to a landmark's sight line gives two close hypotheses); the set's
    radius always holds the error while tracking, the bank's k σ radius on ≥ 80 % (measured 87–100 %:
    the dead reckoning's correlated bias makes the bank's covariance optimistic by a few cm)."""
    fa_consistency = {"EKF bank": [], "set-membership": []}
    fa_weights = {"EKF bank": [], "set-membership": []}
    for seed in range(4):
        for e in _run(seed):
            assert e.integrity is not None
            rows, names, err = _rows(e, after=5.0)
            assert float(err.max()) < 0.15
            reasons = [set(e.integrity.reasons[i].split()) for i in rows]
            fa_consistency[e.name].append(np.mean([bool(r & CONSISTENCY) for r in reasons]))
            fa_weights[e.name].append(np.mean(names == "ambiguous"))
            trk = names == "tracking"
            inside = err[trk] <= e.integrity.protection[rows][trk]
            assert np.mean(inside) >= (0.999 if e.name == "set-membership" else 0.8)
    for name in fa_consistency:
        assert np.mean(fa_consistency[name]) <= 0.05, (name, fa_consistency[name])
        assert np.mean(fa_weights[name]) <= 0.3, (name, fa_weights[name])


@pytest.mark.parametrize("case", ["kidnap", "wrong start"])
def test_a_lost_run_is_not_reported_tracking_while_wrong(case: str) -> None:
    """Kidnapped (carried 0.3 of the course, unseen by the odometry) or started 1.5 m off, without
    re-seeding: ≥ 90 % of the time more than 1 m off is not `tracking`, no `tracking` stretch more
    than 1 m off lasts over 3 s, and `lost` is reported; the set re-seeds on every `lost`."""
    if case == "kidnap":
        results = _run(1, kidnap_at=20.0)
    else:
        data = simulate(np.random.default_rng(2))
        p0 = interpolate_poses(data.groundtruth_stamps, data.groundtruth, data.events.stamps[:1])[0]
        start = p0 + np.array([1.5, 0.0, 0.0])
        results = _run(2, start=start)
    for e in results:
        assert e.integrity is not None
        names = _rows(e)[1]
        scores = integrity_scores(e.stamps, e.position_error, e.integrity, e.frame_rows())
        assert scores["time_far_s"] > 5.0
        assert scores["not_tracking_while_over"] >= 0.9, (e.name, scores)
        assert scores["longest_wrong_lock_s"] <= 3.0, (e.name, scores)
        assert "lost" in set(names)
    sm = results[1]
    assert sm.integrity is not None
    codes = sm.integrity.names()
    lost = [i for i, s in enumerate(codes[:-1]) if s == "lost"]
    assert lost
    assert sm.n_reinit >= len(lost)
    assert all(codes[i + 1] in ("initializing", "lost") for i in lost)  # a fresh set after each


def test_the_bank_reseeds_when_its_monitor_says_lost() -> None:
    """The bank's re-seeding asks the monitor's lost test: a bank whose position spread exceeds the
    lost σ gets new hypotheses from the window vote; one that explains its bearings gets none."""
    data = simulate(np.random.default_rng(4), duration=15.0)
    cfg = config(reseed=True)
    ev = data.events
    k = int(np.searchsorted(ev.stamps, 12.0))
    truth = interpolate_poses(data.groundtruth_stamps, data.groundtruth, ev.stamps[k : k + 1])[0]
    assoc = np.where(ev.truth[:k] >= 0, ev.truth[:k], -1)
    fine = Hypothesis.from_pose(truth, np.diag([0.01, 0.01, 0.001]))
    assert Reseeder(data, cfg, 0, 0.0)(k, fine, assoc) == []
    spread = Hypothesis.from_pose(truth, np.diag([1.0, 1.0, 0.1]))
    new = Reseeder(data, cfg, 0, 0.0)(k, spread, assoc)
    assert new
    best = min(new, key=lambda h: float(np.hypot(*(h.mean[:2] - truth[:2]))))
    assert float(np.hypot(*(best.mean[:2] - truth[:2]))) < 0.5


def test_integrity_scores_time_the_first_correct_lock() -> None:
    from loc2d.estimation.bearing_integrity import STATUS_CODES, IntegrityTrace
    from loc2d.estimation.localizer_config import LocalizerStatus

    t = np.arange(10.0)
    err = np.array([2.0, 2.0, 0.3, 0.3, 0.3, 0.2, 0.2, 0.2, 0.2, 0.2])
    head = np.array([0.0, 0.0, 0.5, 0.5, 0.05, 0.05, 0.0, 0.0, 0.0, 0.0])  # rad: 0.5 is > 10°
    trk, ini = STATUS_CODES.index(LocalizerStatus.TRACKING), STATUS_CODES.index(LocalizerStatus.INITIALIZING)
    status = np.array([trk, trk, trk, trk, ini, trk, trk, trk, trk, trk], dtype=np.int8)
    z = np.zeros(10)
    tr = IntegrityTrace(status, np.full(10, 1.0), z, z, np.ones(10, dtype=bool), z, ("",) * 10)
    s = integrity_scores(t, err, tr, np.arange(10), heading_error=head)
    assert s["correct_lock_s"] == 5.0  # row 4 is right but initializing; rows 2-3 have the heading wrong
    assert s["longest_wrong_lock_s"] == 2.0
    never = integrity_scores(t, err + 1.0, tr, np.arange(10), heading_error=head)
    assert never["correct_lock_s"] == float("inf")
    assert "correct_lock_s" not in integrity_scores(t, err, tr, np.arange(10))


def test_a_rival_that_explains_the_bearings_as_well_makes_the_bank_ambiguous() -> None:
    from dataclasses import replace

    from loc2d.estimation.bearing_twins import apply_twin
    from loc2d.experiments.mrclam_integrity import rival_flags, twin_flags
    from loc2d.maps.landmark_groups import cluster_landmarks

    data = simulate(np.random.default_rng(5), duration=40.0)
    cfg = config(reseed=False)
    track = run_bank(data, cfg)
    late = data.events.stamps >= data.events.stamps[0] + 2 * cfg.integrity.twin_window
    # the office is not symmetric (without its walls it has look-alikes: the likelihood ignores them)
    plain = rival_flags(data, track, cfg)[late].mean()
    assert plain < 0.5
    assert not twin_flags(data, track, cfg)[late].any()
    # the map with its half-turn image added: the twin trajectory sees the same bearings
    c = data.landmarks.mean(axis=0) + np.array([4.0, 0.0])
    half = np.array([np.pi, 2.0 * c[0], 2.0 * c[1]])
    image = apply_twin(half, np.c_[data.landmarks, np.zeros(len(data.landmarks))])[:, :2]
    lm = np.vstack([data.landmarks, image])
    sym = replace(data, landmarks=lm, member=cluster_landmarks(lm, 0.3).member,
                  area=np.stack([lm.min(axis=0) - 1.0, lm.max(axis=0) + 1.0]))  # fmt: skip
    assert twin_flags(sym, track, cfg)[late].all()
    # a bank gone wrong (its trajectory moved off): the vote's modes out-explain it
    off = replace(track, centers=track.centers + np.array([1.5, -1.0, 0.6]))
    assert rival_flags(data, off, cfg)[late].mean() > max(0.8, plain + 0.4)


def test_the_set_is_not_tracking_while_its_association_source_is_ambiguous() -> None:
    """The set fuses the bank's associations: while the bank is ambiguous for any reason (here its
    twin test on a map with a half-turn image, whose bearings the twin trajectory sees alike), the
    set is not `tracking` either."""
    from dataclasses import replace

    from loc2d.estimation.bearing_twins import apply_twin
    from loc2d.maps.landmark_groups import cluster_landmarks

    data = simulate(np.random.default_rng(5), duration=40.0)
    cfg = config(reseed=False)
    track = run_bank(data, cfg)
    c = data.landmarks.mean(axis=0) + np.array([4.0, 0.0])
    half = np.array([np.pi, 2.0 * c[0], 2.0 * c[1]])
    image = apply_twin(half, np.c_[data.landmarks, np.zeros(len(data.landmarks))])
    lm = np.vstack([data.landmarks, image[:, :2]])
    sym = replace(data, landmarks=lm, member=cluster_landmarks(lm, 0.3).member,
                  area=np.stack([lm.min(axis=0) - 1.0, lm.max(axis=0) + 1.0]))  # fmt: skip
    scorer = Scorer(sym, 0, "")
    rows_b, bank, _ = _rows(bank_result(sym, track, scorer, cfg, 0.0))
    rows_s, sm, _ = _rows(set_membership_result(sym, 0, track, scorer, cfg))
    np.testing.assert_array_equal(rows_b, rows_s)
    ambiguous = bank == "ambiguous"
    assert ambiguous.mean() > 0.5
    assert not np.any(ambiguous & (sm == "tracking"))
    assert np.any(sm == "ambiguous")
