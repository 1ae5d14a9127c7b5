"""The MRCLAM Dataset 7 runs (`loc2d.experiments.mrclam`): configuration, estimators and scores."""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError, replace
from pathlib import Path

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.bearing_smoother import SmootherConfig
from loc2d.experiments.mrclam import (
    Association,
    BankConfig,
    Estimator,
    InitConfig,
    MrclamConfig,
    ReseedConfig,
    Start,
    run,
    run_robot,
)


def test_mrclam_tracking_from_vicon_runs_and_scores(datasets_dir: Path) -> None:
    """Robot 2, tracking only (labelled Vicon start): every event is scored, the EKF bank and the
    set-membership tracker stay near Vicon (0.12 m / 0.14 m median measured at the time of writing;
    0.4 m ceiling), the offline smoother started from the bank's trajectory improves on it (0.084 m
    measured) and the association is scored against the barcodes."""
    cfg = MrclamConfig(init=InitConfig(start=Start.GROUNDTRUTH), reseed=ReseedConfig(enabled=False))
    res = run_robot(datasets_dir / "mrclam_dataset7", 2, cfg)
    assert res.n_bearings == 4518
    assert res.n_false_bearings == 700
    by = {e.name: e.summary() for e in res.estimators}
    assert set(by) == {"set-membership", "EKF bank", "smoother"}
    assert by["EKF bank"]["n_events"] == res.n_bearings
    assert by["EKF bank"]["position_median_m"] < 0.4
    assert by["set-membership"]["position_median_m"] < 0.4
    assert 0.5 < by["EKF bank"]["group_agreement"] <= 1.0
    assert by["EKF bank"]["association_agreement"] <= by["EKF bank"]["group_agreement"]
    assert 0.0 <= by["set-membership"]["inside_fraction"] <= 1.0
    assert by["smoother"]["n_events"] == res.n_bearings
    assert by["smoother"]["position_median_m"] < by["EKF bank"]["position_median_m"]
    assert 0.5 < by["smoother"]["group_agreement"] <= 1.0
    assert math.isnan(by["smoother"]["inside_fraction"])  # no bounding set or covariance


def test_mrclam_barcode_ceiling_robot4_camera_offset(datasets_dir: Path) -> None:
    """The association ceiling (barcodes given, labelled) on robot 4, Vicon start: nothing but the
    barcoded landmark is ever fused, and even the offline smoother's position sits a systematic
    ~0.1 m ahead of Vicon's along the robot's heading: robot 4's camera is mounted ahead of the point
    Vicon tracks, and bearings locate the camera. Measured: smoother median 0.130 m, body-frame
    offset (+0.088, +0.027) m, median 0.073 m once that offset is removed; EKF bank median 0.149 m."""
    from loc2d.io.mrclam import load_dataset, load_robot
    from loc2d.io.records import interpolate_poses

    folder = datasets_dir / "mrclam_dataset7"
    cfg = MrclamConfig(
        init=InitConfig(start=Start.GROUNDTRUTH),
        reseed=ReseedConfig(enabled=False),
        association=Association.BARCODES,
        estimators=(Estimator.EKF_BANK, Estimator.SMOOTHER),
        calibrate_camera=False,  # the bank with the barcodes (the self-calibrating EKF: see below)
    )
    res = run_robot(folder, 4, cfg)
    by = {e.name: e for e in res.estimators}
    assert set(by) == {"EKF bank [barcodes]", "smoother [barcodes]"}
    for e in res.estimators:
        s = e.summary()
        assert s["association_agreement"] == 1.0
        assert s["robot_bearings_used"] == 0
    sm = by["smoother [barcodes]"]
    assert sm.summary()["position_median_m"] < by["EKF bank [barcodes]"].summary()["position_median_m"]
    rob = load_robot(folder, 4, load_dataset(folder).barcodes)
    ref = interpolate_poses(rob.groundtruth_stamps, rob.groundtruth, sm.stamps)
    d = sm.poses[:, :2] - ref[:, :2]
    c, s_ = np.cos(ref[:, 2]), np.sin(ref[:, 2])
    fwd, lat = c * d[:, 0] + s_ * d[:, 1], -s_ * d[:, 0] + c * d[:, 1]
    assert 0.06 < float(np.median(fwd)) < 0.12
    assert sm.summary()["position_median_m"] > 0.10
    rest = np.hypot(fwd - np.median(fwd), lat - np.median(lat))
    assert float(np.median(rest)) < 0.10
    # self-calibrated (no Vicon): the smoother finds the camera ahead and the bias goes (measured: offset
    # (+0.079, +0.035) m, median 0.087 m, p90 0.138 m)
    cal = run_robot(
        folder,
        4,
        replace(cfg, estimators=(Estimator.SMOOTHER,), smoother=SmootherConfig(estimate_camera_offset=True)),
    )
    (sc,) = cal.estimators
    assert sc.camera_offset is not None
    assert 0.04 < sc.camera_offset[0] < 0.14
    assert sc.summary()["position_median_m"] < 0.10
    assert sc.summary()["camera_offset_m"] == list(sc.camera_offset)


