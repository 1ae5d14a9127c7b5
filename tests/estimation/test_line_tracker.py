"""The self-starting line tracker: search → bank → track, ambiguity, kidnap recovery."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.line_ekf import LineEkfModel, extract
from loc2d.estimation.line_matching import Correction
from loc2d.estimation.line_tracker import LineTracker, Mode, TrackerConfig, TrackerStep, WindowScan
from loc2d.maps.builtin import builtin_line_map
from loc2d.maps.linemap import LineMap
from loc2d.sensors.lrf import LaserScanner, simulate
from loc2d.sensors.odometry import PoseIncrement

SCANNER = LaserScanner.create(fov_deg=360.0, resolution_deg=1.0, max_range=15.0, sigma_d=0.01)
COV0 = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])


class _Report(NamedTuple):
    status: str
    protection_m: float
    explained: float


class _Monitor:
    """Stand-in monitor: tracking while at least 3 lines matched, lost otherwise."""

    def reset(self) -> None:
        self.n = 0

    def update(self, model: LineEkfModel, correction: Correction, ranges: np.ndarray, angles: np.ndarray,
               stamp: float) -> _Report:  # fmt: skip
        self.n += 1
        sigma = math.sqrt(float(np.linalg.eigvalsh(correction.belief.cov[:2, :2])[-1]))
        ok = correction.n_matched >= 3
        return _Report("tracking" if ok else "lost", 5.0 * sigma, 1.0 if ok else 0.0)


class _Oracle:
    """Stand-in global search: proposes the given poses (the truth among decoys); with ``follow``
    set, ``poses[follow]`` is the robot's pose at the current scan (`_drive` sets ``now``)."""

    def __init__(self) -> None:
        self.poses: list[np.ndarray] = []
        self.calls = 0
        self.follow: int | None = None
        self.now: np.ndarray | None = None

    def __call__(
        self, window: Sequence[WindowScan], ranges: np.ndarray, angles: np.ndarray
    ) -> list[Gaussian]:
        self.calls += 1
        assert window  # the tracker always passes the current scan
        poses = list(self.poses)
        if self.follow is not None and self.now is not None:
            poses[self.follow] = self.now
        return [Gaussian(p.astype(float), COV0) for p in poses]


def _drive(tracker: LineTracker, lm: LineMap, poses: np.ndarray, seed: int = 0) -> list[TrackerStep]:
    rng = np.random.default_rng(seed)
    out = []
    for k, pose in enumerate(poses):
        inc = None
        if k:
            d = np.array(poses[k]) - np.array(poses[k - 1])
            c, s = math.cos(poses[k - 1][2]), math.sin(poses[k - 1][2])
            local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])
            inc = PoseIncrement(local, np.diag([1e-6, 1e-6, 1e-6]))
        scan = simulate(SCANNER, lm, pose, rng)
        if isinstance(tracker.hypothesize, _Oracle):
            tracker.hypothesize.now = np.array(pose, dtype=float)
        lines = extract(tracker.model, scan.ranges, scan.angles)
        out.append(tracker.step(0.1 * k, inc, lines, scan.ranges, scan.angles))
    return out


def _straight(start: np.ndarray, n: int, step: float = 0.02) -> np.ndarray:
    return np.array([start + np.array([k * step * math.cos(start[2]), k * step * math.sin(start[2]), 0.0])
                     for k in range(n)])  # fmt: skip


def test_starts_itself_on_an_asymmetric_map() -> None:
    lm = builtin_line_map("office")
    model = LineEkfModel.create(lm, sigma_d=0.01, max_range=15.0)
    oracle = _Oracle()
    truth = _straight(np.array([6.0, 6.5, 0.0]), 12, step=0.1)
    oracle.poses = [np.array([10.0, 3.0, math.pi / 2]), truth[0], np.array([20.0, 6.5, math.pi])]
    oracle.follow = 1
    tr = LineTracker(model, oracle, _Monitor(), TrackerConfig(search_every=1))
    steps = _drive(tr, lm, truth)
    assert steps[0].status == "initializing"
    assert steps[-1].status == "tracking"
    assert tr.mode is Mode.TRACK
    assert steps[-1].belief is not None
    assert np.linalg.norm(steps[-1].belief.mean[:2] - truth[-1, :2]) < 0.05
    assert math.isfinite(steps[-1].protection_m)
    assert all(math.isinf(s.protection_m) for s in steps if s.status != "tracking")


