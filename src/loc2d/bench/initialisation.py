"""Bench rows for the scalable initialisation (`initialize_pose`, ``method="index"``; the
all-visible rooms and the office also with ``method="bnb"``, the branch-and-bound).

Trials: a map of N landmarks, a random pose, one static goniometer scan (the office run's sensor:
δα = 0.02°, 10 % missed, 5 % false bearings) from the *true* map (the nominal one perturbed within
its 1 cm bounds), a global prior. A trial is *correct* when a pose is returned and its bounding
set contains the true pose, *wrong* when a pose is returned outside it, a *failure* when the
initialiser reports one. Trials per N: 100 (20 with ``--quick``), or ``$LOC2D_BENCH_INIT_TRIALS``
(`trial_count`; CI sets a few). Times are medians over the trials of one wall-clock call each (numba
compiled beforehand); the machine is shared, so medians. Peak memory: the peak RSS of a fresh
subprocess that builds the N = 1,000 map and runs the trials (the child's own high-water mark,
``VmHWM`` of ``/proc/self/status``: includes the interpreter, numpy, numba and the compiled kernels;
not ``getrusage``'s ``ru_maxrss``, which Linux keeps across the fork and exec and so reports at least
the parent's size at the fork), and the tracemalloc peak of
Python/numpy allocations during one call.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import tracemalloc
from dataclasses import dataclass

import numpy as np

from loc2d.bench import BenchRow
from loc2d.errors import InputError
from loc2d.estimation.association import Initialization, initialize_pose
from loc2d.maps.landmarks import LandmarkMap, builtin_landmark_map, hanebeck_course
from loc2d.sensors.goniometer import Goniometer, simulate_static_scan
from loc2d.sets.ellipsoid import Ellipsoid

GROUP = "initialisation"
DENSITY = 0.28  # landmarks per m²
RANGE = 4.0  # m


@dataclass
class Tally:
    """Outcome counts and times of a batch of trials."""

    times: list[float]
    correct: int = 0
    wrong: int = 0
    failed: int = 0
    eligible: int = 0  # trials with ≥ 4 real bearings
    correct_eligible: int = 0

    @property
    def n(self) -> int:
        return self.correct + self.wrong + self.failed


def random_map(
    n: int, rng: np.random.Generator, *, density: float = DENSITY, size: tuple[float, float] | None = None
) -> LandmarkMap:
    """N uniform landmarks in a square of N / density m² (or a ``size`` rectangle), no walls."""
    w, h = size if size is not None else (float(np.sqrt(n / density)),) * 2
    return LandmarkMap.from_arrays(rng.uniform([0.0, 0.0], [w, h], (n, 2)), name=f"random_{n}")


def global_prior(m: LandmarkMap) -> Ellipsoid:
    """An ellipsoid containing the map's bounding box and every heading."""
    lo, hi = m.bounds
    half = 0.5 * (hi - lo) * np.sqrt(2.0) + 0.5
    shape = np.diag([half[0] ** 2 * 2, half[1] ** 2 * 2, (2 * np.pi) ** 2])
    return Ellipsoid(np.r_[0.5 * (lo + hi), 0.0], shape)


def run_trials(
    m: LandmarkMap, gonio: Goniometer, n_trials: int, rng: np.random.Generator, *, method: str = "index",
    poses: np.ndarray | None = None,
) -> Tally:
    """Random poses in the map's bounding box (or the given ``poses``); see the module docstring."""
    prior = global_prior(m)
    lo, hi = m.bounds
    tally = Tally([])
    for q in range(n_trials):
        truth = m.perturbed(rng)
        pose = poses[q] if poses is not None else np.r_[rng.uniform(lo, hi), rng.uniform(-np.pi, np.pi)]
        scan = simulate_static_scan(gonio, truth, pose, rng=rng)
        t0 = time.perf_counter()
        res = initialize_pose(
            scan.bearings, m, prior, gonio.bound_alpha, max_range=gonio.max_range, method=method
        )
        tally.times.append(time.perf_counter() - t0)
        eligible = int(np.count_nonzero(scan.landmark_ids >= 0)) >= 4
        tally.eligible += eligible
        if isinstance(res, Initialization):
            if pose_inside(res, pose):
                tally.correct += 1
                tally.correct_eligible += eligible
            else:
                tally.wrong += 1
        else:
            tally.failed += 1
    return tally


def pose_inside(res: Initialization, pose: np.ndarray) -> bool:
    """Whether the true pose lies in the returned bounding set (heading compared modulo 2π)."""
    z = np.asarray(pose, dtype=np.float64).copy()
    z[2] = res.pose_set.center[2] + np.angle(np.exp(1j * (z[2] - res.pose_set.center[2])))
    return bool(res.pose_set.contains(z, tol=1e-6))


def _rows(label: str, tally: Tally, goal_ms: float | None, note: str) -> list[BenchRow]:
    med = float(np.median(tally.times)) * 1e3
    share = tally.correct_eligible / max(tally.eligible, 1)
    counts = (
        f"{tally.correct} correct, {tally.wrong} wrong, {tally.failed} reported failures of {tally.n}; "
        f"{tally.correct_eligible}/{tally.eligible} correct with ≥ 4 landmarks seen"
    )
    return [
        BenchRow(
            GROUP, f"{label}: median time", med, "ms", goal=f"<= {goal_ms:.0f} ms" if goal_ms else "",
            met=(med <= goal_ms) if goal_ms else None, note=f"{note}; max {max(tally.times) * 1e3:.0f} ms",
        ),
        BenchRow(
            GROUP, f"{label}: correct where ≥ 4 seen", 100.0 * share, "%", goal=">= 99 %, 0 wrong",
            met=share >= 0.99 and tally.wrong == 0, note=counts,
        ),
    ]


