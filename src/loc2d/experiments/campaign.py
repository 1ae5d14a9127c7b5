"""Campaigns: many runs of one experiment over a parameter grid and seeds, on ``dask.distributed``.

`run_campaign` expands a campaign (`loc2d.experiments.campaign_spec`), skips the runs whose row in the
campaign folder's results table is ``ok`` (a campaign is resumable), and executes the others with an
`Executor`:

- by default a local Dask cluster of worker *processes* on this machine (``workers`` processes, one
  thread each: the runs are numpy/numba code holding the GIL);
- an existing cluster (``scheduler="tcp://HOST:PORT"``);
- serially in this process (``workers=0``): the same function, for comparison and where Dask is not
  installed.

Each run calls its experiment's ``run(config, rng=seed)`` (`execute_run`, in the worker) and returns a
row: id, kind, seed, status (``ok``/``failed``), error text, seconds, the parameters
(``param.<name>``) and the run's ``.summary()`` flattened. The client appends the row to the results
table as the run finishes (`loc2d.experiments.campaign_table`) and writes the run's files under
``runs/<id>/`` — workers need to read the inputs (logs, maps) but write nothing, so a remote cluster
needs no shared folder for outputs. A run that raises is recorded as failed with its error and the
others go on. A worker that dies mid-run (killed, out of memory) loses its task to the scheduler,
which runs it again on another worker (up to Dask's ``distributed.scheduler.allowed-failures``), after
which the run is recorded as failed: never lost, and the table holds each id once.

Dask is imported only inside the functions here (`require_dask`): nothing in the core imports it.
This module writes files: it is the campaign's driver, called by ``loc2d campaign run``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import time
import traceback
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from loc2d._files import atomic_write, write_text
from loc2d._progress import Progress, track
from loc2d._result import Table
from loc2d.errors import InputError, Loc2dError
from loc2d.experiments.campaign_kinds import KINDS, Trajectory
from loc2d.experiments.campaign_spec import Campaign, RunSpec
from loc2d.experiments.campaign_table import flatten, read_rows, write_combined, write_row

__all__ = [
    "CampaignResult",
    "DaskMissingError",
    "Executor",
    "execute",
    "execute_run",
    "failed_row",
    "require_dask",
    "run_campaign",
]

T = TypeVar("T")
R = TypeVar("R")

#: Dask's install hint, in every message about a missing Dask.
DASK_HINT = "pip install 'loc2d[dask]'"


class DaskMissingError(Loc2dError):
    """dask.distributed is not installed."""


def require_dask() -> Any:
    """The ``distributed`` module, or `DaskMissingError` with the install hint."""
    try:
        import distributed
    except ModuleNotFoundError:
        raise DaskMissingError(
            f"running on Dask needs dask.distributed: {DASK_HINT} (or run serially with --workers 0)"
        ) from None
    return distributed


@dataclass(frozen=True)
class Executor:
    """Where runs execute.

    ``workers``: local Dask worker processes (0: serially in this process); ``scheduler``: the address
    of an existing Dask scheduler (``workers`` is then ignored); ``processes=False`` makes the local
    cluster's workers threads of this process (tests); ``retries``: how often Dask re-runs a task that
    raised (a run's own errors are caught and recorded, so this covers failures around it).
    """

    workers: int = 2
    scheduler: str | None = None
    processes: bool = True
    retries: int = 2

    def __post_init__(self) -> None:
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 0:
            raise InputError(f"--workers must be an integer >= 0, got {self.workers!r}")
        if self.retries < 0:
            raise InputError(f"retries must be >= 0, got {self.retries}")

    @property
    def serial(self) -> bool:
        return self.scheduler is None and self.workers == 0

    def describe(self) -> str:
        if self.scheduler is not None:
            return f"Dask cluster at {self.scheduler}"
        if self.serial:
            return "serial (this process)"
        what = "processes" if self.processes else "threads"
        return f"local Dask cluster, {self.workers} worker {what} x 1 thread"


@contextlib.contextmanager
def _client(executor: Executor) -> Iterator[Any]:
    distributed = require_dask()
    if executor.scheduler is not None:
        try:
            client = distributed.Client(executor.scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            why = " ".join(str(exc).split())
            raise InputError(f"--scheduler {executor.scheduler}: cannot connect: {why}") from None
        try:
            yield client
        finally:
            client.close()
        return
    cluster = distributed.LocalCluster(
        n_workers=executor.workers,
        threads_per_worker=1,
        processes=executor.processes,
        dashboard_address=":0",
        silence_logs=40,
    )
    try:
        client = distributed.Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def execute(
    fn: Callable[[T], R],
    items: Sequence[tuple[str, T]],
    executor: Executor,
    *,
    progress: Progress | None = None,
    desc: str = "runs",
) -> Iterator[tuple[str, R | BaseException]]:
    """Apply ``fn`` to each ``(key, item)`` and yield ``(key, result)`` as each finishes.

    ``fn`` must be a module-level function (Dask workers import it by name). A task that failed on
    the cluster (it raised after its retries, or its workers kept dying) yields its exception instead
    of a result; serially, an exception from ``fn`` propagates.
    """
    if not items:
        return
    if executor.serial:
        for key, item in track(items, progress, total=len(items), desc=desc):
            yield key, fn(item)
        return
    distributed = require_dask()
    tag = uuid.uuid4().hex[:8]  # keys unique per submission: an old campaign's tasks are not reused
    with _client(executor) as client:
        futures = [
            client.submit(fn, item, key=f"loc2d-{key}-{tag}", pure=False, retries=executor.retries)
            for key, item in items
        ]
        keys = {fut.key: key for fut, (key, _) in zip(futures, items, strict=True)}
        done = distributed.as_completed(futures)
        for fut in track(done, progress, total=len(items), desc=desc):
            key = keys[fut.key]
            try:
                result: R | BaseException = fut.result()
            except Exception as exc:  # the task's error or KilledWorker, as Dask reports it
                result = exc
            yield key, result
            fut.release()


# --------------------------------------------------------------------------------------- one run
def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="microseconds")


def _base_row(spec: RunSpec) -> dict[str, Any]:
    row: dict[str, Any] = {"id": spec.id, "kind": spec.kind, "seed": spec.seed, "status": "ok", "error": None}
    row.update({f"param.{k}": (str(v) if isinstance(v, list) else v) for k, v in spec.params})
    return row


def failed_row(spec: RunSpec, error: str, seconds: float | None = None) -> dict[str, Any]:
    """The row of a run that did not produce a result."""
    row = _base_row(spec)
    row.update({"status": "failed", "error": error, "seconds": seconds, "finished": _now()})
    return row


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or "(no message)"
    return f"{type(exc).__name__}: {text}"


def execute_run(spec: RunSpec) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run one campaign run (in a worker, or serially): its row and its files.

    The experiment's errors are caught: the row is then ``failed`` with the error's one line (a
    `Loc2dError`'s message, or the exception type and message plus where it was raised).
    """
    row = _base_row(spec)
    t0 = time.perf_counter()
    try:
        out = KINDS[spec.kind].execute(spec.resolved(), spec.seed)
    except Exception as exc:  # a run's failure is recorded, never raised: the other runs go on
        err = _one_line(exc)
        if not isinstance(exc, Loc2dError):
            frame = traceback.extract_tb(exc.__traceback__)[-1]
            err += f" (at {Path(frame.filename).name}:{frame.lineno})"
        return failed_row(spec, err, time.perf_counter() - t0), {}
    row["seconds"] = time.perf_counter() - t0
    row["finished"] = _now()
    for k, v in flatten(out.figures).items():
        row.setdefault(k, v)
    return row, {"summary.json": out.summary, **out.files}


def _write_files(folder: Path, files: dict[str, Any]) -> None:
    import json

    import numpy as np

    from loc2d.io.tum import write_tum

    for name, content in files.items():
        path = folder / name
        if isinstance(content, Trajectory):
            write_tum(path, content.stamps, content.poses, header=content.header or None)
        elif isinstance(content, str):
            write_text(path, content)
        else:
            with atomic_write(path) as fh:
                json.dump(content, fh, indent=2, default=lambda o: np.asarray(o).tolist())


# ---------------------------------------------------------------------------------------- campaign
@dataclass(frozen=True, eq=False)
class CampaignResult:
    """What `run_campaign` did: the rows of the campaign's runs (in expansion order), how many ran,
    were skipped (already ``ok``) or failed, the wall time [s] and where the table is."""

    campaign: Campaign
    rows: tuple[dict[str, Any], ...]
    n_ran: int
    n_skipped: int
    seconds: float
    executor: str
    folder: str
    table: str

    @property
    def n_failed(self) -> int:
        return sum(r.get("status") != "ok" for r in self.rows)

    def summary(self) -> dict[str, Any]:
        return {
            "campaign": self.campaign.name,
            "kind": self.campaign.kind,
            "source": self.campaign.source,
            "executor": self.executor,
            "n_runs": len(self.rows),
            "n_ran": self.n_ran,
            "n_skipped": self.n_skipped,
            "n_failed": self.n_failed,
            "seconds": self.seconds,
            "folder": self.folder,
            "table": self.table,
            "rows": list(self.rows),
        }

    def tables(self) -> tuple[Table, ...]:
        headers, rows = row_table(self.rows, self.campaign.grid_keys, KINDS[self.campaign.kind].headline)
        notes = [
            f"{len(self.rows)} runs: {self.n_ran} ran, {self.n_skipped} already done, "
            f"{self.n_failed} failed; {self.seconds:.1f} s on {self.executor}"
        ]
        return (Table.of(f"campaign {self.campaign.name} ({self.campaign.kind})", headers, rows, notes),)


def row_table(
    rows: Sequence[dict[str, Any]], grid_keys: Sequence[str], headline: Sequence[str]
) -> tuple[list[str], list[list[Any]]]:
    """Headers and cells of the printed table: id, status, seconds, the grid's parameters, seed and
    the kind's headline figures (an error instead of the figures for a failed run)."""
    params = [f"param.{k}" for k in grid_keys]
    cols = ["id", "status", "seconds", *params, "seed", *headline]
    out = []
    for r in rows:
        cells: list[Any] = [r.get(c) if r.get(c) is not None else "-" for c in cols]
        if r.get("status") != "ok" and headline:
            cells[len(cols) - len(headline)] = str(r.get("error"))[:60]
            for i in range(len(cols) - len(headline) + 1, len(cols)):
                cells[i] = ""
        out.append(cells)
    return [c.removeprefix("param.").removeprefix("summary.") for c in cols], out


def _manifest(campaign: Campaign, runs: Sequence[RunSpec]) -> dict[str, Any]:
    return {
        "name": campaign.name,
        "kind": campaign.kind,
        "source": str(Path(campaign.source).resolve()) if campaign.source else "",
        "description": campaign.description,
        "grid": list(campaign.grid_keys),
        "headline": list(KINDS[campaign.kind].headline),
        "runs": [{"id": r.id, "seed": r.seed, "params": dict(r.params)} for r in runs],
    }


def run_campaign(
    campaign: Campaign,
    folder: str | Path,
    executor: Executor | None = None,
    *,
    progress: Progress | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> CampaignResult:
    """Execute the campaign's runs not yet ``ok`` in ``folder`` (see the module docstring).

    ``on_row`` is called with each row after it was written (for a caller's own reporting).
    """
    import json

    ex = executor or Executor()
    out = Path(folder)
    runs = campaign.runs()
    write_text(out / "campaign.json", json.dumps(_manifest(campaign, runs), indent=2))
    ids = [r.id for r in runs]
    done = {r["id"] for r in read_rows(out, ids) if r.get("status") == "ok"}
    pending = [r for r in runs if r.id not in done]
    by_id = {r.id: r for r in pending}
    if ex.retries != campaign.retries and executor is None:
        ex = Executor(ex.workers, ex.scheduler, ex.processes, campaign.retries)
    t0 = time.perf_counter()
    n_ran = 0
    for rid, result in execute(execute_run, [(r.id, r) for r in pending], ex, progress=progress,
                               desc=f"campaign {campaign.name}"):  # fmt: skip
        files: dict[str, Any]
        if isinstance(result, BaseException):
            row, files = failed_row(by_id[rid], f"run lost on the cluster: {_one_line(result)}"), {}
        else:
            row, files = result
        if files:
            _write_files(out / "runs" / rid, files)
        write_row(out, row)
        n_ran += 1
        if on_row is not None:
            on_row(row)
    seconds = time.perf_counter() - t0
    all_rows = read_rows(out, ids)
    table = write_combined(out, all_rows)
    mine = tuple(r for r in all_rows if r["id"] in set(ids))
    return CampaignResult(
        campaign, mine, n_ran, len(runs) - len(pending), seconds, ex.describe(), str(out), str(table)
    )
