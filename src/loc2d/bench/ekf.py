"""``loc2d bench`` rows of the line-map EKF: one update, one step, end-to-end scan → pose."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from loc2d.bench import BenchRow, time_call
from loc2d.estimation.ekf import Gaussian, update, update_fused
from loc2d.estimation.line_ekf import LineEkfConfig, LineEkfModel, correct, extract
from loc2d.features.config import ExtractionConfig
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


def _config(method: str) -> LineEkfConfig:
    return LineEkfConfig(extraction=ExtractionConfig.refined(method=method))


def _best(func: Callable[[], object], repeats: int, rounds: int) -> float:
    """The lowest of ``rounds`` medians (the machine is shared: the minimum is the least disturbed)."""
    return min(time_call(func, repeats=repeats) for _ in range(rounds))


def run(quick: bool) -> list[BenchRow]:
    """The line-EKF rows: one update, one office scan (step, extraction, end to end), a run."""
    repeats = 7 if quick else 25
    rounds = 1 if quick else 3
    rows = _update_rows(repeats, rounds)
    rows.extend(_scan_rows(repeats, rounds))
    rows.extend(_run_rows(quick))
    if not quick:
        rows.append(_simulate_row())
    return rows


def _update_rows(repeats: int, rounds: int) -> list[BenchRow]:
    rows: list[BenchRow] = []
    # one EKF update with 6 lines: fused kernel vs the generic numpy update (3 lines as the reference)
    x, p, nu, h, r = _update_problem(6)
    t_fused = _best(lambda: update_fused(x, p, nu, h, r), repeats, rounds)
    x3, p3, nu3, h3, r3 = _update_problem(3)
    t_generic3 = _best(lambda: update(x3, p3, nu3, h3, r3), repeats, rounds)
    t_generic6 = _best(lambda: update(x, p, nu, h, r), repeats, rounds)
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
    return rows


def _scan_rows(repeats: int, rounds: int) -> list[BenchRow]:
    """One office scan: where its time goes, one step, the extraction, end to end."""
    rows: list[BenchRow] = []
    office = builtin_line_map("office")
    scanner = LaserScanner.lms200()
    scan = simulate(scanner, office, BENCH_POSE, rng=1)
    drive = DiffDrive.create()
    tick = WheelTick(np.array([5.0, 5.1]), 1.0 / 75.0)
    prior = Gaussian(BENCH_POSE + np.array([0.01, -0.01, 0.003]), np.diag([0.02, 0.02, 0.01]) ** 2)
    # where an end-to-end scan's time goes: the segmentation and the ragged fits it calls
    from loc2d.features.linefit import fit_ranges
    from loc2d.features.segmentation import segment_scan

    seg_model = LineEkfModel.for_scanner(office, scanner)
    seg_cfg = seg_model.extraction.segmentation
    seg = segment_scan(scan.ranges, scan.angles, seg_cfg)
    t_seg = _best(lambda: segment_scan(scan.ranges, scan.angles, seg_cfg), repeats, rounds)
    t_fit = _best(lambda: fit_ranges(seg.x, seg.y, seg.starts, seg.stops, "clsq", 0.03, 0.0), repeats, rounds)
    rows.append(BenchRow("ekf", "  of which: segmentation (features.segmentation)", t_seg * 1e6, "µs"))
    rows.append(
        BenchRow("ekf", f"  of which: {len(seg)} ragged cLSQ fits (features.linefit)", t_fit * 1e6, "µs")
    )
    for method in ("clsq", "olsq"):
        model = LineEkfModel.for_scanner(office, scanner, config=_config(method), drive=drive)
        lines = extract(model, scan.ranges, scan.angles)
        n_used = len(lines)

        def step_no_extract(model: LineEkfModel = model, lines: object = lines) -> object:
            xp, pp = predict_wheels_fused(prior.mean, prior.cov, tick, drive)
            return correct(model, Gaussian(xp, pp), lines)  # type: ignore[arg-type]

        def end_to_end(model: LineEkfModel = model) -> object:
            return correct(model, prior, extract(model, scan.ranges, scan.angles))

        t_step = _best(step_no_extract, repeats, rounds)
        t_e2e = _best(end_to_end, repeats, rounds)

        def extract_only(model: LineEkfModel = model) -> object:
            return extract(model, scan.ranges, scan.angles)

        t_extract = _best(extract_only, repeats, rounds)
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
    return rows


def _simulate_row() -> BenchRow:
    import time

    from loc2d.experiments import ekf_sim

    ekf_sim.run(ekf_sim.EkfSimConfig(seconds=2.0))  # warm-up (JIT)
    t0 = time.perf_counter()
    res = ekf_sim.run(ekf_sim.EkfSimConfig())
    total = time.perf_counter() - t0
    return BenchRow(
        "ekf",
        "simulate ekf default run (120 s, sim + dead reckoning + EKF, no figures)",
        total,
        "s",
        "a few seconds",
        total <= 5.0,
        note=f"EKF loop {res.filter_seconds:.2f} s for {res.stamps.size} corrections "
        f"+ {res.n_ticks} predictions",
    )


def _run_rows(quick: bool) -> list[BenchRow]:
    """End-to-end over the scans of a simulated office run (every scan different, as in use)."""
    import time

    from loc2d.experiments.ekf_sim import EkfSimConfig, simulate_run

    line_map, run = simulate_run(EkfSimConfig(seconds=10.0 if quick else 20.0, process_every=1, seed=7))
    rows = []
    for method in ("clsq", "olsq"):
        model = LineEkfModel.for_scanner(line_map, run.scanner, config=_config(method), drive=run.drive)
        best = float("inf")
        for _ in range(1 if quick else 3):
            x = run.true_poses[0].copy()
            p = np.diag([0.02, 0.02, 0.01]) ** 2
            t0 = time.perf_counter()
            for s in range(run.n_scans):
                lines = extract(model, run.ranges[s], run.angles)
                c = correct(model, Gaussian(x, p), lines)
                x, p = c.belief.mean, c.belief.cov
            best = min(best, (time.perf_counter() - t0) / run.n_scans)
        rows.append(
            BenchRow(
                "ekf",
                f"end-to-end scan → pose {method}, over a run ({run.n_scans} office scans)",
                1.0 / best,
                "scans/s",
                ">= 5000 scans/s",
                1.0 / best >= 5000,
                note=f"{best * 1e6:.0f} µs per scan = {1.0 / best / 75.0:.0f}x the LMS200's 75 Hz",
            )
        )
    return rows
