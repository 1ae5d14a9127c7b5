"""``loc2d localize`` / ``map build`` / ``evaluate`` on small logs: outputs, pose options, bad input,
Ctrl-C."""

from __future__ import annotations

import gzip
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from loc2d.cli import main
from loc2d.io.linemaps import load_line_map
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


def _lines(test_data_dir: Path) -> list[str]:
    with gzip.open(test_data_dir / HEAD, "rt") as fh:
        return fh.read().splitlines()


def _localize(log: Path, mp: Path, out: Path, *extra: str) -> int:
    """Localize with the map frame taken as the log's odometry frame (the fixture is the corrected log
    its map was built from), unless ``extra`` says otherwise."""
    start = () if "--start-mode" in extra else ("--start-mode", "odometry")
    return main(["localize", "--log", str(log), "--map", str(mp), "--out", str(out), "--no-progress",
                 *start, *extra])  # fmt: skip


def test_outputs_sorted_with_status(
    head_map: Path, test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = _lines(test_data_dir)
    idx = [i for i, t in enumerate(lines) if t.startswith("FLASER")]
    lines[idx[3]], lines[idx[4]] = lines[idx[4]], lines[idx[3]]  # two scans out of time order
    log = tmp_path / "swapped.log"
    log.write_text("\n".join(lines) + "\n")
    out = tmp_path / "loc"
    assert _localize(log, head_map, out) == 0
    printed = capsys.readouterr().out
    assert "stamps out of time order: 1 laser" in printed
    for name in ("trajectory.tum", "odometry.tum", "status.csv", "trajectory.png"):
        assert f"wrote {out / name}" in printed
    t, _ = read_tum(out / "trajectory.tum")
    to, _ = read_tum(out / "odometry.tum")
    assert t.shape == (16,)
    assert np.all(np.diff(t) >= 0)  # sorted by stamp although the log is not
    np.testing.assert_array_equal(t, to)
    rows = (out / "status.csv").read_text().splitlines()
    assert rows[0] == STATUS_HEADER
    assert len(rows) == 17
    cells = [r.split(",") for r in rows[1:]]
    np.testing.assert_allclose([float(c[0]) for c in cells], t, rtol=0, atol=1e-6)
    assert cells[0][1] == "tracking"
    assert {c[1] for c in cells} <= {"tracking", "degraded"}
    for c in cells:
        sigma, protection = float(c[5]), float(c[7])
        if c[1] == "tracking":  # the monitor's radius: beyond 3σ, inflated by the map, within the alert limit
            assert 3 * sigma < protection <= 1.0
        else:  # degraded: the radius passed the alert limit (16 scans: the lines thin out at the end)
            assert protection == math.inf
        matched = int(c[8])
        assert c[9] == "" or 0.0 <= float(c[9]) <= 1.0
        assert matched >= 0


def test_global_start_rows_before_a_pose(head_map: Path, test_data_dir: Path, tmp_path: Path) -> None:
    """Without a pose the run starts globally: rows before the first hypothesis have no pose and
    ``initializing``; the TUM file holds only the scans with a pose; never tracking far off."""
    out = tmp_path / "g"
    assert _localize(test_data_dir / HEAD, head_map, out, "--start-mode", "global", "--json",
                     str(tmp_path / "g.json")) == 0  # fmt: skip
    rows = [r.split(",") for r in (out / "status.csv").read_text().splitlines()[1:]]
    t, _ = read_tum(out / "trajectory.tum")
    with_pose = [r for r in rows if r[2] != ""]
    assert len(t) == len(with_pose)
    for r in rows:
        if r[2] == "":
            assert r[1] == "initializing"
            assert r[7] == "inf"
    data = json.loads((tmp_path / "g.json").read_text())
    assert sum(data["status_time_share"].values()) == pytest.approx(1.0)
    assert set(data["status_time_share"]) == {"initializing", "tracking", "degraded", "lost", "ambiguous"}


def test_initial_sigma_needs_a_pose(head_map: Path, test_data_dir: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    assert _localize(test_data_dir / HEAD, head_map, tmp_path / "s", "--initial-sigma", "0.1,0.1,3") == 1
    assert "--initial-sigma needs --initial-pose" in capsys.readouterr().err


def test_max_scans_and_start(head_map: Path, test_data_dir: Path, tmp_path: Path) -> None:
    assert _localize(test_data_dir / HEAD, head_map, tmp_path / "a", "--max-scans", "5") == 0
    assert len(read_tum(tmp_path / "a" / "trajectory.tum")[0]) == 5
    assert _localize(test_data_dir / HEAD, head_map, tmp_path / "b", "--start", "10") == 0
    t, _ = read_tum(tmp_path / "b" / "trajectory.tum")
    assert 0 < len(t) < 16
    assert t[0] >= 32.9068 + 10


@pytest.mark.parametrize("form", [["--initial-pose", "-1.5,2,90"], ["--initial-pose", "-1.5", "2", "90"]])
def test_negative_initial_pose(head_map: Path, test_data_dir: Path, tmp_path: Path, form: list[str]) -> None:
    assert _localize(test_data_dir / HEAD, head_map, tmp_path / "o", *form) == 0


def test_bad_pose_and_wrong_frame(
    head_map: Path, test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _localize(test_data_dir / HEAD, head_map, tmp_path / "o", "--initial-pose", "") == 1
    assert "--initial-pose" in capsys.readouterr().err
    # odometry 50 m away from the map frame (the map frame taken as the odometry frame)
    lines = _lines(test_data_dir)
    for i, text in enumerate(lines):
        if text.startswith("FLASER"):
            tok = text.split()
            n = int(tok[1])
            for k in (2 + n + 3, 2 + n + 4):  # odometry x, y
                tok[k] = str(float(tok[k]) + 50.0)
            for k in (2 + n, 2 + n + 1):  # and the laser pose with it
                tok[k] = str(float(tok[k]) + 50.0)
            lines[i] = " ".join(tok)
    log = tmp_path / "moved.log"
    log.write_text("\n".join(lines) + "\n")
    # the start matches nothing: the monitor says so and the background search relocalizes the robot
    assert _localize(log, head_map, tmp_path / "m") == 0
    rows = [r.split(",") for r in (tmp_path / "m" / "status.csv").read_text().splitlines()[1:]]
    assert rows[0][1] != "tracking"
    ends = load_line_map(head_map).segments.reshape(-1, 2)
    lo, hi = ends.min(0), ends.max(0)
    for r in rows:
        if r[1] == "tracking":
            xy = np.array([float(r[2]), float(r[3])])
            assert np.all(xy > lo - 1.0)
            assert np.all(xy < hi + 1.0)


def test_bad_inputs_name_the_problem(
    head_map: Path, test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "folder"
    folder.mkdir()
    assert _localize(folder, head_map, tmp_path / "o") == 1
    assert "is a folder" in capsys.readouterr().err
    noise = tmp_path / "noise.bag"
    noise.write_bytes(np.random.default_rng(1).bytes(4000))
    pytest.importorskip("rosbags")
    assert main(["localize", "--bag", str(noise), "--map", str(head_map), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "not a ROS bag" in err
    assert "codec" not in err
    bad_map = tmp_path / "bad.json"
    bad_map.write_text('{"format": "loc2d.linemap/1", "segments": [[[0, 0], [1, 1]], [[0, 0], [1]]]}')
    assert _localize(test_data_dir / HEAD, bad_map, tmp_path / "o") == 1
    err = capsys.readouterr().err
    assert "segments[1][1]" in err
    assert "inhomogeneous" not in err


def test_numeric_flags_rejected(
    head_map: Path, test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit):
        main(["map", "build", "--log", str(test_data_dir / HEAD), "--out", str(tmp_path / "m.json"),
              "--min-support", "-1"])  # fmt: skip
    err = capsys.readouterr().err
    assert "--min-support" in err
    assert "MapBuildConfig" not in err
    with pytest.raises(SystemExit):
        main(["evaluate", "--estimate", "a.tum", "--reference", "b.tum", "--time-offset", "nan"])
    assert "--time-offset" in capsys.readouterr().err
    for flag, value in (("--max-scans", "0"), ("--sigma-d", "-1"), ("--start", "nan")):
        with pytest.raises(SystemExit):
            _localize(test_data_dir / HEAD, head_map, tmp_path / "o", flag, value)
        assert flag in capsys.readouterr().err


def test_method_and_fit(
    head_map: Path, test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--method lines`` is the line EKF, ``--fit`` its line fit (formerly ``--method clsq|olsq``)."""
    import json

    runs = {}
    for fit in ("clsq", "olsq"):
        js = tmp_path / f"{fit}.json"
        assert _localize(test_data_dir / HEAD, head_map, tmp_path / fit, "--method", "lines", "--fit", fit,
                         "--json", str(js)) == 0  # fmt: skip
        data = json.loads(js.read_text())
        assert (data["method"], data["fit"]) == ("lines", fit)
        runs[fit] = read_tum(tmp_path / fit / "trajectory.tum")[1]
    assert runs["clsq"].shape == runs["olsq"].shape == (16, 3)
    assert not np.array_equal(runs["clsq"], runs["olsq"])  # the fit reaches the filter
    assert _localize(test_data_dir / HEAD, head_map, tmp_path / "d") == 0
    np.testing.assert_array_equal(read_tum(tmp_path / "d" / "trajectory.tum")[1], runs["clsq"])
    capsys.readouterr()
    with pytest.raises(SystemExit):
        _localize(test_data_dir / HEAD, head_map, tmp_path / "o", "--method", "olsq")
    assert "--method" in capsys.readouterr().err


def test_ctrl_c_during_bag_localize(datasets_dir: Path, test_data_dir: Path, tmp_path: Path) -> None:
    """SIGINT at several moments of a bag run: exit 130, "interrupted", never a traceback."""
    pytest.importorskip("rosbags")
    d = datasets_dir / "intel_lab"
    mp = test_data_dir / "intel" / "intel-map.json"  # the map `loc2d map build` makes of the corrected log
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2] / "src"))
    cmd = [sys.executable, "-m", "loc2d", "localize", "--bag", str(d / "intel.orig.bag"), "--map", str(mp),
           "--beam-angles", "carmen", "--out", str(tmp_path / "o")]  # fmt: skip
    for delay in (0.0, 0.3, 0.8, 1.5, 2.5):
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        assert proc.stderr is not None
        seen = b""
        while b"localize:" not in seen:  # the bar: the run is in the scan loop
            byte = proc.stderr.read(1)
            assert byte, "the run ended before its progress bar showed"
            seen += byte
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, rest = proc.communicate(timeout=60)
        err = (seen + rest).decode(errors="replace")
        if proc.returncode == 0:  # finished before the signal: nothing to check
            continue
        assert proc.returncode == 130, err
        assert "interrupted" in err
        assert "Traceback" not in err
        assert "SystemError" not in err
