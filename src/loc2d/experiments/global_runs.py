"""The global-localization evaluation on a log: the runners for each method, and `run`.

A runner turns a window of log records (and an optional prior) into a `Trace` by feeding a streaming
localizer record by record: ``lines`` is `loc2d.estimation.localizer.Localizer` (global search,
hypothesis bank, line EKF, integrity monitor); ``mcl`` is the Monte-Carlo baseline
(`loc2d.experiments.mcl_log`). CPU time is process time, so other programs on the machine do not
count; the first window of each method compiles its kernels, and that window's time is left out of
the CPU figures by `Stopwatch`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from loc2d._kernels.compile_watch import compile_seconds
from loc2d._progress import Progress
from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.localizer import Localizer
from loc2d.estimation.localizer_config import LocalizeConfig
from loc2d.experiments.global_eval import (
    EvalWindows,
    GlobalEvalResult,
    Runner,
    evaluate_methods,
    reference_for,
)
from loc2d.experiments.global_reference_fit import RegistrationConfig
from loc2d.experiments.global_scoring import LockCriteria, Trace
from loc2d.io.carmen import read_carmen
from loc2d.io.linemaps import load_line_map
from loc2d.io.records import LaserRecord, monotone_stamps
from loc2d.io.scanlog import LogSource
from loc2d.io.streaming import track_records
from loc2d.io.tum import read_tum
from loc2d.maps.linemap import LineMap

__all__ = ["GlobalRunConfig", "lines_runner", "run"]

METHODS = ("lines", "mcl")


def lines_runner(line_map: LineMap, config: LocalizeConfig | None = None) -> Runner:
    """The line method: a fresh `Localizer` per window (global start, or the prior)."""
    cfg = config or LocalizeConfig()

    def run_window(records: Sequence[LaserRecord], prior: Gaussian | None) -> Trace:
        loc = Localizer(
            line_map, cfg, initial_pose=None if prior is None else prior.mean,
            initial_cov=None if prior is None else prior.cov,
        )  # fmt: skip
        n = len(records)
        stamps, poses = np.zeros(n), np.zeros((n, 3))
        status = np.empty(n, dtype="<U12")
        prot = np.zeros(n)
        attempts: list[float] = []
        c0 = time.process_time()
        k0 = compile_seconds()
        for i, rec in enumerate(records):
            odo = rec.pose_odometry if rec.pose_odometry is not None else np.zeros(3)
            loc.add_odometry(rec.stamp, odo)
            est = loc.add_scan(rec.stamp, rec.ranges, rec.angles, max_range=rec.max_range)
            stamps[i], poses[i], status[i], prot[i] = est.stamp, est.pose, est.status, est.protection_m
            st = loc.last_step
            if st is not None and st.global_cpu > 0:
                attempts.append(st.global_cpu)
        cpu = time.process_time() - c0 - (compile_seconds() - k0)
        return Trace(stamps, poses, status, prot, np.asarray(attempts), max(cpu, 0.0))

    return run_window


@dataclass(frozen=True)
class GlobalRunConfig:
    """The evaluation of `loc2d evaluate global`.

    ``reference``: a TUM trajectory or a CARMEN log with corrected laser poses (its stamps plus
    ``time_offset`` are the log's), matched to scans within ``max_dt``; ``methods``: of `METHODS`;
    ``registration``: how each scan's reference is registered to the map (None: the corrected poses
    moved by odometry alone, see `loc2d.experiments.global_reference_fit`).
    """

    source: LogSource
    map_path: str
    reference: str
    methods: tuple[str, ...] = ("lines",)
    windows: EvalWindows = field(default_factory=EvalWindows)
    criteria: LockCriteria = field(default_factory=LockCriteria)
    localize: LocalizeConfig = field(default_factory=LocalizeConfig)
    time_offset: float = 0.0
    max_dt: float = 0.02
    registration: RegistrationConfig | None = field(default_factory=RegistrationConfig)

    def __post_init__(self) -> None:
        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise InputError(f"--method: unknown {bad or 'none'}; choose from lines, mcl, both")


def _reference(path: str, offset: float) -> tuple[np.ndarray, np.ndarray, list[np.ndarray] | None]:
    """Reference stamps, poses and, for a CARMEN log, its scans' ranges (to pair scans by content)."""
    name = path.lower()
    if name.endswith((".log", ".clf", ".log.gz", ".clf.gz")):
        log = read_carmen(path, odometry=False)
        ranges = [np.asarray(s.ranges) for s in log.scans]
        return np.asarray(log.scan_stamps) + offset, np.asarray(log.scan_poses), ranges
    t, p = read_tum(path)
    return np.asarray(t) + offset, np.asarray(p), None


def _runners(config: GlobalRunConfig, line_map: LineMap, seed: int) -> dict[str, Runner]:
    out: dict[str, Runner] = {}
    for m in config.methods:
        if m == "lines":
            out[m] = lines_runner(line_map, config.localize)
        else:  # AMCL's design on a grid rendered from the same map (needs the mcl modules)
            from loc2d.estimation.mcl import LikelihoodField
            from loc2d.estimation.mcl_config import MclConfig
            from loc2d.experiments.mcl_log import mcl_runner

            mcfg = MclConfig()
            out[m] = mcl_runner(LikelihoodField.from_line_map(line_map, mcfg.laser), mcfg, seed=seed)
    return out


def repaired_clock(records: Sequence[LaserRecord]) -> list[LaserRecord]:
    """The records in the log's order with stamps that jump back replaced by `monotone_stamps` (the
    clock the streaming reader interpolates a bag's odometry on): a method sees time run forward, and
    windows, hold times and the reference are cut on one clock. Stamps already in order are kept."""
    t = np.array([r.stamp for r in records], dtype=np.float64)
    fixed, glitch = monotone_stamps(t)
    if not glitch.any():
        return list(records)
    return [replace(r, stamp=float(s)) if g else r for r, s, g in zip(records, fixed, glitch, strict=True)]


def run(config: GlobalRunConfig, *, rng: Any = None, progress: Progress | None = None) -> GlobalEvalResult:
    """Read the log once, draw the windows from ``rng`` (an int seed; default 0), run and score every
    method (`evaluate_methods`)."""
    seed = 0 if rng is None else int(rng)
    line_map = load_line_map(config.map_path)
    if len(line_map) == 0:
        raise InputError(f"{config.map_path}: the map has no segments")
    with config.source.open(progress) as stream:
        records = repaired_clock(list(track_records(stream, progress, total=stream.n_scans, desc="read log")))
    if not records:
        raise InputError(f"{config.source.path}: the log has no laser scans")
    ref_t, ref_p, ref_r = _reference(config.reference, config.time_offset)
    ref = reference_for(
        records, ref_t, ref_p, max_dt=config.max_dt, ref_ranges=ref_r,
        line_map=None if config.registration is None else line_map, registration=config.registration,
    )  # fmt: skip
    if not ref.valid.any():
        raise InputError(
            f"{config.reference}: no reference pose matched a scan stamp (check --time-offset, --max-dt)"
        )
    return evaluate_methods(
        records, ref, _runners(config, line_map, seed), config.windows, criteria=config.criteria, seed=seed,
        progress=progress,
    )  # fmt: skip
