"""A line-map localizer that starts itself and recovers: global search, hypothesis bank, EKF tracking.

The three modes (`Mode`) and what moves between them:

``search``  no pose yet. Every ``search_every``-th scan a global attempt (the injected `Hypothesize`,
            e.g. `loc2d.estimation.global_lines`) proposes poses from the scan's lines (or a window of
            recent scans joined by odometry); when it finds some, they seed a bank. Status
            ``initializing``.
``bank``    several hypotheses weighed scan by scan (`loc2d.estimation.line_bank`); status
            ``initializing`` (or ``ambiguous`` when the bank cannot decide, e.g. a symmetric map);
            when one wins and the integrity monitor, reset, passes it on that scan (a look-alike
            place 90° or 180° round can fit the bank's line likelihood for a few scans while the
            beams or the NIS already say no), its EKF is kept and the mode is ``track``; else the
            bank weighs on; a bank that matches nothing for a while goes back to ``search``. The
            hand-over may use a stricter monitor than tracking does (``entry_monitor``: hysteresis,
            strict tests to enter ``tracking``, the calibrated ones to stay in it).
            While searching or weighing, a new global attempt every ``search_every`` scans adds
            the poses not already in the bank.
``track``   one line EKF (`loc2d.estimation.line_ekf`); each scan's status and protection radius come
            from the injected integrity `Monitor`. When the status is not ``tracking`` for
            ``relocalize_after_s`` of log time (a kidnapping, a wrong lock), a global attempt every
            ``relocalize_every_s`` runs in the background of tracking; poses it finds away from the
            current one start a bank together with the current belief, and the bank decides. The
            status stays the monitor's until then. A scan whose lines mostly fail to match the
            prediction is corrected again from turned predictions (the heading rescue,
            `LineTracker._rescue`): a wrong odometry heading increment is not a reason to drift.

With an initial pose (a prior) the tracker starts in ``track`` with it.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np

from loc2d._typing import FloatArray
from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.line_bank import (
    BankConfig,
    BankState,
    BankStatus,
    bank_add,
    bank_init,
    bank_step,
    scan_log_likelihood,
)
from loc2d.estimation.line_ekf import LineEkfModel, correct, predict_odometry
from loc2d.estimation.line_matching import Correction
from loc2d.features.extract import ExtractedLines
from loc2d.geometry.angles import wrap_angle
from loc2d.sensors.odometry import PoseIncrement

__all__ = [
    "Hypothesize",
    "IntegrityLike",
    "LineTracker",
    "Mode",
    "Monitor",
    "TrackerConfig",
    "TrackerStep",
    "WindowScan",
]


class Mode(enum.StrEnum):
    SEARCH = "search"
    BANK = "bank"
    TRACK = "track"


class WindowScan(NamedTuple):
    """One scan of the recent window: its lines and the odometry increment that led to it."""

    lines: ExtractedLines
    increment: PoseIncrement | None


#: A global attempt: (recent scans, oldest first; the last scan's ranges and angles) -> candidate poses.
Hypothesize = Callable[[Sequence[WindowScan], FloatArray, FloatArray], Sequence[Gaussian]]


class IntegrityLike(Protocol):
    @property
    def status(self) -> str: ...
    @property
    def protection_m(self) -> float: ...
    @property
    def explained(self) -> float: ...


class Monitor(Protocol):
    """The integrity monitor of the tracked EKF (e.g. `loc2d.estimation.line_integrity`)."""

    def reset(self) -> None: ...

    def update(
        self,
        model: LineEkfModel,
        correction: Correction,
        ranges: FloatArray,
        angles: FloatArray,
        stamp: float,
    ) -> IntegrityLike: ...


@dataclass(frozen=True)
class TrackerConfig:
    """When to search, relocalize and hand over (seconds are log time).

    Attributes
    ----------
    bank : the hypothesis bank's rules
    search_every : scans between global attempts while there is no pose (1: every scan)
    window : scans joined by odometry that a global attempt sees (1: the current scan only)
    relocalize_after_s : a status other than ``tracking`` held this long starts background relocalization
    relocalize_every_s : log time between background global attempts
    newcomer_log_weight : log weight (relative to the bank's total) of a pose added to a running bank
    min_search_lines : a global attempt runs only on a scan with at least this many usable lines (4):
        with two or three lines nearly every corner of a building fits, the candidates a search keeps
        need not include the true pose, and a bank of the wrong ones would pick one of them
    rescue_turn_deg, rescue_step_deg, rescue_share, rescue_min_lines : heading rescue while tracking
        (see `LineTracker`): when fewer than ``rescue_share`` of a scan's usable lines (at least
        ``rescue_min_lines``) match, the correction is retried from the prediction turned by
        ±``rescue_step_deg``, ±2·step, … up to ±``rescue_turn_deg`` (25°; 0 turns it off)
    confirm_m, confirm_deg : a bank's winner must have been proposed again, within ``confirm_m``
        and ``confirm_deg``, by a global attempt after the one that added it (the attempts while
        weighing, or a fresh one on the scan it wins on; the attempts' other poses join the bank and
        it weighs on; on a scan with fewer than ``min_search_lines`` lines the winner waits): an
        independent look at a later scan; ``confirm_m`` 0 turns the check off
    probation_scans : the monitor watches a confirmed winner (its window kept while the bank weighs
        on, even when another hypothesis leads for a while); it is handed over when the monitor
        passes it, or, once the monitor has failed it, after this many consecutive passes (25)
    bank_search_every_s : while a bank weighs, global attempts (every ``search_every`` scans) run
        at most once per this much log time (0: no limit). They were most of the line method's CPU
        on the Intel log, but they also re-propose (confirm) and replace the bank's poses: at 1 s
        the CPU per scan fell from 1.45 to 0.89 ms on 45 start windows, and 2 of them locked wrong
        (0 without the limit)
    reconfirm : a track that the monitor failed goes back to ``tracking`` only when a global attempt
        on a later scan proposes it again (``confirm_m``, ``confirm_deg``); until then it is
        ``degraded``. After a kidnapping the EKF can settle on a wrong pose that the monitor then
        passes: on the Intel log that re-locked wrong after 8 % of 88 kidnappings
    """

    bank: BankConfig = field(default_factory=BankConfig)
    search_every: int = 2
    window: int = 1
    relocalize_after_s: float = 1.0
    relocalize_every_s: float = 1.0
    newcomer_log_weight: float = math.log(1e-2)
    min_search_lines: int = 4
    rescue_turn_deg: float = 25.0
    rescue_step_deg: float = 2.5
    rescue_share: float = 0.5
    rescue_min_lines: int = 3
    confirm_m: float = 0.5
    confirm_deg: float = 10.0
    probation_scans: int = 25
    bank_search_every_s: float = 0.0
    reconfirm: bool = True

    def __post_init__(self) -> None:
        if self.search_every < 1 or self.window < 1 or self.min_search_lines < 0:
            raise InputError("search_every and window must be ≥ 1 scan, min_search_lines ≥ 0")
        if not (0.0 <= self.rescue_turn_deg < 90.0 and self.rescue_step_deg > 0.0):
            raise InputError("tracker rescue_turn_deg must be in [0, 90) and rescue_step_deg > 0")
        if self.probation_scans < 1:
            raise InputError(f"tracker probation_scans must be ≥ 1, got {self.probation_scans}")
        if not 0.0 <= self.rescue_share <= 1.0 or self.rescue_min_lines < 1:
            raise InputError("tracker rescue_share must be in [0, 1] and rescue_min_lines ≥ 1")
        keys = ("relocalize_after_s", "relocalize_every_s", "confirm_m", "confirm_deg", "bank_search_every_s")
        for key in keys:
            v = float(getattr(self, key))
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"{key} must be a finite non-negative time, got {v}")


class TrackerStep(NamedTuple):
    """One scan's result: the belief (the best hypothesis while weighing; None before any), the status,
    the protection radius [m] (inf unless ``tracking``), matched and extracted lines, the share of the
    scan explained (NaN when not computed), the mode, the candidate poses (H, 3), the global attempt's
    CPU time [s] on this scan (0 if none), and the correction of the tracked (or best) filter."""

    belief: Gaussian | None
    status: str
    protection_m: float
    n_matched: int
    n_lines: int
    explained: float
    mode: Mode
    candidates: FloatArray
    global_cpu: float
    correction: Correction | None = None


def _far_from(candidates: Sequence[Gaussian], others: Sequence[Gaussian], d2_max: float) -> list[Gaussian]:
    out = []
    for c in candidates:
        near = False
        for o in others:
            d = c.mean - o.mean
            d[2] = wrap_angle(d[2])
            try:
                near = float(d @ np.linalg.solve(c.cov + o.cov, d)) <= d2_max
            except np.linalg.LinAlgError:
                near = False
            if near:
                break
        if not near:
            out.append(c)
    return out


class LineTracker:
    """The self-starting line localizer (see the module docstring). Feed it `step` once per scan."""

    def __init__(
        self,
        model: LineEkfModel,
        hypothesize: Hypothesize,
        monitor: Monitor,
        config: TrackerConfig | None = None,
        *,
        prior: Gaussian | None = None,
        clock: Callable[[], float] | None = None,
        entry_monitor: Monitor | None = None,
    ) -> None:
        import time

        self.model = model
        self.hypothesize = hypothesize
        self.monitor = monitor
        self.entry_monitor = entry_monitor or monitor
        self.config = config or TrackerConfig()
        self.clock = clock or time.process_time
        self.window: deque[WindowScan] = deque(maxlen=self.config.window)
        self.reset(prior)

    def reset(self, prior: Gaussian | None = None) -> None:
        """Forget everything; start tracking ``prior`` or searching without one."""
        self.mode = Mode.TRACK if prior is not None else Mode.SEARCH
        self.belief: Gaussian | None = prior
        self.bank: BankState | None = None
        self.confirmed: set[int] = set()
        self.trial = -1  # the bank hypothesis (id) the monitor is watching before a hand-over
        self.trial_passes = 0
        self.trial_failed = False
        self.recovering = False
        self.scans = 0
        self.bad_since: float | None = None
        self.last_attempt = -math.inf
        self.bank_attempt = -math.inf
        self.since_attempt = self.config.search_every - 1
        self.last_status = "tracking" if prior is not None else "initializing"
        self.window.clear()
        self.monitor.reset()
        self.entry_monitor.reset()

    # ------------------------------------------------------------------------------ global attempts
    def _attempt(self, ranges: FloatArray, angles: FloatArray) -> tuple[list[Gaussian], float]:
        t0 = self.clock()
        found = list(self.hypothesize(tuple(self.window), ranges, angles))
        return found, self.clock() - t0

    def _near(self, a: Gaussian, b: Gaussian) -> bool:
        d = a.mean - b.mean
        turn = abs(float(wrap_angle(d[2])))
        cfg = self.config
        return math.hypot(d[0], d[1]) <= cfg.confirm_m and turn <= math.radians(cfg.confirm_deg)

    def _seed(self, found: list[Gaussian], keep: Sequence[Gaussian] = ()) -> None:
        if self.bank is not None:  # bank poses a later attempt proposes again are confirmed
            for hid, b in zip(self.bank.ids.tolist(), self.bank.beliefs, strict=True):
                if any(self._near(g, b) for g in found):
                    self.confirmed.add(int(hid))
        new = _far_from(found, keep, self.config.bank.merge_d2)
        if self.bank is None:
            if not keep and not new:
                return
            self.bank = bank_init([*keep, *new])
            self.confirmed, self.trial = set(), -1
        elif new:
            self.bank = bank_add(self.bank, new, self.config.newcomer_log_weight)
        self.mode = Mode.BANK

    # ------------------------------------------------------------------------------------- one scan
    def step(
        self, stamp: float, increment: PoseIncrement | None, lines: ExtractedLines, ranges: FloatArray,
        angles: FloatArray, *, predict: Callable[[Gaussian], Gaussian] | None = None,
    ) -> TrackerStep:  # fmt: skip
        """Process one scan: the odometry ``increment`` since the previous scan (None for the first
        scan or no motion), the scan's ``lines`` and its ``ranges``/``angles`` (n,). ``predict``, when
        given, moves a belief through the odometry since the previous scan instead of ``increment``
        (a caller with several odometry poses between scans; ``increment`` then only joins the window
        of scans for the global search)."""
        move = predict if predict is not None else self._mover(increment)
        self.scans += 1
        self.window.append(WindowScan(lines, increment))
        n_lines = int(np.count_nonzero(np.asarray(lines.fits.ok)))
        if self.mode is Mode.TRACK:
            return self._track(stamp, move, lines, ranges, angles, n_lines)
        if self.belief is not None and self.bank is None:
            self.belief = move(self.belief)
        cpu = 0.0
        self.since_attempt += 1
        due = self.since_attempt >= self.config.search_every and n_lines >= self.config.min_search_lines
        if due and self.bank is not None:  # while weighing, new poses are wanted less often
            due = stamp - self.bank_attempt >= self.config.bank_search_every_s
        if due:
            self.since_attempt = 0
            self.bank_attempt = stamp
            found, cpu = self._attempt(ranges, angles)
            self._seed(found, () if self.bank is None else self.bank.beliefs)
        if self.bank is None:
            status = "lost" if self.recovering else "initializing"
            return TrackerStep(self.belief, status, math.inf, 0, n_lines, math.nan, self.mode,
                               np.zeros((0, 3)), cpu)  # fmt: skip
        moved = (
            (0.0, 0.0)
            if increment is None
            else (
                math.hypot(float(increment.delta[0]), float(increment.delta[1])),
                abs(float(increment.delta[2])),
            )
        )
        scan = (ranges, angles)
        out = bank_step(self.model, self.bank, move, lines, self.config.bank, moved=moved, scan=scan)
        self.bank = out.state
        self.belief = out.best
        cands = out.state.means
        rep: IntegrityLike | None = None
        confirmed = out.status is BankStatus.TRACKING
        if confirmed and self.config.confirm_m > 0:
            confirmed, c = self._confirm(ranges, angles, n_lines)
            cpu += c
        leader = int(out.state.lead[0])
        if confirmed and leader != self.trial:  # a new candidate: the monitor starts afresh on it
            self.entry_monitor.reset()
            self.trial, self.trial_passes, self.trial_failed = leader, 0, False
        if leader == self.trial:  # the candidate must pass the monitor, its window kept across scans
            rep = self.entry_monitor.update(self.model, out.correction, ranges, angles, stamp)
            passed = str(rep.status) == "tracking"
            self.trial_passes = self.trial_passes + 1 if passed else 0
            self.trial_failed |= not passed
            need = self.config.probation_scans if self.trial_failed else 1
            if not confirmed or self.trial_passes < need:
                rep = None
        if rep is not None:
            self.mode, self.bank, self.recovering, self.bad_since = Mode.TRACK, None, False, None
            self.trial = -1
            if self.entry_monitor is not self.monitor:  # tracking's monitor starts on the handed-over EKF
                self.monitor.reset()
                self.monitor.update(self.model, out.correction, ranges, angles, stamp)
            status = "tracking"
        elif out.status is BankStatus.LOST:
            self.mode, self.bank = Mode.SEARCH, None
            self.since_attempt = self.config.search_every - 1
            status = "lost" if self.recovering else "initializing"
        elif self.recovering:
            status = "ambiguous" if out.status is BankStatus.AMBIGUOUS else "lost"
        elif out.status is BankStatus.TRACKING:  # a winner the monitor refused: keep weighing
            status = "initializing"
        else:
            status = str(out.status)
        prot = math.inf if rep is None else float(rep.protection_m)
        self.last_status = status
        return TrackerStep(self.belief, status, prot, out.n_matched, n_lines, math.nan, self.mode, cands, cpu,
                           out.correction)  # fmt: skip

    def _confirm(self, ranges: FloatArray, angles: FloatArray, n_lines: int) -> tuple[bool, float]:
        """Whether the bank's best hypothesis has been proposed again by a global attempt after the
        one that added it (earlier, or a fresh one on this scan), and the CPU time of that attempt;
        the attempt's other poses join the bank."""
        if self.bank is None:
            return False, 0.0
        winner = int(self.bank.ids[self.bank.best])
        if winner in self.confirmed:
            return True, 0.0
        if n_lines < self.config.min_search_lines:
            return False, 0.0
        found, cpu = self._attempt(ranges, angles)
        self._seed(found, self.bank.beliefs)
        return winner in self.confirmed, cpu

    def _rescue(self, pred: Gaussian, lines: ExtractedLines, corr: Correction, n_lines: int) -> Correction:
        """Heading rescue: a scan whose lines mostly fail to match after the prediction (an odometry
        heading increment that is wrong: on the Intel bag, odometry interpolated at mistimed stamps
        in turns is off by up to 20° for a scan) is corrected again from the prediction turned by
        each of ±step … ±``rescue_turn_deg`` (the heading variance raised by step²); the turn whose
        correction matches the most lines (then the highest gated likelihood) is kept when it
        matches at least two lines more than the prediction and ``rescue_share`` of them."""
        cfg = self.config
        few = n_lines >= cfg.rescue_min_lines and corr.n_matched < cfg.rescue_share * n_lines
        if cfg.rescue_turn_deg <= 0 or not few:
            return corr
        step = math.radians(cfg.rescue_step_deg)
        k = math.floor(cfg.rescue_turn_deg / cfg.rescue_step_deg + 1e-9)
        ok = np.asarray(lines.fits.ok, dtype=bool).reshape(-1)
        gate = self.model.config.gate_d2
        cov = pred.cov.copy()
        cov[2, 2] += step * step
        best, key = corr, (corr.n_matched, scan_log_likelihood(corr.nis_lines, ok, gate))
        for i in range(1, k + 1):
            for sgn in (1.0, -1.0):
                mean = pred.mean.copy()
                mean[2] = wrap_angle(mean[2] + sgn * i * step)
                c = correct(self.model, Gaussian(mean, cov), lines)
                kc = (c.n_matched, scan_log_likelihood(c.nis_lines, ok, gate))
                if kc > key:
                    best, key = c, kc
        if best.n_matched >= max(corr.n_matched + 2, cfg.rescue_share * n_lines):
            return best
        return corr

    def _recover(self, found: list[Gaussian]) -> bool:
        """Start a bank of the current belief and the ``found`` poses away from it (recovering)."""
        if self.belief is None:
            return False
        far = _far_from(found, [self.belief], self.config.bank.merge_d2)
        if not far:
            return False
        self.bank = bank_init([self.belief, *far])
        self.confirmed, self.trial = set(), -1
        self.mode, self.recovering = Mode.BANK, True
        self.since_attempt = 0
        return True

    def _reconfirm(
        self, stamp: float, ranges: FloatArray, angles: FloatArray, n_lines: int
    ) -> tuple[bool, float]:
        """A track the monitor failed passes again: whether a global attempt on this scan proposes
        it again (within ``confirm_m``, ``confirm_deg``), and the attempt's CPU time. An attempt
        that proposes only other poses starts a bank with the belief (`_recover`); a scan with
        fewer than ``min_search_lines`` lines waits for a later one."""
        if self.belief is None or n_lines < self.config.min_search_lines:
            return False, 0.0
        self.last_attempt = stamp
        found, cpu = self._attempt(ranges, angles)
        if any(self._near(g, self.belief) for g in found):
            return True, cpu
        self._recover(found)
        return False, cpu

    @staticmethod
    def _mover(increment: PoseIncrement | None) -> Callable[[Gaussian], Gaussian]:
        if increment is None:
            return lambda g: g
        return lambda g: predict_odometry(g, increment)

    def _track(
        self, stamp: float, move: Callable[[Gaussian], Gaussian], lines: ExtractedLines, ranges: FloatArray,
        angles: FloatArray, n_lines: int,
    ) -> TrackerStep:  # fmt: skip
        if self.belief is None:
            raise InputError("a tracker in track mode needs a belief (reset it with a prior)")
        pred = move(self.belief)
        corr = self._rescue(pred, lines, correct(self.model, pred, lines), n_lines)
        self.belief = corr.belief
        rep = self.monitor.update(self.model, corr, ranges, angles, stamp)
        status = str(rep.status)
        cpu = 0.0
        cands = np.zeros((0, 3))
        again = self.config.reconfirm and self.config.confirm_m > 0
        if status == "tracking" and self.bad_since is not None and again:
            ok, cpu = self._reconfirm(stamp, ranges, angles, n_lines)
            status = "tracking" if ok else "degraded"
            cands = self.bank.means if self.bank is not None else cands
        if status == "tracking":
            self.bad_since = None
        elif self.mode is Mode.TRACK:
            if self.bad_since is None:
                self.bad_since = stamp
            held = stamp - self.bad_since >= self.config.relocalize_after_s
            due = stamp - self.last_attempt >= self.config.relocalize_every_s
            due = due and n_lines >= self.config.min_search_lines
            if held and due:
                self.last_attempt = stamp
                found, cpu = self._attempt(ranges, angles)
                if self._recover(found) and self.bank is not None:
                    cands = self.bank.means
        prot = float(rep.protection_m) if status == "tracking" else math.inf
        self.last_status = status
        return TrackerStep(self.belief, status, prot, corr.n_matched, n_lines, float(rep.explained),
                           self.mode, cands, cpu, corr)  # fmt: skip
