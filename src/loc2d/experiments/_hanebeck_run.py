"""The simulated office run of Hanebeck & Schmidt §5 and how its estimates are scored.

`simulate_office_run`: course, goniometer scans, dead reckoning, with the ground truth;
`score`: error and set figures of an estimator over the run's events. Used by
`loc2d.experiments.hanebeck` (and its benchmark).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from loc2d._progress import Progress, track
from loc2d._typing import FloatArray, IntArray
from loc2d.estimation.association import (
    InitConfig,
    InitFailure,
    Initialization,
    VisibilityGrid,
    initialize_pose,
    prepare_grid,
)
from loc2d.geometry.angles import angle_diff, wrap_angle
from loc2d.maps.landmarks import LandmarkMap, builtin_landmark_map
from loc2d.sensors.goniometer import BearingScan, Goniometer, simulate_scan
from loc2d.sets.ellipsoid import Ellipsoid
from loc2d.sim.omni import (
    DeadReckoning,
    DeadReckoningModel,
    OmniCourse,
    office_course,
    simulate_dead_reckoning,
)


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


def simulate_office_run(
    *,
    cycles: int,
    speed: float,
    goniometer: Goniometer,
    bound_landmark: float,
    kidnap_time: float | None,
    kidnap_shift: float,
    dead_reckoning: DeadReckoningModel,
    rng: np.random.Generator,
    progress: Progress | None = None,
) -> RunData:
    """The office course of §5 (``cycles`` at up to ``speed``) after one scan standing still.

    The true map is the nominal one perturbed within its bounds; at ``kidnap_time`` the robot is
    carried ``kidnap_shift`` of a cycle along the course, unseen by the dead reckoning.
    """
    nominal = builtin_landmark_map("hanebeck_office", bound_radius=bound_landmark)
    true_map = nominal.perturbed(rng)
    course = office_course(speed)
    gonio = goniometer
    t_rest = gonio.period  # one scan standing still, for the initialisation
    shift = kidnap_shift * course.period
    t_kid = kidnap_time

    def course_time(t: FloatArray) -> FloatArray:
        tc = np.maximum(np.asarray(t, dtype=np.float64) - t_rest, 0.0)
        if t_kid is not None:
            tc = tc + np.where(np.asarray(t) >= t_kid, shift, 0.0)
        return np.asarray(tc)

    def pose_at(t: FloatArray) -> FloatArray:
        return course.pose_at(course_time(t))

    t_end = t_rest + cycles * course.period
    n_scans = math.ceil(t_end / gonio.period)
    scans: list[BearingScan] = []
    for chunk in track(
        np.array_split(np.arange(n_scans), cycles), progress, total=cycles, desc="simulate (cycles)"
    ):
        scans.extend(simulate_scan(gonio, true_map, pose_at, int(k) * gonio.period, rng) for k in chunk)
    init_scan = scans[0]
    rest = scans[1:]
    stamps = np.concatenate([s.stamps for s in rest])
    bearings = np.concatenate([s.bearings for s in rest])
    ids = np.concatenate([s.landmark_ids for s in rest]).astype(np.intp)
    scan_index = np.concatenate([np.full(len(s), k + 1, dtype=np.intp) for k, s in enumerate(rest)])
    scan_bounds = np.array([[s.t_start, s.t_end] for s in scans])
    # dead reckoning from the end of the initial scan through every event; the kidnapping is not seen
    dr_stamps = np.concatenate([[t_rest], stamps])
    dr_model = dead_reckoning
    if t_kid is None:
        dr = simulate_dead_reckoning(pose_at, dr_stamps, dr_model, rng)
    else:
        dr = _kidnapped_dead_reckoning(course, pose_at, dr_stamps, t_rest, t_kid, dr_model, rng)
    true_start = pose_at(np.array([t_rest]))[0]
    return RunData(
        course, nominal, true_map, gonio, np.asarray(init_scan.bearings), t_rest, stamps, bearings, ids,
        scan_index, scan_bounds, pose_at(stamps), true_start, dr, pose_at,
    )


def _kidnapped_dead_reckoning(
    course: OmniCourse,
    pose_at: Callable[[FloatArray], FloatArray],
    dr_stamps: FloatArray,
    t_rest: float,
    t_kid: float,
    dr_model: DeadReckoningModel,
    rng: np.random.Generator,
) -> DeadReckoning:
    """Dead reckoning across a kidnapping: the wheels see the course without the jump at ``t_kid``."""
    k_cut = int(np.searchsorted(dr_stamps, t_kid))  # first stamp after the kidnapping
    k_cut = min(max(k_cut, 1), dr_stamps.size - 1)
    before = simulate_dead_reckoning(pose_at, dr_stamps[:k_cut], dr_model, rng) if k_cut >= 2 else None

    def odo_pose(t: FloatArray) -> FloatArray:  # the wheels' view: no jump
        return course.pose_at(np.maximum(np.asarray(t) - t_rest, 0.0))

    across = simulate_dead_reckoning(odo_pose, dr_stamps[k_cut - 1 : k_cut + 1], dr_model, rng)
    after = simulate_dead_reckoning(pose_at, dr_stamps[k_cut:], dr_model, rng)
    parts = [p for p in (before, across, after) if p is not None]
    return DeadReckoning(
        dr_stamps,
        np.concatenate([p.increments for p in parts]),
        np.concatenate([p.shape_bounds for p in parts]),
        np.concatenate([p.errors for p in parts]),
        np.concatenate([p.true_increments for p in parts]),
    )


def score(
    est: FloatArray, truth: FloatArray, shapes: FloatArray | None, *, inside_scale: float = 1.0
) -> dict[str, float]:
    """Error and set figures over events: est, truth (K, 3); shapes (K, 3, 3) scaled by inside_scale.

    A saturated (unbounded) set — +inf on its diagonal, as the dead-reckoning-only bound becomes —
    contains every pose; while any event's set is unbounded, the mean area and heading width are
    +inf (reported "unbounded") and ``unbounded`` is the fraction of such events.
    """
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
        "unbounded": math.nan,
    }
    if shapes is None:
        return out
    p = shapes * inside_scale
    unbounded = ~np.all(np.isfinite(p.reshape(-1, 9)), axis=1)
    inside = np.ones(p.shape[0], dtype=bool)
    ok = ~unbounded
    if np.any(ok):
        e_ok = err[ok]
        m2 = np.einsum("ki,ki->k", e_ok, np.linalg.solve(p[ok], e_ok[..., None])[..., 0])
        inside[ok] = m2 <= 1.0 + 1e-9
    out["inside"] = float(np.mean(inside))
    out["unbounded"] = float(np.mean(unbounded))
    if np.any(unbounded):
        out["area_m2"] = math.inf
        out["head_width_deg"] = math.inf
    else:
        det_xy = p[:, 0, 0] * p[:, 1, 1] - p[:, 0, 1] ** 2
        out["area_m2"] = float(np.mean(np.pi * np.sqrt(np.maximum(det_xy, 0.0))))
        out["head_width_deg"] = float(np.degrees(np.mean(2.0 * np.sqrt(p[:, 2, 2]))))
    return out


def recovery_time(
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
    idx = np.flatnonzero(bad & (stamps >= t_kid))
    if idx.size == 0:
        return 0.0
    last_bad = int(idx[-1])
    if last_bad + 1 >= stamps.size:
        return None
    return float(stamps[last_bad + 1] - t_kid)


def _global_prior(landmark_map: LandmarkMap) -> Ellipsoid:
    lo, hi = landmark_map.bounds
    c = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo) * math.sqrt(2.0) + 0.05
    return Ellipsoid([c[0], c[1], 0.0], np.diag([half[0] ** 2, half[1] ** 2, (math.pi + 0.05) ** 2]))


class Reinitializer:
    """After a kidnapping: the next complete scan's bearings, rotated to its last instant with the
    dead-reckoning heading, through §3 with a global prior and the scan's motion in the bounds."""

    def __init__(self, init: InitConfig, speed: float, run_: RunData) -> None:
        self.run = run_
        self.prior = _global_prior(run_.nominal_map)
        self.config = replace(
            init,
            bound_position_extra=1.05 * speed * run_.gonio.period,
            bound_heading_extra=math.radians(0.05),
        )
        self.grid: VisibilityGrid | None = None
        self.cum_psi = np.concatenate([[0.0], np.cumsum(run_.dr.increments[:, 2])])  # heading since t_init
        self.nodes: list[int] = []
        self.times: list[float] = []

    def __call__(self, k_lost: int) -> tuple[Ellipsoid, int] | None:
        run_ = self.run
        ev = np.flatnonzero(run_.scan_index == int(run_.scan_index[k_lost]) + 1)
        if ev.size < 3:
            return None
        last = int(ev[-1])
        al = wrap_angle(run_.bearings[ev] - (self.cum_psi[last + 1] - self.cum_psi[ev + 1]))
        ba = run_.gonio.bound_alpha
        if self.grid is None:
            self.grid = prepare_grid(run_.nominal_map, self.prior, ba, config=self.config)
        t1 = time.perf_counter()
        try:
            res: Initialization | InitFailure = initialize_pose(
                al, run_.nominal_map, self.prior, ba, config=self.config, grid=self.grid
            )
        except np.linalg.LinAlgError as exc:  # a numerical failure inside the search: try the next scan
            res = InitFailure(f"linear algebra failure: {exc}")
        self.times.append(time.perf_counter() - t1)
        self.nodes.append(int(res.nodes_visited))
        return (res.pose_set, last) if isinstance(res, Initialization) else None
