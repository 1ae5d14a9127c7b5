"""The warehouse run: the set-membership tracker among 1,000 identical reflectors, with a kidnapping.

The world of `loc2d.sim.warehouse` (a jittered reflector grid on the rack faces, racks as walls, the
office run's goniometer with 5 % false and 10 % missed bearings), a robot driving the aisles'
serpentine at 2 m/s after one scan standing still. The start is global: the indexed
initialisation (`initialize_pose(method="index")`, global prior) on that first scan. The
set-membership tracker of Hanebeck & Schmidt §4 (`loc2d.estimation.set_membership.track`) then
fuses every bearing; at ``kidnap_time`` the robot is carried ``kidnap_shift`` seconds along the
course, unseen by the dead reckoning. When the tracker declares itself lost it re-initialises
on the next ``reinit_sweeps`` complete sweeps with the motion-aware search
(`loc2d.estimation.moving_init.initialize_moving`): each bearing comes with its dead-reckoning
offset to the window's last instant and that offset's error bound, so the gates hold the
odometry's error over the window, not the 10 cm the robot drives during one sweep.

Figures (as in the office run, `loc2d.experiments.hanebeck`): maximum position / heading error and
containment of the true pose in the set over the scored events (all but those from the kidnapping
until recovery), the recovery time (from the kidnapping until the error stays within 2 cm / 0.5°),
and the tracker's time per bearing event (numba compilation excluded).

With ``calibration="heading"`` the tracker runs on self-calibrated dead reckoning
(`loc2d.estimation.calibrated_tracking`): the heading drift per metre and turn scale consistent
with the sets' heading bounds, rate-bounded by the model's ``bias_period``.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from loc2d._kernels.compile_watch import Stopwatch
from loc2d._progress import Progress
from loc2d._progress import track as progress_track
from loc2d._result import Table
from loc2d._rng import RngLike, as_generator
from loc2d._typing import BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.association import InitConfig, Initialization, initialize_pose
from loc2d.estimation.calibrated_tracking import CalibrationConfig, track_calibrated
from loc2d.estimation.moving_init import MovingInitConfig, initialize_moving, offsets_from_increments
from loc2d.estimation.odometry_calibration import HeadingBiasBounds
from loc2d.estimation.set_membership import EventStatus, TrackerConfig, TrackResult, track
from loc2d.experiments._hanebeck_run import score
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.landmarks import LandmarkMap
from loc2d.sets.ellipsoid import Ellipsoid
from loc2d.sim.omni import DeadReckoning, DeadReckoningModel, OmniCourse, simulate_dead_reckoning
from loc2d.sim.warehouse import (
    WarehouseConfig,
    simulate_local_scans,
    warehouse_course,
    warehouse_gonio,
    warehouse_map,
)

__all__ = ["CalibrationMode", "WarehouseResult", "WarehouseRunConfig", "calibration_config", "run"]

#: Recovery bounds after the kidnapping (the office run's): 2 cm, 0.5°.
RECOVERY_POS = 0.02
RECOVERY_HEAD = math.radians(0.5)


class CalibrationMode(StrEnum):
    """Online self-calibration of the dead reckoning (`WarehouseRunConfig.calibration`)."""

    OFF = "off"
    HEADING = "heading"  # heading scale bias and drift per metre (loc2d.estimation.odometry_calibration)


def calibration_config(model: DeadReckoningModel, chunk: float) -> CalibrationConfig:
    """The heading calibration for a run with ``model``'s bounds (rates 2π B / ``bias_period``)."""
    bounds = HeadingBiasBounds.periodic(model.bound_scale_turn, model.bound_drift, model.bound_noise_turn,
                                        model.bias_period)  # fmt: skip
    return CalibrationConfig(bounds, chunk=chunk)


