"""The ray-cast grid of a corrected log (what a SLAM package writes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.experiments.grid_from_log import GridFromLogConfig, run
from loc2d.io.carmen import read_carmen
from loc2d.io.scanlog import LogSource

HEAD = "intel/intel-corrected-head.log.gz"


def test_laser_cells_are_free_and_returns_occupied(test_data_dir: Path) -> None:
    res = run(GridFromLogConfig(LogSource(str(test_data_dir / HEAD)), resolution=0.1))
    g = res.grid
    assert res.n_scans == 16
    total = sum(len(r.ranges) for r in read_carmen(test_data_dir / HEAD, odometry=False).scans)
    assert 0 < res.n_returns == res.n_beams < total  # beams without a return are not cast
    log = read_carmen(test_data_dir / HEAD, odometry=False)
    rows, cols = g.world_to_cell(log.scan_poses[:, :2])
    assert np.all(g.inside(rows, cols))
    assert np.all(g.cells[rows, cols] == 0)  # every laser stood in free space
    # most returns fall in occupied cells (a few are overwritten by later beams passing through)
    ends = []
    for rec in log.scans:
        pose, r = rec.pose_sensor, rec.ranges
        assert pose is not None
        ok = r < rec.max_range
        th = pose[2] + rec.angles[ok]
        ends.append(np.stack([pose[0] + r[ok] * np.cos(th), pose[1] + r[ok] * np.sin(th)], axis=-1))
    er, ec = g.world_to_cell(np.concatenate(ends))
    assert np.mean(g.cells[er, ec] == 100) > 0.9
    s = res.summary()
    assert s["occupied_cells"] + s["free_cells"] + s["unknown_cells"] == g.cells.size
    assert s["unknown_cells"] > 0
    assert res.tables()[0].rows


def test_config_is_validated(test_data_dir: Path) -> None:
    src = LogSource(str(test_data_dir / HEAD))
    with pytest.raises(InputError, match="--resolution"):
        GridFromLogConfig(src, resolution=0.0)
    with pytest.raises(InputError, match="--occupied-ratio"):
        GridFromLogConfig(src, occupied_ratio=0.0)
    with pytest.raises(InputError, match="--margin"):
        GridFromLogConfig(src, margin=-1.0)


def test_beams_without_return_free_space_up_to_a_range(test_data_dir: Path) -> None:
    src = LogSource(str(test_data_dir / HEAD))
    plain = run(GridFromLogConfig(src, resolution=0.1))
    more = run(GridFromLogConfig(src, resolution=0.1, no_return_range=5.0))
    assert more.n_beams > plain.n_beams
    assert more.n_returns == plain.n_returns
    assert more.summary()["free_cells"] >= plain.summary()["free_cells"]
