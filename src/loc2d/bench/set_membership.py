"""Benchmarks of the set-membership tracker (Hanebeck & Schmidt §4; goals: step ≤ 20 µs, 10 cycles < 30 s)."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import numpy as np

from loc2d.bench import BenchRow, time_call

if TYPE_CHECKING:
    from loc2d.estimation.set_membership import TrackerConfig
    from loc2d.experiments.hanebeck import RunData


def run(quick: bool) -> list[BenchRow]:
    from loc2d.estimation._set_membership_kernel import repeat_step, step
    from loc2d.estimation.set_membership import KernelMap, TrackerConfig, tracker_step
    from loc2d.experiments.hanebeck import HanebeckConfig, simulate_run
    from loc2d.experiments.hanebeck import run as run_hanebeck
    from loc2d.sets import Ellipsoid, intersect_strip, minkowski_sum_bound

    repeats = 5 if quick else 30
    rows: list[BenchRow] = []
    group = "set_membership"

    data = simulate_run(HanebeckConfig(cycles=1, seed=0))
    km = KernelMap.from_map(data.nominal_map)
    cfg = TrackerConfig()
    k = len(data.stamps) // 2
    truth = data.true_poses[k - 1]
    center = np.ascontiguousarray(truth + np.array([0.003, -0.002, 0.0005]))
    shape = np.ascontiguousarray(np.diag([0.01**2, 0.01**2, math.radians(0.3) ** 2]))
    dz = np.ascontiguousarray(data.dr.increments[k])
    cd = np.ascontiguousarray(data.dr.shape_bounds[k])
    alpha = float(data.bearings[k])
    ba = data.gonio.bound_alpha

    params = cfg.kernel_params(ba, temporal=False)

    def kernel_step() -> object:
        return step(center, shape, dz, cd, alpha, km.positions, km.shape_bounds, km.walls, params)

    status = int(kernel_step()[2])  # type: ignore[index]
    n_rep = 2000
    repeat_step(2, center, shape, dz, cd, alpha, km.positions, km.shape_bounds, km.walls, params)

    def repeated() -> object:
        return repeat_step(
            n_rep, center, shape, dz, cd, alpha, km.positions, km.shape_bounds, km.walls, params
        )

    t_inner = time_call(repeated, repeats=max(5, repeats // 3), number=1) / n_rep
    rows.append(BenchRow(group, "tracker step: propagate + associate (22 landmarks) + fuse one bearing",
                         t_inner * 1e6, "µs", "<= 20 µs", t_inner <= 20e-6,
                         f"inside jitted code, status {status}"))
    t_step = time_call(kernel_step, repeats=repeats)
    rows.append(BenchRow(group, "tracker step called from Python (one jitted call)", t_step * 1e6, "µs",
                         "<= 20 µs", t_step <= 20e-6, "includes numba dispatch of 9 arguments"))

    state = Ellipsoid(center, shape)

    def api_step() -> object:
        return tracker_step(state, dz, cd, alpha, km, ba, cfg)

    t_api = time_call(api_step, repeats=repeats)
    rows.append(BenchRow(group, "tracker_step() public API (validation + Ellipsoid)", t_api * 1e6, "µs",
                         note="same step through the Python wrapper"))

    rows += _run_rows(data, cfg, repeats)
    e3 = Ellipsoid(center, shape)
    t_ms = time_call(lambda: minkowski_sum_bound(e3, Ellipsoid(dz, cd), "M"), repeats=repeats)
    rows.append(BenchRow(group, "minkowski_sum_bound(size='M') public API", t_ms * 1e6, "µs"))
    normal = np.array([30.0, -20.0, 5.0])
    off = float(normal @ center) + 0.3
    t_is = time_call(lambda: intersect_strip(e3, normal, off, criterion="projection", axes=(0, 1)),
                     repeats=repeats)
    rows.append(BenchRow(group, "intersect_strip(criterion='projection') public API", t_is * 1e6, "µs"))

    if not quick:
        t0 = time.perf_counter()
        res = run_hanebeck(HanebeckConfig(cycles=10))
        dt = time.perf_counter() - t0
        rows.append(BenchRow(group, "reproduction: 10 cycles (simulate + init + DR + tracker + EKF)", dt, "s",
                             "< 30 s", dt < 30.0,
                             "simulation {:.1f} s, tracker {:.2f} s, EKF {:.2f} s".format(
                                 res.timings_s["simulate"], res.timings_s["set_membership"],
                                 res.timings_s["ekf"])))
    return rows


def _run_rows(data: RunData, cfg: TrackerConfig, repeats: int) -> list[BenchRow]:
    """Whole-cycle rows: the tracker and the EKF baseline over one course cycle."""
    from loc2d.estimation.bearing_ekf import cov_from_box_shape, run_bearing_ekf, sigma_from_bound
    from loc2d.estimation.ekf import Gaussian
    from loc2d.estimation.set_membership import track
    from loc2d.sets import Ellipsoid

    group = "set_membership"
    rows: list[BenchRow] = []
    ba = data.gonio.bound_alpha
    init = Ellipsoid(data.true_start, np.diag([0.02**2, 0.02**2, math.radians(0.5) ** 2]))
    n_ev = len(data.stamps)

    def whole_track() -> object:
        return track(init, data.bearings, data.dr.increments, data.dr.shape_bounds, data.nominal_map, ba,
                     stamps=data.stamps, config=cfg)

    t_track = time_call(whole_track, repeats=max(3, repeats // 5), number=1)
    rows.append(BenchRow(group, "track(): one course cycle, per bearing event", t_track / n_ev * 1e6, "µs",
                         "<= 20 µs", t_track / n_ev <= 20e-6, f"{n_ev} events in {t_track * 1e3:.0f} ms"))

    g0 = Gaussian(init.center, init.shape / 9.0)
    cq = cov_from_box_shape(data.dr.shape_bounds)
    sig = float(sigma_from_bound(ba))

    def ekf_run() -> object:
        return run_bearing_ekf(g0, data.bearings, data.dr.increments, cq, data.nominal_map, sig,
                               stamps=data.stamps)

    t_ekf = time_call(ekf_run, repeats=max(3, repeats // 5), number=1)
    rows.append(BenchRow(group, "EKF baseline: one course cycle, per bearing event", t_ekf / n_ev * 1e6, "µs",
                         note="numba backend"))
    return rows