def _child_rss(n: int, trials: int) -> dict[str, float]:
    """Peak RSS (MB) of a subprocess that builds an N-landmark map and runs ``trials`` trials."""
    code = (
        "import json, resource, numpy as np\n"
        "def peak():\n"
        "    try:\n"
        "        with open('/proc/self/status') as f:\n"
        "            return next(int(x.split()[1]) / 1024.0 for x in f if x.startswith('VmHWM:'))\n"
        "    except (OSError, StopIteration):\n"
        "        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0\n"
        "from loc2d.bench.initialisation import random_map, run_trials, RANGE\n"
        "from loc2d.sensors.goniometer import Goniometer\n"
        f"rng = np.random.default_rng({n})\n"
        f"m = random_map({n}, rng)\n"
        "g = Goniometer(max_range=RANGE, p_miss=0.1, false_rate=0.05)\n"
        f"t = run_trials(m, g, {trials}, rng)\n"
        "print(json.dumps({'rss_mb': peak(),"
        " 'median_ms': float(np.median(t.times)) * 1e3}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def _traced_peak(m: LandmarkMap, gonio: Goniometer, rng: np.random.Generator) -> float:
    """tracemalloc peak (MB) of one call (index already built), Python and numpy allocations."""
    prior = global_prior(m)
    lo, hi = m.bounds
    scan = simulate_static_scan(gonio, m, np.r_[rng.uniform(lo, hi), 0.0], rng=rng)
    tracemalloc.start()
    initialize_pose(scan.bearings, m, prior, gonio.bound_alpha, max_range=gonio.max_range, method="index")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


#: Environment variable that sets the trials per N (default 100, 20 with ``--quick``).
TRIALS_ENV = "LOC2D_BENCH_INIT_TRIALS"


def trial_count(quick: bool, trials: int | None = None) -> int:
    """Trials per N: ``trials``, else ``$LOC2D_BENCH_INIT_TRIALS``, else 100 (20 when quick)."""
    if trials is None:
        env = os.environ.get(TRIALS_ENV, "").strip()
        trials = int(env) if env.isdigit() else (20 if quick else 100)
    if trials < 1:
        raise InputError(f"{TRIALS_ENV}: the trial count must be ≥ 1, got {trials}")
    return trials


def run(quick: bool, *, trials: int | None = None) -> list[BenchRow]:
    trials = trial_count(quick, trials)
    rows: list[BenchRow] = []
    gonio = Goniometer(max_range=RANGE, p_miss=0.1, false_rate=0.05)
    for n, goal in ((22, 20.0), (100, 20.0), (1000, 100.0)):
        rng = np.random.default_rng(n)
        m = random_map(n, rng)
        run_trials(m, gonio, 2, rng)  # compile, build the index
        tally = run_trials(m, gonio, trials, rng)
        note = f"{trials} random poses, {DENSITY} /m², {RANGE:.0f} m range, 5 % false, 10 % missed"
        rows += _rows(f"init N = {n}", tally, goal, note)
        if n == 1000:
            peak = _traced_peak(m, gonio, rng)
            rows.append(BenchRow(GROUP, "init N = 1000: tracemalloc peak of one call", peak, "MB"))
            first = _child_rss(n, min(trials, 20))  # a cold numba cache compiles here (LLVM, not the search)
            child = _child_rss(n, min(trials, 20))
            rows.append(
                BenchRow(
                    GROUP, "init N = 1000: peak RSS of a subprocess", child["rss_mb"], "MB", goal="<= 300 MB",
                    met=child["rss_mb"] <= 300.0,
                    note="VmHWM of a fresh interpreter: imports, cached kernels, map, index, trials "
                    f"(the first child, which may compile: {first['rss_mb']:.0f} MB)",
                )
            )
    room = Goniometer(p_miss=0.1, false_rate=0.05)
    room_trials = trials
    for n in (22, 50, 100):
        rng = np.random.default_rng(1000 + n)
        m = random_map(n, rng, size=(12.0, 6.5))
        # the index search explodes on all-visible rooms past N = 22: only there
        for method in ("index", "bnb") if n == 22 else ("bnb",):
            run_trials(m, room, 1, rng, method=method)
            tally = run_trials(m, room, room_trials, rng, method=method)
            room_goal = 100.0 if n == 100 else None
            note = f"{room_trials} random poses, all visible"
            rows += _rows(f"room 12 × 6.5 m, N = {n}, {method}", tally, room_goal, note)
    office = builtin_landmark_map()
    off_gonio = Goniometer(p_miss=0.1, false_rate=0.05)
    rng = np.random.default_rng(7)
    course = hanebeck_course()
    picks = rng.integers(len(course), size=trials)
    u = rng.uniform(size=trials)
    xy = course[picks] + (course[(picks + 1) % len(course)] - course[picks]) * u[:, None]
    poses = np.c_[xy, rng.uniform(-np.pi, np.pi, trials)]
    for method in ("index", "bnb"):  # "auto" picks "bnb" on the office (every landmark in range)
        run_trials(office, off_gonio, 1, rng, poses=poses, method=method)
        tally = run_trials(office, off_gonio, trials, rng, poses=poses, method=method)
        rows += _rows(f"office, global prior, {method}", tally, 10.0, f"{trials} poses on the course")
    return rows
