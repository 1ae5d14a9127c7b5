"""Simulated line-map EKF localization: dead reckoning vs the EKF on the same run (``loc2d simulate ekf``).

A differential-drive robot drives the built-in office's corridor loop; the simulator emits wheel
readings at the LMS200's 75 Hz and a scan per reading (`loc2d.sim.lrf_run`). Two estimators use the
same readings: dead reckoning (prediction only) and the EKF (prediction + line correction,
`loc2d.estimation.line_ekf`). Neither is fed the ground truth: both start from a pose drawn from
the initial covariance around the true start. The scoring uses the truth at each processed scan:
absolute trajectory error and NEES (`loc2d.estimation.metrics`).

Correlated line errors: consecutive scans see the same walls from nearly the same
pose, so any line error that is a function of the geometry repeats from scan to scan instead of
averaging out as the EKF assumes; at 75 Hz the filter averages hundreds of scans and such errors
must be far below 0.1 σ. With the paper's pipeline (LSQ fits, fixed end trimming, covariances at
the fitted line) the run at every scan is over-confident (NEES ≈ 6.5 over 120 s), which earlier
defaults hid by correcting with every third scan and doubling R. The four causes and their fixes
are listed in `loc2d.features.extract` and `loc2d.estimation.line_ekf`; dead reckoning alone is
consistent (NEES of 1 s windows from the true pose 3.0–3.6, per component 0.9–1.1), and the scan
and the odometry are aligned on the tick. The default run corrects with every scan and unscaled
covariances. One model choice remains: the extraction's ``min_points = 15`` — segments of fewer
points (0.5 m niche sides seen from 2 m) have a non-Gaussian (r, ψ) error whose spread their
first-order covariance understates (normalised variance 1.15–1.6 for 14–18 points); with 10 the
NEES is 3.3–3.9 over five seeds, with 15 2.6–3.3.

The NEES band: consecutive NEES values of one run are correlated, so the 95 % χ² band of their
average is computed for the run's *effective* number of independent samples (from the NEES
series' autocorrelation), not for the raw step count; both counts are reported.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from loc2d._progress import Progress, track
from loc2d._result import Table
from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.line_ekf import LineEkfConfig, LineEkfModel, correct, extract
from loc2d.estimation.metrics import (
    Consistency,
    TrajectoryError,
    absolute_trajectory_error,
    consistency,
    effective_sample_size,
    nees_per_step,
)
from loc2d.features.config import ExtractionConfig
from loc2d.features.linefit import FitMethod, Method
from loc2d.maps.builtin import BUILTIN_LINE_MAPS, builtin_line_map, office_waypoints
from loc2d.maps.linemap import LineMap
from loc2d.sensors.lrf import LaserScanner
from loc2d.sensors.odometry import DiffDrive, WheelTick, predict_wheels_fused
from loc2d.sim.lrf_run import LrfRun, clutter_boxes, simulate_lrf_run
from loc2d.sim.trajectory import waypoint_trajectory


def default_filter(method: Method | str = FitMethod.CLSQ, line_cov_scale: float = 1.0) -> LineEkfConfig:
    """The filter of the simulated run: the line EKF's defaults with segments of ≥ 15 points (see the
    module notes), the given fit method and line-covariance factor."""
    return LineEkfConfig(
        extraction=ExtractionConfig.refined(method=method, min_points=15), line_cov_scale=line_cov_scale
    )


@dataclass(frozen=True)
class EkfSimConfig:
    """The simulated run and the filter.

    Attributes
    ----------
    map : str
        A built-in map name or a JSON map file; a file needs ``meta.waypoints`` (K, 2).
    seconds : float
        Length of the run [s].
    seed : int
    speed, turn_rate : float
        Driving speed [m/s] and turning rate in place [rad/s].
    scan_rate_hz : float
        Mirror rate = odometry rate (LMS200: 75 Hz).
    process_every : int
        Correct with every n-th scan (1 = every scan, the default); odometry is integrated at
        every tick.
    sigma_d, sigma_theta : float
        Range [m] and bearing [rad] noise of the simulated scanner (Teslić §3: 30 mm; 0); the
        filter's extraction uses the same.
    wheel_radius, axle_length, sigma_rate_density, var_slip_per_rad : float
        The robot and its wheel noise (`DiffDrive`); the filter's model equals the simulated one.
    radius_left_scale, radius_right_scale : float
        Systematic wheel-radius errors of the *true* robot (1 = none; the filter does not know them).
    initial_sigma : (float, float, float)
        Standard deviations of the initial belief (x [m], y [m], heading [rad]).
    clutter_boxes : int
        Number of 0.4 m boxes (not in the map) placed along the course.
    filter : LineEkfConfig
        The line EKF and its extraction (`default_filter`).
    """

    map: str = "office"
    seconds: float = 120.0
    seed: int = 0
    speed: float = 0.5
    turn_rate: float = 0.8
    scan_rate_hz: float = 75.0
    process_every: int = 1
    sigma_d: float = 0.03
    sigma_theta: float = 0.0
    wheel_radius: float = 0.1
    axle_length: float = 0.5
    sigma_rate_density: float = 0.02
    var_slip_per_rad: float = 2e-4
    radius_left_scale: float = 1.0
    radius_right_scale: float = 1.0
    initial_sigma: tuple[float, float, float] = (0.05, 0.05, math.radians(2.0))
    clutter_boxes: int = 0
    filter: LineEkfConfig = field(default_factory=default_filter)

    @property
    def method(self) -> FitMethod:
        """The filter's line fit."""
        return self.filter.extraction.method

    def __post_init__(self) -> None:
        if not isinstance(self.filter, LineEkfConfig):
            raise InputError("filter must be a LineEkfConfig")
        if not (math.isfinite(self.seconds) and self.seconds > 0):
            raise InputError(f"seconds must be positive, got {self.seconds}")
        if self.process_every < 1:
            raise InputError(f"process_every must be ≥ 1, got {self.process_every}")
        if not (math.isfinite(self.scan_rate_hz) and self.scan_rate_hz > 0):
            raise InputError(f"scan_rate_hz must be positive, got {self.scan_rate_hz}")


