"""MRCLAM pipeline pieces: dead reckoning from (v, ω), increment bounds, the window initialiser."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.experiments.mrclam import (
    MrclamConfig,
    dead_reckoning,
    increment_bounds,
    initialize_window,
    odometry_at,
    spin_time,
    turned_and_travelled,
)
from loc2d.geometry.angles import wrap_angle
from loc2d.geometry.poses import compose_poses, relative_pose


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(-1.0, 1.0), st.integers(2, 200))
def test_dead_reckoning_constant_velocity_is_an_arc(v: float, w: float, n: int) -> None:
    t = np.linspace(0.0, 4.0, n)
    vel = np.tile([v, w], (n, 1))
    p = dead_reckoning(t, vel)
    T = 4.0
    if abs(w) > 1e-9:
        ref = np.array([v / w * math.sin(w * T), v / w * (1 - math.cos(w * T)), w * T])
    else:
        ref = np.array([v * T, 0.0, 0.0])
    np.testing.assert_allclose(p[-1], ref, atol=1e-7)
    # between stamps: the arc continued from the last row
    q = odometry_at(t, vel, p, np.array([T / 3]))
    a = T / 3
    ref_a = (
        np.array([v / w * math.sin(w * a), v / w * (1 - math.cos(w * a)), w * a])
        if abs(w) > 1e-9
        else np.array([v * a, 0.0, 0.0])
    )
    np.testing.assert_allclose(q[0], ref_a, atol=1e-7)


def test_turn_distance_and_bounds() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    vel = np.array([[0.2, 0.5], [0.2, -0.5], [0.0, 0.0], [0.0, 0.0]])
    turn, dist = turned_and_travelled(t, vel, np.array([0.0, 1.0, 2.0, 2.5]))
    np.testing.assert_allclose(turn, [0.0, 0.5, 1.0, 1.0])  # back and forth: 1 rad turned, 0 net
    np.testing.assert_allclose(dist, [0.0, 0.2, 0.4, 0.4])
    cfg = MrclamConfig()
    b = increment_bounds(np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.array([0.0, 0.0]), cfg)
    assert b[0, 0] == pytest.approx(cfg.bound_trans_floor)
    assert b[1, 2] == pytest.approx(cfg.bound_rot_per_rad + cfg.bound_rot_per_m + cfg.bound_rot_floor)
    with pytest.raises(InputError):
        MrclamConfig(estimators=("pf",))
    with pytest.raises(InputError, match="association"):
        MrclamConfig(association="vicon")
    with pytest.raises(InputError, match="snapshot"):
        MrclamConfig(estimators=("snapshot",))
    with pytest.raises(InputError, match="camera_offset"):
        MrclamConfig(camera_offset=(0.1, math.nan))


def test_window_initialiser_recovers_pose() -> None:
    rng = np.random.default_rng(3)
    landmarks = np.array([[0.0, 0.0], [6.0, 0.5], [5.5, 5.0], [0.5, 6.0], [3.0, 7.5], [-1.0, 3.0]])
    start = np.array([2.5, 2.0, 0.4])
    # the robot drives an arc and turns, seeing every landmark inside ±34° at each frame
    rel = []
    for k in range(40):
        rel.append(np.array([0.05 * k, 0.0, 0.0]) if k < 20 else np.array([1.0, 0.0, 0.15 * (k - 19)]))
    rel_a = np.array(rel)
    bearings, stamps, rels = [], [], []
    for k, r in enumerate(rel_a):
        pose = compose_poses(start, r)
        b = wrap_angle(np.arctan2(landmarks[:, 1] - pose[1], landmarks[:, 0] - pose[0]) - pose[2])
        for bb in b[np.abs(b) < math.radians(34)]:
            bearings.append(bb + rng.normal(0, 0.003))
            stamps.append(0.25 * k)
            rels.append(r)
    cfg = MrclamConfig(init_grid=0.25, init_heading_step=math.radians(5), init_tolerance=0.02)
    area = np.array([[-1.0, -1.0], [6.0, 7.5]])
    got = initialize_window(np.array(bearings), np.array(stamps), np.array(rels), landmarks, cfg, area)
    assert got is not None
    pose, votes = got
    assert votes >= 0.8 * len(bearings)
    assert np.hypot(*(pose[:2] - start[:2])) < 0.1
    assert abs(wrap_angle(pose[2] - start[2])) < math.radians(2)
    # two bearings are not enough
    assert (
        initialize_window(
            np.array(bearings[:2]), np.array(stamps[:2]), np.array(rels[:2]), landmarks, cfg, area
        )
        is None
    )


def test_mrclam_dead_reckoning_against_vicon(datasets_dir: Path) -> None:
    from loc2d.io.mrclam import load_dataset, load_robot
    from loc2d.io.records import interpolate_poses

    folder = datasets_dir / "mrclam_dataset7"
    ds = load_dataset(folder)
    rob = load_robot(folder, 1, ds.barcodes)
    dr = dead_reckoning(rob.odometry_stamps, rob.odometry)
    t = rob.odometry_stamps[0] + np.arange(0.0, 60.0, 2.0)
    odo = odometry_at(rob.odometry_stamps, rob.odometry, dr, t)
    gt = interpolate_poses(rob.groundtruth_stamps, rob.groundtruth, t)
    # 2-second increments of the commanded-velocity odometry against Vicon: a few cm
    a = relative_pose(gt[:-1], gt[1:])
    b = relative_pose(odo[:-1], odo[1:])
    assert np.median(np.hypot(*(a[:, :2] - b[:, :2]).T)) < 0.05


def test_cluster_landmarks_groups_close_ones() -> None:
    from loc2d.experiments.mrclam import cluster_landmarks

    pos = np.array([[0.0, 0.0], [0.2, 0.0], [5.0, 5.0], [5.0, 5.25], [9.0, 0.0]])
    cent, rad, member = cluster_landmarks(pos, 0.3)
    assert member.tolist() == [0, 0, 1, 1, 2]
    np.testing.assert_allclose(cent, [[0.1, 0.0], [5.0, 5.125], [9.0, 0.0]])
    np.testing.assert_allclose(rad, [0.1, 0.125, 0.0])
    cent0, rad0, member0 = cluster_landmarks(pos, 0.0)
    assert np.all(rad0 == 0.0)
    assert member0.tolist() == [0, 1, 2, 3, 4]
    np.testing.assert_allclose(cent0, pos)


def test_mrclam_tracking_from_vicon_runs_and_scores(datasets_dir: Path) -> None:
    """Robot 2, tracking only (labelled Vicon start): every event is scored, the EKF bank and the
    set-membership tracker stay near Vicon (0.12 m / 0.14 m median measured at the time of writing;
    0.4 m ceiling), the offline smoother started from the bank's trajectory improves on it (0.084 m
    measured) and the association is scored against the barcodes."""
    from loc2d.experiments.mrclam import run_robot

    cfg = MrclamConfig(init="groundtruth", reinit=False)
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
    from loc2d.experiments.mrclam import run_robot
    from loc2d.io.mrclam import load_dataset, load_robot
    from loc2d.io.records import interpolate_poses

    folder = datasets_dir / "mrclam_dataset7"
    cfg = MrclamConfig(
        init="groundtruth", reinit=False, association="barcodes", estimators=("ekf", "smoother")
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
    cal = run_robot(folder, 4, replace(cfg, estimators=("smoother",), estimate_camera_offset=True))
    (sc,) = cal.estimators
    assert sc.camera_offset is not None
    assert 0.04 < sc.camera_offset[0] < 0.14
    assert sc.summary()["position_median_m"] < 0.10
    assert sc.summary()["camera_offset_m"] == list(sc.camera_offset)


def test_mrclam_snapshot_baseline_robot2(datasets_dir: Path) -> None:
    """The per-frame N-bearing solve with the barcodes (no tracking) on robot 2: only ~10 % of the
    frames hold ≥ 3 distinct landmarks, and those are often one tight group, so the solve is poor.
    Measured: 203 frames, median 0.231 m, p90 1.70 m (all robots: medians 0.15–0.38 m, p90 1.6–3.9 m),
    not the median ≈ 0.10 m and p90 ≈ 0.9 m the issue quotes for such a solve."""
    from loc2d.experiments.mrclam import run_robot

    cfg = MrclamConfig(init="groundtruth", reinit=False, association="barcodes", estimators=("snapshot",))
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
    from loc2d.experiments.mrclam import run_robot

    base = MrclamConfig(init="groundtruth", association="barcodes", estimators=("ekf",))
    off = run_robot(datasets_dir / "mrclam_dataset7", 5, replace(base, reinit=False)).estimators[0].summary()
    on = run_robot(datasets_dir / "mrclam_dataset7", 5, base).estimators[0].summary()
    assert off["position_p90_m"] > 2.0
    assert on["position_p90_m"] < 0.5
    assert on["position_median_m"] < off["position_median_m"]
    assert 1 <= on["n_reinit"] <= 10


def test_mrclam_known_camera_offset_robot4(datasets_dir: Path) -> None:
    """The trackers track the camera's pose when its offset is given (here the smoother's
    self-calibration, rounded) and report the robot's: robot 4 with the barcodes, EKF bank median
    0.149 → 0.107 m, p90 0.27 → 0.23 m, 99 % ellipsoid 0.85 → 0.95 (measured)."""
    from loc2d.experiments.mrclam import run_robot

    base = MrclamConfig(init="groundtruth", association="barcodes", estimators=("ekf",))
    plain = run_robot(datasets_dir / "mrclam_dataset7", 4, base).estimators[0].summary()
    off = run_robot(datasets_dir / "mrclam_dataset7", 4, replace(base, camera_offset=(0.08, 0.035)))
    s = off.estimators[0].summary()
    assert s["position_median_m"] < plain["position_median_m"] - 0.02
    assert s["inside_fraction"] > plain["inside_fraction"]


def test_odometry_delay_shifts_the_dead_reckoning() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    vel = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    p0 = odometry_at(t, vel, dead_reckoning(t, vel), np.array([0.5, 1.2]))
    p1 = odometry_at(t + 0.2, vel, dead_reckoning(t + 0.2, vel), np.array([0.5, 1.2]))
    np.testing.assert_allclose(p0[:, 0], [0.5, 1.0])
    np.testing.assert_allclose(p1[:, 0], [0.3, 1.0])


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5),
    st.floats(-1.5, 1.5), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3),
)  # fmt: skip
def test_camera_increments_move_the_camera_pose(
    x: float, y: float, th: float, ux: float, uy: float, uth: float, ox: float, oy: float
) -> None:
    from loc2d.experiments.mrclam import _from_camera, _to_camera, camera_increments

    off = np.array([ox, oy])
    p = np.array([[x, y, th]])
    u = np.array([[ux, uy, uth]])
    q = np.diag([0.01, 0.02, 0.03])[None]
    b = np.array([[0.1, 0.2, 0.3]])
    u_c, q_c, b_c = camera_increments(u, q, b, off)
    # the camera pose moves by u_c exactly when the robot moves by u
    after = compose_poses(p, u)
    np.testing.assert_allclose(compose_poses(_to_camera(p, off), u_c)[0, :2], _to_camera(after, off)[0, :2],
                               atol=1e-12)  # fmt: skip
    assert float(wrap_angle(u_c[0, 2] - uth)) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(_from_camera(_to_camera(p, off), off), p, atol=1e-12)
    # covariance J Q Jᵀ with J by central differences; box bounds contain the linearised error box
    eps = 1e-6
    jac = np.zeros((3, 3))
    for i in range(3):
        d = np.zeros((1, 3))
        d[0, i] = eps
        hi, lo = camera_increments(u + d, q, b, off)[0], camera_increments(u - d, q, b, off)[0]
        jac[:, i] = (hi - lo)[0] / (2 * eps)
    np.testing.assert_allclose(q_c[0], jac @ q[0] @ jac.T, atol=1e-8)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * b[0]
    assert np.all(np.abs(corners @ jac.T) <= b_c[0] + 1e-9)


def test_spin_time_counts_turning_on_the_spot_only() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    # driving and turning, turning on the spot, standing still, turning on the spot slowly forward
    vel = np.array([[0.2, 0.5], [0.0, 0.4], [0.0, 0.0], [0.01, -0.3], [0.0, 0.0]])
    q = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 3.5, 4.0, 9.0])
    np.testing.assert_allclose(spin_time(t, vel, q, 0.02), [0, 0, 0, 0.5, 1, 1, 1.5, 2, 2])
    # a slower spin threshold no longer counts the 0.01 m/s row
    np.testing.assert_allclose(spin_time(t, vel, q, 0.005)[-1], 1.0)
