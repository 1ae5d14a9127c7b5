import json
from pathlib import Path

import pytest

from loc2d.cli import build_parser, main
from loc2d.cli._common import format_table, write_json
from loc2d.errors import InputError, LogFormatError


def test_no_command_prints_help_and_returns_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "usage: loc2d" in capsys.readouterr().out


def test_loc2d_error_becomes_one_line_message(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = build_parser()

    def boom(_args: object) -> int:
        raise LogFormatError("run.log", 17, "ranges", "not a number: 'x'")

    args = parser.parse_args(["bench", "--only"])
    args.func = boom
    monkeypatch.setattr("loc2d.cli.build_parser", lambda: _FixedParser(args))
    assert main(["bench"]) == 1
    err = capsys.readouterr().err
    assert err.strip() == "loc2d: error: run.log:17: field 'ranges': not a number: 'x'"
    assert "Traceback" not in err


class _FixedParser:
    def __init__(self, args: object) -> None:
        self._args = args

    def parse_args(self, _argv: object) -> object:
        return self._args


def test_write_json_replaces_nonfinite(tmp_path: Path) -> None:
    out = tmp_path / "sub" / "x.json"
    write_json(str(out), {"a": float("nan"), "b": [1.0, float("inf")], "c": (1, 2)})
    data = json.loads(out.read_text())
    assert data == {"a": None, "b": [1.0, None], "c": [1, 2]}


def test_write_json_unwritable_path_is_input_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(InputError, match="cannot write"):
        write_json(str(blocker / "x.json"), {})


def test_format_table_aligns_columns() -> None:
    text = format_table(["a", "value"], [("x", 1.5), ("longer", 123456.0)])
    lines = text.splitlines()
    assert len(lines) == 4
    assert len({len(line) for line in lines}) == 1
    assert "1.23e+05" in text


def test_bench_unknown_group_is_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--only", "no_such_group"]) == 1
    assert "unknown bench group" in capsys.readouterr().err
