"""``stride``: every k-th scan of a log (CARMEN and a ROS 1 bag), counted after ``start``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.io.scanlog import LogSource, open_scan_log

HEAD = "intel/intel-corrected-head.log.gz"


def _stamps(source: LogSource) -> list[float]:
    with source.open() as stream:
        return [rec.stamp for rec in stream]


def test_carmen_stride_keeps_every_kth_scan(test_data_dir: Path) -> None:
    path = str(test_data_dir / HEAD)
    every = _stamps(LogSource(path))
    assert len(every) > 9
    assert _stamps(LogSource(path, stride=3)) == every[::3]
    assert _stamps(LogSource(path, stride=2, max_scans=3)) == every[::2][:3]
    late = _stamps(LogSource(path, start=20.0))
    assert _stamps(LogSource(path, start=20.0, stride=4)) == late[::4]
    assert _stamps(LogSource(path, stride=len(every) + 5)) == every[:1]


def test_bag_stride_and_counts(datasets_dir: Path) -> None:
    bag = datasets_dir / "intel_lab" / "intel.orig.bag"
    if not bag.is_file():
        pytest.skip("Intel bag not found")
    with open_scan_log(bag, max_scans=30) as stream:
        every = list(stream)
    with open_scan_log(bag, max_scans=10, stride=3) as stream:
        assert stream.n_scans == 10
        strided = list(stream)
    assert [r.stamp for r in strided] == [r.stamp for r in every[::3]]
    np.testing.assert_array_equal(strided[4].pose_odometry, every[12].pose_odometry)


@pytest.mark.parametrize("stride", [0, -1, 1.5, True])
def test_bad_stride(test_data_dir: Path, stride: object) -> None:
    with pytest.raises(InputError, match="stride"), open_scan_log(test_data_dir / HEAD, stride=stride):  # type: ignore[arg-type]
        pass