@dataclass(frozen=True)
class WarehouseRunConfig:
    """One warehouse run.

    Attributes
    ----------
    warehouse : WarehouseConfig
        World and sensor (1,000 reflectors, 4 m range, 2 m/s).
    duration : float
        Driving time after the first scan, s.
    kidnap_time : float or None
        Instant of the kidnapping, s (None: none).
    kidnap_shift : float
        How far along the course the robot is carried, s of driving (30 s: from the 300 s kidnapping
        of the 10-minute run into an aisle; 60 s would land on the reflector-less return leg).
    recovery_hold : float
        Recovered: the error is back within 2 cm / 0.5° and stays there for this long, s (or to the
        end of the run).
    seed : int
    tracker : TrackerConfig
        The set-membership tracker (its ``max_range`` defaults to the sensor's range here).
    init : InitConfig
        The initialisation (``method`` is forced to "index").
    dead_reckoning : DeadReckoningModel
    start_offset : float
        Where on the course the robot stands for the first scan, s of driving (10 s: in the first
        aisle, not in the end cross aisle where few reflectors are in view).
    reinit : MovingInitConfig
        The motion-aware re-initialisation.
    reinit_sweeps : int
        Sweeps joined by dead reckoning for one re-initialisation attempt (the tracker tries again
        after the next sweep).
    calibration : {"off", "heading"}
        Online self-calibration of the dead reckoning's heading biases from the tracker's sets
        (`loc2d.estimation.calibrated_tracking`), with the prior bounds and rates of
        ``dead_reckoning``. Off by default: the bounds it can back calibrate the drift per metre
        in the aisles, never the turn scale (the biases decorrelate between the aisle ends'
        U-turns), and the 600 s run's maximum errors do not improve.
    calibration_chunk : float
        Tracker chunk between calibration updates [s].
    """

    warehouse: WarehouseConfig = field(default_factory=WarehouseConfig)
    duration: float = 600.0
    kidnap_time: float | None = 300.0
    kidnap_shift: float = 30.0
    recovery_hold: float = 5.0
    seed: int = 0
    tracker: TrackerConfig | None = None
    init: InitConfig = field(default_factory=InitConfig)
    dead_reckoning: DeadReckoningModel = field(default_factory=DeadReckoningModel)
    reinit: MovingInitConfig = field(default_factory=MovingInitConfig)
    reinit_sweeps: int = 2
    start_offset: float = 10.0
    calibration: CalibrationMode = CalibrationMode.OFF
    calibration_chunk: float = 1.0

    def __post_init__(self) -> None:
        if self.calibration not in tuple(CalibrationMode):
            raise InputError(f"warehouse calibration must be 'off' or 'heading', got {self.calibration!r}")
        object.__setattr__(self, "calibration", CalibrationMode(self.calibration))
        if not (math.isfinite(self.calibration_chunk) and self.calibration_chunk > 0):
            raise InputError("warehouse calibration_chunk must be positive")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise InputError(f"warehouse duration must be positive, got {self.duration}")
        if self.kidnap_time is not None and not 0 < self.kidnap_time < self.duration:
            raise InputError("warehouse kidnap_time must lie inside the run")
        if not (math.isfinite(self.kidnap_shift) and self.kidnap_shift > 0):
            raise InputError("warehouse kidnap_shift must be positive")
        if not (math.isfinite(self.recovery_hold) and self.recovery_hold >= 0):
            raise InputError("warehouse recovery_hold must be ≥ 0")
        if not 1 <= self.reinit_sweeps <= 10:
            raise InputError("warehouse reinit_sweeps must lie in [1, 10]")

    def tracker_config(self) -> TrackerConfig:
        """The tracker's settings (default: `TrackerConfig` with the sensor's range)."""
        return self.tracker or TrackerConfig(max_range=self.warehouse.max_range)


