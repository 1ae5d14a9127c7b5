"""CLI on real-log fixtures: map build, localize, evaluate; corrupt input and non-logs."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from loc2d.cli import main
from loc2d.io.tum import read_tum, write_tum

HEAD = "intel/intel-corrected-head.log.gz"


@pytest.fixture(scope="module")
def built_map(test_data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("map") / "head_map.json"
    rc = main(["map", "build", "--log", str(test_data_dir / HEAD), "--out", str(out), "--min-support", "2"])
    assert rc == 0
    return out


def test_map_build(
    built_map: Path, test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = json.loads(built_map.read_text())
    assert data["format"] == "loc2d.linemap/1"
    assert len(data["segments"]) >= 5
    assert min(data["support"]) >= 2
    js = tmp_path / "m.json"
    png = tmp_path / "m.png"
    rc = main(["map", "build", "--log", str(test_data_dir / HEAD), "--out", str(tmp_path / "x.json"),
               "--png", str(png), "--json", str(js)])  # fmt: skip
    assert rc == 0
    assert png.stat().st_size > 10_000
    assert json.loads(js.read_text())["n_scans"] == 16
    assert "no corrupt records" in capsys.readouterr().out
    # the fit flag reaches the map's recorded extraction; --method is kept as the old name
    for flag in ("--fit", "--method"):
        out = tmp_path / f"olsq{flag}.json"
        args = ["map", "build", "--log", str(test_data_dir / HEAD), "--out", str(out), flag, "olsq"]
        assert main(args) == 0
        assert json.loads(out.read_text())["extraction"]["method"] == "olsq"


def test_map_build_carves_unless_told_not_to(test_data_dir: Path, tmp_path: Path) -> None:
    maps = {}
    for carve in (True, False):
        out, js = tmp_path / f"c{carve}.json", tmp_path / f"c{carve}.summary.json"
        args = ["map", "build", "--log", str(test_data_dir / HEAD), "--out", str(out), "--json", str(js)]
        assert main(args + ([] if carve else ["--no-carve"])) == 0
        maps[carve] = (json.loads(out.read_text()), json.loads(js.read_text()))
    carved, plain = maps[True], maps[False]
    assert plain[1]["carved_m"] == 0.0
    assert "carved_m" not in plain[0]["meta"]
    assert carved[1]["carved_m"] == carved[0]["meta"]["carved_m"]
    assert carved[0]["meta"]["carve_beams"] > 16 * 100  # every returned beam of the 16 scans replayed
    expected = plain[1]["total_length_m"] - carved[1]["carved_m"]
    assert carved[1]["total_length_m"] == pytest.approx(expected, abs=1e-2)


def _corrupt(test_data_dir: Path, tmp_path: Path) -> Path:
    with gzip.open(test_data_dir / HEAD, "rt") as fh:
        lines = fh.read().splitlines()
    idx = [i for i, t in enumerate(lines) if t.startswith("FLASER")]
    lines[idx[0]] = lines[idx[0]][:200]  # truncated
    tok = lines[idx[1]].split()
    tok[7] = "abc"  # non-numeric
    lines[idx[1]] = " ".join(tok)
    tok = lines[idx[2]].split()
    tok[30] = "NaN"  # NaN range
    lines[idx[2]] = " ".join(tok)
    tok = lines[idx[3]].split()
    tok[1] = "181"  # wrong beam count
    lines[idx[3]] = " ".join(tok)
    p = tmp_path / "corrupt.log"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_corrupt_log_is_processed_with_count(
    test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = _corrupt(test_data_dir, tmp_path)
    js = tmp_path / "r.json"
    rc = main(["map", "build", "--log", str(bad), "--out", str(tmp_path / "m.json"), "--json", str(js)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "skipped 4 corrupt record(s)" in out
    rep = json.loads(js.read_text())["read_report"]
    assert rep["total_skipped"] == 4
    assert rep["read"]["laser"] == 12
    # --strict stops at the first one with a one-line error naming file and line
    rc = main(["map", "build", "--log", str(bad), "--out", str(tmp_path / "m2.json"), "--strict"])
    assert rc == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert f"{bad}:" in err


def test_not_a_log_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.log"
    junk.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    rc = main(["map", "build", "--log", str(junk), "--out", str(tmp_path / "m.json")])
    assert rc == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("loc2d: error:")
    assert "\n" not in err
    rc = main(["localize", "--bag", str(junk), "--map", str(tmp_path / "none.json")])
    assert rc == 1
    assert "\n" not in capsys.readouterr().err.strip()


def test_localize_log_and_evaluate(
    built_map: Path, test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("loc2d.estimation.line_ekf")
    out = tmp_path / "loc"
    js = tmp_path / "loc.json"
    rc = main(["localize", "--log", str(test_data_dir / HEAD), "--map", str(built_map), "--out", str(out),
               "--json", str(js), "--no-progress", "--start-mode", "odometry"])  # fmt: skip
    assert rc == 0
    t, p = read_tum(out / "trajectory.tum")
    assert t.shape == (16,)
    assert np.all(np.isfinite(p))
    summary = json.loads(js.read_text())["summary"]
    assert summary["n_scans"] == 16
    assert not summary["lost"]
    # this log's odometry is the corrected pose itself, so the estimate must stay on it
    ej = tmp_path / "ev.json"
    est = str(out / "trajectory.tum")
    rc = main(["evaluate", "--estimate", est, "--reference", str(test_data_dir / HEAD),
               "--json", str(ej)])  # fmt: skip
    assert rc == 0
    pe = json.loads(ej.read_text())["pose_errors"]
    assert pe["n_used"] == 16
    assert pe["position_median_m"] < 0.05


def test_evaluate_relations_and_tum(
    tmp_path: Path, test_data_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from loc2d.io.relations import read_relations

    rel = read_relations(test_data_dir / "intel" / "intel-head.relations")
    # an estimate that realises every relation exactly: a chain through the distinct stamps
    stamps = np.unique(np.concatenate([rel.t1, rel.t2]))
    poses = np.zeros((stamps.size, 3))
    est = tmp_path / "est.tum"
    write_tum(est, stamps, poses)
    js = tmp_path / "e.json"
    relf = str(test_data_dir / "intel" / "intel-head.relations")
    rc = main(["evaluate", "--estimate", str(est), "--reference", relf,
               "--json", str(js)])  # fmt: skip
    assert rc == 0
    s = json.loads(js.read_text())["relations"]
    assert s["n_used"] == 60
    # zero estimate: the error of each relation is its own length
    trans = np.hypot(rel.delta[:, 0], rel.delta[:, 1])
    assert s["trans_m_mean"] == pytest.approx(trans.mean(), rel=1e-6)
    ref = tmp_path / "ref.tum"
    write_tum(ref, stamps + 100.0, poses + np.array([0.1, 0.0, 0.0]))
    rc = main(["evaluate", "--estimate", str(est), "--reference", str(ref), "--time-offset", "-100",
               "--json", str(js)])  # fmt: skip
    assert rc == 0
    pe = json.loads(js.read_text())["pose_errors"]
    assert pe["position_median_m"] == pytest.approx(0.1)
    rc = main(["evaluate", "--estimate", str(est), "--reference", str(ref)])
    assert rc == 1
    assert "no reference stamp matched" in capsys.readouterr().err
