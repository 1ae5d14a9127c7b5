"""``loc2d bench`` rows of the features layer: line fits + covariances, the Teslić reproduction,
and line extraction on a simulated LMS200 scan.

* batched cLSQ and oLSQ fit + covariance at n = 36 (segment-fits per second);
* their time ratio beside the paper's operation-count model C_r1(36) = 5.21, C_r2(36) = 4.39;
* the whole Tables 4–5 reproduction (10,000 trials);
* segmentation + fits + covariances per 361-beam LMS200 scan of the built-in office.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from numba import get_num_threads

from loc2d.bench import BenchRow, time_call
from loc2d.features.cost import cost_ratio
from loc2d.features.linefit import PARALLEL_MIN_POINTS, fit_line

GROUP = "features"
N_POINTS = 36
SIGMA_D = 0.03
SIGMA_THETA = 0.0017


def _segments(batch: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``batch`` noisy copies of Teslić Table 3 line 1 (36 beams), shape (batch, 36) each."""
    rng = np.random.default_rng(seed)
    theta = np.deg2rad(60.0 + np.arange(N_POINTS))
    d = 2.0 / np.cos(theta - np.pi / 2) + rng.normal(0.0, SIGMA_D, (batch, N_POINTS))
    return d * np.cos(theta), d * np.sin(theta)


def _cpu_time(func: Callable[[], object], repeats: int) -> float:
    """Median process CPU time of one call, summed over threads (robust to other jobs on a shared
    machine, where wall time measures the machine's load as much as the code)."""
    func()
    samples = []
    for _ in range(repeats):
        t0 = time.process_time()
        func()
        samples.append(time.process_time() - t0)
    return float(np.median(samples))


def _fit_rows(quick: bool) -> list[BenchRow]:
    batch = 20_000 if quick else 100_000
    repeats = 3 if quick else 9
    x, y = _segments(batch)
    threads = int(get_num_threads()) if batch * N_POINTS >= PARALLEL_MIN_POINTS else 1
    cases = {
        "clsq_eq17": lambda: fit_line(x, y, "clsq"),
        "clsq_apriori_propagated": lambda: fit_line(x, y, "clsq", sigma_d=SIGMA_D, sigma_theta=SIGMA_THETA),
        "clsq_apriori_paper": lambda: fit_line(
            x, y, "clsq", sigma_d=SIGMA_D, sigma_theta=SIGMA_THETA, covariance="paper"
        ),
        "olsq_apriori_theta": lambda: fit_line(x, y, "olsq", sigma_d=SIGMA_D, sigma_theta=SIGMA_THETA),
        "olsq_apriori_no_theta": lambda: fit_line(x, y, "olsq", sigma_d=SIGMA_D, sigma_theta=0.0),
        "olsq_eq31": lambda: fit_line(x, y, "olsq"),
    }
    times = {name: time_call(fn, repeats=repeats, number=1) for name, fn in cases.items()}
    cpu = {name: _cpu_time(fn, repeats) for name, fn in cases.items()}
    rows = []
    notes = {
        "clsq_eq17": "cLSQ eqs. 11-12, 16-20, var(y) by eq. 17 (the paper's Table 2 method)",
        "clsq_apriori_propagated": "cLSQ, exact first-order a-priori covariance (default with sigmas)",
        "clsq_apriori_paper": "cLSQ, a-priori var(y) by eqs. 28-30",
        "olsq_apriori_theta": "oLSQ eqs. 13-14, 21-23, sigma_theta != 0 (Table 1 C_ols1)",
        "olsq_apriori_no_theta": "oLSQ eqs. 21-23, sigma_theta = 0 (Table 1 C_ols2)",
        "olsq_eq31": "oLSQ, sigma_d estimated by eq. 31",
    }
    for name, t in times.items():
        rate = batch / t
        is_clsq = name.startswith("clsq") and name != "clsq_apriori_paper"
        rows.append(
            BenchRow(
                GROUP,
                f"{name}_fits_per_s_n36",
                rate,
                "fits/s",
                goal=">= 2e6 fits/s" if is_clsq else "",
                met=(rate >= 2e6) if is_clsq else None,
                note=(
                    f"{notes[name]}; batch {batch}, {threads} numba thread(s); "
                    f"per CPU-second {batch / cpu[name]:.3g}/s"
                ),
            )
        )
    ratio1 = times["olsq_apriori_theta"] / times["clsq_eq17"]
    ratio2 = times["olsq_apriori_no_theta"] / times["clsq_eq17"]
    cpu1 = cpu["olsq_apriori_theta"] / cpu["clsq_eq17"]
    cpu2 = cpu["olsq_apriori_no_theta"] / cpu["clsq_eq17"]
    rows.append(
        BenchRow(
            GROUP,
            "time_ratio_olsq1_over_clsq_n36",
            ratio1,
            "x",
            note=f"paper's operation-count model C_r1(36) = {float(cost_ratio(36)):.2f}; CPU time {cpu1:.2f}",
        )
    )
    rows.append(
        BenchRow(
            GROUP,
            "time_ratio_olsq2_over_clsq_n36",
            ratio2,
            "x",
            note=(
                f"paper's operation-count model C_r2(36) = {float(cost_ratio(36, zero_theta=True)):.2f}; "
                f"CPU time {cpu2:.2f}"
            ),
        )
    )
    return rows


