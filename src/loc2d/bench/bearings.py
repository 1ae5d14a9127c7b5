"""Bench rows for the bearing work: closed-form solves and the interpretation-tree initialisation."""

from __future__ import annotations

import math
import os
import time

import numba
import numpy as np
from numba import njit

from loc2d.bench import BenchRow, time_call
from loc2d.estimation._bearings_kernel import closed_form_numpy
from loc2d.estimation.association import Initialization, initialize_pose, prepare_grid
from loc2d.estimation.bearings import (
    PARALLEL_MIN_BATCH,
    position_from_bearings,
    predict_bearings,
)
from loc2d.maps.landmarks import builtin_landmark_map, hanebeck_course
from loc2d.sensors.goniometer import Goniometer, simulate_static_scan
from loc2d.sets.ellipsoid import Ellipsoid

GROUP = "bearings"


def _problem(n: int, batch: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lm = rng.uniform(-10.0, 10.0, (batch, n, 2))
    pose = np.concatenate(
        [rng.uniform(-3.0, 3.0, (batch, 2)), rng.uniform(-np.pi, np.pi, (batch, 1))], axis=1
    )
    return lm, predict_bearings(pose, lm)


@njit(cache=True)
def _tan_loop(x: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        out[i] = math.tan(x[i])


def _closed_form_rows(quick: bool) -> list[BenchRow]:
    x = np.random.default_rng(0).uniform(-1.5, 1.5, 200_000)
    buf = np.empty_like(x)
    t_tan = time_call(lambda: _tan_loop(x, buf), repeats=5 if quick else 15, number=1)
    rows = [
        BenchRow(
            GROUP,
            "reference: one scalar math.tan call (numba loop)",
            t_tan / x.size * 1e9,
            "ns/call",
            note="for scale: the N = 3 kernel now uses polynomial sin/cos and atan2 (no libm call)",
        )
    ]
    batch = 50_000 if quick else 200_000
    repeats = 5 if quick else 15
    threads = numba.get_num_threads()
    load = os.getloadavg()[0]
    for n, goal in ((3, 100.0), (8, None)):
        lm, al = _problem(n, batch, n)
        serial = position_from_bearings(lm, al, on_degenerate="nan", threads=False)  # JIT warm-up
        threaded = position_from_bearings(lm, al, on_degenerate="nan", threads=True)
        same = bool(np.array_equal(serial, threaded, equal_nan=True))

        def solve(lm: np.ndarray = lm, al: np.ndarray = al, threads: bool = True) -> object:
            return position_from_bearings(lm, al, on_degenerate="nan", threads=threads)

        def solve_np(lm: np.ndarray = lm, al: np.ndarray = al) -> object:
            return closed_form_numpy(lm, al, "pivot")

        # serial and threaded timed one after the other in the same run, on the same batch
        t_ser = time_call(lambda: solve(threads=False), repeats=repeats, number=1)
        t_par = time_call(lambda: solve(threads=True), repeats=repeats, number=1)
        ns_ser = t_ser / batch * 1e9
        ns_par = t_par / batch * 1e9
        diff = "" if same else ", THREADED RESULT DIFFERS"
        goal_s = f"<= {goal:.0f} ns" if goal else ""
        # the goal row is the serial loop (no thread pool needed); the threaded path, which
        # position_from_bearings takes by default for N = 3 batches ≥ PARALLEL_MIN_BATCH, beside it
        rows.append(
            BenchRow(
                GROUP,
                f"closed form, batched, N = {n}",
                ns_ser,
                "ns/solve",
                goal=goal_s,
                met=(ns_ser <= goal) if goal else None,
                note=f"numba, batch {batch}, 1 thread, load {load:.2f}",
            )
        )
        if n == 3 and batch >= PARALLEL_MIN_BATCH:
            rows.append(
                BenchRow(
                    GROUP,
                    f"closed form, batched, N = {n}, threaded",
                    ns_par,
                    "ns/solve",
                    goal=goal_s,
                    met=(ns_par <= goal) if goal else None,
                    note=f"numba, batch {batch}, {threads} threads (same run; threaded/serial "
                    f"{ns_par / ns_ser:.2f}; slower when the other core is busy){diff}",
                )
            )
        t_np = time_call(solve_np, repeats=max(3, repeats // 3), number=1)
        rows.append(
            BenchRow(
                GROUP,
                f"closed form, numpy reference, N = {n}",
                t_np / batch * 1e9,
                "ns/solve",
                note="vectorised numpy, same maths",
            )
        )
    return rows


def _init_rows(quick: bool) -> list[BenchRow]:
    office = builtin_landmark_map()
    gonio = Goniometer(p_miss=0.1, false_rate=0.05)
    prior_global = Ellipsoid([6.0, 3.25, 0.0], np.diag([8.5**2, 4.6**2, (2 * np.pi) ** 2]))
    t0 = time.perf_counter()
    grid = prepare_grid(office, prior_global, gonio.bound_alpha, max_range=gonio.max_range)
    t_grid = time.perf_counter() - t0
    rng = np.random.default_rng(123)
    course = hanebeck_course()
    n_scans = 6 if quick else 20
    warm = simulate_static_scan(gonio, office, np.r_[course[0], 0.0], rng=0)
    initialize_pose(warm.bearings, office, prior_global, gonio.bound_alpha, grid=grid)  # JIT warm-up
    times, nodes, local_times, local_nodes = [], [], [], []
    correct = 0
    for _ in range(n_scans):
        truth = office.perturbed(rng)
        k = int(rng.integers(len(course)))
        a, b = course[k], course[(k + 1) % len(course)]
        pose = np.r_[a + (b - a) * rng.uniform(), rng.uniform(-np.pi, np.pi)]
        scan = simulate_static_scan(gonio, truth, pose, rng=rng)
        t0 = time.perf_counter()
        res = initialize_pose(scan.bearings, office, prior_global, gonio.bound_alpha, grid=grid)
        times.append(time.perf_counter() - t0)
        if isinstance(res, Initialization):
            nodes.append(res.nodes_visited)
            real = scan.landmark_ids >= 0
            correct += int(np.array_equal(res.association[real], scan.landmark_ids[real]))
        prior_local = Ellipsoid(
            pose + rng.uniform(-0.3, 0.3, 3) * [1, 1, 0.2], np.diag([0.5**2, 0.5**2, np.deg2rad(10.0) ** 2])
        )
        t0 = time.perf_counter()
        res_l = initialize_pose(
            scan.bearings, office, prior_local, gonio.bound_alpha, max_range=gonio.max_range
        )
        local_times.append(time.perf_counter() - t0)
        if res_l:
            local_nodes.append(res_l.nodes_visited)
    note = f"office, {n_scans} scans, 5 % false / 10 % missed, {correct}/{n_scans} associations right"
    return [
        BenchRow(
            GROUP,
            "init: global prior, step-1 grid (once per map+prior)",
            t_grid * 1e3,
            "ms",
            note=f"{len(grid)} grid points",
        ),
        BenchRow(GROUP, "init: global prior, median time", float(np.median(times)) * 1e3, "ms", note=note),
        BenchRow(GROUP, "init: global prior, max time", float(np.max(times)) * 1e3, "ms"),
        BenchRow(
            GROUP,
            "init: global prior, median tree nodes",
            float(np.median(nodes)) if nodes else 0.0,
            "nodes",
            note=f"max {max(nodes) if nodes else 0}",
        ),
        BenchRow(
            GROUP,
            "init: local prior (±0.5 m, ±10°), median time incl. grid",
            float(np.median(local_times)) * 1e3,
            "ms",
            note=f"median nodes {float(np.median(local_nodes)) if local_nodes else 0:.0f}",
        ),
    ]


def run(quick: bool) -> list[BenchRow]:
    return _closed_form_rows(quick) + _init_rows(quick)
