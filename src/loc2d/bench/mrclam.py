"""Bench rows of the MRCLAM Dataset 7 runs (`loc2d.experiments.mrclam`; goal: the default all-robot run
≤ 3 min on a 2-core machine).

Rows: the default run's CPU and wall time (``quick``: robot 2 alone; else all five robots, one after the
other and ``jobs=2``), and the two hot loops each beside the plain version it replaced, timed in the
same run: the window vote (`loc2d.estimation._window_init_kernel.vote_wedges` against the kernel that
tests every grid cell) and the EKF bank (the compiled bank against the node path of
`loc2d.estimation._bearing_mht_nodes`), both on robot 2's data. The machine's load average is noted
on each timed row: on a shared machine the wall time is the CPU time stretched by the load.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np

from loc2d.bench import BenchRow, find_datasets

GROUP = "mrclam"
#: Wall time goal of the default all-robot run [s].
GOAL_ALL_S = 180.0


def _load() -> str:
    try:
        return f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    except OSError:  # pragma: no cover - platforms without getloadavg
        return ""


def run(quick: bool) -> list[BenchRow]:
    d = find_datasets()
    if d is None or not (d / "mrclam_dataset7").is_dir():
        note = "datasets not found (loc2d bench --datasets DIR, or LOC2D_DATASETS)"
        return [BenchRow(GROUP, "mrclam", float("nan"), "", note=note)]
    folder = d / "mrclam_dataset7"
    rows = _kernel_rows(folder)
    rows += _run_rows(folder, quick)
    return rows


def _run_rows(folder: Path, quick: bool) -> list[BenchRow]:
    from loc2d.experiments.mrclam import MrclamConfig, run_robot
    from loc2d.experiments.mrclam import run as run_mrclam

    cfg = MrclamConfig()
    rows: list[BenchRow] = []
    if quick:
        c0, t0 = time.process_time(), time.perf_counter()
        run_robot(folder, 2, cfg)
        cpu, wall = time.process_time() - c0, time.perf_counter() - t0
        return [BenchRow(GROUP, "default run, robot 2 (CPU)", cpu, "s", note=f"wall {wall:.1f} s, {_load()}")]
    c0, t0 = time.process_time(), time.perf_counter()
    run_mrclam(cfg, dataset=folder, jobs=1)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    rows.append(BenchRow(GROUP, "default all-robot run, jobs=1 (CPU)", cpu, "s", note=_load()))
    rows.append(BenchRow(GROUP, "default all-robot run, jobs=1 (wall)", wall, "s", f"<= {GOAL_ALL_S:.0f} s",
                         wall <= GOAL_ALL_S, _load()))  # fmt: skip
    t0 = time.perf_counter()
    run_mrclam(cfg, dataset=folder, jobs=2)
    wall2 = time.perf_counter() - t0
    rows.append(BenchRow(GROUP, "default all-robot run, jobs=2 (wall)", wall2, "s", f"<= {GOAL_ALL_S:.0f} s",
                         wall2 <= GOAL_ALL_S, _load()))  # fmt: skip
    return rows


def _kernel_rows(folder: Path) -> list[BenchRow]:
    from loc2d.estimation._window_init_kernel import vote_kernel, vote_params, vote_wedges
    from loc2d.estimation.bearing_mht import track_mht
    from loc2d.experiments.mrclam import MrclamConfig
    from loc2d.experiments.mrclam_trackers import hypotheses, prepare_robot
    from loc2d.io.mrclam import load_dataset, load_robot
    from loc2d.sensors.velocity_odometry import accumulate

    cfg = MrclamConfig()
    ds = load_dataset(folder)
    data = prepare_robot(load_robot(folder, 2, ds.barcodes), 2, ds.landmarks.positions, ds.landmarks.subjects,
                         cfg)  # fmt: skip
    ev, vc = data.events, cfg.init.vote
    j = int(np.searchsorted(ev.stamps, ev.stamps[0] + cfg.init.window, side="right")) - 1
    rel = np.ascontiguousarray(accumulate(data.increments[1 : j + 1], 0.9))
    xs = np.arange(data.area[0, 0], data.area[1, 0] + 1e-9, vc.grid)
    ys = np.arange(data.area[0, 1], data.area[1, 1] + 1e-9, vc.grid)
    gx, gy = (np.ascontiguousarray(a.ravel()) for a in np.meshgrid(xs, ys, indexing="ij"))
    heads = np.arange(-math.pi, math.pi, vc.heading_step)
    frames = np.flatnonzero(np.r_[True, np.diff(ev.stamps[: j + 1]) > 1e-6, True]).astype(np.intp)
    b, lm = np.ascontiguousarray(ev.bearings[: j + 1]), np.ascontiguousarray(data.landmarks)
    params = vote_params(vc.tolerance, vc.max_range, vc.fov, vc.seen_range, vc.miss_weight)
    args = (heads, b, rel, lm, frames, params)
    vote_kernel(gx, gy, *args)  # warm-up (numba caches)
    vote_wedges(xs, ys, *args)
    t0 = time.perf_counter()
    full = vote_kernel(gx, gy, *args)
    t_full = time.perf_counter() - t0
    t0 = time.perf_counter()
    wedge = vote_wedges(xs, ys, *args)
    t_wedge = time.perf_counter() - t0
    same = bool(np.array_equal(full[0], wedge[0]) and np.array_equal(full[1], wedge[1]))
    name = f"window vote ({j + 1} bearings, {heads.size} × {gx.size} poses)"
    note = f"every cell tested: {t_full * 1e3:.0f} ms ({t_full / t_wedge:.1f}×), same votes: {same}"
    rows = [BenchRow(GROUP, name, t_wedge * 1e3, "ms", note=note)]
    n = min(1500, ev.stamps.shape[0])
    start = hypotheses(data.groundtruth[:1], cfg)
    t, bb, inc, cov = ev.stamps, ev.bearings, data.increments, data.covariances
    track_mht(start, t[:20], bb[:20], inc[:20], cov[:20], lm, cfg.bank.mht)  # warm-up
    t0 = time.perf_counter()
    fast = track_mht(start, t[:n], bb[:n], inc[:n], cov[:n], lm, cfg.bank.mht)
    t_fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    slow = track_mht(start, t[:n], bb[:n], inc[:n], cov[:n], lm, cfg.bank.mht, objects=lambda k: None)
    t_slow = time.perf_counter() - t0  # (an objects callback runs the node path)
    same_b = bool(np.array_equal(fast.landmarks, slow.landmarks))
    note = f"node path {t_slow / n * 1e6:.0f} µs ({t_slow / t_fast:.1f}×), same associations: {same_b}"
    rows.append(BenchRow(GROUP, f"EKF bank over {n} bearings (robot 2)", t_fast / n * 1e6, "µs/bearing",
                         note=note))  # fmt: skip
    return rows