def test_mrclam_snapshot_baseline_robot2(datasets_dir: Path) -> None:
    """The per-frame N-bearing solve with the barcodes (no tracking) on robot 2: only ~10 % of the
    frames hold ≥ 3 distinct landmarks, and those are often one tight group, so the solve is poor.
    Measured: 203 frames, median 0.231 m, p90 1.70 m (all robots: medians 0.15–0.38 m, p90 1.6–3.9 m),
    well above the median ≈ 0.10 m and p90 ≈ 0.9 m once expected of such a solve."""
    cfg = MrclamConfig(
        init=InitConfig(start=Start.GROUNDTRUTH),
        reseed=ReseedConfig(enabled=False),
        association=Association.BARCODES,
        estimators=(Estimator.SNAPSHOT,),
    )
    res = run_robot(datasets_dir / "mrclam_dataset7", 2, cfg)
    (snap,) = res.estimators
    s = snap.summary()
    assert snap.name == "snapshot [barcodes]"
    assert 150 <= s["n_events"] <= 260  # frames solved, of 2,227 frames
    assert s["bearings_used"] == s["n_events"]
    assert 0.15 < s["position_median_m"] < 0.35
    assert s["position_p90_m"] > 0.9


def test_mrclam_identified_relocalization_robot5(datasets_dir: Path) -> None:
    """With the barcodes given, the bank still loses robot 5 at ~710 s (it turns on the spot with
    commanded rates of ±0.1 rad/s while Vicon shows a steady −0.08 rad/s: 57° of heading lost without a
    bearing, then no landmark is predicted in view). Re-seeding from the N-bearing solve of a frame with
    ≥ 3 identified landmarks brings it back. Measured EKF bank: median 0.129 m / p90 4.66 m without,
    0.108 m / 0.258 m with (2 re-seeds)."""
    base = MrclamConfig(
        init=InitConfig(start=Start.GROUNDTRUTH),
        association=Association.BARCODES,
        estimators=(Estimator.EKF_BANK,),
        calibrate_camera=False,  # the bank itself with the barcodes
    )
    off = (
        run_robot(datasets_dir / "mrclam_dataset7", 5, replace(base, reseed=ReseedConfig(enabled=False)))
        .estimators[0]
        .summary()
    )
    on = run_robot(datasets_dir / "mrclam_dataset7", 5, base).estimators[0].summary()
    assert off["position_p90_m"] > 2.0
    assert on["position_p90_m"] < 0.5
    assert on["position_median_m"] < off["position_median_m"]
    assert 1 <= on["n_reinit"] <= 10


def test_mrclam_known_camera_offset_robot4(datasets_dir: Path) -> None:
    """The trackers track the camera's pose when its offset is given (here the smoother's
    self-calibration, rounded) and report the robot's: robot 4 with the barcodes, EKF bank median
    0.149 → 0.107 m, p90 0.27 → 0.23 m, 99 % ellipsoid 0.85 → 0.95 (measured)."""
    base = MrclamConfig(
        init=InitConfig(start=Start.GROUNDTRUTH),
        association=Association.BARCODES,
        estimators=(Estimator.EKF_BANK,),
        calibrate_camera=False,  # the bank itself with the barcodes
    )
    plain = run_robot(datasets_dir / "mrclam_dataset7", 4, base).estimators[0].summary()
    off = run_robot(datasets_dir / "mrclam_dataset7", 4, replace(base, camera_offset=(0.08, 0.035)))
    s = off.estimators[0].summary()
    assert s["position_median_m"] < plain["position_median_m"] - 0.02
    assert s["inside_fraction"] > plain["inside_fraction"]


def test_mrclam_self_calibrating_ekf_robot4(datasets_dir: Path) -> None:
    """With the barcodes and the Vicon start the EKF self-calibrates the camera online: on robot 4 it
    finds the camera ahead of the tracked point (the smoother's offline estimate is (+0.079, +0.035) m)
    and beats the bank's median (measured: 0.149 → 0.108 m, p90 0.270 → 0.199 m) with no offset given."""
    base = MrclamConfig(
        init=InitConfig(start=Start.GROUNDTRUTH),
        association=Association.BARCODES,
        estimators=(Estimator.EKF_BANK,),
    )
    cal = run_robot(datasets_dir / "mrclam_dataset7", 4, base).estimators[0].summary()
    bank = run_robot(datasets_dir / "mrclam_dataset7", 4, replace(base, calibrate_camera=False))
    assert cal["position_median_m"] < bank.estimators[0].summary()["position_median_m"] - 0.02
    assert cal["association_agreement"] == 1.0
    # the calibration is reported: the camera ahead, as the smoother finds it offline; the bank has none
    c = cal["calibration"]
    assert abs(c["camera_x_m"] - 0.079) < 0.03
    assert abs(c["camera_y_m"] - 0.035) < 0.03
    assert 0.0 < c["camera_x_m_sigma"] < 0.05
    assert 0.0 <= c["latency_s"] < 0.1
    assert 0.8 < c["turn_gain"] < 1.1
    assert 0.8 < c["speed_scale"] < 1.1
    assert "calibration" not in bank.estimators[0].summary()


