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
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from loc2d._rng import as_generator
from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.association import (
    InitConfig,
    InitFailure,
    Initialization,
    initialize_pose,
    prepare_grid,
)
from loc2d.estimation.bearing_ekf import (
    EkfTrack,
    cov_from_box_shape,
    run_bearing_ekf,
    sigma_from_bound,
)
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.set_membership import TrackerConfig, TrackResult, track
from loc2d.geometry.angles import angle_diff, wrap_angle
from loc2d.maps.landmarks import LandmarkMap, builtin_landmark_map
from loc2d.sensors.goniometer import Goniometer, simulate_scan
from loc2d.sets.ellipsoid import Ellipsoid
from loc2d.sets.minkowski import SizeMeasure
from loc2d.sets.strips import Criterion, Weighting
from loc2d.sim.omni import (
    DeadReckoning,
    DeadReckoningModel,
    OmniCourse,
    office_course,
    simulate_dead_reckoning,
)

#: χ²₃ quantile at 99.7 % (the "3σ" ellipsoid of a 3-D Gaussian)
CHI2_3_997 = 14.156


@dataclass(frozen=True)
class HanebeckConfig:
    """One reproduction run (defaults: the paper's setting).

    Attributes
    ----------
    cycles : int
        Cycles of the course.
    speed : float
        Top speed [m/s].
    seed : int
    rate_hz : float
        Goniometer scans per second.
    bound_alpha_deg : float
        δα [deg].
    bound_landmark : float
        Landmark position bound radius [m] (±1 cm).
    p_miss, false_rate : float
        Missed-detection probability; false bearings as a fraction of the detections.
    kidnap_time : float or None
        Time [s] at which the robot is carried away (no odometry); None: no kidnapping.
    kidnap_shift : float
        How far along the course (as a fraction of a cycle) it is carried.
    prior_radius, prior_heading_deg : float
        Half-widths of the coarse initial prior around a perturbed start pose.
    variants : bool
        Also run the tracker variants of `tracker_variants` on the same data (no kidnapping only).
    tracker : TrackerConfig
    dead_reckoning : DeadReckoningModel
    """

    cycles: int = 10
    speed: float = 2.0
    seed: int = 0
    rate_hz: float = 20.0
    bound_alpha_deg: float = 0.02
    bound_landmark: float = 0.01
    p_miss: float = 0.0
    false_rate: float = 0.0
    kidnap_time: float | None = None
    kidnap_shift: float = 0.5
    prior_radius: float = 0.5
    prior_heading_deg: float = 10.0
    variants: bool = False
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    dead_reckoning: DeadReckoningModel = field(default_factory=DeadReckoningModel)

    def __post_init__(self) -> None:
        if self.cycles < 1:
            raise InputError(f"cycles must be ≥ 1, got {self.cycles}")
        if not (math.isfinite(self.speed) and 0 < self.speed <= 10):
            raise InputError(f"speed must lie in (0, 10] m/s, got {self.speed}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise InputError(f"rate_hz must be positive, got {self.rate_hz}")
        if not (self.bound_alpha_deg >= 0 and self.bound_landmark > 0):
            raise InputError("bound_alpha_deg must be ≥ 0 and bound_landmark > 0")
        if not (0 <= self.p_miss < 1 and self.false_rate >= 0):
            raise InputError("p_miss must lie in [0, 1) and false_rate be ≥ 0")
        if self.kidnap_time is not None and not self.kidnap_time > 0:
            raise InputError("kidnap_time must be positive")
        if not (self.prior_radius > 0 and self.prior_heading_deg > 0):
            raise InputError("prior_radius and prior_heading_deg must be positive")


@dataclass(frozen=True, eq=False)
class RunData:
    """A simulated run: bearing events (K,) after the initial scan and the ground truth."""

    course: OmniCourse
    nominal_map: LandmarkMap
    true_map: LandmarkMap
    gonio: Goniometer
    init_bearings: FloatArray
    init_time: float
    stamps: FloatArray
    bearings: FloatArray
    landmark_ids: IntArray
    scan_index: IntArray
    scan_bounds: FloatArray
    true_poses: FloatArray
    true_start: FloatArray
    dr: DeadReckoning
    pose_at: Callable[[FloatArray], FloatArray]


def simulate_run(config: HanebeckConfig) -> RunData:
    """Simulate the course, the goniometer scans and the dead reckoning of one run."""
    rng = as_generator(config.seed)
    nominal = builtin_landmark_map("hanebeck_office", bound_radius=config.bound_landmark)
    true_map = nominal.perturbed(rng)
    course = office_course(config.speed)
    gonio = Goniometer(
        rate_hz=config.rate_hz,
        bound_alpha=math.radians(config.bound_alpha_deg),
        p_miss=config.p_miss,
        false_rate=config.false_rate,
    )
    t_rest = gonio.period  # one scan standing still, for the initialisation
    shift = config.kidnap_shift * course.period
    t_kid = config.kidnap_time

    def course_time(t: FloatArray) -> FloatArray:
        tc = np.maximum(np.asarray(t, dtype=np.float64) - t_rest, 0.0)
        if t_kid is not None:
            tc = tc + np.where(np.asarray(t) >= t_kid, shift, 0.0)
        return np.asarray(tc)

    def pose_at(t: FloatArray) -> FloatArray:
        return course.pose_at(course_time(t))

    t_end = t_rest + config.cycles * course.period
    n_scans = math.ceil(t_end / gonio.period)
    scans = [simulate_scan(gonio, true_map, pose_at, k * gonio.period, rng) for k in range(n_scans)]
    init_scan = scans[0]
    rest = scans[1:]
    stamps = np.concatenate([s.stamps for s in rest])
    bearings = np.concatenate([s.bearings for s in rest])
    ids = np.concatenate([s.landmark_ids for s in rest]).astype(np.intp)
    scan_index = np.concatenate([np.full(len(s), k + 1, dtype=np.intp) for k, s in enumerate(rest)])
    scan_bounds = np.array([[s.t_start, s.t_end] for s in scans])
    # dead reckoning from the end of the initial scan through every event; the kidnapping is not seen
    dr_stamps = np.concatenate([[t_rest], stamps])
    dr_model = config.dead_reckoning
    if t_kid is None:
        dr = simulate_dead_reckoning(pose_at, dr_stamps, dr_model, rng)
    else:
        k_cut = int(np.searchsorted(dr_stamps, t_kid))  # first stamp after the kidnapping
        k_cut = min(max(k_cut, 1), dr_stamps.size - 1)
        before = simulate_dead_reckoning(pose_at, dr_stamps[:k_cut], dr_model, rng) if k_cut >= 2 else None

        def odo_pose(t: FloatArray) -> FloatArray:  # the wheels' view: no jump
            return course.pose_at(np.maximum(np.asarray(t) - t_rest, 0.0))

        across = simulate_dead_reckoning(odo_pose, dr_stamps[k_cut - 1 : k_cut + 1], dr_model, rng)
        after = simulate_dead_reckoning(pose_at, dr_stamps[k_cut:], dr_model, rng)
        parts = [p for p in (before, across, after) if p is not None]
        dr = DeadReckoning(
            dr_stamps,
            np.concatenate([p.increments for p in parts]),
            np.concatenate([p.shape_bounds for p in parts]),
            np.concatenate([p.errors for p in parts]),
            np.concatenate([p.true_increments for p in parts]),
        )
    true_start = pose_at(np.array([t_rest]))[0]
    return RunData(
        course, nominal, true_map, gonio, np.asarray(init_scan.bearings), t_rest, stamps, bearings, ids,
        scan_index, scan_bounds, pose_at(stamps), true_start, dr, pose_at,
    )


# ------------------------------------------------------------------------------------------ scoring


def score(
    est: FloatArray, truth: FloatArray, shapes: FloatArray | None, *, inside_scale: float = 1.0
) -> dict[str, float]:
    """Error and set figures over events: est, truth (K, 3); shapes (K, 3, 3) scaled by inside_scale."""
    err = est - truth
    err[:, 2] = angle_diff(est[:, 2], truth[:, 2])
    pos = np.hypot(err[:, 0], err[:, 1])
    out = {
        "pos_rms_m": float(np.sqrt(np.mean(pos**2))),
        "pos_max_m": float(np.max(pos)),
        "head_rms_deg": float(np.degrees(np.sqrt(np.mean(err[:, 2] ** 2)))),
        "head_max_deg": float(np.degrees(np.max(np.abs(err[:, 2])))),
        "inside": math.nan,
        "area_m2": math.nan,
        "head_width_deg": math.nan,
    }
    if shapes is not None:
        p = shapes * inside_scale
        m2 = np.einsum("ki,ki->k", err, np.linalg.solve(p, err[..., None])[..., 0])
        with np.errstate(over="ignore", invalid="ignore"):  # the dead-reckoning-only set grows without bound
            det_xy = p[:, 0, 0] * p[:, 1, 1] - p[:, 0, 1] ** 2
        out["inside"] = float(np.mean(m2 <= 1.0 + 1e-9))
        out["area_m2"] = float(np.mean(np.pi * np.sqrt(np.maximum(det_xy, 0.0))))
        out["head_width_deg"] = float(np.degrees(np.mean(2.0 * np.sqrt(p[:, 2, 2]))))
    return out


@dataclass(frozen=True, eq=False)
class HanebeckResult:
    """Everything a reproduction produced (figures, arrays for plots, the run)."""

    config: HanebeckConfig
    run: RunData
    init_ok: bool
    init_reason: str
    init_nodes: int
    init_time_s: float
    init_set: Ellipsoid
    dead_reckoning: TrackResult
    set_membership: TrackResult
    ekf: EkfTrack
    metrics: dict[str, dict[str, float]]
    counts: dict[str, int]
    recovery_time_s: float | None
    reinit_nodes: list[int]
    reinit_times_s: list[float]
    timings_s: dict[str, float]
    scored: FloatArray  # bool mask (K,) of events that enter the metrics
    variants: dict[str, dict[str, float]] = field(default_factory=dict)

    def table_rows(self) -> list[list[Any]]:
        """Rows of the CLI table (one per estimator)."""
        rows: list[list[Any]] = []
        for name, key in (("dead reckoning", "dead_reckoning"), ("set-membership", "set_membership"),
                          ("EKF", "ekf")):
            m = self.metrics[key]
            nodes = self.init_nodes if key != "dead_reckoning" else "-"
            t_init = self.init_time_s * 1e3 if key != "dead_reckoning" else "-"
            rows.append([
                name,
                m["pos_rms_m"] * 100, m["pos_max_m"] * 100,
                m["head_rms_deg"], m["head_max_deg"],
                format_percent(m["inside"]), m["area_m2"] * 1e4, m["head_width_deg"],
                nodes, t_init,
            ])
        return rows

    def to_json(self) -> dict[str, Any]:
        c = self.config
        return {
            "paper": "Hanebeck & Schmidt, absolute localization of fast mobile robots (angle measurements)",
            "config": {
                "cycles": c.cycles, "speed": c.speed, "seed": c.seed, "rate_hz": c.rate_hz,
                "bound_alpha_deg": c.bound_alpha_deg, "bound_landmark_m": c.bound_landmark,
                "p_miss": c.p_miss, "false_rate": c.false_rate, "kidnap_time": c.kidnap_time,
            },
            "n_events": int(self.run.stamps.size),
            "n_false_bearings": int(np.count_nonzero(self.run.landmark_ids < 0)),
            "course_length_m": self.run.course.length,
            "course_period_s": self.run.course.period,
            "init": {"ok": self.init_ok, "reason": self.init_reason, "nodes_visited": self.init_nodes,
                     "time_s": self.init_time_s},
            "metrics": self.metrics,
            "tracker_counts": self.counts,
            "recovery_time_s": self.recovery_time_s,
            "reinit_nodes": self.reinit_nodes,
            "reinit_times_s": self.reinit_times_s,
            "timings_s": self.timings_s,
            "tracker_variants": self.variants,
            "goals": goals(self),
        }


def format_percent(fraction: float) -> str:
    """A fraction as a percentage that never rounds 99.998 up to 100."""
    if not math.isfinite(fraction):
        return "-"
    if fraction >= 1.0:
        return "100"
    return f"{math.floor(fraction * 1e5) / 1e3:.3f}"


def goals(result: HanebeckResult) -> dict[str, Any]:
    """The issue's goals for this run and whether they are met."""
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


def _global_prior(landmark_map: LandmarkMap) -> Ellipsoid:
    lo, hi = landmark_map.bounds
    c = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo) * math.sqrt(2.0) + 0.05
    return Ellipsoid([c[0], c[1], 0.0], np.diag([half[0] ** 2, half[1] ** 2, (math.pi + 0.05) ** 2]))