@dataclass(frozen=True, eq=False)
class EstimatorTrack:
    """One estimator's output at the processed scans: means (S, 3), covariances (S, 3, 3), metrics."""

    name: str
    means: FloatArray
    covs: FloatArray
    ate: TrajectoryError
    consistency: Consistency
    nees: FloatArray
    n_effective: int


@dataclass(frozen=True, eq=False)
class EkfSimResult:
    """Everything a caller needs to print, plot and save a run.

    ``stamps`` (S,), ``truth`` (S, 3) at the processed scans; ``ekf`` and ``dead_reckoning`` tracks;
    per-scan ``n_lines``, ``n_matched`` (S,), ``nis`` (S,) and ``nis_dof`` (S,); ``filter_seconds``
    the wall time of the EKF loop (prediction at every tick + extraction + correction).
    """

    config: EkfSimConfig
    line_map: LineMap
    stamps: FloatArray
    truth: FloatArray
    ekf: EstimatorTrack
    dead_reckoning: EstimatorTrack
    n_lines: IntArray
    n_matched: IntArray
    nis: FloatArray
    nis_dof: IntArray
    filter_seconds: float
    n_ticks: int
    meta: dict[str, Any] = field(default_factory=dict)

    def tables(self) -> tuple[Table, ...]:
        """The run, the metrics of both estimators and the timing (warm kernels)."""
        s = self.summary()
        title = (
            f"map {s['map']}, {s['duration_s']:.1f} s, {s['n_scans_processed']} scans corrected "
            f"({self.meta['decimation']}), method {self.config.method}, seed {self.config.seed}\n"
            f"lines per scan {s['mean_lines_per_scan']:.1f}, matched {s['mean_matched_per_scan']:.1f}, "
            f"scans without a match {s['scans_without_match']}, NIS/dof {s['nis_per_dof_mean']:.3f}\n"
            f"EKF loop {self.filter_seconds:.2f} s = {self.scans_per_second:.0f} scans/s "
            f"(odometry at every tick, extraction, fits, matching, update; kernels compiled before)"
        )
        return (Table.of(title, METRIC_HEADERS, metrics_rows(self)),)

    @property
    def scans_per_second(self) -> float:
        """Processed scans per second of filter wall time."""
        return float(self.stamps.shape[0] / self.filter_seconds) if self.filter_seconds > 0 else math.inf

    def summary(self) -> dict[str, Any]:
        """A JSON-ready summary (figures with units in the keys)."""
        out: dict[str, Any] = {
            "config": asdict(self.config),  # nested: the filter and its extraction
            "map": self.line_map.name,
            "n_scans_processed": int(self.stamps.shape[0]),
            "n_ticks": self.n_ticks,
            "duration_s": float(self.stamps[-1] - self.stamps[0]) if self.stamps.size else 0.0,
            "filter_seconds": self.filter_seconds,
            "scans_per_second": self.scans_per_second,
            "mean_lines_per_scan": float(np.mean(self.n_lines)) if self.n_lines.size else 0.0,
            "mean_matched_per_scan": float(np.mean(self.n_matched)) if self.n_matched.size else 0.0,
            "scans_without_match": int(np.sum(self.n_matched == 0)),
            "nis_per_dof_mean": float(np.sum(self.nis) / max(int(np.sum(self.nis_dof)), 1)),
        }
        for tr in (self.ekf, self.dead_reckoning):
            out[tr.name] = {
                **tr.ate.as_dict(),
                **tr.consistency.as_dict(),
                "n_steps": int(tr.nees.shape[0]),
            }
        out.update(self.meta)
        return out


