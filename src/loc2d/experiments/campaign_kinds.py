"""The kinds of run a campaign can hold, their parameters, and how one run of each is executed.

A kind (`RunKind`) names the experiment a campaign runs, the parameters a campaign file may set for it
(`Param`: TOML type, default, allowed values or range, whether it is a path), and a module-level
function ``execute(params, seed) -> RunOutput`` that builds the experiment's config, calls its
``run(config, rng=seed)`` and returns its ``.summary()`` (trimmed to the figures worth a column) and
the per-run files. The functions are module-level so that a Dask worker can import them by name.

Kinds (documented in ``docs/campaign.md``):

- ``log_localize``: line-EKF localization of a CARMEN log or ROS bag against a line map
  (`loc2d.experiments.logs.run`); writes the run's ``trajectory.tum``.
- ``teslic2010``: the Monte Carlo of Teslić et al. 2010, Tables 4–5 (`loc2d.experiments.teslic2010`).
- ``hanebeck``: the office run of Hanebeck & Schmidt §5 (`loc2d.experiments.hanebeck`).
- ``ekf_sim``: the simulated line-map EKF run (`loc2d.experiments.ekf_sim`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from loc2d._typing import FloatArray

__all__ = ["KINDS", "REQUIRED", "Param", "RunKind", "RunOutput", "Trajectory"]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: The default of a parameter every run must set.
REQUIRED: Any = _Required()


@dataclass(frozen=True)
class Param:
    """One parameter of a kind as a campaign file sets it.

    ``types``: the accepted Python types after TOML decoding (an int is accepted for a float);
    ``choices``: the allowed values (None: any); ``low``/``high``: an inclusive range for numbers
    (``low_open``: exclusive low end); ``path``: a file path, resolved relative to the campaign file's
    folder; ``length``: a list of exactly this many numbers.
    """

    name: str
    types: tuple[type, ...]
    default: Any = None
    help: str = ""
    choices: tuple[Any, ...] | None = None
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    path: bool = False
    length: int | None = None

    @property
    def is_float(self) -> bool:
        return self.types == (float,)

    def check(self, value: Any) -> str | None:
        """Why ``value`` is not a valid setting (None when it is)."""
        if self.length is not None:
            ok = isinstance(value, list) and len(value) == self.length
            ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            return None if ok else f"must be a list of {self.length} numbers, got {value!r}"
        accepted = self.types + ((int,) if self.is_float else ())
        if (isinstance(value, bool) and bool not in self.types) or not isinstance(value, accepted):
            names = " or ".join(_TYPE_NAMES[t] for t in self.types)
            return f"must be {names}, got {value!r}"
        if self.choices is not None and value not in self.choices:
            return f"must be one of {', '.join(repr(c) for c in self.choices)}, got {value!r}"
        if isinstance(value, int | float) and not isinstance(value, bool):
            if not math.isfinite(value):
                return f"must be finite, got {value!r}"
            if self.low is not None and (value <= self.low if self.low_open else value < self.low):
                return f"must be {'>' if self.low_open else '>='} {self.low:g}, got {value!r}"
            if self.high is not None and value > self.high:
                return f"must be <= {self.high:g}, got {value!r}"
        return None


_TYPE_NAMES = {str: "a string", int: "an integer", float: "a number", bool: "true or false", list: "a list"}


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A per-run trajectory to be written as a TUM file: stamps (N,), poses (N, 3)."""

    stamps: FloatArray
    poses: FloatArray
    header: str = ""


@dataclass(frozen=True, eq=False)
class RunOutput:
    """What one run returns to the campaign: its summary (JSON-ready), the part of it that becomes the
    results row (``figures``, nested dicts, flattened by the caller) and the per-run files (name → text
    or `Trajectory`)."""

    summary: dict[str, Any]
    figures: dict[str, Any]
    files: dict[str, str | Trajectory] = field(default_factory=dict)


@dataclass(frozen=True)
class RunKind:
    """A kind of run: its parameters, the function that executes one, the headline columns that
    ``loc2d campaign show`` prints by default, and whether runs of it differ by seed."""

    name: str
    help: str
    params: tuple[Param, ...]
    execute: Callable[[dict[str, Any], int], RunOutput]
    headline: tuple[str, ...]
    seeded: bool = True

    def param(self, name: str) -> Param | None:
        for p in self.params:
            if p.name == name:
                return p
        return None


def _drop(summary: dict[str, Any], *keys: str) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k not in keys}