def test_symmetric_map_is_reported_ambiguous() -> None:
    c = [[0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [0.0, 4.0]]
    lm = LineMap.from_segments([[c[i], c[(i + 1) % 4]] for i in range(4)])
    model = LineEkfModel.create(lm, sigma_d=0.01, max_range=15.0)
    truth = np.tile(np.array([1.5, 1.2, 0.3]), (40, 1))
    oracle = _Oracle()
    oracle.poses = [truth[0], np.array([4.5, 2.8, 0.3 + math.pi])]
    cfg = TrackerConfig(search_every=1)
    tr = LineTracker(model, oracle, _Monitor(), cfg)
    steps = _drive(tr, lm, truth)
    assert all(s.status != "tracking" for s in steps)
    assert steps[-1].status == "ambiguous"
    assert steps[-1].candidates.shape == (2, 3)


def test_kidnap_is_detected_and_recovered() -> None:
    lm = builtin_line_map("office")
    model = LineEkfModel.create(lm, sigma_d=0.01, max_range=15.0)
    before = _straight(np.array([6.0, 6.5, 0.0]), 20, step=0.05)
    after = _straight(np.array([20.0, 4.0, math.pi / 2]), 40, step=0.05)
    oracle = _Oracle()
    oracle.poses = [after[0]]
    oracle.follow = 0
    cfg = TrackerConfig(relocalize_after_s=0.3, relocalize_every_s=0.2)
    tr = LineTracker(model, oracle, _Monitor(), cfg, prior=Gaussian(before[0], COV0))
    # the robot is carried: its odometry says it did not move across the jump
    rng = np.random.default_rng(2)
    status = []
    for k in range(60):
        pose = before[k] if k < 20 else after[k - 20]
        inc = None if k in (0, 20) else PoseIncrement(
            np.array([0.05, 0.0, 0.0]), np.diag([1e-6, 1e-6, 1e-6]))  # fmt: skip
        scan = simulate(SCANNER, lm, pose, rng)
        oracle.now = pose
        st = tr.step(0.1 * k, inc, extract(model, scan.ranges, scan.angles), scan.ranges, scan.angles)
        status.append(st.status)
    assert all(s == "tracking" for s in status[:20])
    first_bad = next(k for k in range(20, 60) if status[k] != "tracking")
    assert first_bad - 20 <= 2
    assert status[-1] == "tracking"
    assert tr.belief is not None
    assert np.linalg.norm(tr.belief.mean[:2] - after[-1, :2]) < 0.05
    assert oracle.calls >= 1


def test_bad_config() -> None:
    with pytest.raises(InputError):
        TrackerConfig(search_every=0)
    with pytest.raises(InputError):
        TrackerConfig(relocalize_after_s=math.nan)


class _Fading(_Oracle):
    """Proposes the truth (``poses[follow]``) on the first call only, then the decoys alone."""

    def __call__(
        self, window: Sequence[WindowScan], ranges: np.ndarray, angles: np.ndarray
    ) -> list[Gaussian]:
        found = super().__call__(window, ranges, angles)
        return found if self.calls == 1 else [g for i, g in enumerate(found) if i != self.follow]


@pytest.mark.parametrize("confirm_m", [0.5, 0.0])
def test_winner_needs_a_later_global_attempt_to_agree(confirm_m: float) -> None:
    """A bank's winner that a fresh global attempt on the scan it wins on does not propose is not
    handed over (the decoys join the bank instead); with the check off the same run tracks."""
    lm = builtin_line_map("office")
    model = LineEkfModel.create(lm, sigma_d=0.01, max_range=15.0)
    oracle = _Fading()
    truth = _straight(np.array([6.0, 6.5, 0.0]), 14, step=0.1)
    oracle.poses = [truth[0], np.array([20.0, 6.5, math.pi])]
    oracle.follow = 0
    tr = LineTracker(model, oracle, _Monitor(), TrackerConfig(search_every=1, confirm_m=confirm_m))
    steps = _drive(tr, lm, truth)
    if confirm_m > 0:
        assert all(s.status != "tracking" for s in steps)
        assert tr.mode is Mode.BANK
    else:
        assert steps[-1].status == "tracking"


def test_heading_rescue_recovers_from_a_wrong_odometry_turn() -> None:
    """Tracking along the office corridor, one odometry increment says the robot turned 15° more
    than it did (odometry interpolated at a mistimed stamp): with the rescue the belief's heading
    stays within 1° and every scan matches; without it the lines fail to match on that scan."""
    lm = builtin_line_map("office")
    model = LineEkfModel.create(lm, sigma_d=0.01, max_range=15.0)
    truth = _straight(np.array([6.0, 6.5, 0.0]), 12, step=0.05)
    for turn in (25.0, 0.0):
        tr = LineTracker(model, _Oracle(), _Monitor(), TrackerConfig(rescue_turn_deg=turn),
                         prior=Gaussian(truth[0], COV0))  # fmt: skip
        rng = np.random.default_rng(3)
        worst = 0.0
        matched = []
        for k, pose in enumerate(truth):
            dth = math.radians(15.0) if k == 6 else 0.0
            inc = None if k == 0 else PoseIncrement(np.array([0.05, 0.0, dth]), np.diag([1e-6, 1e-6, 1e-6]))
            scan = simulate(SCANNER, lm, pose, rng)
            st = tr.step(0.1 * k, inc, extract(model, scan.ranges, scan.angles), scan.ranges, scan.angles)
            assert st.belief is not None
            worst = max(worst, abs(math.degrees(float(st.belief.mean[2] - pose[2]))))
            matched.append(st.n_matched)
        if turn > 0:
            assert worst < 1.0
            assert min(matched) >= 3
        else:
            assert matched[6] < 3


class _Refuse(_Monitor):
    """An entry monitor that refuses every candidate."""

    def update(self, model: LineEkfModel, correction: Correction, ranges: np.ndarray, angles: np.ndarray,
               stamp: float) -> _Report:  # fmt: skip
        self.n += 1
        return _Report("degraded", math.inf, 0.0)


def test_entry_monitor_decides_the_hand_over_and_tracking_monitor_takes_over() -> None:
    lm = builtin_line_map("office")
    model = LineEkfModel.create(lm, sigma_d=0.01, max_range=15.0)
    truth = _straight(np.array([6.0, 6.5, 0.0]), 12, step=0.1)
    for entry, handed in ((_Refuse(), False), (_Monitor(), True)):
        oracle = _Oracle()
        oracle.poses = [np.array([10.0, 3.0, math.pi / 2]), truth[0], np.array([20.0, 6.5, math.pi])]
        oracle.follow = 1
        tracking = _Monitor()
        tr = LineTracker(model, oracle, tracking, TrackerConfig(search_every=1), entry_monitor=entry)
        steps = _drive(tr, lm, truth)
        assert (tr.mode is Mode.TRACK) is handed
        assert entry.n > 0  # the candidate was shown to the entry monitor
        if handed:
            k = next(i for i, s in enumerate(steps) if s.status == "tracking")
            assert tracking.n == len(steps) - k  # from the hand-over on, the tracking monitor reports
        else:
            assert all(s.status != "tracking" for s in steps)
            assert tracking.n == 0


class _Blink(_Monitor):
    """Stand-in monitor that fails scans 5–7 (a passing crowd, a kidnapping) and passes the rest."""

    def update(self, model: LineEkfModel, correction: Correction, ranges: np.ndarray, angles: np.ndarray,
               stamp: float) -> _Report:  # fmt: skip
        rep = super().update(model, correction, ranges, angles, stamp)
        return _Report("degraded", math.inf, rep.explained) if 5 <= self.n - 1 <= 7 else rep


@pytest.mark.parametrize(("proposed", "reconfirm"), [("truth", True), ("decoy", True), ("decoy", False)])
def test_a_failed_track_returns_to_tracking_only_when_a_global_attempt_proposes_it(
    proposed: str, reconfirm: bool
) -> None:
    """After the monitor failed a track, its passing again is not enough: a global attempt on that scan
    must propose the track's pose (else it stays degraded and the attempt's poses start a bank)."""
    lm = builtin_line_map("office")
    model = LineEkfModel.create(lm, sigma_d=0.01, max_range=15.0)
    truth = _straight(np.array([6.0, 6.5, 0.0]), 14, step=0.05)
    oracle = _Oracle()
    oracle.poses = [np.array([20.0, 6.5, math.pi])]
    oracle.follow = 0 if proposed == "truth" else None
    cfg = TrackerConfig(reconfirm=reconfirm, relocalize_after_s=10.0)
    tr = LineTracker(model, oracle, _Blink(), cfg, prior=Gaussian(truth[0], COV0))
    status = [s.status for s in _drive(tr, lm, truth)]
    assert status[:5] == ["tracking"] * 5
    assert status[5:8] == ["degraded"] * 3
    if not reconfirm:
        assert status[8] == "tracking"
        assert oracle.calls == 0
    elif proposed == "truth":
        assert status[8:] == ["tracking"] * (len(truth) - 8)
        assert oracle.calls == 1  # one attempt confirmed it; none after
    else:
        assert status[8] != "tracking"
        assert tr.mode is Mode.BANK  # the decoy and the track are weighed against each other
        assert oracle.calls >= 1
