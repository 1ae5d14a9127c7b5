"""``loc2d bench`` rows of the global localization on a line map (`loc2d.estimation.global_lines`).

* Intel Research Lab: the line map built from the corrected log (`loc2d map build`'s pipeline), then
  one global attempt per corrected scan (every 5th with ``quick``), with the scan's lines as the log
  pipeline extracts them and the scan itself for verification; the corrected laser pose is the
  reference. Reported: process CPU time per attempt (median, p90; compilation excluded by a warm-up),
  the share of scans whose top hypothesis is within 0.3 m / 5° of the reference, the share with the
  reference among the top-K, the share whose top hypothesis is wrong (> 1 m or > 10°), and why the
  others returned nothing.
* Intel, a window of 3 scans (`global_localize_window`): each attempt's scan with the two corrected
  scans before it, joined by the corrected poses' increments with the log pipeline's odometry noise
  as their covariance (so the figure shows what the window adds, not the raw odometry's error).
* The built-in office: random poses along the ring corridor, a 360° scanner (0.5°, 15 m, σd 1 cm).
"""

from __future__ import annotations

import itertools
import math
import time
from collections import Counter
from dataclasses import replace
from typing import Any

import numpy as np

from loc2d.bench import BenchRow, find_datasets
from loc2d.errors import LogFormatError
from loc2d.estimation.global_lines import GlobalConfig, GlobalFailure, GlobalResult, global_localize
from loc2d.estimation.global_lines_window import global_localize_window
from loc2d.estimation.line_ekf import LineEkfModel, extract
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import relative_pose
from loc2d.sensors.odometry import PoseIncrement, increment_covariance

GROUP = "global_lines"
#: Scans in the window rows.
WINDOW = 3


def _near(a: np.ndarray, b: np.ndarray, dist: float, angle_deg: float) -> bool:
    turn = abs(float(wrap_angle(a[2] - b[2])))
    return bool(np.hypot(*(a[:2] - b[:2])) <= dist and turn <= math.radians(angle_deg))


def _attempt(lines: Any, model: LineEkfModel, scan: Any, cfg: GlobalConfig) -> GlobalResult | GlobalFailure:
    """One scan's lines, or (scans' lines, odometry increments) for a window."""
    if isinstance(lines, tuple):
        return global_localize_window(lines[0], lines[1], model, scan=scan, config=cfg)
    return global_localize(lines, model, scan=scan, config=cfg)


def _attempts(cases: list[tuple[Any, tuple[np.ndarray, np.ndarray], np.ndarray]], model: LineEkfModel,
              cfg: GlobalConfig) -> dict[str, Any]:  # fmt: skip
    """Run one attempt per (lines, scan, reference pose); CPU times and outcomes."""
    _attempt(cases[0][0], model, cases[0][1], cfg)  # warm-up: compile or load the cache
    cpu, top1, topk, wrong, nodes = [], 0, 0, 0, []
    reasons: Counter[str] = Counter()
    for lines, scan, ref in cases:
        t0 = time.process_time()
        res = _attempt(lines, model, scan, cfg)
        cpu.append(time.process_time() - t0)
        if res.stats is not None:
            nodes.append(res.stats.nodes)
        if not isinstance(res, GlobalResult):
            reasons[str(res.reason)] += 1
            continue
        top1 += _near(res.best.pose, ref, 0.3, 5.0)
        topk += any(_near(h.pose, ref, 0.3, 5.0) for h in res.hypotheses)
        wrong += not _near(res.best.pose, ref, 1.0, 10.0)
    n = len(cases)
    return {"n": n, "cpu_ms": 1e3 * np.asarray(cpu), "top1": top1, "topk": topk, "wrong": wrong,
            "reasons": reasons, "nodes": np.asarray(nodes)}  # fmt: skip


def _rows(label: str, r: dict[str, Any], cfg: GlobalConfig, cpu_goal: bool) -> list[BenchRow]:
    n = r["n"]
    med = float(np.median(r["cpu_ms"]))
    why = ", ".join(f"{k}: {v}" for k, v in sorted(r["reasons"].items())) or "none"
    nodes = r["nodes"]
    node_note = ""
    if len(nodes):
        node_note = f"nodes median {np.median(nodes):.0f}, max {nodes.max()} of {cfg.budget}"
    return [
        BenchRow(GROUP, f"{label} CPU per global attempt (median)", med, "ms",
                 "<= 50 ms" if cpu_goal else "", (med <= 50.0) if cpu_goal else None,
                 f"{n} attempts; {node_note}"),
        BenchRow(GROUP, f"{label} CPU per global attempt (p90)", float(np.percentile(r["cpu_ms"], 90)), "ms"),
        BenchRow(GROUP, f"{label} top hypothesis within 0.3 m / 5 deg", 100.0 * r["top1"] / n, "%",
                 note=f"{r['top1']} of {n}; no pose: {why}"),
        BenchRow(GROUP, f"{label} reference among the top-{cfg.top_k}", 100.0 * r["topk"] / n, "%",
                 note=f"{r['topk']} of {n}"),
        BenchRow(GROUP, f"{label} top hypothesis wrong (> 1 m or > 10 deg)", 100.0 * r["wrong"] / n, "%",
                 note=f"{r['wrong']} of {n}: a single scan's answer, before any tracking"),
    ]  # fmt: skip