def _reproduction_row(quick: bool) -> BenchRow:
    from loc2d.experiments.teslic2010 import Teslic2010Config, run

    t = time_call(lambda: run(Teslic2010Config(trials=10_000, seed=0)), repeats=1 if quick else 3, number=1)
    return BenchRow(
        GROUP,
        "teslic2010_tables4_5_10000_trials",
        t,
        "s",
        goal="<= 2 s",
        met=t <= 2.0,
        note="2 tables x 3 lines x 2 methods, Monte Carlo + all covariance variants",
    )


def _scan_rows(quick: bool) -> list[BenchRow]:
    from loc2d.features.config import ExtractionConfig
    from loc2d.features.extract import extract_lines
    from loc2d.maps.builtin import builtin_line_map, office_waypoints
    from loc2d.sensors.lrf import LaserScanner, simulate

    scanner = LaserScanner.lms200()
    line_map = builtin_line_map("office")
    waypoints = office_waypoints()
    rng = np.random.default_rng(1)
    scans = []
    for i in range(8):
        a, b = waypoints[i % len(waypoints)], waypoints[(i + 1) % len(waypoints)]
        heading = float(np.arctan2(b[1] - a[1], b[0] - a[0]))
        scans.append(simulate(scanner, line_map, np.array([a[0], a[1], heading]), rng))
    n_lines = [len(extract_lines(s.ranges, s.angles)) for s in scans]
    rows = []
    for label, kw in (("eq. 17", {}), ("a-priori propagated", {"sigma_d": scanner.sigma_d})):

        def run_all(kw: dict[str, float] = kw) -> None:
            for s in scans:
                extract_lines(s.ranges, s.angles, **kw)  # type: ignore[arg-type]

        t = time_call(run_all, repeats=5 if quick else 25) / len(scans)
        suffix = "" if not kw else "_apriori"
        rows.append(
            BenchRow(
                GROUP,
                f"lms200_office_scan_extract_lines{suffix}",
                t * 1e3,
                "ms",
                goal="<= 0.1 ms",
                met=t * 1e3 <= 0.1,
                note=(
                    f"361 beams, segmentation + cLSQ fits + {label} covariances; "
                    f"{min(n_lines)}-{max(n_lines)} lines per scan over {len(scans)} poses"
                ),
            )
        )
    refined = ExtractionConfig.refined().with_sensor(scanner.sigma_d, scanner.sigma_theta, scanner.max_range)

    def run_refined() -> None:
        for s in scans:
            extract_lines(s.ranges, s.angles, config=refined)

    t = time_call(run_refined, repeats=5 if quick else 25) / len(scans)
    rows.append(
        BenchRow(
            GROUP,
            "filter-path extraction (ExtractionConfig.refined: guard + cLSQ + polar refine + debias)",
            t * 1e6,
            "µs",
            goal="<= one extraction with refinement",
            note="the line EKF's per-scan extraction; one fit with covariance per segment",
        )
    )
    return rows


def run(quick: bool) -> list[BenchRow]:
    """The features layer's bench rows (see the module docstring)."""
    rows = _fit_rows(quick)
    rows.append(_reproduction_row(quick))
    rows.extend(_scan_rows(quick))
    return rows
