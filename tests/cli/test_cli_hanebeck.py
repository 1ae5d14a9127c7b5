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
    rc = main(
        [
            "reproduce",
            "hanebeck",
            "--cycles",
            "1",
            "--seed",
            "1",
            "--json",
            str(js),
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    for word in ("dead reckoning", "set-membership", "EKF", "pos RMS [cm]", "inside [%]", "init nodes"):
        assert word in text
    for name in ("hanebeck_fig4_course.png", "hanebeck_errors.png", "hanebeck_fig2_fusion.png"):
        assert f"wrote {out / name}" in text
    assert f"wrote {js}" in text
    data = json.loads(js.read_text())
    sm = data["metrics"]["set_membership"]
    assert sm["pos_max_m"] <= 0.02
    assert sm["inside"] == 1.0
    for name in ("hanebeck_fig4_course.png", "hanebeck_errors.png", "hanebeck_fig2_fusion.png"):
        assert (out / name).stat().st_size > 10_000


@pytest.mark.parametrize("argv", [["--speed", "12"], ["--p-miss", "1"]])
def test_bad_arguments_give_one_line_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "hanebeck", *argv]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("loc2d: error:")
    assert argv[0] in err
    assert "\n" not in err


@pytest.mark.parametrize(
    "argv",
    [
        ["--cycles", "0"],
        ["--cycles", "nan"],
        ["--speed", "-2"],
        ["--speed", "nan"],
        ["--false-rate", "2"],
        ["--false-rate", "-3"],
        ["--p-miss", "-0.1"],
        ["--kidnap-at", "-1"],
        ["--seed", "-1"],
    ],
)
def test_out_of_range_flags_are_rejected_by_the_parser(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "hanebeck", *argv])
    assert exc.value.code != 0
    assert f"argument {argv[0]}" in capsys.readouterr().err


def test_flags_not_given_take_the_config_defaults() -> None:
    from loc2d.cli import build_parser
    from loc2d.cli.hanebeck import config_from_args
    from loc2d.experiments.hanebeck import HanebeckConfig

    args = build_parser().parse_args(["reproduce", "hanebeck"])
    assert config_from_args(args) == HanebeckConfig()
    args = build_parser().parse_args(["reproduce", "hanebeck", "--cycles", "3", "--false-rate", "0.05"])
    cfg = config_from_args(args)
    assert cfg.cycles == 3
    assert cfg.goniometer.false_rate == 0.05
    assert cfg.speed == HanebeckConfig().speed
