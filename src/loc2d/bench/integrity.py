"""``loc2d bench`` rows of the line-EKF integrity monitor (`loc2d.estimation.line_integrity`).

- The monitor's added cost per scan relative to the filter's step (prediction, extraction,
  correction), both timed in one run over the same scans: on the Intel Research Lab bag when the
  datasets are found (its real scans and built map), else on a simulated office run.
- The whole Intel bag from a global start (`loc2d.experiments.logs.localize` without a pose, as
  ``loc2d localize --bag`` runs it): share of scans ``tracking``, error above the protection radius
  while ``tracking`` at the corrected poses (paired by identical scans), accuracy, run time.
- Integrity over the Intel bag (the filter of `loc2d.experiments.intel`, started at the reference pose,
  with the log pipeline's monitor, `loc2d.estimation.localizer_config.log_integrity_config`):
  share of scans per status, the fraction of scans whose error against the corrected poses exceeds
  the protection radius while ``tracking``, median σ and protection radius.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from loc2d.bench import BenchRow, find_datasets

GROUP = "integrity"


@dataclass
class IntegrityLogRun:
    """Per-scan figures of a monitored run: stamps (N,), poses (N, 3), status strings (N,),
    protection radii, σ, explained fractions (N,), and the filter's and monitor's seconds."""

    stamps: np.ndarray
    poses: np.ndarray
    status: np.ndarray
    protection: np.ndarray
    sigma: np.ndarray
    explained: np.ndarray
    filter_seconds: float
    monitor_seconds: float
    reasons: dict[str, int]
    ranges: list[np.ndarray]


def monitor_intel(datasets: Path, *, max_scans: int | None = None, config: Any = None) -> dict[str, Any]:
    """Run the Intel evaluation's filter over the bag with the monitor beside it; figures against the
    corrected poses (the Intel evaluation's stamp matching)."""
    from loc2d.estimation.metrics import match_stamps
    from loc2d.experiments.intel import IntelConfig, initial_pose_from_reference
    from loc2d.experiments.logs import MapFromLogConfig, build_map
    from loc2d.io.carmen import read_carmen
    from loc2d.io.scanlog import LogSource

    ic = IntelConfig(str(datasets), max_scans=max_scans)
    d = ic.folder
    mres = build_map(MapFromLogConfig(LogSource(str(d / ic.corrected_log)), build=ic.map_build,
                                      extraction=ic.localize.extraction))  # fmt: skip
    ref = read_carmen(d / ic.corrected_log, odometry=False)
    ref_t = ref.scan_stamps + ic.time_offset
    source = LogSource(str(d / ic.bag), beam_angles=ic.beam_angles, max_scans=max_scans)
    with source.open() as stream:
        assert stream.stamps is not None
        assert stream.odometry is not None
        x0 = initial_pose_from_reference(stream.stamps, stream.odometry, ref_t, ref.scan_poses, ic.max_dt)
        run = _monitored(iter(stream), mres.line_map, ic.localize, x0, config or ic.localize.integrity)
    idx, found = match_stamps(ref_t, run.stamps, ic.max_dt)
    err = np.hypot(*(run.poses[idx[found], :2] - ref.scan_poses[found, :2]).T)
    st = run.status[idx[found]]
    prot = run.protection[idx[found]]
    tracking = st == "tracking"
    same = _same_scan(ref.scans, ref_t, run)
    ok = same >= 0
    err_s = np.hypot(*(run.poses[same[ok], :2] - ref.scan_poses[ok, :2]).T)
    out_s = (err_s > run.protection[same[ok]]) & (run.status[same[ok]] == "tracking")
    out: dict[str, Any] = {
        "n_reference_same_scan": int(ok.sum()),
        "stamp_matched_other_scan": int(np.sum(found & (same != idx))),
        "exceed_while_tracking_same_scan": float(np.mean(out_s)) if out_s.size else math.nan,
        "error_median_same_scan_m": float(np.median(err_s)) if err_s.size else math.nan,
        "n_scans": int(run.stamps.shape[0]),
        "n_reference": int(found.sum()),
        "fractions": {s: float(np.mean(run.status == s)) for s in ("tracking", "degraded", "lost")},
        "exceed_while_tracking": float(np.mean((err > prot) & tracking)) if err.size else math.nan,
        "exceed_any_status": float(np.mean(err > prot)) if err.size else math.nan,
        "error_median_m": float(np.median(err)) if err.size else math.nan,
        "sigma_median_m": float(np.median(run.sigma)),
        "protection_median_m": float(np.median(run.protection)),
        "protection_tracking_median_m": float(np.median(run.protection[run.status == "tracking"]))
        if np.any(run.status == "tracking") else math.nan,
        "explained_median": float(np.nanmedian(run.explained)),
        "filter_ms_per_scan": 1e3 * run.filter_seconds / max(run.stamps.shape[0], 1),
        "monitor_ms_per_scan": 1e3 * run.monitor_seconds / max(run.stamps.shape[0], 1),
        "reasons": run.reasons,
    }  # fmt: skip
    return out


def global_start_intel(datasets: Path, *, max_scans: int | None = None) -> dict[str, Any]:
    """The whole bag from a global start with the log pipeline's defaults; figures at the corrected
    poses paired by identical scans (`_same_scan`)."""
    from loc2d.experiments.global_reference import pose_error
    from loc2d.experiments.intel import IntelConfig
    from loc2d.experiments.logs import MapFromLogConfig, build_map, localize
    from loc2d.io.carmen import read_carmen
    from loc2d.io.scanlog import LogSource

    ic = IntelConfig(str(datasets), max_scans=max_scans)
    d = ic.folder
    mres = build_map(MapFromLogConfig(LogSource(str(d / ic.corrected_log)), build=ic.map_build,
                                      extraction=ic.localize.extraction))  # fmt: skip
    ref = read_carmen(d / ic.corrected_log, odometry=False)
    ref_t = ref.scan_stamps + ic.time_offset
    with LogSource(str(d / ic.bag), beam_angles=ic.beam_angles, max_scans=max_scans).open() as stream:
        records = list(stream)
    run = localize(records, mres.line_map, config=ic.localize)
    status = run.statuses
    kept = [np.asarray(r.ranges, dtype=np.float32) for r in records]
    got = IntegrityLogRun(run.stamps, run.poses, status, np.asarray(run.protection), np.zeros(0),
                          np.zeros(0), run.seconds, 0.0, {}, kept)  # fmt: skip
    same = _same_scan(ref.scans, ref_t, got)
    ok = same >= 0
    dist, head = pose_error(run.poses[same[ok]], ref.scan_poses[ok])
    trk = status[same[ok]] == "tracking"
    prot = np.asarray(run.protection)[same[ok]]
    return {
        "n_scans": len(run),
        "n_reference": int(ok.sum()),
        "share": {s: float(np.mean(status == s)) for s in ("tracking", "initializing", "degraded", "lost")},
        "exceed_while_tracking": float(np.mean((dist > prot) & trk)) if ok.any() else math.nan,
        "error_median_m": float(np.median(dist)) if ok.any() else math.nan,
        "error_p95_m": float(np.percentile(dist, 95)) if ok.any() else math.nan,
        "heading_median_deg": float(np.degrees(np.median(head))) if ok.any() else math.nan,
        "seconds": float(run.seconds),
    }


def _same_scan(ref_scans: Any, ref_t: np.ndarray, run: IntegrityLogRun, window_s: float = 3.0) -> np.ndarray:
    """For each reference scan the index of the localized scan with the same ranges, −1 where none
    (`loc2d.experiments.global_reference.same_scans`: the bag's stamps come in bursts 1 ms apart after a
    gap, so matching by stamp alone pairs some reference poses with a scan taken up to 2 s away)."""
    from loc2d.experiments.global_reference import same_scans

    want = [np.asarray(getattr(s, "ranges", s), dtype=np.float32) for s in ref_scans]
    got = [np.asarray(r, dtype=np.float32) for r in run.ranges]
    return same_scans(run.stamps, got, ref_t, want, window_s=window_s)


def _monitored(scans: Any, line_map: Any, cfg: Any, x0: Any, icfg: Any) -> IntegrityLogRun:
    """`loc2d.experiments.logs.localize`'s loop with the monitor after each correction (timed apart)."""
    from loc2d.estimation.ekf import Gaussian
    from loc2d.estimation.line_ekf import LineEkfModel, correct, extract, predict_odometry
    from loc2d.estimation.line_integrity import IntegrityMonitor
    from loc2d.sensors.odometry import PoseIncrement

    p0 = np.diag([cfg.sigma_xy0**2, cfg.sigma_xy0**2, cfg.sigma_heading0**2])
    rows: list[tuple[Any, ...]] = []
    reasons: dict[str, int] = {}
    kept: list[np.ndarray] = []
    model = monitor = None
    belief = Gaussian(np.zeros(3), p0)
    prev = np.zeros(3)
    t_filter = t_mon = 0.0
    for rec in scans:
        odo = rec.pose_odometry if rec.pose_odometry is not None else np.zeros(3)
        t0 = time.perf_counter()
        if model is None:
            ext = cfg.extraction
            pipeline = replace(cfg.filter.extraction, method=ext.method, segmentation=ext.segmentation)
            model = LineEkfModel.create(line_map, mounting_pose=cfg.mounting_pose, sigma_d=ext.sigma_d or 0.0,
                                        sigma_theta=ext.sigma_theta or 0.0, max_range=rec.max_range,
                                        config=replace(cfg.filter, extraction=pipeline))  # fmt: skip
            monitor = IntegrityMonitor(model, icfg, max_range=rec.max_range)
            start = odo if x0 is None else np.asarray(x0, dtype=np.float64)
            predicted = Gaussian(np.array(start, dtype=np.float64), p0)
        else:
            predicted = predict_odometry(belief, PoseIncrement.from_odometry_poses(prev, odo, cfg.odometry))
        ranges = rec.ranges_inf()
        corr = correct(model, predicted, extract(model, ranges, rec.angles))
        belief = corr.belief
        t1 = time.perf_counter()
        assert monitor is not None
        rep = monitor.update(corr, ranges, rec.angles, rec.stamp)
        t_mon += time.perf_counter() - t1
        t_filter += t1 - t0
        prev = odo
        for why in rep.reasons:
            key = why.split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
        kept.append(np.asarray(rec.ranges, dtype=np.float32))
        rows.append(
            (rec.stamp, belief.mean, rep.status.value, rep.protection_m, rep.sigma_xy_m, rep.explained)
        )
    if not rows:
        raise ValueError("no scans")
    cols = list(zip(*rows, strict=True))
    return IntegrityLogRun(np.array(cols[0]), np.array(cols[1]), np.array(cols[2]), np.array(cols[3]),
                           np.array(cols[4]), np.array(cols[5]), t_filter, t_mon, reasons, kept)  # fmt: skip


def _office_cost(quick: bool) -> tuple[float, float]:
    """Filter and monitor seconds per scan on a simulated office run (no datasets)."""
    from loc2d.estimation.ekf import Gaussian
    from loc2d.estimation.line_ekf import LineEkfModel, correct, extract
    from loc2d.estimation.line_integrity import IntegrityMonitor
    from loc2d.maps.builtin import builtin_line_map, office_waypoints
    from loc2d.sensors.lrf import LaserScanner, simulate
    from loc2d.sim.trajectory import waypoint_trajectory

    lm = builtin_line_map("office")
    sc = LaserScanner.lms200(sigma_d=0.03)
    tr = waypoint_trajectory(office_waypoints(), dt=0.1, duration=20.0 if quick else 60.0)
    rng = np.random.default_rng(0)
    scans = [simulate(sc, lm, p, rng) for p in tr.poses]
    model = LineEkfModel.for_scanner(lm, sc)
    mon = IntegrityMonitor(model, max_range=sc.max_range)
    p0 = np.diag([0.02, 0.02, 0.01]) ** 2
    mon.update(
        correct(model, Gaussian(tr.poses[0], p0), extract(model, scans[0].ranges, scans[0].angles)),
        scans[0].ranges,
        scans[0].angles,
        -1.0,
    )  # fmt: skip  (warm the kernels)
    t_f = t_m = 0.0
    for k, (pose, s) in enumerate(zip(tr.poses, scans, strict=True)):
        t0 = time.perf_counter()
        c = correct(model, Gaussian(pose, p0), extract(model, s.ranges, s.angles))
        t1 = time.perf_counter()
        mon.update(c, s.ranges, s.angles, float(k))
        t_m += time.perf_counter() - t1
        t_f += t1 - t0
    n = len(scans)
    return t_f / n, t_m / n


def run(quick: bool) -> list[BenchRow]:
    d = find_datasets()
    if d is None or not (d / "intel_lab" / "intel.orig.bag").is_file():
        f, m = _office_cost(quick)
        ratio = m / f
        return [
            BenchRow(GROUP, "monitor cost / filter cost per scan (simulated office)", ratio, "ratio",
                     "<= 0.2", ratio <= 0.2, f"filter {1e3 * f:.3f} ms, monitor {1e3 * m:.3f} ms"),
            BenchRow(GROUP, "intel integrity", float("nan"), "", note="datasets not found"),
        ]  # fmt: skip
    monitor_intel(d, max_scans=50)  # warm the kernels
    global_start_intel(d, max_scans=300)
    g = global_start_intel(d, max_scans=3000 if quick else None)
    s = monitor_intel(d, max_scans=3000 if quick else None)
    full = s["n_scans"] == 13631
    ratio = s["monitor_ms_per_scan"] / s["filter_ms_per_scan"]
    fr = s["fractions"]
    same_scan = s["exceed_while_tracking_same_scan"]
    gs = g["share"]
    gfull = g["n_scans"] == 13631
    rows = [
        BenchRow(
            GROUP,
            f"intel global start: scans tracking ({g['n_scans']} scans)",
            gs["tracking"],
            "fraction",
            ">= 0.95",
            gs["tracking"] >= 0.95 if gfull else None,
            f"initializing {gs['initializing']:.3f}, degraded {gs['degraded']:.3f}, lost {gs['lost']:.3f}",
        ),
        BenchRow(
            GROUP,
            "intel global start: error > protection while tracking (same scan)",
            g["exceed_while_tracking"],
            "fraction",
            "<= 0.005",
            g["exceed_while_tracking"] <= 0.005 if gfull else None,
            f"{g['n_reference']} corrected poses paired by identical ranges",
        ),
        BenchRow(
            GROUP,
            "intel global start: error median (same scan)",
            g["error_median_m"],
            "m",
            "<= 0.05",
            g["error_median_m"] <= 0.05 if gfull else None,
        ),
        BenchRow(
            GROUP,
            "intel global start: error p95 (same scan)",
            g["error_p95_m"],
            "m",
            "<= 0.15",
            g["error_p95_m"] <= 0.15 if gfull else None,
        ),
        BenchRow(
            GROUP,
            "intel global start: heading error median (same scan)",
            g["heading_median_deg"],
            "deg",
            "<= 1",
            g["heading_median_deg"] <= 1.0 if gfull else None,
        ),
        BenchRow(
            GROUP,
            "intel global start: whole-log run",
            g["seconds"],
            "s",
            "<= 15",
            g["seconds"] <= 15 if gfull else None,
            "the localizer's time, as loc2d localize reports it",
        ),
    ]
    return [
        *rows,
        BenchRow(GROUP, "monitor cost / filter cost per scan (intel bag)", ratio, "ratio", "<= 0.2",
                 ratio <= 0.2,
                 f"filter {s['filter_ms_per_scan']:.3f} ms, monitor {s['monitor_ms_per_scan']:.3f} ms"),
        BenchRow(GROUP, f"intel scans tracking ({s['n_scans']} scans)", fr["tracking"], "fraction",
                 note=f"degraded {fr['degraded']:.3f}, lost {fr['lost']:.3f}"),
        BenchRow(GROUP, "intel error > protection while tracking (stamp-matched)", s["exceed_while_tracking"],
                 "fraction", "<= 0.005", s["exceed_while_tracking"] <= 0.005 if full else None,
                 f"{s['n_reference']} corrected poses; any status {s['exceed_any_status']:.4f}; "
                 f"{s['stamp_matched_other_scan']} matched to another scan"),
        BenchRow(GROUP, "intel error > protection while tracking (same scan)", same_scan, "fraction",
                 "<= 0.005", same_scan <= 0.005 if full else None,
                 f"{s['n_reference_same_scan']} corrected poses paired by identical ranges"),
        BenchRow(GROUP, "intel protection radius median (tracking)", s["protection_tracking_median_m"], "m",
                 note=f"sigma median {s['sigma_median_m']:.3f} m, error median {s['error_median_m']:.3f} m"),
    ]  # fmt: skip
