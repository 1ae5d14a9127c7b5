"""``loc2d campaign run|show`` and the reproductions' ``--scheduler``/``--chunks``."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from loc2d.cli import main


def _toml(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "c.toml"
    path.write_text(body)
    return path


TESLIC = '[campaign]\nname = "t"\nkind = "teslic2010"\nseeds = [0, 1]\n[grid]\ntrials = [30, 1]\n'


def test_run_and_show(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, js = tmp_path / "out", tmp_path / "r.json"
    rc = main(["campaign", "run", str(_toml(tmp_path, TESLIC)), "--serial", "--out", str(out),
               "--no-progress", "--json", str(js)])  # fmt: skip
    assert rc == 1  # two of the four runs failed (trials = 1)
    text = capsys.readouterr().out
    assert "4 runs of teslic2010 on serial" in text
    assert "4 runs: 4 ran, 0 already done, 2 failed" in text
    data = json.loads(js.read_text())
    assert (data["n_runs"], data["n_failed"]) == (4, 2)
    assert [r["status"] for r in data["rows"]] == ["ok", "ok", "failed", "failed"]
    assert main(["campaign", "show", str(out)]) == 0
    shown = capsys.readouterr().out
    for r in data["rows"]:
        assert r["id"] in shown
    assert "4 rows: 2 ok, 2 failed" in shown
    assert main(["campaign", "show", str(out), "--columns", "t4.sigma_ru.L1.clsq"]) == 0
    assert "t4.sigma_ru.L1.clsq" in capsys.readouterr().out
    rc = main(["campaign", "run", str(tmp_path / "c.toml"), "--serial", "--out", str(out), "--no-progress"])
    assert "2 ran, 2 already done" in capsys.readouterr().out


def test_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: Any) -> None:
    bad = _toml(tmp_path, '[campaign]\nkind = "teslic2010"\n[grid]\ntrials = ["many"]\n')
    assert main(["campaign", "run", str(bad), "--serial"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("loc2d: error: ")
    assert "grid.trials[0]: must be an integer" in err
    assert "\n" not in err
    assert main(["campaign", "show", str(tmp_path / "nothing")]) == 1
    assert "not a campaign folder" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if Dask were not installed
    ok = _toml(tmp_path, TESLIC)
    assert main(["campaign", "run", str(ok), "--workers", "2", "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip()
    assert "pip install 'loc2d[dask]'" in err
    assert "\n" not in err


def test_help_imports_no_dask() -> None:
    code = (
        "import sys\nfrom loc2d.cli import main\ntry:\n    main(['campaign', 'run', '--help'])\n"
        "except SystemExit:\n    pass\n"
        "heavy = ('dask', 'distributed', 'numba', 'matplotlib', 'pyarrow')\n"
        "print(sorted(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0"
    ) as cluster:
        yield str(cluster.scheduler_address)


def _figures(path: Path) -> Any:
    data = json.loads(path.read_text())
    data.pop("elapsed_s", None)
    data.pop("timings_s", None)
    data.get("init", {}).pop("time_s", None)
    data.get("fig2", {}).pop("png", None)
    data.pop("figures", None)
    return data


def test_teslic_chunks_on_a_scheduler_equal_the_same_chunks_here(tmp_path: Path, scheduler: str) -> None:
    common = ["reproduce", "teslic2010", "--trials", "60", "--chunks", "2", "--no-progress"]
    assert main([*common, "--out", str(tmp_path / "a"), "--json", str(tmp_path / "a.json")]) == 0
    assert main([*common, "--scheduler", scheduler, "--out", str(tmp_path / "b"),
                 "--json", str(tmp_path / "b.json")]) == 0  # fmt: skip
    a, b = _figures(tmp_path / "a.json"), _figures(tmp_path / "b.json")
    assert a == b
    assert a["trials"] == 60


def test_hanebeck_on_a_scheduler_equals_the_local_run(tmp_path: Path, scheduler: str) -> None:
    common = ["reproduce", "hanebeck", "--cycles", "1", "--seed", "3", "--no-figures", "--no-progress"]
    assert main([*common, "--json", str(tmp_path / "a.json")]) == 0
    assert main([*common, "--scheduler", scheduler, "--json", str(tmp_path / "b.json")]) == 0
    a, b = _figures(tmp_path / "a.json"), _figures(tmp_path / "b.json")
    assert a == b
    assert a["n_events"] > 0
