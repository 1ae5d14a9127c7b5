"""``loc2d simulate ekf``: exit codes, JSON figures, PNG and TUM files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from loc2d.cli import main


def test_simulate_ekf_writes_json_figures_and_tum(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    rc = main(
        [
            "simulate",
            "ekf",
            "--seconds",
            "10",
            "--seed",
            "4",
            "--out",
            str(out),
            "--json",
            str(tmp_path / "r.json"),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "dead_reckoning" in text
    assert text.count("wrote ") == 7
    assert "pos RMS [m]" in text
    data = json.loads((tmp_path / "r.json").read_text())
    ekf = data["clsq"]["ekf"]
    assert ekf["position_rms_m"] < 0.02
    assert ekf["heading_rms_deg"] < 0.5
    assert data["clsq"]["dead_reckoning"]["position_rms_m"] > ekf["position_rms_m"]
    for name in (
        "truth.tum",
        "dead_reckoning.tum",
        "ekf_clsq.tum",
        "ekf_clsq_paths.png",
        "ekf_clsq_errors.png",
        "ekf_clsq_nees.png",
    ):
        assert (out / name).stat().st_size > 0


def test_simulate_ekf_both_methods_without_figures(tmp_path: Path) -> None:
    rc = main(
        ["simulate", "ekf", "--seconds", "5", "--method", "both", "--no-figures", "--process-every", "3",
         "--out", str(tmp_path), "--json", str(tmp_path / "r.json")]
    )  # fmt: skip
    assert rc == 0
    data = json.loads((tmp_path / "r.json").read_text())
    assert set(data) == {"clsq", "olsq"}
    assert not list(tmp_path.glob("*.png"))
    assert (tmp_path / "ekf_olsq.tum").exists()


def test_simulate_ekf_bad_map_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["simulate", "ekf", "--map", str(tmp_path / "nope.json"), "--out", str(tmp_path)])
    assert rc == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("loc2d: error:")
    assert "\n" not in err


def test_simulate_ekf_rejects_out_of_range_flags(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = (("--clutter", "-3"), ("--seconds", "nan"), ("--process-every", "0"), ("--line-cov-scale", "0"))
    for flag, value in bad:
        with pytest.raises(SystemExit):
            main(["simulate", "ekf", flag, value, "--out", str(tmp_path)])
        assert flag in capsys.readouterr().err