def _recovery_time(
    stamps: FloatArray,
    est: FloatArray,
    truth: FloatArray,
    t_kid: float,
    *,
    bound_pos: float,
    bound_head: float,
) -> float | None:
    """Time after the kidnapping from which the error stays within the bounds to the end."""
    err = np.hypot(est[:, 0] - truth[:, 0], est[:, 1] - truth[:, 1])
    herr = np.abs(angle_diff(est[:, 2], truth[:, 2]))
    bad = (err > bound_pos) | (herr > bound_head)
    after = stamps >= t_kid
    idx = np.flatnonzero(bad & after)
    if idx.size == 0:
        return 0.0
    last_bad = int(idx[-1])
    if last_bad + 1 >= stamps.size:
        return None
    return float(stamps[last_bad + 1] - t_kid)


def run_hanebeck(config: HanebeckConfig | None = None, *, progress: bool = False) -> HanebeckResult:
    """Simulate one run and evaluate the three estimators on it."""
    cfg = config or HanebeckConfig()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    run = simulate_run(cfg)
    timings["simulate"] = time.perf_counter() - t0
    rng = as_generator(cfg.seed + 7919)
    bound_alpha = run.gonio.bound_alpha

    # coarse prior around the true start, containing it
    u = rng.uniform(-1.0, 1.0, 3) * np.array([0.4, 0.4, 0.4])
    half = np.array([cfg.prior_radius, cfg.prior_radius, math.radians(cfg.prior_heading_deg)])
    prior_c = run.true_start + u * half
    prior = Ellipsoid(
        prior_c,
        np.diag([cfg.prior_radius**2, cfg.prior_radius**2, math.radians(cfg.prior_heading_deg) ** 2]),
    )
    t0 = time.perf_counter()
    try:
        init: Initialization | InitFailure = initialize_pose(
            run.init_bearings, run.nominal_map, prior, bound_alpha
        )
    except np.linalg.LinAlgError as exc:
        init = InitFailure(f"linear algebra failure: {exc}")
    init_time = time.perf_counter() - t0
    timings["initialize"] = init_time
    if isinstance(init, Initialization):
        init_set = init.pose_set
        cov0 = init.cov if np.all(np.linalg.eigvalsh(init.cov) > 0) else init.pose_set.shape / 9.0
        init_ok, init_reason, init_nodes = True, "ok", int(init.nodes_visited)
    else:
        # fall back to the prior itself (still a valid bound)
        init_set = prior
        cov0 = prior.shape / 9.0
        init_ok, init_reason, init_nodes = False, init.reason, int(init.nodes_visited)

    k_all = run.stamps.size
    dz, cd = run.dr.increments, run.dr.shape_bounds
    tcfg = cfg.tracker

    # dead reckoning only: propagate the set without fusing anything
    t0 = time.perf_counter()
    dr_only = track(init_set, np.full(k_all, np.nan), dz, cd, run.nominal_map, bound_alpha, config=tcfg)
    timings["dead_reckoning"] = time.perf_counter() - t0

    # re-initialisation after a kidnapping: the next complete scan, bearings rotated to its last
    # instant with the dead-reckoning heading, the translation during the scan added to the bounds
    prior_global = _global_prior(run.nominal_map)
    init_cfg = InitConfig(
        bound_position_extra=1.05 * cfg.speed * run.gonio.period,
        bound_heading_extra=math.radians(0.05),
    )
    grid_cache: dict[str, Any] = {}
    cum_psi = np.concatenate([[0.0], np.cumsum(dz[:, 2])])  # heading change since t_init, per event
    reinit_nodes: list[int] = []
    reinit_times: list[float] = []

    def reinitialize(k_lost: int) -> tuple[Ellipsoid, int] | None:
        scan = int(run.scan_index[k_lost]) + 1
        ev = np.flatnonzero(run.scan_index == scan)
        if ev.size < 3:
            return None
        last = int(ev[-1])
        # bearing directions in the frame of the scan's last instant: α' = α + (ψ_i − ψ_last)
        al = wrap_angle(run.bearings[ev] - (cum_psi[last + 1] - cum_psi[ev + 1]))
        if "grid" not in grid_cache:
            grid_cache["grid"] = prepare_grid(run.nominal_map, prior_global, bound_alpha, config=init_cfg)
        t1 = time.perf_counter()
        try:
            res: Initialization | InitFailure = initialize_pose(
                al, run.nominal_map, prior_global, bound_alpha, config=init_cfg, grid=grid_cache["grid"]
            )
        except np.linalg.LinAlgError as exc:  # a numerical failure inside the search: try the next scan
            res = InitFailure(f"linear algebra failure: {exc}")
        reinit_times.append(time.perf_counter() - t1)
        reinit_nodes.append(int(res.nodes_visited))
        if not isinstance(res, Initialization):
            return None
        return res.pose_set, last

    t0 = time.perf_counter()
    sm = track(
        init_set, run.bearings, dz, cd, run.nominal_map, bound_alpha, stamps=run.stamps, config=tcfg,
        reinitialize=reinitialize if cfg.kidnap_time is not None else None,
    )
    timings["set_membership"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    ekf = run_bearing_ekf(
        Gaussian(init_set.center, cov0), run.bearings, dz, cov_from_box_shape(cd), run.nominal_map,
        float(sigma_from_bound(bound_alpha)), stamps=run.stamps,
    )
    timings["ekf"] = time.perf_counter() - t0

    truth = run.true_poses
    scored = np.ones(k_all, dtype=bool)
    recovery: float | None = None
    if cfg.kidnap_time is not None:
        recovery = _recovery_time(run.stamps, sm.centers, truth, cfg.kidnap_time,
                                  bound_pos=0.02, bound_head=math.radians(0.5))
        t_back = cfg.kidnap_time + (recovery if recovery is not None else math.inf)
        scored &= ~((run.stamps >= cfg.kidnap_time) & (run.stamps < t_back))
    variants: dict[str, dict[str, float]] = {}
    if cfg.variants and cfg.kidnap_time is None:
        for name, vcfg in tracker_variants(tcfg).items():
            t0 = time.perf_counter()
            v = track(
                init_set, run.bearings, dz, cd, run.nominal_map, bound_alpha, stamps=run.stamps, config=vcfg
            )
            m = score(v.centers, truth, v.shapes)
            m["time_s"] = time.perf_counter() - t0
            m["wrong_associations"] = float(
                np.count_nonzero((v.landmarks >= 0) & (v.landmarks != run.landmark_ids))
            )
            variants[name] = m
    metrics = {
        "dead_reckoning": score(dr_only.centers[scored], truth[scored], dr_only.shapes[scored]),
        "set_membership": score(sm.centers[scored], truth[scored], sm.shapes[scored]),
        "ekf": score(ekf.means[scored], truth[scored], ekf.covs[scored], inside_scale=CHI2_3_997),
    }
    counts = sm.counts()
    counts["false_bearings_fused"] = int(np.count_nonzero((sm.landmarks >= 0) & (run.landmark_ids < 0)))
    counts["wrong_associations"] = int(
        np.count_nonzero((sm.landmarks >= 0) & (sm.landmarks != run.landmark_ids))
    )
    counts["ekf_fused"] = ekf.n_fused
    counts["ekf_gated"] = ekf.n_gated
    counts["ekf_wrong_associations"] = int(
        np.count_nonzero((ekf.landmarks >= 0) & (ekf.landmarks != run.landmark_ids))
    )
    return HanebeckResult(
        cfg, run, init_ok, init_reason, init_nodes, init_time, init_set, dr_only, sm, ekf, metrics, counts,
        recovery, reinit_nodes, reinit_times, timings, scored, variants,
    )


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