@dataclass(frozen=True, eq=False)
class WarehouseResult:
    """Figures of one warehouse run (`summary`, `tables`) and the tracker's output."""

    config: WarehouseRunConfig
    n_landmarks: int
    n_events: int
    init_reason: str
    init_time_s: float
    metrics: dict[str, float]
    recovery_s: float | None
    reinit_times_s: tuple[float, ...]
    reinit_events: tuple[int, ...]
    reinit_reasons: tuple[str, ...]
    step_us: float
    counts: dict[str, int]
    track: TrackResult = field(repr=False)
    true_poses: FloatArray = field(repr=False)
    stamps: FloatArray = field(repr=False)

    def summary(self) -> dict[str, Any]:
        return {
            "n_landmarks": self.n_landmarks,
            "n_events": self.n_events,
            "duration_s": self.config.duration,
            "kidnap_time_s": self.config.kidnap_time,
            "initialisation": {"reason": self.init_reason, "time_ms": 1e3 * self.init_time_s},
            "set_membership": dict(self.metrics),
            "recovery_s": self.recovery_s,
            "reinitialisations": {
                "events": list(self.reinit_events),
                "times_ms": [1e3 * t for t in self.reinit_times_s],
                "outcomes": dict(Counter(r.split(":")[0] for r in self.reinit_reasons)),
            },
            "tracker_step_us": self.step_us,
            "calibration": self.config.calibration.value,
            "counts": dict(self.counts),
        }

    def tables(self) -> tuple[Table, ...]:
        m = self.metrics
        rec = "not recovered" if self.recovery_s is None else f"{self.recovery_s:.2f} s"
        rows = [
            ("max position error", f"{100 * m['pos_max_m']:.2f} cm", "<= 2 cm"),
            ("max heading error", f"{m['head_max_deg']:.3f}°", "<= 0.5°"),
            ("containment", f"{100 * m['inside']:.2f} %", "100 %"),
            ("recovery after the kidnapping", rec if self.config.kidnap_time is not None else "-", "<= 2 s"),
            ("tracker time per event", f"{self.step_us:.1f} µs", "<= 20 µs"),
        ]
        notes = (
            f"{self.n_landmarks} reflectors, {self.n_events} bearing events over "
            f"{self.config.duration:.0f} s",
            f"global start: {self.init_reason} ({1e3 * self.init_time_s:.0f} ms); dead-reckoning "
            f"calibration: {self.config.calibration.value}",
            f"re-initialisations after events {list(self.reinit_events)} "
            f"({', '.join(f'{1e3 * t:.0f} ms' for t in self.reinit_times_s) or 'none'})",
        )
        return (Table.of("warehouse run (set-membership tracker)", ("figure", "value", "goal"), rows, notes),)


@dataclass(frozen=True, eq=False)
class _Run:
    nominal: LandmarkMap
    course: OmniCourse
    init_bearings: FloatArray
    t_rest: float
    stamps: FloatArray
    bearings: FloatArray
    landmark_ids: IntArray
    scan_index: IntArray
    true_poses: FloatArray
    dr: DeadReckoning


