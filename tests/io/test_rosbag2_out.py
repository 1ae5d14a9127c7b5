"""ROS 2 bags out: CDR bytes, stamps, covariance layout, and the bag of a localization / MRCLAM run read
back with rosbags and the mcap package."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from loc2d.cli import main
from loc2d.errors import InputError
from loc2d.experiments.logs import LocalizationRun
from loc2d.geometry.poses import compose_poses
from loc2d.io import rosbag2_out_cdr as cdr
from loc2d.io.linemaps import load_line_map
from loc2d.io.records import LaserRecord
from loc2d.io.rosbag2_out import LocalizationBag, Rosbag2Config, status_level
from loc2d.io.rosbag2_out_msgs import (
    POSE_SLOTS,
    RosMessages,
    covariance_6x6,
    ellipse_points,
    pose7_array,
    ros_time,
    ros_times,
    yaw_quaternion,
)
from loc2d.io.scanlog import LogSource, open_scan_log
from loc2d.io.tum import read_tum
from loc2d.maps.grid import render_line_map

pytest.importorskip("rosbags")

HEAD = "intel/intel-corrected-head.log.gz"
TOPICS = {
    "/scan": "sensor_msgs/msg/LaserScan",
    "/loc2d/pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/loc2d/lines": "visualization_msgs/msg/MarkerArray",
    "/loc2d/status": "diagnostic_msgs/msg/DiagnosticArray",
    "/map": "nav_msgs/msg/OccupancyGrid",
    "/loc2d/path": "nav_msgs/msg/Path",
}


@pytest.fixture(scope="module")
def msgs() -> RosMessages:
    return RosMessages()


# ------------------------------------------------------------------------------------ pieces
@given(st.floats(0.0, 4e9, allow_nan=False))
def test_ros_time_roundtrip_and_vectorised(t: float) -> None:
    sec, nsec = ros_time(t)
    assert 0 <= nsec < 1_000_000_000
    assert abs(sec + nsec * 1e-9 - t) <= 0.5e-9 + 4 * math.ulp(t)
    vs, vn = ros_times([t, t])
    assert vs.tolist() == [sec, sec]
    assert vn.tolist() == [nsec, nsec]


def test_ros_time_carry_and_bad_stamps() -> None:
    assert ros_time(1.9999999999) == (2, 0)
    assert ros_times([1.9999999999])[0].tolist() == [2]
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(InputError, match="stamp"):
            ros_time(bad)
        with pytest.raises(InputError, match="stamp"):
            ros_times([0.0, bad])


@given(st.floats(-20.0, 20.0, allow_nan=False))
def test_yaw_quaternion(yaw: float) -> None:
    x, y, z, w = yaw_quaternion(yaw)
    assert (x, y) == (0.0, 0.0)
    assert w >= -1e-12
    assert math.isclose(
        math.atan2(2 * w * z, 1 - 2 * z * z), math.remainder(yaw, 2 * math.pi), abs_tol=1e-9
    ) or (abs(abs(math.remainder(yaw, 2 * math.pi)) - math.pi) < 1e-9)
    np.testing.assert_allclose(np.abs(pose7_array([[0, 0, yaw]])[0, 5:]), np.abs([z, w]), atol=1e-12)


def test_covariance_6x6_slots() -> None:
    cov = np.array([[1.0, 2.0, 3.0], [2.0, 5.0, 6.0], [3.0, 6.0, 9.0]])
    c6 = covariance_6x6(cov).reshape(6, 6)
    for i, a in enumerate(POSE_SLOTS):
        for j, b in enumerate(POSE_SLOTS):
            assert c6[a, b] == cov[i, j]
    mask = np.zeros((6, 6), dtype=bool)
    mask[np.ix_(POSE_SLOTS, POSE_SLOTS)] = True
    assert np.all(c6[~mask] == 0.0)
    assert c6[0, 5] == 3.0
    assert c6[5, 1] == 6.0
    with pytest.raises(InputError, match="3x3"):
        covariance_6x6(np.eye(2))


_frames = st.text("abz_/", min_size=0, max_size=9)


@given(
    t=st.floats(0.0, 2e9, allow_nan=False),
    frame=_frames,
    ns=_frames,
    n_seg=st.integers(0, 4),
    seed=st.integers(0, 2**31),
)
def test_cdr_equals_rosbags_serializer(t: float, frame: str, ns: str, n_seg: int, seed: int) -> None:
    m = _MSGS
    rng = np.random.default_rng(seed)
    sec, nsec = ros_time(t)
    pose, cov = rng.normal(size=3), rng.normal(size=(3, 3))
    p7 = pose7_array(pose)[0]
    ref = m.serialize(m.pose_with_covariance(t, frame, pose, cov))
    assert cdr.pose_with_covariance_stamped(sec, nsec, frame, p7, covariance_6x6(cov)) == bytes(ref)
    rows = cdr.pose_with_covariance_rows(
        np.array([sec, sec + 1]),
        np.array([nsec, 0]),
        frame,
        np.stack([p7, p7]),
        np.stack([covariance_6x6(cov)] * 2),
    )
    assert rows[0].tobytes() == bytes(ref)
    assert rows[1].tobytes() == cdr.pose_with_covariance_stamped(sec + 1, 0, frame, p7, covariance_6x6(cov))
    other = rng.normal(size=3)
    ref = m.serialize(m.tf([m.transform(t, frame, ns, pose), m.transform(t, ns, "b", other)]))
    mine = cdr.tf_message([(sec, nsec, frame, ns, p7), (sec, nsec, ns, "b", pose7_array(other)[0])])
    assert mine == bytes(ref)
    tf_rows = cdr.tf_message_rows(
        np.array([sec]), np.array([nsec]), [(frame, ns, p7[None]), (ns, "b", pose7_array(other))]
    )
    assert tf_rows[0].tobytes() == bytes(ref)
    angles = np.linspace(-1.5, 1.5, 7 + n_seg)
    ranges = rng.uniform(0.1, 10.0, angles.size)
    ranges[0] = 10.0  # a no-return beam
    ref = m.serialize(m.laser_scan(t, frame, ranges, angles, 10.0))
    fields = np.array([angles[0], angles[-1], (angles[-1] - angles[0]) / (angles.size - 1), 0, 0, 0, 10.0])
    assert cdr.laser_scan(sec, nsec, frame, fields, np.where(ranges >= 10.0, np.inf, ranges)) == bytes(ref)
    pts = rng.normal(size=(2 * n_seg, 2))
    color = (0.1, 0.8, 0.2, 1.0)
    ref = m.serialize(
        m.marker_array([m.marker(t, frame, ns=ns, id=7, kind="LINE_LIST", points=pts, scale=(0.05, 0, 0),
                                 color=color, delete=n_seg == 0)])
    )  # fmt: skip
    assert cdr.line_list_marker_array(
        sec, nsec, frame, ns, 7, pts, (0.05, 0, 0), color, delete=n_seg == 0
    ) == bytes(ref)
    values = {f"k{i}{ns}": f"{rng.normal():.{i}f}" for i in range(n_seg + 1)}
    ref = m.serialize(m.diagnostics(t, ns, 2, frame, values))
    assert cdr.diagnostic_array(sec, nsec, ns, 2, frame, values) == bytes(ref)


_MSGS = RosMessages()


def test_status_levels() -> None:
    assert [status_level(s) for s in ("tracking", "degraded", "ambiguous", "initializing", "lost")] == [
        0,
        1,
        1,
        1,
        2,
    ]


def test_config_validation(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="--rosbag2-storage"):
        Rosbag2Config(storage="zip")
    with pytest.raises(InputError, match="grid_resolution"):
        Rosbag2Config(grid_resolution=0.0)
    with pytest.raises(InputError, match="version"):
        Rosbag2Config(version=5)


@given(
    c=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    a=st.floats(0.01, 3.0),
    b=st.floats(0.0, 3.0),
    rot=st.floats(-3.2, 3.2),
)
def test_ellipse_points_lie_on_the_ellipse(c: tuple[float, float], a: float, b: float, rot: float) -> None:
    r = np.array([[math.cos(rot), -math.sin(rot)], [math.sin(rot), math.cos(rot)]])
    shape = r @ np.diag([a * a, b * b]) @ r.T
    pts = ellipse_points(c, shape, n=24)
    assert pts.shape == (25, 2)
    np.testing.assert_array_equal(pts[0], pts[-1])
    d = pts - np.asarray(c)
    if b > 1e-3:
        q = np.einsum("ki,ij,kj->k", d, np.linalg.inv(shape), d)
        np.testing.assert_allclose(q, 1.0, rtol=1e-6)
    else:  # a flat set: the points stay on its segment
        assert np.all(np.abs(d @ r[:, 1]) <= b + 1e-7 * a)  # (round-off in the zero eigenvalue)
    assert np.max(np.linalg.norm(d, axis=1)) <= max(a, b) * (1 + 1e-9)


# ------------------------------------------------------------------------------ reading back
def read_bag(path: Path) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, Any]]:
    """Every message of a bag by topic, as (bag time [ns], message), and the connections by topic."""
    from rosbags.rosbag2 import Reader

    out: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with Reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
        for conn, t, raw in reader.messages():
            out[conn.topic].append((t, _MSGS.typestore.deserialize_cdr(raw, conn.msgtype)))
    return out, conns


def stamp_of(header: Any) -> float:
    return float(header.stamp.sec + header.stamp.nanosec * 1e-9)


def yaw_of(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def planar(position: Any, q: Any) -> np.ndarray:
    return np.array([position.x, position.y, yaw_of(q)])


@pytest.fixture(scope="module")
def head_map(test_data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("map") / "head_map.json"
    rc = main(["map", "build", "--log", str(test_data_dir / HEAD), "--out", str(out), "--min-support", "2",
               "--no-progress"])  # fmt: skip
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def localized(head_map: Path, test_data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("loc")
    rc = main(["localize", "--log", str(test_data_dir / HEAD), "--map", str(head_map), "--out", str(out),
               "--rosbag2", str(out / "bag"), "--no-progress", "--start-mode", "odometry"])  # fmt: skip
    assert rc == 0
    return out


def test_cli_bag_topics_counts_and_stamps(localized: Path) -> None:
    msgs, conns = read_bag(localized / "bag")
    assert {t: c.msgtype for t, c in conns.items()} == TOPICS
    stamps, poses = read_tum(localized / "trajectory.tum")  # the scans with a pose
    n = len(stamps)
    rows = (localized / "status.csv").read_text().splitlines()[1:]  # every scan
    scan_stamps = np.array([float(r.split(",")[0]) for r in rows])
    assert len(rows) == 16
    assert 0 < n <= 16
    for topic in ("/loc2d/pose", "/tf"):
        assert len(msgs[topic]) == n, topic
    for topic in ("/scan", "/loc2d/lines", "/loc2d/status"):
        assert len(msgs[topic]) == len(rows), topic
    for topic in ("/map", "/loc2d/path", "/tf_static"):
        assert len(msgs[topic]) == 1, topic
    for topic, want in (("/loc2d/pose", stamps), ("/scan", scan_stamps), ("/loc2d/status", scan_stamps)):
        got = sorted(stamp_of(m.header) for _, m in msgs[topic])
        np.testing.assert_allclose(got, np.sort(want), rtol=0, atol=1e-6)
        assert all(t == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for t, m in msgs[topic])
    assert {m.header.frame_id for _, m in msgs["/loc2d/pose"]} == {"map"}
    assert {m.header.frame_id for _, m in msgs["/scan"]} == {"base_laser"}
    got = sorted(
        (stamp_of(m.header), planar(m.pose.pose.position, m.pose.pose.orientation))
        for _, m in msgs["/loc2d/pose"]
    )
    np.testing.assert_allclose(np.array([p for _, p in got]), poses, atol=1e-9)
    ((_, path),) = msgs["/loc2d/path"]
    assert path.header.frame_id == "map"
    assert len(path.poses) == n
    np.testing.assert_allclose([stamp_of(p.header) for p in path.poses], stamps, atol=1e-6)
    np.testing.assert_allclose(
        [planar(p.pose.position, p.pose.orientation) for p in path.poses], poses, atol=1e-9
    )
    durability = {t: [q.durability.name for q in c.ext.offered_qos_profiles] for t, c in conns.items()}
    assert durability["/map"] == ["TRANSIENT_LOCAL"]
    assert durability["/tf_static"] == ["TRANSIENT_LOCAL"]
    assert durability["/loc2d/pose"] == []


def test_cli_bag_tf_composes_to_the_pose(localized: Path) -> None:
    msgs, _ = read_bag(localized / "bag")
    odo_t, odo = read_tum(localized / "odometry.tum")
    by_stamp = {round(stamp_of(m.header), 6): m for _, m in msgs["/loc2d/pose"]}
    for _, tf in msgs["/tf"]:
        a, b = tf.transforms
        assert (a.header.frame_id, a.child_frame_id) == ("map", "odom")
        assert (b.header.frame_id, b.child_frame_id) == ("odom", "base_link")
        t = round(stamp_of(a.header), 6)
        assert t == round(stamp_of(b.header), 6)
        map_odom = planar(a.transform.translation, a.transform.rotation)
        odom_base = planar(b.transform.translation, b.transform.rotation)
        k = int(np.argmin(np.abs(odo_t - t)))
        np.testing.assert_allclose(odom_base, odo[k], atol=1e-9)
        pose = by_stamp[t].pose.pose
        np.testing.assert_allclose(
            compose_poses(map_odom, odom_base)[:2], [pose.position.x, pose.position.y], atol=1e-9
        )
        assert math.isclose(
            math.remainder(compose_poses(map_odom, odom_base)[2] - yaw_of(pose.orientation), 2 * math.pi),
            0.0,
            abs_tol=1e-9,
        )
    ((_, static),) = msgs["/tf_static"]
    (laser,) = static.transforms
    assert (laser.header.frame_id, laser.child_frame_id) == ("base_link", "base_laser")


def test_cli_bag_status_equals_status_csv(localized: Path) -> None:
    msgs, _ = read_bag(localized / "bag")
    rows = [r.split(",") for r in (localized / "status.csv").read_text().splitlines()[1:]]
    got = sorted(msgs["/loc2d/status"], key=lambda tm: tm[0])
    assert len(got) == len(rows)
    for (_, arr), row in zip(got, rows, strict=True):
        (s,) = arr.status
        assert s.message == row[1]
        assert s.level == status_level(row[1])
        kv = {v.key: v.value for v in s.values}
        keys = ("sigma_xy_m", "sigma_heading_deg", "protection_m", "matched", "explained")
        assert kv == dict(zip(keys, row[5:10], strict=True))
        assert abs(stamp_of(arr.header) - float(row[0])) < 1e-6


def test_cli_bag_map_grid_is_ros_ordered(localized: Path, head_map: Path) -> None:
    msgs, _ = read_bag(localized / "bag")
    ((_, grid_msg),) = msgs["/map"]
    lm = load_line_map(head_map)
    grid = render_line_map(lm, 0.05, margin=1.0)
    info = grid_msg.info
    assert grid_msg.header.frame_id == "map"
    assert math.isclose(info.resolution, 0.05, rel_tol=1e-6)
    assert (info.height, info.width) == grid.shape
    np.testing.assert_allclose([info.origin.position.x, info.origin.position.y], grid.origin[:2], atol=1e-9)
    assert info.origin.orientation.w == 1.0
    data = np.asarray(grid_msg.data)
    assert data.shape == (info.width * info.height,)
    assert set(np.unique(data)) <= {0, 100}
    # ROS order, independently of loc2d.maps.grid: cell (row, col) of world (x, y) is data[row * width + col]
    mid = lm.segments.mean(axis=1)  # (the message's resolution is float32: use the configured 5 cm)
    col = np.floor((mid[:, 0] - info.origin.position.x) / 0.05).astype(int)
    row = np.floor((mid[:, 1] - info.origin.position.y) / 0.05).astype(int)
    assert np.all(data[row * info.width + col] == 100)
    assert np.count_nonzero(data == 100) < 0.2 * data.size


def test_cli_bag_matched_lines_are_map_segments(localized: Path, head_map: Path) -> None:
    msgs, _ = read_bag(localized / "bag")
    lm = load_line_map(head_map)
    segs = {tuple(np.round(s.reshape(-1), 9)) for s in lm.segments}
    matched = {
        round(stamp_of(a.header), 6): int(a.status[0].values[3].value) for _, a in msgs["/loc2d/status"]
    }
    for _, arr in msgs["/loc2d/lines"]:
        (mk,) = arr.markers
        assert mk.header.frame_id == "map"
        assert mk.ns == "matched"
        assert mk.type == 5
        pts = np.array([[p.x, p.y] for p in mk.points]).reshape(-1, 4)
        assert (mk.action == 2) == (len(pts) == 0)
        assert 0 < len(pts) <= matched[round(stamp_of(mk.header), 6)] or mk.action == 2
        for p in pts:
            assert tuple(np.round(p, 9)) in segs


def test_cli_bag_opens_with_mcap_reader(localized: Path) -> None:
    mcap_reader = pytest.importorskip("mcap.reader")
    (file,) = (localized / "bag").glob("*.mcap")
    counts: dict[str, int] = defaultdict(int)
    with file.open("rb") as fh:
        reader = mcap_reader.make_reader(fh)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert schemas == TOPICS
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        last = -1
        for _, channel, message in reader.iter_messages(log_time_order=True):
            counts[channel.topic] += 1
            assert message.log_time >= last
            last = message.log_time
    assert counts["/scan"] == counts["/loc2d/status"] == 16
    assert counts["/loc2d/pose"] == len(read_tum(localized / "trajectory.tum")[0])
    assert summary.statistics.message_count == sum(counts.values())


def test_cli_sqlite3_storage(head_map: Path, test_data_dir: Path, tmp_path: Path) -> None:
    rc = main(["localize", "--log", str(test_data_dir / HEAD), "--map", str(head_map), "--out", str(tmp_path),
               "--rosbag2", str(tmp_path / "bag"), "--rosbag2-storage", "sqlite3", "--max-scans", "5",
               "--no-progress", "--start-mode", "odometry"])  # fmt: skip
    assert rc == 0
    assert [p.suffix for p in sorted((tmp_path / "bag").iterdir())] == [".db3", ".yaml"]
    msgs, _ = read_bag(tmp_path / "bag")
    assert len(msgs["/scan"]) == len(msgs["/loc2d/status"]) == 5
    assert len(msgs["/loc2d/pose"]) == len(read_tum(tmp_path / "trajectory.tum")[0])


def test_cli_mcl_bag_equals_its_outputs(head_map: Path, test_data_dir: Path, tmp_path: Path) -> None:
    """``--method mcl`` writes the same bag as the line method: a pose per posed scan, status per scan."""
    with open_scan_log(test_data_dir / HEAD) as stream:
        x0 = next(iter(stream)).pose_sensor
    assert x0 is not None
    pose = f"{x0[0]},{x0[1]},{math.degrees(x0[2])}"
    rc = main(["localize", "--log", str(test_data_dir / HEAD), "--map", str(head_map), "--out", str(tmp_path),
               "--method", "mcl", "--initial-pose", pose, "--rosbag2", str(tmp_path / "bag"),
               "--no-progress"])  # fmt: skip
    assert rc == 0
    msgs, conns = read_bag(tmp_path / "bag")
    assert {t: c.msgtype for t, c in conns.items()} == TOPICS
    stamps, poses = read_tum(tmp_path / "trajectory.tum")
    rows = (tmp_path / "status.csv").read_text().splitlines()[1:]
    assert len(msgs["/scan"]) == len(msgs["/loc2d/status"]) == len(rows) == 16
    got = sorted(
        (stamp_of(m.header), planar(m.pose.pose.position, m.pose.pose.orientation))
        for _, m in msgs["/loc2d/pose"]
    )
    np.testing.assert_allclose([t for t, _ in got], stamps, atol=1e-6)
    np.testing.assert_allclose(np.array([p for _, p in got]), poses, atol=1e-9)
    levels = [m.status[0].message for _, m in msgs["/loc2d/status"]]
    assert sorted(levels) == sorted(r.split(",")[1] for r in rows)


# ----------------------------------------------------------------------- writer API, atomicity
def _run(n: int, match_ids: list[list[int]]) -> LocalizationRun:
    stamps = 100.0 + 0.5 * np.arange(n)
    poses = np.column_stack([np.linspace(0, 1, n), np.zeros(n), np.linspace(0, 3, n)])
    odo = poses + np.array([0.3, -0.2, 0.1])
    covs = np.tile(np.diag([1e-4, 4e-4, 1e-3]), (n, 1, 1))
    covs[:, 0, 2] = covs[:, 2, 0] = 2e-5
    ids = np.array([i for m in match_ids for i in m], dtype=np.intp)
    off = np.r_[0, np.cumsum([len(m) for m in match_ids])]
    n_lines = np.array([len(m) for m in match_ids])
    n_match = np.array([sum(i >= 0 for i in m) for m in match_ids])
    return LocalizationRun(stamps, poses, covs, odo, n_lines, n_match, np.zeros(n), 0.0, match_ids=ids,
                           match_offsets=off)  # fmt: skip


def test_writer_api_lines_covariance_and_observer(
    head_map: Path, test_data_dir: Path, tmp_path: Path
) -> None:
    lm = load_line_map(head_map)
    run = _run(3, [[0, -1, 2, 2], [], [-1]])
    seen: list[LaserRecord] = []
    with LocalizationBag(tmp_path / "b") as bag:
        source = bag.observe(LogSource(str(test_data_dir / HEAD), max_scans=3))
        with source.open() as stream:
            for rec in stream:
                seen.append(rec)
        bag.write_run(
            run, lm, status=["initializing", "tracking", "lost"], protection=np.array([1.0, 2.0, 3.0])
        )
    assert len(seen) == 3
    assert bag.summary.counts["/scan"] == 3
    assert bag.summary.size_bytes == sum(f.stat().st_size for f in (tmp_path / "b").iterdir())
    assert bag.summary.seconds > 0
    msgs, _ = read_bag(tmp_path / "b")
    scans = [m for _, m in msgs["/scan"]]
    np.testing.assert_allclose([stamp_of(s.header) for s in scans], [r.stamp for r in seen], atol=1e-6)
    r0 = seen[0]
    np.testing.assert_allclose(
        np.asarray(scans[0].ranges), np.where(r0.no_return, np.inf, r0.ranges), rtol=1e-6
    )
    assert math.isclose(scans[0].angle_min, r0.angles[0], abs_tol=1e-6)
    assert math.isclose(scans[0].angle_increment, np.mean(np.diff(r0.angles)), abs_tol=1e-6)
    lines = [m.markers[0] for _, m in sorted(msgs["/loc2d/lines"], key=lambda tm: tm[0])]
    pts = np.array([[p.x, p.y] for p in lines[0].points]).reshape(-1, 2, 2)
    np.testing.assert_allclose(pts, lm.segments[[0, 2]], atol=1e-12)  # unique, unmatched dropped
    assert [mk.action for mk in lines] == [0, 2, 2]
    poses = sorted(msgs["/loc2d/pose"], key=lambda tm: tm[0])
    for k, (_, m) in enumerate(poses):
        c6 = np.asarray(m.pose.covariance).reshape(6, 6)
        np.testing.assert_array_equal(c6[np.ix_(POSE_SLOTS, POSE_SLOTS)], run.covs[k])
        assert c6[0, 5] == 2e-5
        assert np.count_nonzero(c6) == 5
    status = [m.status[0] for _, m in sorted(msgs["/loc2d/status"], key=lambda tm: tm[0])]
    assert [s.message for s in status] == ["initializing", "tracking", "lost"]
    assert [s.level for s in status] == [1, 0, 2]
    assert [s.values[2].value for s in status] == ["1.000000", "2.000000", "3.000000"]


def test_writer_is_atomic_and_guards_the_target(head_map: Path, tmp_path: Path) -> None:
    lm = load_line_map(head_map)
    target = tmp_path / "bag"

    def fail() -> None:
        with LocalizationBag(target) as bag:
            bag.write_run(_run(2, [[0], [1]]), lm)
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        fail()
    assert list(tmp_path.iterdir()) == []  # nothing left: no bag, no temporary folder
    with LocalizationBag(target) as bag:
        bag.write_run(_run(2, [[0], [1]]), lm)
    with LocalizationBag(target) as bag:  # an existing bag is replaced
        bag.write_run(_run(4, [[0], [1], [], [0]]), lm)
    msgs, _ = read_bag(target)
    assert len(msgs["/loc2d/pose"]) == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(InputError, match="not a ROS 2 bag folder"), LocalizationBag(other):
        pass
    assert (other / "keep.txt").read_text() == "mine"
    with pytest.raises(InputError, match="no scans"), LocalizationBag(tmp_path / "empty") as bag:
        bag.write_run(_run(0, []), lm)
    assert not (tmp_path / "empty").exists()


def test_mrclam_cli_bag(test_data_dir: Path, tmp_path: Path) -> None:
    rc = main(["mrclam", str(test_data_dir / "mrclam"), "--robot", "1", "--estimator", "both",
               "--mrclam-init", "groundtruth", "--out", str(tmp_path), "--rosbag2", str(tmp_path / "bag"),
               "--no-progress"])  # fmt: skip
    assert rc == 0
    msgs, conns = read_bag(tmp_path / "bag")
    tums = sorted(tmp_path.glob("robot1_*.tum"))
    assert len(tums) == 2
    for tum in tums:
        stem = tum.stem.removeprefix("robot1_")
        stamps, poses = read_tum(tum)
        got = sorted(msgs[f"/robot1/{stem}/pose"], key=lambda tm: tm[0])
        assert len(got) == len(stamps) > 0
        assert conns[f"/robot1/{stem}/pose"].msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped"
        np.testing.assert_allclose([stamp_of(m.header) for _, m in got], stamps, atol=1e-6)
        np.testing.assert_allclose([planar(m.pose.pose.position, m.pose.pose.orientation) for _, m in got],
                                   poses, atol=1e-9)  # fmt: skip
        assert len(msgs[f"/robot1/{stem}/path"]) == 1
        c6 = np.array([np.asarray(m.pose.covariance).reshape(6, 6) for _, m in got])
        if stem == "ekf_bank":  # the bank's covariance in the x, y, heading slots
            assert np.all(c6[:, 0, 0] > 0)
            assert np.all(c6[:, 5, 5] > 0)
            assert np.all(c6[:, 2, 2] == 0)
        else:
            assert np.all(c6 == 0)
        sets = sorted(msgs.get(f"/robot1/{stem}/set", []), key=lambda tm: tm[0])
        if stem == "set_membership":  # one bounding-set ellipse per pose, closed, around the estimate
            assert len(sets) == len(got)
            for (_, arr), (_, pm) in zip(sets, got, strict=True):
                (mk,) = arr.markers
                ring = np.array([[p.x, p.y] for p in mk.points])
                assert mk.type == 4
                np.testing.assert_allclose(ring[0], ring[-1], atol=1e-12)
                centre = [pm.pose.pose.position.x, pm.pose.pose.position.y]
                np.testing.assert_allclose(ring[:-1].mean(axis=0), centre, atol=1e-9)
        else:
            assert sets == []
    ((_, lm),) = msgs["/landmarks"]
    (mk,) = lm.markers
    assert mk.type == 7
    assert len(mk.points) == 15


def test_mcap_chunks_compressed_or_not(head_map: Path, tmp_path: Path) -> None:
    mcap_reader = pytest.importorskip("mcap.reader")
    lm = load_line_map(head_map)
    run = _run(40, [[0, 1]] * 40)
    contents = []
    for compress in (True, False):
        out = tmp_path / f"bag_{compress}"
        with LocalizationBag(out, Rosbag2Config(compress=compress)) as bag:
            bag.write_run(run, lm)
        (file,) = out.glob("*.mcap")
        with file.open("rb") as fh:
            summary = mcap_reader.make_reader(fh).get_summary()
        assert {c.compression for c in summary.chunk_indexes} == ({"zstd"} if compress else {""})
        msgs, _ = read_bag(out)
        contents.append({t: [(s, repr(m)) for s, m in v] for t, v in msgs.items()})
    assert contents[0] == contents[1]