def _intel_cases(d: Any, stride: int) -> tuple[list[Any], list[Any], LineEkfModel]:
    from loc2d.experiments.logs import LocalizeConfig, MapFromLogConfig, build_map
    from loc2d.io.scanlog import LogSource

    source = LogSource(str(d / "intel_lab" / "intel-corrected.log.gz"))
    line_map = build_map(MapFromLogConfig(source)).line_map
    lc = LocalizeConfig()
    ext = lc.extraction
    model: LineEkfModel | None = None
    cases: list[Any] = []
    window: list[Any] = []
    recent: list[tuple[Any, np.ndarray]] = []
    with source.open() as stream:
        for i, rec in enumerate(stream):
            if model is None:
                pipeline = replace(lc.filter.extraction, method=ext.method, segmentation=ext.segmentation)
                model = LineEkfModel.create(
                    line_map, mounting_pose=lc.mounting_pose, sigma_d=ext.sigma_d or 0.0,
                    sigma_theta=ext.sigma_theta or 0.0, max_range=rec.max_range,
                    config=replace(lc.filter, extraction=pipeline),
                )  # fmt: skip
            if rec.pose_sensor is None:
                continue
            z = rec.ranges_inf()
            lines = extract(model, z, rec.angles)
            recent = [*recent[-(WINDOW - 1) :], (lines, np.asarray(rec.pose_sensor))]
            if i % stride:
                continue
            cases.append((lines, (z, rec.angles), np.asarray(rec.pose_sensor)))
            if len(recent) == WINDOW:
                incs = []
                for (_la, pa), (_lb, pb) in itertools.pairwise(recent):
                    d_ab = relative_pose(pa, pb)
                    incs.append(PoseIncrement(d_ab, increment_covariance(d_ab, lc.odometry)))
                scans_lines = [lw for lw, _p in recent]
                window.append(((scans_lines, incs), (z, rec.angles), np.asarray(rec.pose_sensor)))
    if model is None:
        raise LogFormatError(str(source.path), None, None, "the corrected log has no laser scans")
    return cases, window, model


def _office_cases(n: int) -> tuple[list[Any], LineEkfModel]:
    from loc2d.maps.builtin import builtin_line_map, office_waypoints
    from loc2d.sensors.lrf import LaserScanner, simulate

    line_map = builtin_line_map("office")
    scanner = LaserScanner.create(fov_deg=360.0, resolution_deg=0.5, max_range=15.0, sigma_d=0.01)
    model = LineEkfModel.for_scanner(line_map, scanner)
    rng = np.random.default_rng(0)
    wp = office_waypoints()
    cases = []
    for _ in range(n):
        pose = np.r_[wp[rng.integers(len(wp))] + rng.normal(0.0, 0.3, 2), rng.uniform(-np.pi, np.pi)]
        s = simulate(scanner, line_map, pose, rng)
        cases.append((extract(model, s.ranges, s.angles), (s.ranges, s.angles), pose))
    return cases, model


def run(quick: bool) -> list[BenchRow]:
    cfg = GlobalConfig()
    office, office_model = _office_cases(50 if quick else 200)
    rows = _rows("office (simulated)", _attempts(office, office_model, cfg), cfg, False)
    d = find_datasets()
    if d is None or not (d / "intel_lab" / "intel-corrected.log.gz").is_file():
        note = "datasets not found (loc2d bench --datasets DIR, or LOC2D_DATASETS)"
        return [*rows, BenchRow(GROUP, "intel", float("nan"), "", note=note)]
    cases, window, model = _intel_cases(d, 5 if quick else 1)
    label = f"intel ({len(model)} segments)"
    rows += _rows(label, _attempts(cases, model, cfg), cfg, True)
    return rows + _rows(f"{label}, window of {WINDOW} scans", _attempts(window, model, cfg), cfg, True)