def resolve_map(name_or_path: str) -> tuple[LineMap, FloatArray]:
    """A built-in map by name or a JSON map file, and its waypoint loop (K, 2)."""
    if name_or_path in BUILTIN_LINE_MAPS:
        line_map = builtin_line_map(name_or_path)
        if name_or_path != "office":
            raise InputError(
                f"map {name_or_path!r} has no waypoint loop; use 'office' or a map file with meta.waypoints"
            )
        return line_map, office_waypoints()
    path = Path(name_or_path)
    if not path.exists():
        raise InputError(
            f"--map: {name_or_path!r} is neither a built-in map ({', '.join(BUILTIN_LINE_MAPS)}) nor a file"
        )
    line_map = LineMap.load(path)
    wp = line_map.meta.get("waypoints")
    try:
        waypoints = np.asarray(wp, dtype=np.float64)
    except (TypeError, ValueError):
        waypoints = np.zeros(0)
    if waypoints.ndim != 2 or waypoints.shape[0] < 2 or waypoints.shape[1] != 2:
        raise InputError(f"{path}: field 'meta.waypoints' must be a list of ≥ 2 [x, y] points")
    return line_map, waypoints


def simulate_run(config: EkfSimConfig) -> tuple[LineMap, LrfRun]:
    """The simulated run of ``config`` (seeded): map, trajectory, wheel readings, scans, truth."""
    line_map, waypoints = resolve_map(config.map)
    dt = 1.0 / config.scan_rate_hz
    traj = waypoint_trajectory(
        waypoints, speed=config.speed, turn_rate=config.turn_rate, dt=dt, duration=config.seconds
    )
    scanner = LaserScanner.lms200(sigma_d=config.sigma_d, sigma_theta=config.sigma_theta)
    drive = DiffDrive.create(
        wheel_radius=config.wheel_radius,
        axle_length=config.axle_length,
        sigma_rate_density=config.sigma_rate_density,
        var_slip_per_rad=config.var_slip_per_rad,
    )
    truth = drive.biased(
        radius_left_scale=config.radius_left_scale, radius_right_scale=config.radius_right_scale
    )
    clutter = None
    if config.clutter_boxes > 0:
        # boxes beside the course: 0.6 m to the left of the path at evenly spaced instants
        idx = np.linspace(0, len(traj), config.clutter_boxes + 2).astype(int)[1:-1]
        poses = traj.poses[idx]
        left = np.stack([-np.sin(poses[:, 2]), np.cos(poses[:, 2])], axis=-1)
        clutter = clutter_boxes(poses[:, :2] + 0.75 * left, 0.2)
    run = simulate_lrf_run(
        line_map, traj, scanner, drive, drive_true=truth, scan_every=config.process_every,
        clutter=clutter, rng=config.seed,
    )  # fmt: skip
    return line_map, run


