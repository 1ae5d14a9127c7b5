"""Tests of ``loc2d demo`` (first version: one simulated office scan → lines with covariances)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from loc2d.cli import main
from loc2d.experiments.scan_lines import ScanLinesConfig
from loc2d.experiments.scan_lines import run as run_scan_lines
from loc2d.plot.scan import band_polygon


def test_cli_demo_prints_table_and_writes_png_and_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "figs"
    js = tmp_path / "demo.json"
    assert main(["demo", "--seed", "3", "--seconds", "20", "--out", str(out), "--json", str(js)]) == 0
    text = capsys.readouterr().out
    assert "clsq" in text
    assert "olsq" in text
    assert "sigma_r [mm]" in text
    assert "files:" not in text
    assert text.count("wrote ") == 6 + 2 + 1  # TUM + run figures, scan figures, the JSON
    full = json.loads(js.read_text())
    ekf, dr = full["ekf"]["ekf"], full["ekf"]["dead_reckoning"]
    # the main job: the EKF localizes to centimetres while dead reckoning drifts
    assert ekf["position_rms_m"] < 0.02
    assert ekf["heading_rms_deg"] < 0.5
    assert dr["position_rms_m"] > 5 * ekf["position_rms_m"]
    for f in full["ekf"]["files"].values():
        assert Path(f).is_file()
    assert "ekf (clsq)" in text
    data = full["scan_lines"]
    assert data["seed"] == 3
    assert data["scanner"]["n_beams"] == 361
    for method in ("clsq", "olsq"):
        lines = data["methods"][method]["lines"]
        assert len(lines) >= 3
        for ln in lines:
            assert ln["points"] >= 5
            assert ln["r_m"] >= 0
            assert 0 < ln["sigma_r_mm"] < 1000
    for f in data["figures"]:
        p = Path(f)
        assert p.is_file()
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data["figures"]) == 2


def test_cli_demo_is_reproducible_and_seed_matters() -> None:
    a, b, c = (run_scan_lines(ScanLinesConfig(seed=s)).summary() for s in (5, 5, 6))
    assert a["methods"] == b["methods"]
    assert a["methods"] != c["methods"]
    # both methods see the same segments (same points), with close parameters
    la, lo = a["methods"]["clsq"]["lines"], a["methods"]["olsq"]["lines"]
    assert [x["points"] for x in la] == [x["points"] for x in lo]
    for x, y in zip(la, lo, strict=True):
        assert abs(x["r_m"] - y["r_m"]) < 0.05


def test_cli_demo_bad_arguments_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):  # argparse: the numeric types of loc2d.cli._common
        main(["demo", "--seed", "-1", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert "--seed" in err
    assert "Traceback" not in err
    with pytest.raises(SystemExit):
        main(["demo", "--seconds", "nan", "--out", str(tmp_path)])
    assert "--seconds" in capsys.readouterr().err
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    assert main(["demo", "--out", str(blocker / "sub")]) == 1
    err = capsys.readouterr().err
    assert "cannot create folder" in err
    assert "Traceback" not in err


def test_plot_band_polygon_width_follows_covariance() -> None:
    """The band's half-width at position t along the line is n σ(t), σ(t)² = σr² − 2t σrψ + t² σψ²."""
    cov = np.array([[1e-4, 2e-5], [2e-5, 1e-4]])
    ends = np.array([[2.0, -1.0], [2.0, 1.0]])  # on the line r = 2, ψ = 0 (x = 2)
    poly = band_polygon(2.0, 0.0, cov, ends, n_sigma=3.0, n=5)
    upper, lower = poly[:5], poly[5:][::-1]
    t = upper[:, 1]  # direction (-sin ψ, cos ψ) = +y
    half = (upper[:, 0] - lower[:, 0]) / 2
    np.testing.assert_allclose(half, 3 * np.sqrt(1e-4 - 2 * t * 2e-5 + t * t * 1e-4))
    np.testing.assert_allclose((upper[:, 0] + lower[:, 0]) / 2, 2.0)
    assert math.isclose(t[0], -1.0)
    assert math.isclose(t[-1], 1.0)
