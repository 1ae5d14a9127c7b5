"""The line method's CPU per scan against MCL's, in one process on the same scans.

The windows of ``loc2d evaluate global``'s global starts (`loc2d.experiments.global_eval`: 60 s of
the Intel bag from start times drawn from seed 1, the log's order on the repaired clock) are run by
both runners of the evaluation (`loc2d.experiments.global_runs.lines_runner`, the line EKF with its
global search, bank and integrity monitor; `loc2d.experiments.mcl_log.mcl_runner`, AMCL's design at
AMCL's defaults) one after the other, window by window, so both see the machine in the same state.
Both are timed the same way: process time around the runner call (other programs do not count;
one warm-up window first compiles the kernels). The goal is the issue's: the line method at ≤ 1/5
of MCL's CPU per scan. ``quick`` runs 4 windows, the full row 24.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from loc2d.bench import BenchRow, find_datasets

GROUP = "line_cpu"

#: The goal for the line method's CPU per scan over MCL's in the same run.
GOAL_RATIO = 0.2


def _windows(bag: Path, n: int, seed: int) -> list[list[Any]]:
    from loc2d._rng import as_generator
    from loc2d.experiments.global_eval import EvalWindows
    from loc2d.experiments.global_reference import start_times
    from loc2d.experiments.global_runs import repaired_clock
    from loc2d.io.scanlog import open_scan_log

    with open_scan_log(bag, beam_angles="carmen") as stream:
        records = repaired_clock(list(stream))
    t = np.maximum.accumulate(np.array([r.stamp for r in records]))
    w = EvalWindows()
    starts = start_times(float(t[0]), float(t[-1]) - w.window_s, n, as_generator(seed))
    out = []
    for s in starts:
        lo, hi = np.searchsorted(t, [s, s + w.window_s])
        out.append(list(records[int(lo) : int(hi)]))
    return out


def _cpu(runner: Any, window: list[Any]) -> tuple[float, Any]:
    c0 = time.process_time()
    trace = runner(window, None)
    return time.process_time() - c0, trace


def run(quick: bool) -> list[BenchRow]:
    from loc2d.estimation.mcl import LikelihoodField
    from loc2d.estimation.mcl_config import MclConfig
    from loc2d.experiments.global_runs import lines_runner
    from loc2d.experiments.mcl_log import mcl_runner
    from loc2d.io.linemaps import load_line_map

    d = find_datasets()
    map_path = Path(__file__).resolve().parents[3] / "tests" / "data" / "intel" / "intel-map.json"
    if d is None or not (d / "intel_lab" / "intel.orig.bag").is_file() or not map_path.is_file():
        note = "datasets or the Intel map not found (loc2d bench --datasets DIR, or LOC2D_DATASETS)"
        return [BenchRow(GROUP, "lines / MCL CPU per scan (Intel)", float("nan"), "", note=note)]
    line_map = load_line_map(str(map_path))
    cfg = MclConfig()
    field = LikelihoodField.from_line_map(line_map, cfg.laser)
    runners = {"lines": lines_runner(line_map), "mcl": mcl_runner(field, cfg, seed=1)}
    windows = _windows(d / "intel_lab" / "intel.orig.bag", 4 if quick else 24, seed=1)
    for r in runners.values():  # warm-up: numba caches, first-call costs
        r(windows[0][:60], None)
    cpu = dict.fromkeys(runners, 0.0)
    attempts: list[float] = []
    n = 0
    for win in windows:
        n += len(win)
        for name, r in runners.items():
            c, trace = _cpu(r, win)
            cpu[name] += c
            if name == "lines":
                attempts.extend(np.asarray(trace.global_cpu, dtype=np.float64).tolist())
    lines_ms, mcl_ms = (1e3 * cpu[k] / max(n, 1) for k in ("lines", "mcl"))
    ratio = lines_ms / mcl_ms if mcl_ms > 0 else float("nan")
    att = np.asarray(attempts)
    att_ms = 1e3 * float(np.median(att)) if att.size else float("nan")
    share = 1e3 * float(att.sum()) / max(n, 1) / lines_ms if lines_ms > 0 else float("nan")
    where = f"{len(windows)} global-start windows of 60 s, {n} scans, seed 1"
    met = bool(ratio <= GOAL_RATIO) if not quick else None
    goal = f"<= {GOAL_RATIO:g}"
    note = f"{where}; process time of each runner call, interleaved window by window"
    attempts_note = f"global attempts {100 * share:.0f} % of it ({att.size}, median {att_ms:.2f} ms)"
    return [
        BenchRow(GROUP, "lines / MCL CPU per scan, same run (Intel)", ratio, "", goal, met, note),
        BenchRow(GROUP, "lines CPU per scan", lines_ms, "ms", note=attempts_note),
        BenchRow(GROUP, "MCL CPU per scan", mcl_ms, "ms", note="AMCL's defaults, global start"),
    ]
