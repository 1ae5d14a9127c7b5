"""``loc2d reproduce teslic2010``: printed tables, JSON figures, Fig. 2 PNG, exit codes."""

from __future__ import annotations

import json

from loc2d.cli import main


def test_reproduce_teslic2010_writes_json_and_png(tmp_path, capsys):
    out = tmp_path / "figs"
    js = tmp_path / "res" / "t.json"
    args = ["--trials", "2000", "--seed", "1", "--json", str(js), "--out", str(out)]
    rc = main(["reproduce", "teslic2010", *args])
    assert rc == 0
    text = capsys.readouterr().out
    for title in ("Table 1", "Table 2", "Table 3", "Table 4", "Table 5"):
        assert title in text
    assert "162/162 published" in text
    assert "C_r1 = 5.21, C_r2 = 4.39" in text
    data = json.loads(js.read_text())
    assert data["trials"] == 2000
    assert data["seed"] == 1
    assert data["summary"] == {"within": 162, "compared": 162, "failures": 0}
    assert data["cost"]["C_ls"] == 12 * 36 + 52
    t4 = data["tables"]["4"]
    assert len(t4) == 90
    cell = next(c for c in t4 if c["row"] == "sigma_ru" and c["line"] == 2 and c["method"] == "clsq")
    assert cell["published"] == 11.9
    assert abs(cell["value"] - 11.9) <= cell["tolerance"]
    empty = [c for c in data["tables"]["5"] if c["published"] is None]
    assert len(empty) == 18
    assert all(c["value"] is None and c["within"] is None for c in empty)
    png = out / "fig2_relative_complexity.png"
    assert data["fig2"]["png"] == str(png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 5000
    assert len(data["fig2"]["n"]) == 195


def test_reproduce_teslic2010_bad_trials_is_a_one_line_error(tmp_path, capsys):
    rc = main(["reproduce", "teslic2010", "--trials", "1", "--out", str(tmp_path)])
    assert rc == 1
    err = capsys.readouterr().err
    assert err.startswith("loc2d: error:")
    assert "--trials" in err
    assert len(err.strip().splitlines()) == 1


def test_reproduce_teslic2010_unwritable_out_is_a_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = main(["reproduce", "teslic2010", "--trials", "10", "--out", str(blocker / "sub")])
    assert rc == 1
    assert "cannot create folder" in capsys.readouterr().err