# ------------------------------------------------------------------------------------ log_localize
_LOG_PARAMS = (
    Param("log", (str,), REQUIRED, "CARMEN log or ROS bag", path=True),
    Param("map", (str,), REQUIRED, "line map JSON (loc2d map build)", path=True),
    Param("log_kind", (str,), "auto", "how to read the log", choices=("auto", "carmen", "bag")),
    Param("beam_angles", (str,), "message", "bag beam angles", choices=("message", "carmen")),
    Param("order", (str,), "auto", "bag message order", choices=("auto", "seq", "stamp", "bag")),
    Param("scan_topic", (str,), None, "LaserScan topic (default: the only one)"),
    Param("odom_topic", (str,), None, "Odometry topic (default: the only one)"),
    Param("max_scans", (int,), None, "only the first N scans (after start and stride)", low=1),
    Param("start", (float,), 0.0, "skip the first seconds", low=0.0),
    Param("stride", (int,), 1, "every k-th scan", low=1),
    Param("fit", (str,), "clsq", "line fit", choices=("clsq", "olsq")),
    Param("sigma_d", (float,), 0.02, "range noise σd [m]", low=0.0, low_open=True),
    Param("sigma_theta", (float,), 1e-3, "beam-angle noise σθ [rad]", low=0.0),
    Param("initial_pose", (list,), None, "[x, y, heading_deg] at the first scan", length=3),
    Param("trajectory", (bool,), True, "write the run's trajectory.tum"),
)


def execute_log_localize(params: dict[str, Any], seed: int) -> RunOutput:
    """Line-EKF localization over a log (`loc2d.experiments.logs.run`); deterministic (``seed`` unused)."""
    from loc2d.experiments.logs import LOG_EXTRACTION, LocalizeConfig, LogLocalizeConfig
    from loc2d.experiments.logs import run as run_log
    from loc2d.io.scanlog import LogKind, LogSource

    p = params
    source = LogSource(
        p["log"], kind=LogKind(p["log_kind"]), scan_topic=p["scan_topic"], odom_topic=p["odom_topic"],
        order=p["order"], beam_angles=p["beam_angles"], max_scans=p["max_scans"], start=float(p["start"]),
        stride=p["stride"],
    )  # fmt: skip
    extraction = replace(
        LOG_EXTRACTION, method=p["fit"], sigma_d=float(p["sigma_d"]), sigma_theta=float(p["sigma_theta"])
    )
    x0 = p["initial_pose"]
    pose = None if x0 is None else (float(x0[0]), float(x0[1]), math.radians(float(x0[2])))
    res = run_log(LogLocalizeConfig(source, p["map"], LocalizeConfig(extraction=extraction), pose), rng=seed)
    summary = res.summary()
    files: dict[str, str | Trajectory] = {}
    if p["trajectory"]:
        order = np.argsort(res.run.stamps, kind="stable")
        files["trajectory.tum"] = Trajectory(
            res.run.stamps[order], res.run.poses[order], "loc2d campaign: line EKF"
        )
    return RunOutput(summary, _drop(summary, "source"), files)


# -------------------------------------------------------------------------------------- teslic2010
_TESLIC_PARAMS = (Param("trials", (int,), 10_000, "Monte Carlo trials per line and table", low=1),)


def execute_teslic2010(params: dict[str, Any], seed: int) -> RunOutput:
    """The Tables 4–5 Monte Carlo with ``trials`` trials, seeded by ``seed``; every cell is a column
    ``t<table>.<row>.L<line>.<method>``."""
    from loc2d.experiments.teslic2010 import Teslic2010Config
    from loc2d.experiments.teslic2010 import run as run_teslic

    res = run_teslic(Teslic2010Config(trials=params["trials"], seed=seed), rng=seed)
    summary = res.summary()
    figures: dict[str, Any] = {"trials": res.trials, "within": res.n_within, "compared": res.n_compared,
                               "failures": res.failures}  # fmt: skip
    for c in res.cells:
        figures[f"t{c.table}.{c.row}.L{c.line}.{c.method}"] = c.value
    return RunOutput(summary, figures)


# ---------------------------------------------------------------------------------------- hanebeck
_HANEBECK_PARAMS = (
    Param("cycles", (int,), 10, "cycles of the office course", low=1),
    Param("speed", (float,), 2.0, "top speed [m/s]", low=0.0, low_open=True, high=10.0),
    Param("p_miss", (float,), 0.0, "missed-detection probability", low=0.0, high=0.999),
    Param("false_rate", (float,), 0.0, "false bearings per detection", low=0.0, high=1.0),
    Param("kidnap_time", (float,), None, "carry the robot away at this time [s]", low=0.0, low_open=True),
    Param("variants", (bool,), False, "also run the tracker variants"),
)


