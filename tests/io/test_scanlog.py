"""The streaming scan reader on CARMEN logs (bags: tests/io/test_rosbag.py)."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from loc2d.errors import InputError, LogFormatError
from loc2d.io.carmen import read_carmen
from loc2d.io.scanlog import LogKind, LogSource, detect_log_kind, open_scan_log

HEAD = "intel/intel-corrected-head.log.gz"


def test_carmen_stream_equals_the_whole_read(test_data_dir: Path) -> None:
    whole = read_carmen(test_data_dir / HEAD, odometry=False)
    with open_scan_log(test_data_dir / HEAD) as stream:
        assert stream.kind is LogKind.CARMEN
        assert stream.n_scans is None
        scans = list(stream)
    assert len(scans) == len(whole.scans) == 16
    for a, b in zip(scans, whole.scans, strict=True):
        assert a.stamp == b.stamp
        np.testing.assert_array_equal(a.ranges, b.ranges)
        np.testing.assert_array_equal(a.pose_odometry, b.pose_odometry)
    assert stream.report.n_read["laser"] == 16
    assert not stream.report.n_out_of_order


def test_out_of_time_order_counted_and_reported(test_data_dir: Path, tmp_path: Path) -> None:
    with gzip.open(test_data_dir / HEAD, "rt") as fh:
        lines = fh.read().splitlines()
    idx = [i for i, t in enumerate(lines) if t.startswith("FLASER")]
    picked = [lines[i] for i in idx]
    for i, text in zip(idx, reversed(picked), strict=True):  # every scan in reverse time order
        lines[i] = text
    p = tmp_path / "reversed.log"
    p.write_text("\n".join(lines) + "\n")
    with open_scan_log(p) as stream:
        scans = list(stream)
    assert len(scans) == 16  # kept, in file order
    assert scans[0].stamp > scans[-1].stamp
    assert stream.report.n_out_of_order["laser"] == 15
    assert "stamps out of time order: 15 laser" in stream.report.summary()
    assert stream.report.to_dict()["out_of_order"] == {"laser": 15}


def test_max_scans_start_and_source(test_data_dir: Path) -> None:
    with open_scan_log(test_data_dir / HEAD, max_scans=4) as stream:
        assert len(list(stream)) == 4
    with LogSource(str(test_data_dir / HEAD), start=20.0).open() as stream:
        stamps = [s.stamp for s in stream]
    assert stamps
    assert min(stamps) >= 32.9068 + 20.0
    with pytest.raises(InputError, match="max_scans"), open_scan_log(test_data_dir / HEAD, max_scans=0):
        pass
    with pytest.raises(InputError, match="start"), open_scan_log(test_data_dir / HEAD, start=float("nan")):
        pass
    with pytest.raises(InputError, match="kind"), open_scan_log(test_data_dir / HEAD, kind="csv"):
        pass


def test_kinds_and_bad_paths(tmp_path: Path) -> None:
    assert detect_log_kind("a.bag") is LogKind.BAG
    assert detect_log_kind("a.clf.gz") is LogKind.CARMEN
    assert detect_log_kind(tmp_path) is LogKind.BAG
    with pytest.raises(LogFormatError, match="is a folder"), open_scan_log(tmp_path, kind="carmen") as s:
        list(s)
    with pytest.raises(LogFormatError, match="no such file"), open_scan_log(tmp_path / "x.log") as s:
        list(s)
