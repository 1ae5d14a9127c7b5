"""Benchmarks behind ``loc2d bench``: speed goals are measured here, never in unit tests.

Each module ``loc2d.bench.<name>`` listed in `BENCH_MODULES` exposes
``run(quick: bool) -> list[BenchRow]``. Times are medians over repeats; where two things are
compared, both are timed in the same run and reported as a ratio.
"""

from __future__ import annotations

import importlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np

BENCH_MODULES = (
    "features",
    "ekf",
    "bearings",
    "set_membership",
    "logs",
    "global_lines",
    "localizer",
    "integrity",
    "rosbag2",
    "mcl",
    "line_cpu",
    "initialisation",
    "mrclam",
    "warehouse",
)


@dataclass(frozen=True)
class BenchRow:
    """One measured figure.

    ``goal`` is a human-readable target such as ``"<= 0.1 ms"``; ``met`` is None where the row
    has no pass/fail goal (e.g. a reported ratio).
    """

    group: str
    name: str
    value: float
    unit: str
    goal: str = ""
    met: bool | None = None
    note: str = ""


def time_call(
    func: Callable[[], object],
    *,
    repeats: int = 50,
    number: int | None = None,
    min_time: float = 0.02,
) -> float:
    """Median wall time in seconds of one call of ``func``.

    ``number`` calls are timed together per repeat (chosen so one repeat lasts ≥ ``min_time``
    when None); the first call is a warm-up (JIT compile, caches).
    """
    func()
    if number is None:
        number = 1
        while True:
            t0 = time.perf_counter()
            for _ in range(number):
                func()
            dt = time.perf_counter() - t0
            if dt >= min_time or number >= 1 << 20:
                break
            number *= 2
    samples = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            func()
        samples[i] = (time.perf_counter() - t0) / number
    return float(np.median(samples))


def bench_modules() -> list[tuple[str, ModuleType]]:
    """The bench modules that exist in this installation."""
    out = []
    for name in BENCH_MODULES:
        full = f"loc2d.bench.{name}"
        try:
            out.append((name, importlib.import_module(full)))
        except ModuleNotFoundError as exc:
            if exc.name != full:
                raise
    return out


def find_datasets(explicit: str | Path | None = None) -> Path | None:
    """The real-datasets folder: ``explicit`` (``loc2d bench --datasets DIR``), else
    ``$LOC2D_DATASETS``, else ``../shared/datasets`` or ``shared/datasets`` from the current folder,
    else ``../shared/datasets`` from the project root of a source checkout. None where none exists.

    A folder counts when it holds ``intel_lab/`` or ``mrclam_dataset7/``.
    """
    if explicit is not None:
        return Path(explicit)
    env = os.environ.get("LOC2D_DATASETS")
    cwd = Path.cwd()
    candidates = [Path(env)] if env else []
    candidates += [cwd.parent / "shared" / "datasets", cwd / "shared" / "datasets"]
    candidates.append(Path(__file__).resolve().parents[3].parent / "shared" / "datasets")
    for c in candidates:
        if (c / "intel_lab").is_dir() or (c / "mrclam_dataset7").is_dir():
            return c
    return None