def _simulate(cfg: WarehouseRunConfig, g: np.random.Generator, progress: Progress | None) -> _Run:
    w = cfg.warehouse
    nominal = warehouse_map(w, g)
    truth = nominal.perturbed(g)
    course = warehouse_course(w)
    gonio = warehouse_gonio(w)
    t_rest = gonio.period
    t_kid = cfg.kidnap_time

    def pose_at(t: FloatArray) -> FloatArray:
        tc = np.maximum(np.asarray(t, dtype=np.float64) - t_rest, 0.0) + cfg.start_offset
        if t_kid is not None:
            tc = tc + np.where(np.asarray(t) >= t_kid, cfg.kidnap_shift, 0.0)
        return course.pose_at(tc)

    n_scans = math.ceil((t_rest + cfg.duration) / gonio.period)
    starts = np.arange(n_scans) * gonio.period
    blocks = np.array_split(starts, max(1, n_scans // 200))
    scans = []
    for block in progress_track(blocks, progress, total=len(blocks), desc="simulate (10 s blocks)"):
        scans += simulate_local_scans(gonio, truth, pose_at, block, g)
    rest = scans[1:]
    stamps = np.concatenate([s.stamps for s in rest])
    ids = np.concatenate([s.landmark_ids for s in rest]).astype(np.intp)
    scan_index = np.concatenate([np.full(len(s), k + 1, dtype=np.intp) for k, s in enumerate(rest)])
    dr_stamps = np.concatenate([[t_rest], stamps])
    dr = _dead_reckoning(course, pose_at, dr_stamps, t_rest, cfg.start_offset, t_kid, cfg.dead_reckoning, g)
    return _Run(
        nominal, course, np.asarray(scans[0].bearings), t_rest, stamps,
        np.concatenate([s.bearings for s in rest]), ids, scan_index, pose_at(stamps), dr,
    )  # fmt: skip


def _dead_reckoning(
    course: OmniCourse,
    pose_at: Callable[[FloatArray], FloatArray],
    stamps: FloatArray,
    t_rest: float,
    offset: float,
    t_kid: float | None,
    model: DeadReckoningModel,
    g: np.random.Generator,
) -> DeadReckoning:
    """Dead reckoning over ``stamps``; across the kidnapping the wheels see the course without the jump."""
    if t_kid is None:
        return simulate_dead_reckoning(pose_at, stamps, model, g)
    cut = min(max(int(np.searchsorted(stamps, t_kid)), 1), stamps.size - 1)

    def wheels(t: FloatArray) -> FloatArray:
        return course.pose_at(np.maximum(np.asarray(t) - t_rest, 0.0) + offset)

    parts = [simulate_dead_reckoning(pose_at, stamps[:cut], model, g)] if cut >= 2 else []
    parts.append(simulate_dead_reckoning(wheels, stamps[cut - 1 : cut + 1], model, g))
    parts.append(simulate_dead_reckoning(pose_at, stamps[cut:], model, g))
    return DeadReckoning(
        stamps,
        np.concatenate([p.increments for p in parts]),
        np.concatenate([p.shape_bounds for p in parts]),
        np.concatenate([p.errors for p in parts]),
        np.concatenate([p.true_increments for p in parts]),
    )


def global_prior(landmark_map: LandmarkMap) -> Ellipsoid:
    """An ellipsoid containing the map's bounding box (+ 0.5 m) and every heading: each of the three
    half-axes √3 × the box's half-width, so every corner at every heading is inside."""
    lo, hi = landmark_map.bounds
    half = 0.5 * (hi - lo) + 0.5
    shape = 3.0 * np.diag([half[0] ** 2, half[1] ** 2, (math.pi + 0.05) ** 2])
    return Ellipsoid(np.r_[0.5 * (lo + hi), 0.0], shape)


class MovingReinitializer:
    """After the tracker is lost: the next ``reinit_sweeps`` complete sweeps through
    `initialize_moving`, each bearing with its dead-reckoning offset (and bound) to the window's
    last event (`offsets_from_increments`); the set it returns is valid after that event."""

    def __init__(self, cfg: WarehouseRunConfig, run_: _Run) -> None:
        w = cfg.warehouse
        self.run = run_
        self.prior = global_prior(run_.nominal)
        self.max_range = w.max_range
        self.bound_alpha = warehouse_gonio(w).bound_alpha
        self.config = cfg.reinit
        self.sweeps = cfg.reinit_sweeps
        self.times: list[float] = []
        self.reasons: list[str] = []

    def __call__(self, k_lost: int) -> tuple[Ellipsoid, int] | None:
        r = self.run
        s0 = int(r.scan_index[k_lost]) + 1
        ev = np.flatnonzero((r.scan_index >= s0) & (r.scan_index < s0 + self.sweeps))
        if ev.size < self.config.min_pairings or int(r.scan_index[-1]) < s0 + self.sweeps - 1:
            return None
        first, last = int(ev[0]), int(ev[-1])
        offsets, bounds = offsets_from_increments(r.dr.increments[first : last + 1],
                                                  r.dr.shape_bounds[first : last + 1])  # fmt: skip
        t0 = time.perf_counter()
        res = initialize_moving(
            r.bearings[ev], offsets, r.nominal, self.prior, self.bound_alpha, max_range=self.max_range,
            offset_bounds=bounds, sweeps=r.scan_index[ev], config=self.config,
        )
        self.times.append(time.perf_counter() - t0)
        self.reasons.append(res.reason)
        return (res.pose_set, last) if isinstance(res, Initialization) else None


def recovery_after(
    stamps: FloatArray, est: FloatArray, truth: FloatArray, t_kid: float, hold: float
) -> float | None:
    """Time from ``t_kid`` to the first event from which the error stays within 2 cm / 0.5° for
    ``hold`` seconds (or to the end of the run); None when it never does."""
    err = np.hypot(est[:, 0] - truth[:, 0], est[:, 1] - truth[:, 1])
    herr = np.abs(wrap_angle(est[:, 2] - truth[:, 2]))
    good = (err <= RECOVERY_POS) & (herr <= RECOVERY_HEAD) & (stamps >= t_kid)
    idx = np.flatnonzero(good)
    if idx.size == 0:
        return None
    for run_ in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
        k0, k1 = int(run_[0]), int(run_[-1])
        if k1 == stamps.size - 1 or stamps[k1 + 1] - stamps[k0] >= hold:
            return float(stamps[k0] - t_kid)
    return None


def _unestimated(sm: TrackResult) -> BoolArray:
    """Events after a loss up to (not including) the re-initialisation's event: they carry the new
    set, which is valid only at the re-initialisation's own (later) instant."""
    out = np.zeros(sm.status.shape[0], dtype=bool)
    for k in sm.reinit_events:
        j = k - 1
        while j >= 0 and sm.status[j] == EventStatus.SKIPPED:
            out[j] = True
            j -= 1
    return out


def run(
    config: WarehouseRunConfig | None = None, *, rng: RngLike = None, progress: Progress | None = None
) -> WarehouseResult:
    """Simulate the warehouse run and track it (see the module docstring)."""
    cfg = config or WarehouseRunConfig()
    g = as_generator(cfg.seed if rng is None else rng)
    r = _simulate(cfg, g, progress)
    gonio = warehouse_gonio(cfg.warehouse)
    t0 = time.perf_counter()
    init = initialize_pose(
        r.init_bearings, r.nominal, global_prior(r.nominal), gonio.bound_alpha, max_range=gonio.max_range,
        config=cfg.init, method="index",
    )
    init_time = time.perf_counter() - t0
    start = init.pose_set if isinstance(init, Initialization) else global_prior(r.nominal)
    reinit = MovingReinitializer(cfg, r)
    tcfg = cfg.tracker_config()
    with Stopwatch() as sw:
        if cfg.calibration == CalibrationMode.HEADING:
            sm = track_calibrated(
                start, r.bearings, r.dr.increments, r.dr.shape_bounds, r.nominal, gonio.bound_alpha,
                stamps=r.stamps, calibration=calibration_config(cfg.dead_reckoning, cfg.calibration_chunk),
                config=tcfg, reinitialize=reinit,
            ).track
        else:
            sm = track(
                start, r.bearings, r.dr.increments, r.dr.shape_bounds, r.nominal, gonio.bound_alpha,
                stamps=r.stamps, config=tcfg, reinitialize=reinit,
            )
    # the tracker's own time per event (the re-initialisations it called are timed apart)
    step_us = 1e6 * max(sw.seconds - sum(reinit.times), 0.0) / max(r.stamps.size, 1)
    truth = r.true_poses
    # no estimate between a loss and the re-initialisation's own instant (those events carry the new set)
    scored = ~_unestimated(sm)
    recovery: float | None = None
    if cfg.kidnap_time is not None:
        recovery = recovery_after(r.stamps, sm.centers, truth, cfg.kidnap_time, cfg.recovery_hold)
        t_back = cfg.kidnap_time + (recovery if recovery is not None else math.inf)
        scored &= ~((r.stamps >= cfg.kidnap_time) & (r.stamps < t_back))
    metrics = score(sm.centers[scored], truth[scored], sm.shapes[scored])
    counts = sm.counts()
    wrong = (sm.landmarks >= 0) & (sm.landmarks != r.landmark_ids)
    counts["wrong_associations"] = int(np.count_nonzero(wrong))
    counts["scored_events"] = int(np.count_nonzero(scored))
    counts["unestimated_events"] = int(np.count_nonzero(_unestimated(sm)))
    return WarehouseResult(
        cfg, len(r.nominal), int(r.stamps.size), init.reason, init_time, metrics, recovery,
        tuple(reinit.times), sm.reinit_events, tuple(reinit.reasons), step_us, counts, sm,
        truth, r.stamps,
    )  # fmt: skip
