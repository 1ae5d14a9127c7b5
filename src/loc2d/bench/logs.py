"""Real-log figures: Intel Research Lab read, map-build and localization times and errors.

The datasets folder is found by `loc2d.bench.find_datasets`; without it the rows say so. ``quick``
localizes only the first 3,000 scans. The bag is streamed: its read time is the time spent reading
(index pass and decoding) inside the localization run; the streaming reader's own row reads the whole
bag without the filter.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from loc2d.bench import BenchRow, find_datasets

GROUP = "logs"


def run(quick: bool) -> list[BenchRow]:
    from loc2d.experiments.intel import IntelConfig
    from loc2d.experiments.intel import run as run_intel

    d = find_datasets()
    if d is None or not (d / "intel_lab" / "intel.orig.bag").is_file():
        note = "datasets not found (loc2d bench --datasets DIR, or LOC2D_DATASETS)"
        return [BenchRow(GROUP, "intel", float("nan"), "", note=note)]
    cfg = IntelConfig(str(d), max_scans=3000 if quick else None)
    # warm-up (numba caches) on a short prefix so the timed run measures the filter, not compilation
    run_intel(IntelConfig(str(d), max_scans=50))
    t0 = time.perf_counter()
    res = run_intel(cfg)
    total = time.perf_counter() - t0
    stream_s = _stream_seconds(d / "intel_lab" / "intel.orig.bag")
    return _rows(res.summary(), total, stream_s)


def _rows(s: dict[str, Any], total: float, stream_s: float) -> list[BenchRow]:
    loc = s["localization"]
    pe = s["pose_errors"]
    rel = s["relations"]
    n = loc["n_scans"]
    full = n == 13631
    rows = [
        BenchRow(GROUP, "intel bag read (13,631 scans + 26,915 odometry)", s["read_seconds"], "s"),
        BenchRow(
            GROUP,
            "intel map build (910 corrected scans)",
            s["map"]["seconds"],
            "s",
            note=f"{s['map']['segments']} segments from {s['map']['raw_segments']}",
        ),
        BenchRow(
            GROUP,
            f"intel localization ({n} scans)",
            loc["seconds"],
            "s",
            "<= 15 s" if full else "",
            (loc["seconds"] <= 15.0) if full else None,
            f"{loc['ms_per_scan']:.3f} ms/scan",
        ),
        BenchRow(
            GROUP,
            "intel never lost (position sigma <= 1 m)",
            float(not loc["lost"]),
            "bool",
            "1",
            not loc["lost"],
            f"max sigma {loc['sigma_position_max_m']:.3f} m",
        ),
        BenchRow(
            GROUP,
            "intel position error median",
            pe["position_median_m"],
            "m",
            "<= 0.05",
            pe["position_median_m"] <= 0.05 if full else None,
            f"{pe['n_used']} corrected poses",
        ),
        BenchRow(
            GROUP,
            "intel position error p95",
            pe["position_p95_m"],
            "m",
            "<= 0.15",
            pe["position_p95_m"] <= 0.15 if full else None,
        ),
        BenchRow(
            GROUP,
            "intel heading error median",
            pe["heading_median_deg"],
            "deg",
            "<= 1",
            pe["heading_median_deg"] <= 1.0 if full else None,
        ),
        BenchRow(
            GROUP,
            "intel relation error (translational mean)",
            rel.get("trans_m_mean", float("nan")),
            "m",
            note=f"{rel['n_used']} relations",
        ),
        BenchRow(
            GROUP, "intel relation error (rotational mean)", rel.get("rot_deg_mean", float("nan")), "deg"
        ),
        BenchRow(GROUP, "intel whole evaluation (map + read + localize + metrics)", total, "s"),
        BenchRow(GROUP, "intel bag streamed alone (open_scan_log, all scans)", stream_s, "s"),
    ]
    return rows


def _stream_seconds(bag: Path) -> float:
    """Wall time of streaming every scan of the bag through `open_scan_log` (no filter)."""
    from loc2d.io.scanlog import open_scan_log

    t0 = time.perf_counter()
    with open_scan_log(bag, beam_angles="carmen") as stream:
        for _ in stream:
            pass
    return time.perf_counter() - t0
