"""CARMEN reader: fixtures cut from the Intel corrected log, corrupt-record policy, full file."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from loc2d.errors import LogFormatError
from loc2d.io.carmen import carmen_beam_angles, iter_carmen, read_carmen
from loc2d.io.records import LaserRecord, OdometryRecord, ReadReport

HEAD = "intel/intel-corrected-head.log.gz"


def _lines(test_data_dir: Path) -> list[str]:
    with gzip.open(test_data_dir / HEAD, "rt") as fh:
        return fh.read().splitlines()


def test_head_fixture_counts_and_first_scan(test_data_dir: Path) -> None:
    log = read_carmen(test_data_dir / HEAD)
    assert len(log.scans) == 16
    assert log.report.total_skipped == 0
    s0 = log.scans[0]
    # dataset README: first corrected pose (0.6003, -0.0320, -0.3547) at ts 32.9068 s
    np.testing.assert_allclose(s0.pose_sensor, [0.600266, -0.0320327, -0.354665])
    assert s0.stamp == pytest.approx(32.9068)
    assert s0.ranges.shape == (180,)
    np.testing.assert_allclose(s0.ranges[:5], [1.09, 1.08, 1.08, 1.07, 1.06])
    # CARMEN rule: -90° + i·1° for 180 beams (not π/179)
    assert s0.angles[0] == pytest.approx(-math.pi / 2)
    assert s0.angles[-1] == pytest.approx(math.radians(89.0))
    assert log.odometry_poses.shape[1] == 3
    assert len(log.odometry_stamps) == log.report.n_read["odometry"]


def test_beam_angle_rule() -> None:
    np.testing.assert_allclose(np.diff(carmen_beam_angles(361)), math.pi / 360)
    assert carmen_beam_angles(361)[-1] == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(np.diff(carmen_beam_angles(181)), math.pi / 180)
    assert carmen_beam_angles(401)[0] == pytest.approx(math.radians(-50))
    a = carmen_beam_angles(91)
    assert a[0] == pytest.approx(-math.pi / 2)
    assert a[-1] == pytest.approx(math.pi / 2)


@given(st.integers(min_value=2, max_value=2000))
def test_beam_angles_increase_over_at_most_180_deg(n: int) -> None:
    a = carmen_beam_angles(n)
    assert a.shape == (n,)
    assert np.all(np.diff(a) > 0)
    assert a[-1] - a[0] <= math.pi + 1e-12


def _corrupt_file(test_data_dir: Path, tmp_path: Path) -> tuple[Path, int]:
    lines = _lines(test_data_dir)
    idx = [i for i, t in enumerate(lines) if t.startswith("FLASER")]
    odo = [i for i, t in enumerate(lines) if t.startswith("ODOM")]
    bad = dict.fromkeys(range(0))
    # 1) truncated FLASER line
    bad[idx[1]] = lines[idx[1]][: len(lines[idx[1]]) // 2]
    # 2) non-numeric range
    tok = lines[idx[2]].split()
    tok[10] = "1.2x"
    bad[idx[2]] = " ".join(tok)
    # 3) NaN range
    tok = lines[idx[3]].split()
    tok[20] = "nan"
    bad[idx[3]] = " ".join(tok)
    # 4) wrong beam count (one range missing)
    tok = lines[idx[4]].split()
    del tok[50]
    bad[idx[4]] = " ".join(tok)
    # 5) truncated ODOM and 6) non-numeric ODOM
    bad[odo[5]] = "ODOM 0.1 0.2"
    bad[odo[6]] = "ODOM a b c 0 0 0 1.0 pippo 1.0"
    out = [bad.get(i, t) for i, t in enumerate(lines)]
    p = tmp_path / "corrupt.log"
    p.write_text("\n".join(out) + "\n")
    return p, len(bad)


def test_corrupt_records_are_skipped_and_counted(test_data_dir: Path, tmp_path: Path) -> None:
    path, n_bad = _corrupt_file(test_data_dir, tmp_path)
    log = read_carmen(path)
    rep = log.report
    assert len(log.scans) == 16 - 4
    assert rep.total_skipped == n_bad
    assert rep.n_skipped["non-finite value"] == 1
    assert rep.n_skipped["non-numeric field"] == 2
    assert rep.n_skipped["truncated"] + rep.n_skipped["wrong beam count"] == 3
    assert "skipped 6 corrupt record(s)" in rep.summary()
    assert all(str(path) in e for e in rep.examples)
    assert all(np.all(np.isfinite(s.ranges)) for s in log.scans)


def test_error_policy_names_file_line_and_field(test_data_dir: Path, tmp_path: Path) -> None:
    path, _ = _corrupt_file(test_data_dir, tmp_path)
    with pytest.raises(LogFormatError) as info:
        list(iter_carmen(path, on_error="error"))
    err = info.value
    assert err.path == str(path)
    assert err.line is not None
    assert err.line > 0
    assert err.field is not None
    assert err.field.startswith("ODOM")
    assert "\n" not in str(err)


def test_not_a_log_gets_one_line_error(tmp_path: Path) -> None:
    p = tmp_path / "notes.txt"
    p.write_text("hello world\nthis is not\na carmen log\nat all\n")
    with pytest.raises(LogFormatError, match="not a CARMEN log"):
        list(iter_carmen(p))
    b = tmp_path / "blob.log"
    b.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(LogFormatError, match=r"binary|not a CARMEN"):
        list(iter_carmen(b))
    with pytest.raises(LogFormatError, match="no such file"):
        list(iter_carmen(tmp_path / "missing.log"))
    e = tmp_path / "empty.log"
    e.write_text("")
    with pytest.raises(LogFormatError, match="not a CARMEN log"):
        read_carmen(e)


def test_robotlaser1_and_plain_text(tmp_path: Path) -> None:
    n = 5
    ranges = " ".join(["1.0", "2.0", "81.9", "3.0", "4.0"])
    rl = (
        f"ROBOTLASER1 0 -1.5 3.0 0.75 81.9 0.01 0 {n} {ranges} 0 "
        "1 2 0.5 0.9 2.1 0.4 0 0 0 0 0 123.5 host 123.6"
    )
    p = tmp_path / "rl.log"
    p.write_text(
        f"# comment\nPARAM robot_front_laser_max 50 host 0\n{rl}\nODOM 1 2 0.3 0.1 0 0 124 host 124\n"
    )
    rep = ReadReport()
    recs = list(iter_carmen(p, report=rep))
    assert isinstance(recs[0], LaserRecord)
    assert isinstance(recs[1], OdometryRecord)
    las = recs[0]
    np.testing.assert_allclose(las.angles, -1.5 + 0.75 * np.arange(n))
    np.testing.assert_allclose(las.pose_sensor, [1, 2, 0.5])
    np.testing.assert_allclose(las.pose_odometry, [0.9, 2.1, 0.4])
    assert las.max_range == pytest.approx(81.9)
    assert las.no_return.tolist() == [False, False, True, False, False]
    assert np.isinf(las.ranges_inf()[2])
    assert las.stamp == pytest.approx(123.5)
    np.testing.assert_allclose(recs[1].pose, [1, 2, 0.3])
    assert rep.n_ignored == 2


def test_param_sets_flaser_max_range(tmp_path: Path) -> None:
    r = " ".join(["1"] * 179 + ["9.5"])
    p = tmp_path / "m.log"
    p.write_text(f"PARAM robot_front_laser_max 9.0 h 0\nFLASER 180 {r} 0 0 0 0 0 0 1.0 h 1.0\n")
    (las,) = [x for x in iter_carmen(p) if isinstance(x, LaserRecord)]
    assert las.max_range == 9.0
    assert las.no_return.sum() == 1
    (las2,) = [x for x in iter_carmen(p, max_range=20.0) if isinstance(x, LaserRecord)]
    assert las2.no_return.sum() == 0


def test_full_corrected_log(datasets_dir: Path) -> None:
    log = read_carmen(datasets_dir / "intel_lab" / "intel-corrected.log.gz")
    # dataset README: 910 FLASER, 14,541 ODOM, nothing corrupt
    assert len(log.scans) == 910
    assert log.odometry_poses.shape == (14541, 3)
    assert log.report.total_skipped == 0
    assert all(s.ranges.shape == (180,) for s in log.scans)
