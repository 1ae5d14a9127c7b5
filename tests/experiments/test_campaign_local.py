"""Campaign execution in one process: serial vs an in-process Dask cluster, failures, resume, table."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from loc2d.experiments.campaign import Executor, run_campaign
from loc2d.experiments.campaign_spec import parse_campaign
from loc2d.experiments.campaign_table import figures_only, read_rows, write_row

HEAD = "intel/intel-corrected-head.log.gz"


def _teslic(trials: list[int], seeds: list[int]) -> Any:
    head = {"kind": "teslic2010", "name": "t", "seeds": seeds}
    return parse_campaign({"campaign": head, "grid": {"trials": trials}})


def test_serial_and_in_process_cluster_give_identical_rows_and_a_failure_is_recorded(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    c = _teslic([30, 1], [0, 1])  # trials = 1 fails in the experiment (it needs >= 2)
    serial = run_campaign(c, tmp_path / "serial", Executor(workers=0))
    dask = run_campaign(c, tmp_path / "dask", Executor(workers=2, processes=False))
    assert serial.n_ran == dask.n_ran == 4
    assert [r["id"] for r in serial.rows] == [r["id"] for r in dask.rows] == [r.id for r in c.runs()]
    for a, b in zip(serial.rows, dask.rows, strict=True):
        assert figures_only(a) == figures_only(b)
    failed = [r for r in dask.rows if r["status"] == "failed"]
    assert [r["param.trials"] for r in failed] == [1, 1]
    assert all("trials must be an integer >= 2" in r["error"] and "\n" not in r["error"] for r in failed)
    ok = [r for r in dask.rows if r["status"] == "ok"]
    assert len(ok) == 2
    assert all(r["error"] is None and r["compared"] == 162 and r["seconds"] > 0 for r in ok)
    assert ok[0]["t5.sigma_ru.L2.clsq"] != ok[1]["t5.sigma_ru.L2.clsq"]  # seeds differ
    # per-run outputs under the campaign folder; the combined table beside the parts
    summary = json.loads((tmp_path / "dask" / "runs" / ok[0]["id"] / "summary.json").read_text())
    assert summary["trials"] == 30
    assert Path(dask.table).is_file()
    assert not (tmp_path / "dask" / "runs" / failed[0]["id"]).exists()


def test_resume_skips_finished_runs_and_retries_failed_ones(tmp_path: Path) -> None:
    c = _teslic([30, 1], [0])
    first = run_campaign(c, tmp_path, Executor(workers=0))
    assert (first.n_ran, first.n_skipped, first.n_failed) == (2, 0, 1)
    ok_id = next(r["id"] for r in first.rows if r["status"] == "ok")
    stamp = next(r["finished"] for r in first.rows if r["status"] == "ok")
    seen: list[str] = []
    again = run_campaign(c, tmp_path, Executor(workers=0), on_row=lambda row: seen.append(row["id"]))
    assert (again.n_ran, again.n_skipped) == (1, 1)
    assert ok_id not in seen
    assert next(r["finished"] for r in again.rows if r["id"] == ok_id) == stamp
    # growing the grid runs only the new point
    bigger = run_campaign(_teslic([30, 1, 50], [0]), tmp_path, Executor(workers=0))
    assert (bigger.n_ran, bigger.n_skipped) == (2, 1)
    assert len(list((tmp_path / "results").glob("*.parquet"))) == 3


def test_table_keeps_one_row_per_id_in_parquet_and_csv(tmp_path: Path) -> None:
    row = {"id": "abc", "kind": "k", "seed": 0, "status": "ok", "error": None, "seconds": 1.5,
           "finished": "2026-01-01T00:00:00", "x": 0.1 + 0.2, "flag": True, "name": "a,b"}  # fmt: skip
    write_row(tmp_path, row, parquet=False)
    (back,) = read_rows(tmp_path)
    assert back == row  # CSV round-trips floats, bools and quoted text exactly
    newer = {**row, "finished": "2026-01-02T00:00:00", "x": 2.0}
    write_row(tmp_path, newer, parquet=True)  # replaces the CSV part of the same id
    write_row(tmp_path, newer, parquet=True)
    write_row(tmp_path, {**row, "id": "def"}, parquet=False)
    rows = read_rows(tmp_path, order=["def", "abc"])
    assert [r["id"] for r in rows] == ["def", "abc"]
    assert rows[1]["x"] == 2.0


def test_log_localize_runs_with_strides_write_trajectories(tmp_path: Path, test_data_dir: Path) -> None:
    from loc2d.experiments.logs import MapFromLogConfig, build_map
    from loc2d.io.scanlog import LogSource
    from loc2d.io.tum import read_tum

    log = test_data_dir / HEAD
    build_map(MapFromLogConfig(LogSource(str(log)))).line_map.save(tmp_path / "map.json")
    c = parse_campaign(
        {"campaign": {"kind": "log_localize"}, "params": {"log": str(log), "map": "map.json"},
         "grid": {"stride": [1, 2]}},
        source=str(tmp_path / "c.toml"),
    )  # fmt: skip
    res = run_campaign(c, tmp_path / "out", Executor(workers=0))
    assert [r["status"] for r in res.rows] == ["ok"] * 2
    assert [r["summary.n_scans"] for r in res.rows] == [16, 8]
    for r in res.rows:
        stamps, poses = read_tum(tmp_path / "out" / "runs" / r["id"] / "trajectory.tum")
        assert stamps.shape == (r["summary.n_scans"],)
        assert json.loads(r["final_pose"]) == pytest.approx(poses[-1].tolist(), abs=1e-8)
