"""`loc2d mrclam` on the committed fixture (robot 1, the first 30 s of Dataset 7)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from loc2d.cli import main


@pytest.mark.parametrize("init", ["groundtruth", "bearings"])
def test_mrclam_fixture_prints_and_writes_json(
    test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], init: str
) -> None:
    out = tmp_path / "r.json"
    argv = [
        "mrclam",
        str(test_data_dir / "mrclam"),
        "--robot",
        "1",
        "--mrclam-init",
        init,
        "--json",
        str(out),
        "--out",
        str(tmp_path / "figs"),
        "--no-progress",
    ]
    code = main(argv)
    text = capsys.readouterr().out
    if init == "bearings" and code != 0:
        pytest.fail(f"bearing initialisation failed on the fixture: {text}")
    assert code == 0
    assert "EKF bank" in text
    assert "set-membership" in text
    res = json.loads(out.read_text())["results"][0]
    assert res["robot"] == 1
    assert res["n_bearings"] == 120
    names = {e["estimator"] for e in res["estimators"]}
    assert names == {"EKF bank", "set-membership", "smoother"}
    assert "smoother" in text
    for e in res["estimators"]:
        assert e["n_events"] > 0
        assert math.isfinite(e["position_median_m"])
        assert e["position_median_m"] >= 0
        assert 0 <= e["bearings_used"] <= res["n_bearings"]
        if e["estimator"] == "smoother":
            assert e["inside_fraction"] is None  # NaN (no set) is written as null
        else:
            assert 0.0 <= e["inside_fraction"] <= 1.0
    if init == "groundtruth":
        assert "tracking only" in text


CHOICES = [("both", {"EKF bank", "set-membership"}), ("smoother", {"smoother"})]


@pytest.mark.parametrize(("choice", "names"), CHOICES)
def test_mrclam_estimator_choice(test_data_dir: Path, tmp_path: Path, choice: str, names: set[str]) -> None:
    out = tmp_path / "r.json"
    argv = [
        "mrclam",
        str(test_data_dir / "mrclam"),
        "--robot",
        "1",
        "--mrclam-init",
        "groundtruth",
        "--estimator",
        choice,
        "--json",
        str(out),
        "--out",
        str(tmp_path / "figs"),
        "--no-progress",
    ]
    assert main(argv) == 0
    res = json.loads(out.read_text())["results"][0]
    assert {e["estimator"] for e in res["estimators"]} == names


def test_mrclam_bad_robot_is_one_line(test_data_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["mrclam", str(test_data_dir / "mrclam"), "--robot", "7", "--no-progress"])
    err = capsys.readouterr().err
    assert code != 0
    assert "Robot7" in err
    assert len(err.strip().splitlines()) == 1


def test_mrclam_barcode_ceiling_is_labelled(
    test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r.json"
    argv = [
        "mrclam",
        str(test_data_dir / "mrclam"),
        "--robot",
        "1",
        "--mrclam-init",
        "groundtruth",
        "--association",
        "barcodes",
        "--json",
        str(out),
        "--out",
        str(tmp_path / "figs"),
        "--no-progress",
        "--estimate-camera-offset",
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "association ceiling" in text
    assert "smoother [barcodes] camera offset in the robot frame" in text
    res = json.loads(out.read_text())["results"][0]
    names = {e["estimator"] for e in res["estimators"]}
    assert names == {"EKF bank [barcodes]", "set-membership [barcodes]", "smoother [barcodes]"}
    for e in res["estimators"]:
        assert e["robot_bearings_used"] == 0
        assert e["bearings_used"] > 0
        assert e["association_agreement"] == 1.0


@pytest.mark.parametrize("bad", ["0.1", "a,b", "0.1,inf"])
def test_mrclam_bad_camera_offset_is_one_line(
    test_data_dir: Path, capsys: pytest.CaptureFixture[str], bad: str
) -> None:
    argv = ["mrclam", str(test_data_dir / "mrclam"), "--robot", "1", "--camera-offset", bad, "--no-progress"]
    assert main(argv) != 0
    err = capsys.readouterr().err
    assert "--camera-offset" in err
    assert len(err.strip().splitlines()) == 1


def test_mrclam_writes_one_sorted_tum_per_robot_and_estimator(
    test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from loc2d.io.tum import read_tum

    out = tmp_path / "figs"
    argv = [
        "mrclam",
        str(test_data_dir / "mrclam"),
        "--robot",
        "1",
        "--init",
        "groundtruth",
        "--out",
        str(out),
        "--no-progress",
        "--no-reinit",
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    for stem in ("set_membership", "ekf_bank", "smoother"):
        path = out / f"robot1_{stem}.tum"
        assert f"wrote {path}" in text
        stamps, _poses = read_tum(path)
        assert stamps.size > 10
        assert np.all(np.diff(stamps) > 0)
    assert "files:" not in text


def test_mrclam_default_out_is_under_the_current_folder(
    test_data_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    argv = [
        "mrclam",
        str(test_data_dir / "mrclam"),
        "--robot",
        "1",
        "--init",
        "groundtruth",
        "--estimator",
        "ekf",
        "--no-progress",
    ]
    assert main(argv) == 0
    assert (tmp_path / "loc2d_mrclam" / "robot1_ekf_bank.tum").is_file()


def test_mrclam_negative_camera_offset_is_accepted(
    test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [
        "mrclam",
        str(test_data_dir / "mrclam"),
        "--robot",
        "1",
        "--init",
        "groundtruth",
        "--estimator",
        "ekf",
        "--camera-offset",
        "-0.05,0.01",
        "--out",
        str(tmp_path),
        "--no-progress",
    ]
    assert main(argv) == 0
    assert "EKF bank" in capsys.readouterr().out


def test_mrclam_cli_module_imports_no_numba() -> None:
    import subprocess
    import sys

    code = "import sys, loc2d.cli.mrclam; print('numba' in sys.modules, 'numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False False"


def test_mrclam_snapshot_without_barcodes_names_the_flags(
    test_data_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["mrclam", str(test_data_dir / "mrclam"), "--estimator", "snapshot", "--no-progress"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "--estimator snapshot" in err
    assert "--association barcodes" in err


def test_mrclam_writes_a_status_csv_beside_each_tracker_tum(test_data_dir: Path, tmp_path: Path) -> None:
    """status.csv: the exact header, one row per TUM row with the same stamps, statuses from the
    vocabulary, protection radii > 0; the --json time shares of the statuses sum to 1."""
    import csv

    from loc2d.io.tum import read_tum

    out = tmp_path / "figs"
    js = tmp_path / "r.json"
    argv = ["mrclam", str(test_data_dir / "mrclam"), "--robot", "1", "--init", "groundtruth",
            "--estimator", "both", "--out", str(out), "--json", str(js), "--no-progress",
            "--rosbag2", str(tmp_path / "bag")]  # fmt: skip
    assert main(argv) == 0
    bag_status = _bag_statuses(tmp_path / "bag")
    words = {"initializing", "tracking", "degraded", "lost", "ambiguous"}
    for stem in ("set_membership", "ekf_bank"):
        path = out / f"robot1_{stem}.status.csv"
        lines = path.read_text().splitlines()
        assert lines[0] == (
            "stamp,status,x,y,heading,sigma_xy_m,sigma_heading_deg,protection_m,matched,explained"
        )
        rows = list(csv.DictReader(lines))
        stamps, poses = read_tum(out / f"robot1_{stem}.tum")
        assert len(rows) == stamps.size
        np.testing.assert_allclose([float(r["stamp"]) for r in rows], stamps, atol=1e-6)
        np.testing.assert_allclose([float(r["x"]) for r in rows], poses[:, 0], atol=1e-5)
        assert {r["status"] for r in rows} <= words
        assert all(float(r["protection_m"]) > 0 for r in rows)
        assert all(0.0 <= float(r["explained"]) <= 1.0 and int(r["matched"]) >= 0 for r in rows)
        # the bag's /robot1/<estimator>/status carries the same rows
        got = bag_status[f"/robot1/{stem}/status"]
        assert [m for _, m in got] == [r["status"] for r in rows]
        np.testing.assert_allclose([p for p, _ in got], [float(r["protection_m"]) for r in rows], rtol=1e-5)
    res = json.loads(js.read_text())["results"][0]
    for e in res["estimators"]:
        shares = e["integrity"]["status_share"]
        assert set(shares) == words
        assert sum(shares.values()) == pytest.approx(1.0)
        assert e["integrity"]["longest_wrong_lock_s"] >= 0.0


def _bag_statuses(path: Path) -> dict[str, list[tuple[float, str]]]:
    """(protection radius, status) of each diagnostics message of a bag, by topic, in bag order."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    out: dict[str, list[tuple[float, str]]] = {}
    with Reader(path) as reader:
        for conn, _t, raw in reader.messages():
            if conn.msgtype == "diagnostic_msgs/msg/DiagnosticArray":
                (st,) = ts.deserialize_cdr(raw, conn.msgtype).status
                prot = float({kv.key: kv.value for kv in st.values}["protection_m"])
                out.setdefault(conn.topic, []).append((prot, st.message))
    return out
