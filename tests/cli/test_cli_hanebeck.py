"""``loc2d reproduce hanebeck``: table, JSON, figures, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from loc2d.cli import main


def test_reproduce_hanebeck_writes_table_json_and_figures(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "figs"
    js = tmp_path / "h.json"
    rc = main(["reproduce", "hanebeck", "--cycles", "1", "--seed", "1", "--json", str(js), "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    for word in ("dead reckoning", "set-membership", "EKF", "pos RMS [cm]", "inside [%]", "init nodes"):
        assert word in text
    data = json.loads(js.read_text())
    sm = data["metrics"]["set_membership"]
    assert sm["pos_max_m"] <= 0.02
    assert sm["inside"] == 1.0
    for name in ("hanebeck_fig4_course.png", "hanebeck_errors.png", "hanebeck_fig2_fusion.png"):
        assert (out / name).stat().st_size > 10_000


@pytest.mark.parametrize(
    "argv",
    [["--cycles", "0"], ["--speed", "-2"], ["--false-rate", "2"], ["--p-miss", "1"], ["--kidnap-at", "-1"]],
)
def test_bad_arguments_give_one_line_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "hanebeck", *argv]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("loc2d: error:")
    assert "\n" not in err
