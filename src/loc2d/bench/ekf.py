"""``loc2d bench`` rows of the line-map EKF: one update, one step, end-to-end scan → pose."""

from __future__ import annotations

import numpy as np

from loc2d.bench import BenchRow, time_call
from loc2d.estimation.ekf import Gaussian, update, update_fused
from loc2d.estimation.line_ekf import LineEkfConfig, LineEkfModel, correct, extract
from loc2d.maps.builtin import builtin_line_map
from loc2d.sensors.lrf import LaserScanner, simulate
from loc2d.sensors.odometry import DiffDrive, WheelTick, predict_wheels_fused

#: A pose in the office corridor that sees several walls and niche sides.
BENCH_POSE = np.array([8.0, 1.25, 0.05])


def _update_problem(n_lines: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    x = np.array([8.0, 1.25, 0.05])
    p = np.diag([0.02, 0.02, 0.01]) ** 2
    h = np.zeros((2 * n_lines, 3))
    h[0::2, :2] = rng.normal(size=(n_lines, 2))
    h[0::2, 2] = rng.normal(size=n_lines)
    h[1::2, 2] = -1.0
    r = np.zeros((2 * n_lines, 2 * n_lines))
    for i in range(n_lines):
        r[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = [[1e-4, 1e-6], [1e-6, 4e-5]]
    nu = rng.normal(size=2 * n_lines) * 0.01
    return x, p, nu, h, r


def run(quick: bool) -> list[BenchRow]:
    repeats = 7 if quick else 25
    rows: list[BenchRow] = []
    # one EKF update with 6 lines: fused kernel vs the generic numpy update (3 lines as the reference)
    x, p, nu, h, r = _update_problem(6)
    t_fused = time_call(lambda: update_fused(x, p, nu, h, r), repeats=repeats)
    x3, p3, nu3, h3, r3 = _update_problem(3)
    t_generic3 = time_call(lambda: update(x3, p3, nu3, h3, r3), repeats=repeats)
    t_generic6 = time_call(lambda: update(x, p, nu, h, r), repeats=repeats)
    rows.append(
        BenchRow(
            "ekf",
            "EKF update, 6 lines (fused numba, Joseph)",
            t_fused * 1e6,
            "µs",
            "<= 30 µs",
            t_fused <= 30e-6,
        )
    )
    rows.append(
        BenchRow(
            "ekf",
            "EKF update, 3 lines (generic numpy ekf.update)",
            t_generic3 * 1e6,
            "µs",
            note="reference ~112 µs",
        )
    )
    rows.append(BenchRow("ekf", "EKF update, 6 lines (generic numpy ekf.update)", t_generic6 * 1e6, "µs"))
    rows.append(BenchRow("ekf", "speed-up fused / generic (6 lines)", t_generic6 / t_fused, "x"))
    # one office scan
    office = builtin_line_map("office")
    scanner = LaserScanner.lms200()
    scan = simulate(scanner, office, BENCH_POSE, rng=1)
    drive = DiffDrive.create()
    tick = WheelTick(np.array([5.0, 5.1]), 1.0 / 75.0)
    prior = Gaussian(BENCH_POSE + np.array([0.01, -0.01, 0.003]), np.diag([0.02, 0.02, 0.01]) ** 2)
    for method in ("clsq", "olsq"):
        model = LineEkfModel.for_scanner(office, scanner, config=LineEkfConfig(method=method), drive=drive)
        lines = extract(model, scan.ranges, scan.angles)
        n_used = len(lines)

        def step_no_extract(model: LineEkfModel = model, lines: object = lines) -> object:
            xp, pp = predict_wheels_fused(prior.mean, prior.cov, tick, drive)
            return correct(model, Gaussian(xp, pp), lines)  # type: ignore[arg-type]

        def end_to_end(model: LineEkfModel = model) -> object:
            return correct(model, prior, extract(model, scan.ranges, scan.angles))

        t_step = time_call(step_no_extract, repeats=repeats)
        t_e2e = time_call(end_to_end, repeats=repeats)

        def extract_only(model: LineEkfModel = model) -> object:
            return extract(model, scan.ranges, scan.angles)

        t_extract = time_call(extract_only, repeats=repeats)
        n_match = correct(model, prior, lines).n_matched
        rows.append(
            BenchRow(
                "ekf",
                f"EKF step {method}: predict + match + update",
                t_step * 1e6,
                "µs",
                note=f"{n_used} lines of one office scan, {n_match} matched, 85 map segments",
            )
        )
        rows.append(
            BenchRow(
                "ekf", f"line extraction {method} (segmentation + fits + covariances)", t_extract * 1e6, "µs"
            )
        )
        rows.append(
            BenchRow(
                "ekf",
                f"end-to-end scan → pose {method} (361 beams)",
                1.0 / t_e2e,
                "scans/s",
                ">= 5000 scans/s",
                1.0 / t_e2e >= 5000,
                note=f"{t_e2e * 1e6:.0f} µs per scan = {1.0 / t_e2e / 75.0:.0f}x the LMS200's 75 Hz",
            )
        )
    if not quick:
        import time

        from loc2d.experiments.ekf_sim import EkfSimConfig, run_ekf_simulation

        run_ekf_simulation(EkfSimConfig(seconds=2.0))  # warm-up (JIT)
        t0 = time.perf_counter()
        res = run_ekf_simulation(EkfSimConfig())
        total = time.perf_counter() - t0
        rows.append(
            BenchRow(
                "ekf",
                "simulate ekf default run (120 s, sim + dead reckoning + EKF, no figures)",
                total,
                "s",
                "a few seconds",
                total <= 5.0,
                note=(
                    f"EKF loop {res.filter_seconds:.2f} s for {res.stamps.size} corrections "
                    f"+ {res.n_ticks} predictions"
                ),
            )
        )
    return rows
