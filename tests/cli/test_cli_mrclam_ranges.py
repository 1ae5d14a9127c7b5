"""`loc2d mrclam --ranges` on the committed fixture (robot 1, the first 30 s of Dataset 7): the
range–bearing run is labelled, starts from the range vote and tracks."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from loc2d.cli import main


def test_mrclam_ranges_is_labelled_and_tracks(
    test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r.json"
    argv = ["mrclam", str(test_data_dir / "mrclam"), "--robot", "1", "--estimator", "both", "--ranges",
            "--association", "barcodes", "--json", str(out), "--out", str(tmp_path / "figs"),
            "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "EKF bank [barcodes] [ranges]" in text
    res = json.loads(out.read_text())["results"][0]
    names = {e["estimator"] for e in res["estimators"]}
    assert names == {"EKF bank [barcodes] [ranges]", "set-membership [barcodes] [ranges]"}
    for e in res["estimators"]:
        assert math.isfinite(e["position_median_m"])
        assert e["position_median_m"] < 0.5
    assert (tmp_path / "figs" / "robot1_ekf_bank_barcodes_ranges.tum").is_file()
