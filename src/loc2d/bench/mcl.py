"""``loc2d bench`` rows of the MCL baseline (AMCL's design at AMCL's defaults, `loc2d.estimation.mcl`).

- one filter update (predict, weight 60 beams, estimate, KLD resampling) of a global start with
  5,000 particles spread over the whole map, on the office (simulated scan) and on the Intel map (a
  bag scan);
- Intel tracking from the line method's initial pose: time per scan and per filter update while
  tracking (KLD between 500 and 2,000 particles), the errors against the corrected poses.

The datasets folder is found by `loc2d.bench.find_datasets`; without it the Intel rows say so.
``quick`` tracks only the first 3,000 Intel scans.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from loc2d.bench import BenchRow, find_datasets, time_call

GROUP = "mcl"


def run(quick: bool) -> list[BenchRow]:
    from loc2d.maps.builtin import builtin_line_map
    from loc2d.sensors.lrf import LaserScanner, cast_ranges

    office = builtin_line_map("office")
    sc = LaserScanner.create(fov_deg=180.0, resolution_deg=1.0, max_range=30.0)
    pose = np.array([8.0, 1.25, 0.05])
    rows = [
        _global_row(
            "office (26 m x 13 m, simulated scan)", office, cast_ranges(sc, office, pose), sc.angles, 30.0
        )
    ]
    d = find_datasets()
    if d is None or not (d / "intel_lab" / "intel.orig.bag").is_file():
        note = "datasets not found (loc2d bench --datasets DIR, or LOC2D_DATASETS)"
        return [*rows, BenchRow(GROUP, "intel", float("nan"), "", note=note)]
    rows.extend(_intel_rows(d, quick))
    return rows


def _global_row(
    where: str, line_map: Any, ranges: np.ndarray, angles: np.ndarray, max_range: float
) -> BenchRow:
    """One global update with `MclConfig.n_global` particles uniform over the map's free cells."""
    from loc2d.estimation.mcl import (
        BeamModel,
        LikelihoodField,
        mcl_estimate,
        mcl_init_global,
        mcl_predict,
        mcl_resample,
        mcl_update,
    )
    from loc2d.estimation.mcl_config import MclConfig

    cfg = MclConfig()
    field = LikelihoodField.from_line_map(line_map, cfg.laser)
    model = BeamModel.create(field, cfg.laser, max_range)
    rng = np.random.default_rng(0)
    start = mcl_init_global(field, cfg.n_global, rng)

    def step() -> None:
        ps = mcl_predict(start, [0.0, 0.0, 0.0], [0.25, 0.0, 0.0], cfg.motion, rng)
        upd = mcl_update(ps, model, ranges, angles)
        mcl_estimate(upd.particles, cfg.kld)
        mcl_resample(upd.particles, cfg.kld, rng, n_cap=cfg.n_global)

    t = min(time_call(step, repeats=7) for _ in range(3))
    return BenchRow(
        GROUP, f"mcl global update, {cfg.n_global} particles: {where}", 1e3 * t, "ms",
        note="predict + 60-beam likelihood field + cluster estimate + KLD resampling",
    )  # fmt: skip


def _intel_scan(bag: Path) -> tuple[np.ndarray, np.ndarray, float]:
    from loc2d.io.scanlog import open_scan_log

    with open_scan_log(bag, beam_angles="carmen", max_scans=1) as stream:
        rec = next(iter(stream))
    return rec.ranges_inf(), rec.angles, float(rec.max_range)


def _intel_rows(d: Path, quick: bool) -> list[BenchRow]:
    from loc2d.experiments.intel import IntelConfig
    from loc2d.experiments.logs import MapFromLogConfig, build_map
    from loc2d.experiments.mcl_log import IntelMclConfig, run_intel
    from loc2d.io.scanlog import LogSource

    folder = d / "intel_lab"
    lm = build_map(MapFromLogConfig(LogSource(str(folder / "intel-corrected.log.gz")))).line_map
    rows = [_global_row("Intel map (a bag scan)", lm, *_intel_scan(folder / "intel.orig.bag"))]
    run_intel(IntelMclConfig(IntelConfig(str(d), max_scans=30)), rng=0)  # warm the kernels
    res = run_intel(IntelMclConfig(IntelConfig(str(d), max_scans=3000 if quick else None)), rng=0)
    rows.extend(_tracking_rows(res.summary()))
    return rows


def _tracking_rows(s: dict[str, Any]) -> list[BenchRow]:
    loc, pe = s["localization"], s["pose_errors"]
    n = loc["n_scans"]
    share = loc["status_share"]
    nan = math.nan
    return [
        BenchRow(GROUP, f"mcl intel tracking ({n} scans), per scan", loc["ms_per_scan"], "ms",
                 note=f"{loc['n_updates']} filter updates (every 0.25 m / 0.2 rad)"),
        BenchRow(GROUP, "mcl intel filter update while tracking (median)",
                 loc["ms_per_update_tracking_median"], "ms",
                 note=f"particles median {loc['particles_median']:.0f} (KLD 500-2000)"),
        BenchRow(GROUP, "mcl intel position error median", pe.get("position_median_m", nan), "m",
                 note=f"{pe.get('n_used', 0)} corrected poses"),
        BenchRow(GROUP, "mcl intel position error p95", pe.get("position_p95_m", nan), "m"),
        BenchRow(GROUP, "mcl intel heading error median", pe.get("heading_median_deg", nan), "deg"),
        BenchRow(GROUP, "mcl intel share of scans tracking", share["tracking"], "",
                 note=f"lost {share['lost']:.3f}, initializing {share['initializing']:.3f}"),
    ]  # fmt: skip
