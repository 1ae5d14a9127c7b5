"""A real Dask cluster on 127.0.0.1: ``dask scheduler`` + two ``dask worker`` processes started by the
test; one worker is killed (SIGKILL) mid-campaign and every run still has exactly one row."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from loc2d.experiments.campaign import Executor, run_campaign
from loc2d.experiments.campaign_spec import parse_campaign
from loc2d.experiments.campaign_table import RESULTS, read_rows

pytest.importorskip("distributed")

SRC = Path(__file__).resolve().parents[2] / "src"


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), *filter(None, [env.get("PYTHONPATH")])])
    return env


def _start(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    fh = log.open("wb")
    return subprocess.Popen([sys.executable, "-m", *args], stdout=fh, stderr=subprocess.STDOUT, env=_env())


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)


def _address(scheduler_file: Path, proc: subprocess.Popen[bytes], timeout: float = 30.0) -> str:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if proc.poll() is not None:
            raise RuntimeError("the scheduler exited")
        try:
            return str(json.loads(scheduler_file.read_text())["address"])
        except (OSError, ValueError, KeyError):
            time.sleep(0.1)
    raise TimeoutError("no scheduler address")


def test_killed_worker_mid_campaign_every_run_once(tmp_path: Path) -> None:
    import distributed

    sfile = tmp_path / "scheduler.json"
    procs: list[subprocess.Popen[bytes]] = []
    try:
        scheduler_args = ["--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
        scheduler_args += ["--scheduler-file", str(sfile)]
        sched = _start(["distributed.cli.dask_scheduler", *scheduler_args], tmp_path / "scheduler.log")
        procs.append(sched)
        addr = _address(sfile, sched)
        worker_args = ["--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"]
        workers = [
            _start(["distributed.cli.dask_worker", addr, *worker_args, f"--name=w{i}"], tmp_path / f"{i}.log")
            for i in range(2)
        ]
        procs.extend(workers)
        with distributed.Client(addr, timeout="20s") as client:
            client.wait_for_workers(2, timeout=30)
            info = client.scheduler_info()["workers"]
            assert len(info) == 2
        victim = workers[0]
        killed: dict[str, Any] = {}

        def kill_after_first(row: dict[str, Any]) -> None:
            if not killed:
                os.kill(victim.pid, signal.SIGKILL)
                victim.wait(timeout=10)
                killed["rows_then"] = len(list((tmp_path / "out" / RESULTS).iterdir()))

        c = parse_campaign({"campaign": {"kind": "teslic2010", "seeds": list(range(8))},
                            "params": {"trials": 2000}})  # fmt: skip
        res = run_campaign(c, tmp_path / "out", Executor(scheduler=addr), on_row=kill_after_first)
        assert killed["rows_then"] < 8  # the worker died while runs were left
        assert victim.returncode == -signal.SIGKILL
        ids = [r.id for r in c.runs()]
        assert sorted(r["id"] for r in res.rows) == sorted(ids)
        parts = sorted(p.stem for p in (tmp_path / "out" / RESULTS).glob("*.parquet"))
        assert parts == sorted(ids)  # one part per run: none lost, none duplicated
        rows = read_rows(tmp_path / "out", ids)
        assert [r["id"] for r in rows] == ids
        assert all(r["status"] == "ok" for r in rows)  # the lost runs were re-run on the other worker
        assert res.n_ran == 8
    finally:
        _stop(procs)
