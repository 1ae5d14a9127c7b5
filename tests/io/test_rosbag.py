"""ROS bag reader: tiny ROS 1 / ROS 2 bags written here with the rosbags writers, and the Intel bag."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="rosbags (the 'logs' extra) is not installed")

from rosbags.typesys import Stores, get_typestore

from loc2d.errors import InputError, LogFormatError
from loc2d.io.records import LaserRecord, ReadReport
from loc2d.io.rosbag import bag_topics, odometry_record, open_bag, raw_header
from loc2d.io.scanlog import open_scan_log

N_BEAMS = 11
# stamps with one glitch (scan 3 is stamped late), as in the Intel bag
SCAN_STAMPS = [10.0, 10.2, 10.4, 11.5, 10.8, 11.0, 11.2, 11.4, 11.6, 11.8]


def _msgs(store: Any, ros1: bool) -> tuple[list[tuple[int, Any]], list[tuple[int, Any]]]:
    T = store.types
    Time = T["builtin_interfaces/msg/Time"]

    def header(seq: int, t: float) -> Any:
        stamp = Time(sec=int(t), nanosec=round((t - int(t)) * 1e9))
        if ros1:
            return T["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id="laser")
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id="laser")

    scans = []
    for i, t in enumerate(SCAN_STAMPS):
        ranges = np.full(N_BEAMS, 2.0 + 0.1 * i, dtype=np.float32)
        ranges[1] = np.nan
        ranges[2] = 99.0  # beyond range_max: no return
        n = N_BEAMS - 1 if i == 6 else N_BEAMS  # scan 6 has a wrong beam count
        msg = T["sensor_msgs/msg/LaserScan"](
            header=header(i, t),
            angle_min=-math.pi / 2,
            angle_max=math.pi / 2,
            angle_increment=math.pi / (N_BEAMS - 1),
            time_increment=0.0,
            scan_time=0.0,
            range_min=0.1,
            range_max=80.0,
            ranges=ranges[:n] if n != N_BEAMS else ranges,
            intensities=np.zeros(0, dtype=np.float32),
        )
        if i == 6:
            msg = T["sensor_msgs/msg/LaserScan"](
                header=msg.header, angle_min=msg.angle_min, angle_max=msg.angle_max,
                angle_increment=msg.angle_increment / 2, time_increment=0.0, scan_time=0.0,
                range_min=0.1, range_max=80.0, ranges=ranges, intensities=msg.intensities,
            )  # fmt: skip
        scans.append((int(t * 1e9), msg))
    odo = []
    Pose = T["geometry_msgs/msg/Pose"]
    for i in range(20):
        t = 10.0 + 0.1 * i
        yaw = 0.05 * i
        pose = Pose(
            position=T["geometry_msgs/msg/Point"](x=0.1 * i, y=0.0, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
            ),
        )
        tw = T["geometry_msgs/msg/Twist"](
            linear=T["geometry_msgs/msg/Vector3"](x=1.0, y=0.0, z=0.0),
            angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.5),
        )
        msg = T["nav_msgs/msg/Odometry"](
            header=header(i, t),
            child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=np.zeros(36)),
        )
        odo.append((int(t * 1e9), msg))
    return scans, odo


def _write(path: Path, ros1: bool, compression: str = "none") -> Path:
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    scans, odo = _msgs(store, ros1)
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        w1 = Writer1(path)
        if compression != "none":
            w1.set_compression(Writer1.CompressionFormat[compression.upper()])
            w1.chunk_threshold = 2000  # several chunks
        w1.open()
        cs = w1.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=store)
        co = w1.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        events = sorted([(t, cs, m) for t, m in scans] + [(t, co, m) for t, m in odo], key=lambda e: e[0])
        for t, c, m in events:  # bag time = header stamp: the stamp glitch puts seq out of order
            w1.write(c, t, store.serialize_ros1(m, c.msgtype))
        w1.close()
    else:
        from rosbags.rosbag2 import Writer as Writer2

        w2 = Writer2(path, version=9)
        w2.open()
        cs = w2.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=store)
        co = w2.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        events = sorted([(t, cs, m) for t, m in scans] + [(t, co, m) for t, m in odo], key=lambda e: e[0])
        for t, c, m in events:
            w2.write(c, t, store.serialize_cdr(m, c.msgtype))
        w2.close()
    return path


@pytest.fixture(scope="module")
def ros1_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write(tmp_path_factory.mktemp("bag1") / "tiny.bag", ros1=True)


@pytest.fixture(scope="module")
def ros2_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write(tmp_path_factory.mktemp("bag2") / "tiny_ros2", ros1=False)


def test_topics(ros1_bag: Path) -> None:
    topics = {t.topic: (t.msgtype, t.count) for t in bag_topics(ros1_bag)}
    assert topics["/scan"] == ("sensor_msgs/msg/LaserScan", 10)
    assert topics["/odom"] == ("nav_msgs/msg/Odometry", 20)


def _scans(bag: Path, **kw: Any) -> tuple[list[LaserRecord], ReadReport]:
    with open_scan_log(bag, **kw) as stream:
        return list(stream), stream.report


def test_ros1_seq_order_skip_and_rep117(ros1_bag: Path) -> None:
    scans, rep = _scans(ros1_bag, scan_topic="/scan", odom_topic="/odom")
    # scan 6 (wrong beam count) skipped and counted; the rest in header.seq order despite the stamp glitch
    assert [s.seq for s in scans] == [0, 1, 2, 3, 4, 5, 7, 8, 9]
    assert rep.n_skipped["wrong beam count"] == 1
    assert rep.n_read["laser"] == 9
    assert rep.n_read["odometry"] == 20
    s = scans[0]
    assert np.isinf(s.ranges[1])
    assert np.isinf(s.ranges[2])
    assert s.ranges[0] == pytest.approx(2.0)
    np.testing.assert_allclose(s.angles, np.linspace(-math.pi / 2, math.pi / 2, N_BEAMS))
    # stamp order instead: the glitched scan 3 moves after scan 8
    by_stamp, _ = _scans(ros1_bag, order="stamp")
    assert [r.seq for r in by_stamp] == [0, 1, 2, 4, 5, 7, 3, 8, 9]


def test_odometry_record_and_carmen_angles(ros1_bag: Path) -> None:
    store = get_typestore(Stores.ROS1_NOETIC)
    _, odo = _msgs(store, ros1=True)
    rec = odometry_record(odo[5][1], 5, "/odom", ros1_bag)
    np.testing.assert_allclose(rec.pose, [0.5, 0.0, 0.25], atol=1e-12)
    np.testing.assert_allclose(rec.velocity, [1.0, 0.5])
    assert rec.seq == 5
    scans, _ = _scans(ros1_bag, beam_angles="carmen")
    # 11 beams is not a CARMEN special count: spread over 180°
    np.testing.assert_allclose(scans[0].angles, -math.pi / 2 + np.arange(N_BEAMS) * math.pi / (N_BEAMS - 1))
    with pytest.raises(LogFormatError, match="beams"):
        _scans(ros1_bag, on_error="error")


def test_raw_header_matches_the_decoded_header(ros1_bag: Path, ros2_bag: Path) -> None:
    for bag, ros2 in ((ros1_bag, False), (ros2_bag, True)):
        reader = open_bag(bag)
        try:
            for conn, _t, raw in reader.messages():
                msg = reader.deserialize(raw, conn.msgtype)
                head = raw_header(raw, ros2)
                assert head is not None
                assert head[1] == float(msg.header.stamp.sec) + 1e-9 * float(msg.header.stamp.nanosec)
                assert head[0] == (None if ros2 else msg.header.seq)
        finally:
            reader.close()
    assert raw_header(b"short", False) is None


def test_ros2_bag_orders_by_stamp(ros2_bag: Path) -> None:
    scans, rep = _scans(ros2_bag)
    stamps = [s.stamp for s in scans]
    assert stamps == sorted(stamps)
    assert len(scans) == 9
    assert rep.n_read["odometry"] == 20
    with pytest.raises(InputError, match="seq"):
        _scans(ros2_bag, order="seq")


def test_bad_topics_and_not_a_bag(ros1_bag: Path, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no topic"):
        _scans(ros1_bag, scan_topic="/nope")
    with pytest.raises(InputError, match="not a LaserScan"):
        _scans(ros1_bag, scan_topic="/odom")
    junk = tmp_path / "junk.bag"
    junk.write_text("this is not a bag\n")
    with pytest.raises(LogFormatError, match="not a ROS bag"):
        _scans(junk)
    noise = tmp_path / "noise.bag"
    noise.write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(LogFormatError, match="not a ROS bag") as exc:
        _scans(noise)
    assert "codec" not in str(exc.value)
    (tmp_path / "folder").mkdir()
    with pytest.raises(LogFormatError, match=r"folder without metadata\.yaml"):
        _scans(tmp_path / "folder")
    with pytest.raises(LogFormatError, match="no such file"):
        _scans(tmp_path / "missing.bag")


def test_open_scan_log_ros1_streams_in_seq_order(ros1_bag: Path) -> None:
    with open_scan_log(ros1_bag) as stream:
        assert stream.n_scans == 10  # indexed; scan 6 is found corrupt when decoded
        scans = list(stream)
        rep = stream.report
    assert [s.seq for s in scans] == [0, 1, 2, 3, 4, 5, 7, 8, 9]
    assert rep.n_skipped["wrong beam count"] == 1
    assert rep.n_read["laser"] == 9
    assert rep.n_read["odometry"] == 20
    assert rep.n_out_of_order["laser"] == 1  # scan 3's late stamp, repaired for the odometry lookup
    assert "out of time order" in rep.summary()
    # the odometry at each scan: interpolated at the repaired stamps (scan 3's 11.5 s becomes 10.6 s)
    odo = np.array([s.pose_odometry for s in scans])
    np.testing.assert_allclose(odo[3], [0.6, 0.0, 0.3], atol=1e-9)
    np.testing.assert_allclose(odo[:, 0], [0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.4, 1.6, 1.8], atol=1e-9)
    with open_scan_log(ros1_bag, max_scans=3) as stream:
        first = list(stream)
    assert [s.seq for s in first] == [0, 1, 2]
    for a, b in zip(first, scans, strict=False):
        np.testing.assert_array_equal(a.pose_odometry, b.pose_odometry)
    np.testing.assert_allclose(scans[0].pose_odometry, [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(scans[1].pose_odometry, [0.2, 0.0, 0.1], atol=1e-9)


def test_open_scan_log_orders_start_and_ros2(ros1_bag: Path, ros2_bag: Path) -> None:
    with open_scan_log(ros1_bag, order="stamp") as stream:
        assert [s.seq for s in stream] == [0, 1, 2, 4, 5, 7, 3, 8, 9]
    with open_scan_log(ros1_bag, start=1.0) as stream:
        stamps = [s.stamp for s in stream]
    assert min(stamps) >= 11.0 - 1e-9
    with open_scan_log(ros1_bag, start=1.0, max_scans=2) as stream:
        assert [s.stamp for s in stream] == stamps[:2]
    with open_scan_log(ros2_bag) as stream:
        stamps = [s.stamp for s in stream]
    assert stamps == sorted(stamps)
    assert len(stamps) == 9
    with pytest.raises(InputError, match="seq"), open_scan_log(ros2_bag, order="seq"):
        pass
    with pytest.raises(InputError, match="order"), open_scan_log(ros1_bag, order="time"):
        pass
    with pytest.raises(LogFormatError, match="no odometry"), open_scan_log(ros1_bag, odom_topic=""):
        pass


@pytest.mark.parametrize("compression", ["none", "bz2", "lz4"])
def test_ros1_chunk_reader_equals_rosbags(tmp_path: Path, compression: str) -> None:
    from rosbags.highlevel import AnyReader

    bag = _write(tmp_path / f"{compression}.bag", ros1=True, compression=compression)
    ours = open_bag(bag)
    try:
        assert not ours.is2
        mine = [(c.topic, t, bytes(raw)) for c, t, raw in ours.messages()]
        counts = {c.topic: c.msgcount for c in ours.connections}
        first = next(iter(ours.messages(connections=[c for c in ours.connections if c.topic == "/odom"])))
        assert first[0].topic == "/odom"
        odo = ours.deserialize(first[2], first[0].msgtype)
        assert odo.header.seq == 0
    finally:
        ours.close()
    with AnyReader([bag]) as theirs:
        ref = [(c.topic, t, bytes(raw)) for c, t, raw in theirs.messages()]
        assert counts == {c.topic: c.msgcount for c in theirs.connections}
    assert sorted(mine, key=lambda m: m[1]) == sorted(ref, key=lambda m: m[1])
    assert [m[1] for m in mine] == sorted(m[1] for m in mine)  # written in time order


# The full Intel bag (13,631 scans, 26,915 odometry messages, seq order) is checked once, in
# tests/experiments/test_intel.py::test_intel_first_scans, to read the 4 MB bag only once per run.