def run_filters(
    line_map: LineMap,
    run: LrfRun,
    *,
    initial: Gaussian,
    config: LineEkfConfig | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run dead reckoning and the EKF over ``run`` from the belief ``initial``.

    Returns the raw per-scan arrays: ``ekf_means``, ``ekf_covs``, ``dr_means``, ``dr_covs``
    (S, 3[, 3]), ``n_lines``, ``n_matched``, ``nis``, ``nis_dof`` (S,), ``filter_seconds`` (the EKF
    loop's wall time, its kernels compiled before the clock starts).
    """
    model = LineEkfModel.for_scanner(
        line_map, run.scanner, config=config or default_filter(), drive=run.drive
    )
    s_count = run.n_scans
    scan_at = np.full(run.n_ticks + 1, -1, dtype=np.intp)
    scan_at[run.scan_ticks] = np.arange(s_count)
    dr_means, dr_covs = _dead_reckoning(run, initial, scan_at)
    out: dict[str, Any] = {
        "ekf_means": np.empty((s_count, 3)),
        "ekf_covs": np.empty((s_count, 3, 3)),
        "dr_means": dr_means,
        "dr_covs": dr_covs,
        "n_lines": np.zeros(s_count, dtype=np.intp),
        "n_matched": np.zeros(s_count, dtype=np.intp),
        "nis": np.zeros(s_count),
        "nis_dof": np.zeros(s_count, dtype=np.intp),
    }
    angles_1d = run.angles.ndim == 1
    if s_count:  # compile (or load) the kernels before the clock starts; the result is discarded
        correct(model, initial, extract(model, run.ranges[0], run.angles if angles_1d else run.angles[0]))
    drive = run.drive
    t0 = time.perf_counter()
    x = np.ascontiguousarray(initial.mean, dtype=np.float64)
    p = np.ascontiguousarray(initial.cov, dtype=np.float64)
    for k in track(range(run.n_ticks + 1), progress, total=run.n_ticks + 1, desc="EKF"):
        if k > 0:
            x, p = predict_wheels_fused(x, p, WheelTick(run.wheel_rates[k - 1], float(run.dt[k - 1])), drive)
        s = scan_at[k]
        if s < 0:
            continue
        lines = extract(model, run.ranges[s], run.angles if angles_1d else run.angles[s])
        c = correct(model, Gaussian(x, p), lines)
        x = np.ascontiguousarray(c.belief.mean)
        p = np.ascontiguousarray(c.belief.cov)
        out["ekf_means"][s], out["ekf_covs"][s] = x, p
        out["n_lines"][s] = len(lines)
        out["n_matched"][s] = c.n_matched
        out["nis"][s] = c.nis
        out["nis_dof"][s] = c.dof
    out["filter_seconds"] = time.perf_counter() - t0
    return out


def _dead_reckoning(run: LrfRun, initial: Gaussian, scan_at: IntArray) -> tuple[FloatArray, FloatArray]:
    """Prediction only, from ``initial``: means (S, 3) and covariances (S, 3, 3) at the scans."""
    means = np.empty((run.n_scans, 3))
    covs = np.empty((run.n_scans, 3, 3))
    x = np.ascontiguousarray(initial.mean, dtype=np.float64)
    p = np.ascontiguousarray(initial.cov, dtype=np.float64)
    if scan_at[0] >= 0:
        means[0], covs[0] = x, p
    for k in range(run.n_ticks):
        x, p = predict_wheels_fused(x, p, WheelTick(run.wheel_rates[k], float(run.dt[k])), run.drive)
        s = scan_at[k + 1]
        if s >= 0:
            means[s], covs[s] = x, p
    return means, covs


def _track(name: str, means: FloatArray, covs: FloatArray, truth: FloatArray) -> EstimatorTrack:
    n = nees_per_step(means, covs, truth)
    n_eff = effective_sample_size(n)
    return EstimatorTrack(
        name,
        means,
        covs,
        absolute_trajectory_error(means, truth),
        consistency(means, covs, truth, n_independent=n_eff),
        n,
        n_eff,
    )


def run(
    config: EkfSimConfig | None = None,
    *,
    rng: np.random.Generator | int | None = None,
    progress: Progress | None = None,
) -> EkfSimResult:
    """Simulate the run of ``config``, run dead reckoning and the EKF on it, score both.

    ``rng``: an int replaces ``config.seed`` (a Generator draws one); None keeps it. Writes nothing.
    """
    cfg = config or EkfSimConfig()
    if rng is not None:
        seed = int(rng) if isinstance(rng, int | np.integer) else int(rng.integers(2**31))
        cfg = replace(cfg, seed=seed)
    line_map, sim = simulate_run(cfg)
    start_rng = np.random.default_rng([cfg.seed, 1])
    sig = np.asarray(cfg.initial_sigma, dtype=np.float64)
    if sig.shape != (3,) or not np.all(sig > 0):
        raise InputError("initial_sigma must be three positive numbers")
    p0 = np.diag(sig**2)
    x0 = sim.true_poses[0] + sig * start_rng.standard_normal(3)
    raw = run_filters(line_map, sim, initial=Gaussian(x0, p0), config=cfg.filter, progress=progress)
    truth = sim.true_poses[sim.scan_ticks]
    return EkfSimResult(
        config=cfg,
        line_map=line_map,
        stamps=sim.stamps[sim.scan_ticks],
        truth=truth,
        ekf=_track("ekf", raw["ekf_means"], raw["ekf_covs"], truth),
        dead_reckoning=_track("dead_reckoning", raw["dr_means"], raw["dr_covs"], truth),
        n_lines=raw["n_lines"],
        n_matched=raw["n_matched"],
        nis=raw["nis"],
        nis_dof=raw["nis_dof"],
        filter_seconds=float(raw["filter_seconds"]),
        n_ticks=sim.n_ticks,
        meta={
            "decimation": (
                f"every {cfg.process_every} scan(s) of the {cfg.scan_rate_hz:g} Hz mirror corrected, "
                f"line covariances x{cfg.filter.line_cov_scale:g}"
            ),
            "clutter_segments": int(sim.clutter.shape[0]),
        },
    )


# ------------------------------------------------------------------------------ reporting
def metrics_rows(result: EkfSimResult) -> list[tuple[Any, ...]]:
    """Table rows: estimator, position RMS/max [m], heading RMS/max [deg], NEES mean + band, in 3σ."""
    rows = []
    for tr in (result.dead_reckoning, result.ekf):
        a, c = tr.ate, tr.consistency
        rows.append(
            (
                f"{tr.name} ({result.config.method})" if tr.name == "ekf" else tr.name,
                a.position_rms,
                a.position_max,
                math.degrees(a.heading_rms),
                math.degrees(a.heading_max),
                c.nees_mean,
                f"[{c.band[0]:.2f}, {c.band[1]:.2f}]",
                "yes" if c.inside_band else "no",
                f"{100 * c.inside_3sigma:.1f}%",
            )
        )
    return rows


METRIC_HEADERS = (
    "estimator",
    "pos RMS [m]",
    "pos max [m]",
    "head RMS [deg]",
    "head max [deg]",
    "NEES mean",
    "95% band (n_eff)",
    "in band",
    "in 3σ (xy)",
)
