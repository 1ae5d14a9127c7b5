"""Bench rows of the warehouse run (`loc2d.experiments.warehouse`): 1,000 reflectors, 2 m/s, a kidnapping.

One run of ``$LOC2D_BENCH_WAREHOUSE_S`` seconds (default 600, 60 with ``--quick``; the kidnapping
at half time): the set-membership tracker's maximum position and heading errors and containment
over the scored events, the recovery time after the kidnapping and the tracker's time per bearing
event (re-initialisations and numba compilation excluded; a short run compiles first). The
re-initialisation is the motion-aware search (`loc2d.estimation.moving_init`) on two sweeps; the
recovery counts from the kidnapping until the error is back within 2 cm / 0.5° for 5 s.
``$LOC2D_BENCH_WAREHOUSE_CALIBRATION`` (``off`` or ``heading``) sets the run's online dead-reckoning
calibration (`WarehouseRunConfig.calibration`; default: the run's default).
"""

from __future__ import annotations

import math
import os

from loc2d.bench import BenchRow
from loc2d.errors import InputError
from loc2d.experiments.warehouse import CalibrationMode, WarehouseRunConfig
from loc2d.experiments.warehouse import run as run_warehouse

GROUP = "warehouse"
#: Environment variable that sets the run's duration, s.
DURATION_ENV = "LOC2D_BENCH_WAREHOUSE_S"
#: Environment variable that sets the dead-reckoning calibration ("off" or "heading").
CALIBRATION_ENV = "LOC2D_BENCH_WAREHOUSE_CALIBRATION"


def calibration() -> CalibrationMode:
    """The run's calibration: ``$LOC2D_BENCH_WAREHOUSE_CALIBRATION``, else the run's default."""
    env = os.environ.get(CALIBRATION_ENV, "").strip().lower()
    if not env:
        return WarehouseRunConfig().calibration
    if env not in tuple(CalibrationMode):
        raise InputError(f"{CALIBRATION_ENV}: expected 'off' or 'heading', got {env!r}")
    return CalibrationMode(env)


def duration(quick: bool) -> float:
    """The run's duration: ``$LOC2D_BENCH_WAREHOUSE_S``, else 600 s (60 s when quick)."""
    env = os.environ.get(DURATION_ENV, "").strip()
    try:
        d = float(env) if env else (60.0 if quick else 600.0)
    except ValueError:
        raise InputError(f"{DURATION_ENV}: not a number: {env!r}") from None
    if not (math.isfinite(d) and d >= 2.0):
        raise InputError(f"{DURATION_ENV}: the duration must be ≥ 2 s, got {d}")
    return d


def run(quick: bool) -> list[BenchRow]:
    d = duration(quick)
    cal = calibration()
    # compile the kernels (the tracker's and, through a kidnapping, the re-initialisation's)
    run_warehouse(WarehouseRunConfig(duration=3.0, kidnap_time=1.5, kidnap_shift=3.0, seed=1))
    res = run_warehouse(WarehouseRunConfig(duration=d, kidnap_time=0.5 * d, calibration=cal))
    m = res.metrics
    note = (
        f"{res.n_landmarks} reflectors, {d:.0f} s at 2 m/s, {res.n_events} bearing events, "
        f"kidnapped at {0.5 * d:.0f} s, dead-reckoning calibration {cal.value}"
    )
    rec = math.nan if res.recovery_s is None else res.recovery_s
    return [
        BenchRow(GROUP, "set-membership max position error", 100 * m["pos_max_m"], "cm", goal="<= 2 cm",
                 met=m["pos_max_m"] <= 0.02, note=note),
        BenchRow(GROUP, "set-membership max heading error", m["head_max_deg"], "deg", goal="<= 0.5 deg",
                 met=m["head_max_deg"] <= 0.5),
        BenchRow(GROUP, "containment of the true pose", 100 * m["inside"], "%", goal="100 %",
                 met=m["inside"] >= 1.0),
        BenchRow(GROUP, "recovery after the kidnapping", rec, "s", goal="<= 2 s", met=rec <= 2.0,
                 note="not recovered" if res.recovery_s is None else
                 f"{len(res.reinit_times_s)} re-initialisation attempts"),
        BenchRow(GROUP, "tracker time per bearing event", res.step_us, "µs", goal="<= 20 µs",
                 met=res.step_us <= 20.0, note="re-initialisations excluded"),
    ]
