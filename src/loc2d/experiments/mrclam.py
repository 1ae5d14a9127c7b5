"""UTIAS MRCLAM Dataset 7 (Leung, Halpern, Barfoot & Liu, IJRR 30(8), 2011): bearing-only localization
of each robot.

Inputs per robot: the commanded-velocity odometry (v, ω) and the camera's bearings — ranges unused,
barcodes unused for association (they only score it afterwards). Bearings to the other robots are fed
too (``use_robot_bearings``): they are false bearings for a landmark map, which the estimators must
reject. The 15 landmarks stand in 6 groups of 2–3 a few decimetres apart, and the map is nearly
point-symmetric (rotating it by 180° about (2.1, 0) maps 5 of the 6 groups onto groups), so a short
stretch of bearings from a ±34° camera is often explained about as well by a wrong pose.

- Dead reckoning (`loc2d.sensors.velocity_odometry`): (v, ω) integrated exactly along arcs, applied
  0.2 s late; the increment between two bearing frames has an error covariance and a box bound that
  grow with the distance travelled, the angle turned and the time (`MrclamConfig.odometry`, ``bounds``).
- EKF bank (`loc2d.estimation.bearing_mht`): Gaussian-sum tracker over (x, y, ψ, g) with a clutter
  hypothesis per bearing; g, the gain of the commanded turn rate, is estimated (it settles at
  0.88–0.93: the Creates turn less than commanded). Reported as "EKF bank": the best hypothesis.
- Initialisation (``init.start="bearings"``, the default): the bearings of the first ``init.window``
  seconds are tied together by the odometry (for each turn gain of ``init.gains``) and the poses at
  the window start that explain most of them are found by voting over a grid
  (`loc2d.estimation.window_init`); the ``init.modes`` best distinct modes all enter the bank, which
  re-reads the window's bearings and decides between them. A lost bank is re-seeded (`ReseedConfig`).
  ``init.start="groundtruth"`` (labelled "tracking only") starts at the Vicon pose of the first event.
- Set-membership (`loc2d.estimation.set_membership`: `propagate`, `fuse_bearing`): the ellipsoidal
  bound of Hanebeck & Schmidt §4 propagated with the box bounds and intersected with the strip of each
  bearing the bank associated; it starts from the bank's covariance and restarts from it when the
  bank's estimate leaves the set (`SetMembershipConfig`). In ``loc2d.experiments.mrclam_trackers``.
- Smoother (`loc2d.estimation.bearing_smoother`, offline, estimator "smoother"): the whole log
  re-estimated at once from the bank's trajectory by robust Gauss–Newton with re-association. It uses
  the future, so it is not a tracker; it has no bounding set ("inside" is not defined). With
  ``smoother.estimate_camera_offset`` it also self-calibrates the camera's position in the robot frame
  (robot 4's camera sits ~0.1 m ahead of the point Vicon tracks; bearings locate the camera).
- ``association="barcodes"`` (labelled ``[barcodes]``; not the result): every estimator is given the
  barcode identities: the ceiling a bearing tracker reaches when association is solved. With the
  Vicon start and ``calibrate_camera`` the "EKF bank" row is one EKF that also self-calibrates the
  camera's position and yaw, the turn gain and the speed scale online
  (`loc2d.estimation.camera_calibration`; one start and known identities leave no hypotheses to keep).
- Scoring at every bearing event after the initialisation window: the estimate against Vicon
  interpolated at the event time; the association against the barcodes, per landmark and per group
  of landmarks closer than ``cluster_radius``; the fraction of Vicon poses inside the bounding set
  (set-membership) or inside the bank's ``bank.inside_probability`` ellipsoid.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from loc2d._kernels.compile_watch import Stopwatch
from loc2d._progress import Progress
from loc2d._rng import RngLike
from loc2d._typing import FloatArray
from loc2d.errors import InputError
from loc2d.estimation.bearing_mht import MhtConfig, MhtTrack, track_mht
from loc2d.estimation.camera_calibration import CalibrationConfig, track_calibrated
from loc2d.experiments.mrclam_config import (
    Association,
    BankConfig,
    Estimator,
    InitConfig,
    MrclamConfig,
    ReseedConfig,
    SetMembershipConfig,
    Start,
)
from loc2d.experiments.mrclam_result import EstimatorResult, MrclamResult, RobotResult
from loc2d.experiments.mrclam_team import TeamFn, team_objects
from loc2d.experiments.mrclam_trackers import (
    Events,
    Reseeder,
    RobotData,
    Scorer,
    bank_result,
    first_modes,
    hypotheses,
    prepare_robot,
    set_membership_result,
    smoother_result,
    snapshot_result,
)
from loc2d.geometry.sensor_offset import to_sensor
from loc2d.io.mrclam import load_dataset, load_robot
from loc2d.io.records import OnError, interpolate_poses

__all__ = [
    "ROBOTS",
    "Association",
    "BankConfig",
    "Estimator",
    "EstimatorResult",
    "Events",
    "InitConfig",
    "MrclamConfig",
    "MrclamResult",
    "ReseedConfig",
    "RobotResult",
    "SetMembershipConfig",
    "Start",
    "run",
    "run_robot",
]

#: The robots of an MRCLAM dataset.
ROBOTS = (1, 2, 3, 4, 5)


def _padded(tr: MhtTrack, pad: int) -> MhtTrack:
    """A track over events ``pad``.. back in full event indexing (the first ``pad`` rows empty)."""
    return MhtTrack(
        np.vstack([np.zeros((pad, 3)), tr.centers]),
        np.concatenate([np.zeros((pad, 3, 3)), tr.covs]),
        np.concatenate([np.ones(pad), tr.gains]),
        np.concatenate([np.ones(pad), tr.scales]),
        np.concatenate([np.full(pad, -1, dtype=np.intp), tr.landmarks]),
        np.concatenate([np.zeros(pad, dtype=np.intp), tr.n_hypotheses]),
        np.concatenate([np.full(pad, -np.inf), tr.runner_up]),
        tr.seeded_at + pad,
    )


def ranges_mht(mht: MhtConfig, modes: int) -> MhtConfig:
    """The bank's settings with range-bearing measurements: at least two hypotheses per initial mode
    (``2 · init.modes``). With ranges each measurement also spawns re-sightings of the hypotheses'
    unmapped objects (`loc2d.estimation._bearing_mht_unmapped`), and a true pose that saw only a
    teammate for a while must outlast the re-seeded modes until landmarks come back into view."""
    return replace(mht, max_hypotheses=max(mht.max_hypotheses, 2 * modes))


def _calibrating(cfg: MrclamConfig) -> bool:
    """The self-calibrating EKF replaces the bank: identities given, one known (Vicon) start, and
    bearings only (it has no range model: with ``use_ranges`` the bank's range–bearing update runs,
    so that ``--ranges --association barcodes`` is the ceiling of the range tracker itself)."""
    identified = cfg.association == Association.BARCODES
    one_start = cfg.init.start == Start.GROUNDTRUTH
    return cfg.calibrate_camera and identified and one_start and not cfg.use_ranges


def _calibration_config(cfg: MrclamConfig) -> CalibrationConfig:
    """The self-calibrating EKF's settings: the bank's bearing noise, gate, priors and gain walk, the
    scale walk and camera priors of `MrclamConfig`. It always estimates the speed scale (commanded
    speeds overstate the distance by 9–13 % against Vicon on all five robots of Dataset 7, 1-s
    increments; the bank leaves it off by default)."""
    m, bank = cfg.bank.mht, cfg.bank
    return CalibrationConfig(
        sigma_bearing=m.sigma_bearing, gate=m.gate,
        sigma_gain=bank.sigma_gain, sigma_scale=bank.sigma_scale,
        gain_walk=m.gain_walk, scale_walk=cfg.calibration_scale_walk,
        sigma_offset=cfg.sigma_camera_offset, sigma_yaw=cfg.sigma_camera_yaw,
    )  # fmt: skip


def _run_calibrating(
    data: RobotData, cfg: MrclamConfig, gt0: FloatArray, progress: Progress | None
) -> tuple[MhtTrack, float, RobotData, dict[str, float]]:
    """The self-calibrating EKF (`loc2d.estimation.camera_calibration`) from the robot's Vicon pose
    ``gt0`` (3,) over the identified bearings: a one-hypothesis track of the robot's pose, the seconds,
    and what the other pieces then read — the bearings re-expressed at the robot's point and heading
    by the online calibration (`CalibratedTrack.corrections`), the odometry with its online turn gain
    and speed scale (``corrected_increments``; the boxes unchanged), and no camera offset (the
    calibration took it up; ``camera_offset`` was the EKF's prior); and the calibration at the last
    event (`CalibratedTrack.calibration`)."""
    ev, ini = data.events, cfg.init
    if data.known is None:
        raise InputError("the self-calibrating EKF needs the barcode identities")
    cov0 = np.diag([ini.sigma_xy**2, ini.sigma_xy**2, ini.sigma_heading**2])
    t0 = time.perf_counter()
    out = track_calibrated(
        gt0, cov0, ev.stamps, ev.bearings, data.known, data.robot_increments, data.robot_covariances,
        data.landmarks, _calibration_config(cfg), offset=data.offset, progress=progress,
        desc=f"robot {data.robot}: EKF bank",
    )  # fmt: skip
    sec = time.perf_counter() - t0
    k = ev.stamps.shape[0]
    tr = MhtTrack(
        out.poses, out.conditional_covs, out.states[:, 3].copy(), out.states[:, 4].copy(), out.landmarks,
        np.ones(k, dtype=np.intp), np.full(k, -np.inf), np.zeros(0, dtype=np.intp),
    )  # fmt: skip
    events = replace(ev, bearings=ev.bearings + out.corrections)
    fed = replace(data, events=events, increments=out.corrected_increments, offset=np.zeros(2))
    return tr, sec, fed, out.calibration()


def _run_bank(
    data: RobotData, cfg: MrclamConfig, progress: Progress | None, team: TeamFn | None = None
) -> tuple[int, int, MhtTrack, float, RobotData, dict[str, float] | None]:
    """Start the bank (vote modes or Vicon) and run it: (first event fed, first event scored, the track
    in full event indexing, seconds, and the data the other trackers read: ``data``, or for the
    self-calibrating EKF, the calibrated data of `_run_calibrating`; its calibration, else None)."""
    ev = data.events
    if cfg.init.start == Start.GROUNDTRUTH:
        # labelled fallback that isolates the trackers: the Vicon pose at the first bearing event
        gt0 = to_sensor(
            interpolate_poses(data.groundtruth_stamps, data.groundtruth, ev.stamps[:1]), data.offset
        )
        if _calibrating(cfg):  # one known start, identities given
            robot0 = interpolate_poses(data.groundtruth_stamps, data.groundtruth, ev.stamps[:1])[0]
            tr, sec, fed, calib = _run_calibrating(data, cfg, robot0, progress)
            return 0, 0, tr, sec, fed, calib
        start, s0, hyps = 0, 0, hypotheses(gt0, cfg)
    else:
        start, s0, modes, gains = first_modes(data, cfg)
        hyps = hypotheses(modes, cfg, gains=gains)
    reseed = Reseeder(data, cfg, start, float(ev.stamps[s0]))
    known = data.known
    mht = cfg.bank.mht
    if ev.ranges is not None:  # range-bearing: room for two hypotheses per initial mode (see ranges_mht)
        mht = ranges_mht(mht, cfg.init.modes)
    with Stopwatch() as sw:  # run time without a first run's kernel compilation
        tr = track_mht(
            hyps,
            ev.stamps[start:],
            ev.bearings[start:],
            data.increments[start:],
            data.covariances[start:],
            data.landmarks,
            mht,
            seed=lambda k, best, a: reseed(k + start, best, a),
            known=None if known is None else known[start:],
            ranges=None if ev.ranges is None else ev.ranges[start:],
            objects=None if team is None else (lambda k: team(float(ev.stamps[k + start]))),
            progress=progress,
            desc=f"robot {data.robot}: EKF bank",
        )
    return start, s0, _padded(tr, start), sw.seconds, data, None


def run_robot(
    folder: str | Path,
    robot: int,
    config: MrclamConfig | None = None,
    *,
    progress: Progress | None = None,
    on_error: OnError | str = OnError.SKIP,
    team: TeamFn | None = None,
) -> RobotResult:
    """Localize one MRCLAM robot with the configured estimators; see the module docstring.

    ``progress`` reports the EKF bank's and the set-membership tracker's frames; ``on_error`` is the
    corrupt-row policy of the reader; ``team`` gives the teammates as moving objects to the bank
    (`loc2d.experiments.mrclam_team`).
    """
    cfg = config or MrclamConfig()
    ds = load_dataset(folder, on_error=on_error)
    rob = load_robot(folder, robot, ds.barcodes, on_error=on_error)
    raw = data = prepare_robot(rob, robot, ds.landmarks.positions, ds.landmarks.subjects, cfg)
    if _calibrating(cfg):  # its odometry model adds the on-the-spot heading noise (`MrclamConfig`)
        odo = replace(cfg.odometry, sigma_rot_spin_per_sqrt_s=cfg.calibration_spin_noise)
        lm = ds.landmarks
        data = prepare_robot(rob, robot, lm.positions, lm.subjects, replace(cfg, odometry=odo))
    k_all = data.events.stamps.shape[0]
    if k_all < cfg.init.vote.min_bearings:
        raise InputError(f"robot {robot}: only {k_all} bearings")
    start, s0, track, sec_ekf, data, calib = _run_bank(data, cfg, progress, team)
    # the smoother (offline, its own calibration) reads the bearings as measured and the plain odometry
    scorer = Scorer(data, s0, cfg.labels)
    results: list[EstimatorResult] = []
    for est in Estimator:
        if est not in cfg.estimators:
            continue
        if est == Estimator.SET_MEMBERSHIP:
            results.append(set_membership_result(data, s0, track, scorer, cfg, progress))
        elif est == Estimator.EKF_BANK:
            results.append(replace(bank_result(data, track, scorer, cfg, sec_ekf), calibration=calib))
        elif est == Estimator.SMOOTHER:
            # it reads camera poses under raw.offset (the calibrating EKF tracks the robot)
            cam = replace(track, centers=to_sensor(track.centers, raw.offset)) if data is not raw else track
            results.append(smoother_result(raw, start, cam, scorer, cfg))
        else:
            results.append(snapshot_result(data, s0, cfg))
    ev = data.events
    n_false = int(np.count_nonzero(ev.truth < 0))
    init_time = float(ev.stamps[s0] - ev.stamps[0])
    return RobotResult(robot, k_all, n_false, init_time, tuple(results), rob.groundtruth)


def run(
    config: MrclamConfig | None = None,
    *,
    dataset: str | Path,
    robots: Sequence[int] = ROBOTS,
    rng: RngLike = None,
    progress: Progress | None = None,
    on_error: OnError | str = OnError.SKIP,
    jobs: int = 1,
) -> MrclamResult:
    """`run_robot` for each of ``robots`` of the MRCLAM ``dataset`` folder, ``jobs`` robots at a time
    in separate processes (`loc2d.experiments.mrclam_jobs`; each robot's run is independent and
    deterministic, so the result is the same for any ``jobs``).

    The run is deterministic: ``rng`` is accepted for the common experiment signature and unused.
    """
    del rng
    cfg = config or MrclamConfig()
    if not (isinstance(jobs, int) and jobs >= 1):
        raise InputError(f"--jobs must be an integer >= 1, got {jobs!r}")
    todo = tuple(int(r) for r in robots)
    if min(jobs, len(todo)) > 1:
        from loc2d.experiments.mrclam_jobs import run_robots

        out = run_robots(run_robot, dataset, todo, cfg, progress, str(on_error), min(jobs, len(todo)))
    else:
        out = tuple(run_robot(dataset, r, cfg, progress=progress, on_error=on_error) for r in todo)
    if cfg.team:  # second pass (serial): each bank sees its teammates where their first-pass banks put them
        first = out
        teams = [team_objects(first, r) for r in todo]
        out = tuple(
            run_robot(dataset, r, cfg, progress=progress, on_error=on_error, team=tm)
            for r, tm in zip(todo, teams, strict=True)
        )
    lm = load_dataset(dataset, on_error=on_error).landmarks.positions
    return MrclamResult(str(dataset), out, lm, cfg.smoother.estimate_camera_offset)
