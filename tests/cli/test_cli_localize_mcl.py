"""``loc2d localize --method mcl`` on the Intel fixture: the same outputs as the line method."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from loc2d.cli import main
from loc2d.io.scanlog import open_scan_log
from loc2d.io.tum import read_tum

HEAD = "intel/intel-corrected-head.log.gz"
STATUS_HEADER = "stamp,status,x,y,heading,sigma_xy_m,sigma_heading_deg,protection_m,matched,explained"


@pytest.fixture(scope="module")
def head_map(test_data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("map") / "head_map.json"
    rc = main(["map", "build", "--log", str(test_data_dir / HEAD), "--out", str(out), "--min-support", "2",
               "--no-progress"])  # fmt: skip
    assert rc == 0
    return out


def _mcl(test_data_dir: Path, mp: Path, out: Path, *extra: str) -> int:
    return main(["localize", "--log", str(test_data_dir / HEAD), "--map", str(mp), "--method", "mcl",
                 "--out", str(out), "--no-progress", *extra])  # fmt: skip


def test_mcl_from_an_initial_pose_writes_the_line_methods_outputs(
    head_map: Path, test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with open_scan_log(test_data_dir / HEAD) as stream:
        ref = np.array([r.pose_sensor for r in stream])
    x0 = f"{ref[0, 0]},{ref[0, 1]},{math.degrees(ref[0, 2])}"
    out = tmp_path / "mcl"
    assert _mcl(test_data_dir, head_map, out, "--initial-pose", x0, "--json", str(tmp_path / "m.json")) == 0
    printed = capsys.readouterr().out
    for name in ("trajectory.tum", "odometry.tum", "status.csv", "trajectory.png"):
        assert f"wrote {out / name}" in printed
    assert "MCL" in printed
    t, poses = read_tum(out / "trajectory.tum")
    assert t.shape == (16,)
    assert np.median(np.hypot(*(poses[:, :2] - ref[:, :2]).T)) < 0.3
    rows = (out / "status.csv").read_text().splitlines()
    assert rows[0] == STATUS_HEADER
    assert len(rows) == 17
    fields = [r.split(",") for r in rows[1:]]
    assert {f[1] for f in fields} <= {"initializing", "tracking", "lost"}
    assert all(0.0 <= float(f[9]) <= 1.0 for f in fields)  # share of the beams the map explains
    assert '"method": "mcl"' in (tmp_path / "m.json").read_text()


def test_mcl_without_a_pose_starts_globally(head_map: Path, test_data_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "global"
    assert _mcl(test_data_dir, head_map, out) == 0
    rows = (out / "status.csv").read_text().splitlines()[1:]
    assert rows[0].split(",")[1] == "initializing"  # 5,000 particles over the whole map