def test_config_rejects_bad_modes_and_values() -> None:
    with pytest.raises(InputError, match="estimator"):
        MrclamConfig(estimators=("pf",))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="association"):
        MrclamConfig(association="vicon")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="snapshot"):
        MrclamConfig(estimators=(Estimator.SNAPSHOT,))
    with pytest.raises(InputError, match="camera_offset"):
        MrclamConfig(camera_offset=(0.1, math.nan))
    with pytest.raises(InputError, match="once"):
        MrclamConfig(smoother=SmootherConfig(camera_offset=(0.1, 0.0)))
    with pytest.raises(InputError, match="init"):
        InitConfig(start="vicon")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="inside_probability"):
        BankConfig(inside_probability=1.0)
    with pytest.raises(InputError, match="reseed"):
        ReseedConfig(interval=0.0)
    # plain strings are accepted and become the enums
    cfg = MrclamConfig(estimators=("ekf",), association="barcodes")  # type: ignore[arg-type]
    assert cfg.estimators == (Estimator.EKF_BANK,)
    assert cfg.association is Association.BARCODES


def test_bank_inside_threshold_is_the_chi2_quantile() -> None:
    """The "inside" ellipsoid of the bank: χ²(3) at 99 % is 11.34 (the value the runs were scored with)."""
    assert BankConfig().inside_threshold == 11.34
    assert BankConfig(inside_probability=0.5).inside_threshold == 2.37


def test_run_on_the_fixture_is_a_result_without_side_effects(
    test_data_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`run` returns a frozen result with a summary and one table; trajectories are sorted by stamp."""
    import os

    cfg = MrclamConfig(init=InitConfig(start=Start.GROUNDTRUTH), estimators=(Estimator.EKF_BANK,))
    before = set(os.listdir(tmp_path))
    monkeypatch.chdir(tmp_path)
    seen: list[int] = []

    def progress(it, *, total=None, desc=""):  # type: ignore[no-untyped-def]
        seen.append(total)
        return it

    res = run(cfg, dataset=test_data_dir / "mrclam", robots=(1,), progress=progress)
    assert set(os.listdir(tmp_path)) == before
    assert seen
    assert seen[0] > 1
    (table,) = res.tables()
    assert len(table.rows) == 1
    assert table.rows[0][:2] == (1, "EKF bank")
    s = res.summary()
    assert s["results"][0]["robot"] == 1
    (est,) = res.robots[0].estimators
    stamps, poses = est.trajectory()
    assert np.all(np.diff(stamps) > 0)
    assert poses.shape == (stamps.size, 3)
    assert est.file_stem() == "ekf_bank"
    with pytest.raises(FrozenInstanceError):
        res.dataset = "x"  # type: ignore[misc]


def test_reseeder_reads_the_bank_associations_from_its_start() -> None:
    """A bank fed from event ``start`` > 0 hands the seed callback its own associations (k − start,);
    the re-seeder indexes them in full event indexing (here: the last 12 identified bearings, all
    explained, so no re-seed; reading them at full indices would run past the bank's array)."""
    from loc2d.estimation.bearing_mht import Hypothesis
    from loc2d.experiments.mrclam_trackers import Events, Reseeder, RobotData

    k_all, start, k = 40, 5, 30
    stamps = np.arange(k_all, dtype=float)
    truth = np.zeros(k_all, dtype=np.intp)
    ev = Events(stamps, np.zeros(k_all), truth)
    z3, z33 = np.zeros((k_all, 3)), np.zeros((k_all, 3, 3))
    lm = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    data = RobotData(2, ev, lm, np.array([[-1.0, -1.0], [2.0, 2.0]]), np.zeros(3, dtype=np.intp), z3, z33, z3,
                     z3, z33, np.zeros(2), stamps, z3, truth)  # fmt: skip
    cfg = MrclamConfig(association=Association.BARCODES)
    reseed = Reseeder(data, cfg, start, last_seed=0.0)
    best = Hypothesis.from_pose([0.5, 0.5, 0.0], np.eye(3) * 1e-4)
    assert reseed(k, best, np.zeros(k - start, dtype=np.intp)) == []
    assert reseed.last_seed == 0.0
