"""Reproduction of Hanebeck & Schmidt §5: a fast omnidirectional robot in an office, 10 cycles.

The robot stands still for one goniometer scan, is initialised from a coarse prior by the
interpretation-tree search (§3, `loc2d.estimation.association`), then drives ``cycles`` cycles of the
office course at ``speed``. Three estimators run on identical data:

- **dead reckoning** only (the propagated set of §4.1 without fusion, and its centre);
- the **set-membership tracker** (§4, `loc2d.estimation.set_membership`);
- an **EKF** on the same bearings and odometry (`loc2d.estimation.bearing_ekf`), σ from the bounds.

Optional outliers (missed detections, false bearings) and a kidnapping (the robot is carried along
the course without odometry) test robustness and re-initialisation. Errors are scored at every
bearing event after initialisation; "inside" is the fraction of events whose true pose lies in the
bounding set (for the EKF: in its 99.7 % ellipsoid, χ²₃ = 14.16).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from loc2d._kernels.compile_watch import Stopwatch
from loc2d._progress import Progress
from loc2d._result import Table
from loc2d._rng import RngLike, as_generator
from loc2d._typing import BoolArray, FloatArray
from loc2d.errors import InputError
from loc2d.estimation.association import (
    InitConfig,
    InitFailure,
    Initialization,
    initialize_pose,
)
from loc2d.estimation.bearing_ekf import EkfTrack, cov_from_box_shape, run_bearing_ekf, sigma_from_bound
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.set_membership import TrackerConfig, TrackResult
from loc2d.estimation.set_membership import track as track_set
from loc2d.experiments._hanebeck_run import Reinitializer, RunData, recovery_time, score, simulate_office_run
from loc2d.sensors.goniometer import Goniometer
from loc2d.sets.ellipsoid import Ellipsoid
from loc2d.sets.minkowski import SizeMeasure
from loc2d.sets.strips import Criterion, Weighting
from loc2d.sim.omni import DeadReckoningModel

__all__ = [
    "CHI2_3_997",
    "HanebeckConfig",
    "HanebeckResult",
    "InitOutcome",
    "RunData",
    "format_percent",
    "goals",
    "run",
    "score",
    "simulate_run",
    "tracker_variants",
]

#: χ²₃ quantile at 99.7 % (the "3σ" ellipsoid of a 3-D Gaussian)
CHI2_3_997 = 14.156


@dataclass(frozen=True)
class HanebeckConfig:
    """One reproduction run (defaults: the paper's setting, §5).

    Attributes
    ----------
    cycles : int
        Cycles of the course.
    speed : float
        Top speed [m/s].
    seed : int
        Seed of the simulation (used when `run` gets no ``rng``).
    goniometer : Goniometer
        The bearing sensor: 20 scans/s, δα = 0.02°, missed detections, false bearings.
    bound_landmark : float
        Landmark position bound radius [m] (±1 cm).
    kidnap_time : float or None
        Time [s] at which the robot is carried away (no odometry); None: no kidnapping.
    kidnap_shift : float
        How far along the course (as a fraction of a cycle) it is carried.
    prior_radius, prior_heading_deg : float
        Half-widths of the coarse initial prior around a perturbed start pose.
    variants : bool
        Also run the tracker variants of `tracker_variants` on the same data (no kidnapping only).
    tracker : TrackerConfig
    init : InitConfig
        The interpretation-tree initialisation; the re-initialisation after a kidnapping adds the
        scan's motion to its extra bounds.
    dead_reckoning : DeadReckoningModel
    """

    cycles: int = 10
    speed: float = 2.0
    seed: int = 0
    goniometer: Goniometer = field(default_factory=Goniometer)
    bound_landmark: float = 0.01
    kidnap_time: float | None = None
    kidnap_shift: float = 0.5
    prior_radius: float = 0.5
    prior_heading_deg: float = 10.0
    variants: bool = False
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    init: InitConfig = field(default_factory=InitConfig)
    dead_reckoning: DeadReckoningModel = field(default_factory=DeadReckoningModel)

    def __post_init__(self) -> None:
        if self.cycles < 1:
            raise InputError(f"cycles must be ≥ 1, got {self.cycles}")
        if not (math.isfinite(self.speed) and 0 < self.speed <= 10):
            raise InputError(f"speed must lie in (0, 10] m/s, got {self.speed}")
        if not self.bound_landmark > 0:
            raise InputError(f"bound_landmark_m must be > 0, got {self.bound_landmark}")
        if not self.goniometer.p_miss < 1:
            raise InputError("p_miss must lie in [0, 1)")
        if self.kidnap_time is not None and not self.kidnap_time > 0:
            raise InputError("kidnap_time must be positive")
        if not (self.prior_radius > 0 and self.prior_heading_deg > 0):
            raise InputError("prior_radius and prior_heading_deg must be positive")


def simulate_run(config: HanebeckConfig, *, rng: RngLike = None, progress: Progress | None = None) -> RunData:
    """Simulate the course, the goniometer scans and the dead reckoning of one run.

    ``rng`` (default: ``config.seed``) drives the map perturbation, the scans and the dead reckoning;
    ``progress`` reports the simulation cycle by cycle.
    """
    return simulate_office_run(
        cycles=config.cycles,
        speed=config.speed,
        goniometer=config.goniometer,
        bound_landmark=config.bound_landmark,
        kidnap_time=config.kidnap_time,
        kidnap_shift=config.kidnap_shift,
        dead_reckoning=config.dead_reckoning,
        rng=as_generator(config.seed if rng is None else rng),
        progress=progress,
    )


# ------------------------------------------------------------------------------------------ scoring


def format_percent(fraction: float) -> str:
    """A fraction as a percentage that never rounds 99.998 up to 100."""
    if not math.isfinite(fraction):
        return "-"
    if fraction >= 1.0:
        return "100"
    return f"{math.floor(fraction * 1e5) / 1e3:.3f}"


def _set_figure(value: float, scale: float = 1.0) -> float | str:
    """A set-size figure for the table: "unbounded" for +inf (a saturated bound)."""
    return "unbounded" if value == math.inf else value * scale


TABLE_HEADERS = (
    "estimator",
    "pos RMS [cm]",
    "pos max [cm]",
    "head RMS [deg]",
    "head max [deg]",
    "inside [%]",
    "xy area [cm2]",
    "head width [deg]",
    "init nodes",
    "init [ms]",
)
VARIANT_HEADERS = ("variant", "pos RMS [cm]", "pos max [cm]", "head max [deg]", "inside [%]", "xy area [cm2]",
                   "wrong assoc.")
ESTIMATORS = (("dead reckoning", "dead_reckoning"), ("set-membership", "set_membership"), ("EKF", "ekf"))


@dataclass(frozen=True)
class InitOutcome:
    """The initial interpretation-tree search: the set the trackers start from and its figures."""

    ok: bool
    reason: str
    nodes: int
    time_s: float
    pose_set: Ellipsoid
    cov: FloatArray


@dataclass(frozen=True, eq=False)
class HanebeckResult:
    """Everything a reproduction produced: figures (`summary`, `tables`) and arrays for the plots."""

    config: HanebeckConfig
    seed: int | None
    run: RunData
    init: InitOutcome
    dead_reckoning: TrackResult
    set_membership: TrackResult
    ekf: EkfTrack
    metrics: dict[str, dict[str, float]]
    counts: dict[str, int]
    recovery_time_s: float | None
    reinit_nodes: tuple[int, ...]
    reinit_times_s: tuple[float, ...]
    timings_s: dict[str, float]
    scored: BoolArray  # events that enter the metrics (K,)
    variants: dict[str, dict[str, float]]

    def table_rows(self) -> list[list[Any]]:
        """Rows of the main table (one per estimator)."""
        rows: list[list[Any]] = []
        for name, key in ESTIMATORS:
            m = self.metrics[key]
            dr = key == "dead_reckoning"
            rows.append(
                [
                    name,
                    m["pos_rms_m"] * 100,
                    m["pos_max_m"] * 100,
                    m["head_rms_deg"],
                    m["head_max_deg"],
                    format_percent(m["inside"]),
                    _set_figure(m["area_m2"], 1e4),
                    _set_figure(m["head_width_deg"]),
                    "-" if dr else self.init.nodes,
                    "-" if dr else self.init.time_s * 1e3,
                ]
            )
        return rows

    def tables(self) -> tuple[Table, ...]:
        c, run_, cfg = self.counts, self.run, self.config
        g = cfg.goniometer
        title = (
            f"Hanebeck & Schmidt office run: {cfg.cycles} cycles of {run_.course.length:.1f} m at up to "
            f"{cfg.speed:g} m/s, {g.rate_hz:g} scans/s, δα = {math.degrees(g.bound_alpha):g}°, "
            f"landmark bounds ±{cfg.bound_landmark * 100:g} cm; {run_.stamps.size} bearings "
            f"({int(np.count_nonzero(run_.landmark_ids < 0))} false), seed {self.seed}"
        )
        if not self.init.ok:
            title += f"\ninitialisation failed ({self.init.reason}); tracking from the coarse prior"
        notes = [
            f"tracker: {c['fused']} fused, {c['no_reduction']} without reduction, {c['inconsistent']} "
            f"inconsistent, {c['ambiguous']} ambiguous, {c['unconfirmed']} unconfirmed, "
            f"{c['skipped']} skipped, {c['reinitialized']} "
            f"re-initialisations; {c['wrong_associations']} wrong associations"
        ]
        if self.metrics["dead_reckoning"]["unbounded"] > 0:
            notes.append(
                "dead reckoning: the bound runs away (heading half-width past 1000 turns) for "
                f"{format_percent(self.metrics['dead_reckoning']['unbounded'])} % of the events: unbounded"
            )
        if cfg.kidnap_time is not None:
            rec = self.recovery_time_s
            notes.append(
                f"kidnapping at {cfg.kidnap_time:g} s: "
                + (f"recovered after {rec:.2f} s" if rec is not None else "not recovered")
                + f" (re-initialisation nodes {list(self.reinit_nodes)})"
            )
        notes.append("time [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in self.timings_s.items()))
        out = [Table.of(title, TABLE_HEADERS, self.table_rows(), notes)]
        if self.variants:
            rows = [
                [
                    name,
                    m["pos_rms_m"] * 100,
                    m["pos_max_m"] * 100,
                    m["head_max_deg"],
                    format_percent(m["inside"]),
                    _set_figure(m["area_m2"], 1e4),
                    int(m["wrong_associations"]),
                ]
                for name, m in self.variants.items()
            ]
            out.append(Table.of("tracker variants on the same run:", VARIANT_HEADERS, rows))
        return tuple(out)

    def summary(self) -> dict[str, Any]:
        c = self.config
        g = c.goniometer
        return {
            "paper": "Hanebeck & Schmidt, absolute localization of fast mobile robots (angle measurements)",
            "config": {
                "cycles": c.cycles,
                "speed": c.speed,
                "seed": self.seed,
                "rate_hz": g.rate_hz,
                "bound_alpha_deg": math.degrees(g.bound_alpha),
                "bound_landmark_m": c.bound_landmark,
                "p_miss": g.p_miss,
                "false_rate": g.false_rate,
                "kidnap_time": c.kidnap_time,
            },
            "n_events": int(self.run.stamps.size),
            "n_false_bearings": int(np.count_nonzero(self.run.landmark_ids < 0)),
            "course_length_m": self.run.course.length,
            "course_period_s": self.run.course.period,
            "init": {
                "ok": self.init.ok,
                "reason": self.init.reason,
                "nodes_visited": self.init.nodes,
                "time_s": self.init.time_s,
            },
            "metrics": self.metrics,
            "tracker_counts": self.counts,
            "recovery_time_s": self.recovery_time_s,
            "reinit_nodes": list(self.reinit_nodes),
            "reinit_times_s": list(self.reinit_times_s),
            "timings_s": self.timings_s,
            "tracker_variants": self.variants,
            "goals": goals(self),
        }


def goals(result: HanebeckResult) -> dict[str, Any]:
    """The paper's accuracy (§5: ±2 cm, ±0.5°) and a 100 % bound for this run, and whether they are met."""
    m = result.metrics["set_membership"]
    out: dict[str, Any] = {
        "pos_max_le_2cm": m["pos_max_m"] <= 0.02,
        "head_max_le_0.5deg": m["head_max_deg"] <= 0.5,
        "pos_rms_le_1cm": m["pos_rms_m"] <= 0.01,
        "head_rms_le_0.2deg": m["head_rms_deg"] <= 0.2,
        "inside_100pct": m["inside"] >= 1.0,
    }
    if result.config.kidnap_time is not None:
        out["recovered_within_2s"] = result.recovery_time_s is not None and result.recovery_time_s <= 2.0
    return out


# ------------------------------------------------------------------------------------------ the run


def _initialize(cfg: HanebeckConfig, run_: RunData, rng: np.random.Generator) -> InitOutcome:
    """§3 from a coarse prior around the true start (containing it); the prior itself on failure."""
    u = rng.uniform(-1.0, 1.0, 3) * np.array([0.4, 0.4, 0.4])
    half = np.array([cfg.prior_radius, cfg.prior_radius, math.radians(cfg.prior_heading_deg)])
    prior = Ellipsoid(run_.true_start + u * half, np.diag(half**2))
    with Stopwatch() as sw:  # run time, without a first run's kernel compilation
        try:
            init: Initialization | InitFailure = initialize_pose(
                run_.init_bearings, run_.nominal_map, prior, run_.gonio.bound_alpha, config=cfg.init
            )
        except np.linalg.LinAlgError as exc:
            init = InitFailure(f"linear algebra failure: {exc}")
    dt = sw.seconds
    if isinstance(init, Initialization):
        cov0 = init.cov if np.all(np.linalg.eigvalsh(init.cov) > 0) else init.pose_set.shape / 9.0
        return InitOutcome(True, "ok", int(init.nodes_visited), dt, init.pose_set, cov0)
    return InitOutcome(False, init.reason, int(init.nodes_visited), dt, prior, prior.shape / 9.0)


def _variants(cfg: HanebeckConfig, run_: RunData, init_set: Ellipsoid) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for name, vcfg in tracker_variants(cfg.tracker).items():
        with Stopwatch() as sw:
            v = track_set(
                init_set,
                run_.bearings,
                run_.dr.increments,
                run_.dr.shape_bounds,
                run_.nominal_map,
                run_.gonio.bound_alpha,
                stamps=run_.stamps,
                config=vcfg,
            )
        m = score(v.centers, run_.true_poses, v.shapes)
        m["time_s"] = sw.seconds
        m["wrong_associations"] = float(
            np.count_nonzero((v.landmarks >= 0) & (v.landmarks != run_.landmark_ids))
        )
        out[name] = m
    return out


def _counts(run_: RunData, sm: TrackResult, ekf: EkfTrack) -> dict[str, int]:
    ids = run_.landmark_ids
    counts = sm.counts()
    counts["false_bearings_fused"] = int(np.count_nonzero((sm.landmarks >= 0) & (ids < 0)))
    counts["wrong_associations"] = int(np.count_nonzero((sm.landmarks >= 0) & (sm.landmarks != ids)))
    counts["ekf_fused"] = ekf.n_fused
    counts["ekf_gated"] = ekf.n_gated
    counts["ekf_wrong_associations"] = int(np.count_nonzero((ekf.landmarks >= 0) & (ekf.landmarks != ids)))
    return counts


def run(
    config: HanebeckConfig | None = None, *, rng: RngLike = None, progress: Progress | None = None
) -> HanebeckResult:
    """Simulate one run and evaluate the three estimators on it (Hanebeck & Schmidt §5, Fig. 4).

    ``rng`` overrides ``config.seed`` (an int seed, or a Generator for the simulation from which the
    prior's perturbation is drawn too); ``progress`` reports the simulation per cycle.
    """
    cfg = config or HanebeckConfig()
    seed = cfg.seed if rng is None else (int(rng) if isinstance(rng, int | np.integer) else None)
    sim_rng = as_generator(seed) if seed is not None else as_generator(rng)
    prior_rng = as_generator(seed + 7919) if seed is not None else sim_rng
    timings: dict[str, float] = {}  # run times, without a first run's kernel compilation
    with Stopwatch() as sw:
        run_ = simulate_run(cfg, rng=sim_rng, progress=progress)
    timings["simulate"] = sw.seconds
    init = _initialize(cfg, run_, prior_rng)
    timings["initialize"] = init.time_s
    k_all = run_.stamps.size
    dz, cd, ba, tcfg = run_.dr.increments, run_.dr.shape_bounds, run_.gonio.bound_alpha, cfg.tracker

    # dead reckoning only: propagate the set without fusing anything
    with Stopwatch() as sw:
        dr_only = track_set(init.pose_set, np.full(k_all, np.nan), dz, cd, run_.nominal_map, ba, config=tcfg)
    timings["dead_reckoning"] = sw.seconds

    reinit = Reinitializer(cfg.init, cfg.speed, run_)
    with Stopwatch() as sw:
        sm = track_set(
            init.pose_set,
            run_.bearings,
            dz,
            cd,
            run_.nominal_map,
            ba,
            stamps=run_.stamps,
            config=tcfg,
            reinitialize=reinit if cfg.kidnap_time is not None else None,
        )
    timings["set_membership"] = sw.seconds

    with Stopwatch() as sw:
        ekf = run_bearing_ekf(
            Gaussian(init.pose_set.center, init.cov),
            run_.bearings,
            dz,
            cov_from_box_shape(cd),
            run_.nominal_map,
            float(sigma_from_bound(ba)),
            stamps=run_.stamps,
        )
    timings["ekf"] = sw.seconds

    metrics, scored, recovery = _metrics(cfg, run_, dr_only, sm, ekf)
    variants = _variants(cfg, run_, init.pose_set) if cfg.variants and cfg.kidnap_time is None else {}
    return HanebeckResult(
        cfg,
        seed,
        run_,
        init,
        dr_only,
        sm,
        ekf,
        metrics,
        _counts(run_, sm, ekf),
        recovery,
        tuple(reinit.nodes),
        tuple(reinit.times),
        timings,
        scored,
        variants,
    )


def _metrics(
    cfg: HanebeckConfig, run_: RunData, dr_only: TrackResult, sm: TrackResult, ekf: EkfTrack
) -> tuple[dict[str, dict[str, float]], BoolArray, float | None]:
    """The three estimators' figures over the scored events (all but those of a kidnapping until the
    tracker recovered), the scored mask and the recovery time."""
    truth = run_.true_poses
    scored = np.ones(run_.stamps.size, dtype=bool)
    recovery: float | None = None
    if cfg.kidnap_time is not None:
        recovery = recovery_time(
            run_.stamps, sm.centers, truth, cfg.kidnap_time, bound_pos=0.02, bound_head=math.radians(0.5)
        )
        t_back = cfg.kidnap_time + (recovery if recovery is not None else math.inf)
        scored &= ~((run_.stamps >= cfg.kidnap_time) & (run_.stamps < t_back))
    metrics = {
        "dead_reckoning": score(dr_only.centers[scored], truth[scored], dr_only.shapes[scored]),
        "set_membership": score(sm.centers[scored], truth[scored], sm.shapes[scored]),
        "ekf": score(ekf.means[scored], truth[scored], ekf.covs[scored], inside_scale=CHI2_3_997),
    }
    return metrics, scored, recovery


def tracker_variants(base: TrackerConfig) -> dict[str, TrackerConfig]:
    """Ablations of the tracker run on the same data (the Fig. 2 question and the κ/λ choices)."""
    return {
        "default (logistic weighting, xy-projection λ, κ by trace)": base,
        "κ by the paper's M, eqs. (15)-(17)": replace(base, size=SizeMeasure.M),
        "κ by volume": replace(base, size=SizeMeasure.VOLUME),
        "common scheme: no consistency weighting (Fig. 2 top)": replace(base, weighting=Weighting.NONE),
        "minimum-volume λ, eq. (26)": replace(base, criterion=Criterion.VOLUME),
        "no strip clipping": replace(base, clip=False),
        "relinearised twice (Fig. 3 feedback)": replace(base, n_iterations=2),
    }