def execute_hanebeck(params: dict[str, Any], seed: int) -> RunOutput:
    """One Hanebeck & Schmidt office run (three estimators on the same data), seeded by ``seed``."""
    from loc2d.experiments.hanebeck import HanebeckConfig
    from loc2d.experiments.hanebeck import run as run_hanebeck
    from loc2d.sensors.goniometer import Goniometer

    p = params
    cfg = HanebeckConfig(
        cycles=p["cycles"], speed=float(p["speed"]), seed=seed,
        goniometer=Goniometer(p_miss=float(p["p_miss"]), false_rate=float(p["false_rate"])),
        kidnap_time=None if p["kidnap_time"] is None else float(p["kidnap_time"]), variants=p["variants"],
    )  # fmt: skip
    summary = run_hanebeck(cfg, rng=seed).summary()
    return RunOutput(summary, _drop(summary, "paper", "config", "tracker_variants"))


# ----------------------------------------------------------------------------------------- ekf_sim
_EKF_SIM_PARAMS = (
    Param("map", (str,), "office", "built-in map name or a map file with meta.waypoints"),
    Param("seconds", (float,), 120.0, "length of the run [s]", low=0.0, low_open=True),
    Param("speed", (float,), 0.5, "driving speed [m/s]", low=0.0, low_open=True),
    Param("fit", (str,), "clsq", "line fit", choices=("clsq", "olsq")),
    Param("sigma_d", (float,), 0.03, "range noise σd [m]", low=0.0),
    Param("sigma_theta", (float,), 0.0, "beam-angle noise σθ [rad]", low=0.0),
    Param("process_every", (int,), 1, "correct with every n-th scan", low=1),
    Param("line_cov_scale", (float,), 1.0, "line covariance factor", low=0.0, low_open=True),
    Param("clutter_boxes", (int,), 0, "boxes not in the map", low=0),
    Param("radius_left_scale", (float,), 1.0, "true left wheel radius factor", low=0.0, low_open=True),
    Param("radius_right_scale", (float,), 1.0, "true right wheel radius factor", low=0.0, low_open=True),
)


def execute_ekf_sim(params: dict[str, Any], seed: int) -> RunOutput:
    """The simulated EKF run (dead reckoning vs the line EKF), seeded by ``seed``."""
    from loc2d.experiments.ekf_sim import EkfSimConfig, default_filter
    from loc2d.experiments.ekf_sim import run as run_sim

    p = dict(params)
    filt = default_filter(p.pop("fit"), float(p.pop("line_cov_scale")))
    floats: dict[str, Any] = {
        k: float(v) if isinstance(v, int) and k not in ("process_every", "clutter_boxes") else v
        for k, v in p.items()
    }
    summary = run_sim(EkfSimConfig(**floats, seed=seed, filter=filt), rng=seed).summary()
    return RunOutput(summary, _drop(summary, "config"))


#: Every kind by name.
KINDS: dict[str, RunKind] = {
    k.name: k
    for k in (
        RunKind(
            "log_localize", "line-EKF localization over a log and a map", _LOG_PARAMS, execute_log_localize,
            ("summary.n_scans", "summary.matched_lines_mean", "summary.scans_without_match",
             "summary.sigma_position_max_m", "summary.lost"),
            seeded=False,
        ),
        RunKind(
            "teslic2010", "Teslić 2010 Tables 4-5 Monte Carlo", _TESLIC_PARAMS, execute_teslic2010,
            ("within", "compared", "t5.sigma_ru.L2.clsq", "t5.sigma_ru.L2.olsq"),
        ),
        RunKind(
            "hanebeck", "Hanebeck & Schmidt office run", _HANEBECK_PARAMS, execute_hanebeck,
            ("metrics.set_membership.pos_max_m", "metrics.set_membership.head_max_deg",
             "metrics.set_membership.inside", "metrics.ekf.pos_rms_m"),
        ),
        RunKind(
            "ekf_sim", "simulated line-map EKF run", _EKF_SIM_PARAMS, execute_ekf_sim,
            ("ekf.position_rms_m", "ekf.nees_mean", "dead_reckoning.position_rms_m", "n_scans_processed"),
        ),
    )
}  # fmt: skip
