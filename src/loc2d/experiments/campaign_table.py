"""The results table of a campaign: one row per run, appended as runs finish, read back deduplicated.

Layout under the campaign folder::

    campaign.json          the campaign and its runs (id, seed, parameters), written when it starts
    results/<id>.parquet   one part per finished run (``.csv`` when pyarrow is not installed)
    results.parquet        all rows in one file, rewritten (atomically) when a campaign ends
    runs/<id>/             per-run outputs (summary.json, trajectory.tum, ...)

A part is written atomically under the run's id, so a run finishing twice (a retried task) replaces
its row instead of adding one; reading keeps one row per id (the latest ``finished``), whatever mix of
``.parquet`` and ``.csv`` parts a folder holds.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from loc2d._files import atomic_path, write_text
from loc2d.errors import InputError

__all__ = [
    "BASE_COLUMNS",
    "RESULTS",
    "TIMING_MARKERS",
    "figures_only",
    "flatten",
    "have_pyarrow",
    "read_rows",
    "write_combined",
    "write_row",
]

RESULTS = "results"
#: The columns every row starts with (then ``param.<name>`` for each parameter, then the figures).
BASE_COLUMNS = ("id", "kind", "seed", "status", "error", "seconds", "finished")
#: Column names holding times, which differ between two executions of the same run.
TIMING_MARKERS = ("seconds", "ms_per", "per_second", "timings_s", "time_s", "finished")


def have_pyarrow() -> bool:
    try:
        import pyarrow.parquet  # noqa: F401
    except ModuleNotFoundError:
        return False
    return True


def _scalar(v: Any) -> Any:
    if isinstance(v, np.generic):
        v = v.item()
    if v is None or isinstance(v, bool | int | float | str):
        return v
    if isinstance(v, list | tuple | np.ndarray):
        return json.dumps(_plain(v))
    return str(v)


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, np.generic):
        return v.item()
    return v


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts flattened to ``a.b.c`` keys; lists become JSON text; numpy scalars Python ones."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, f"{key}."))
        else:
            out[key] = _scalar(v)
    return out


def figures_only(row: dict[str, Any]) -> dict[str, Any]:
    """A row without its id and timing columns: what two executions of the same run must share."""
    return {k: v for k, v in row.items() if k != "id" and not any(m in k for m in TIMING_MARKERS)}


# ------------------------------------------------------------------------------------------- write
def write_row(folder: str | Path, row: dict[str, Any], *, parquet: bool | None = None) -> Path:
    """Write one run's row as ``results/<id>.parquet`` (``.csv`` without pyarrow), atomically."""
    use_parquet = have_pyarrow() if parquet is None else parquet
    parts = Path(folder) / RESULTS
    if use_parquet:
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = parts / f"{row['id']}.parquet"
        with atomic_path(path) as tmp:
            pq.write_table(pa.Table.from_pylist([row]), tmp)
        _remove_other(parts / f"{row['id']}.csv")
        return path
    path = parts / f"{row['id']}.csv"
    write_text(path, _csv_text([row]))
    return path


def _remove_other(path: Path) -> None:
    if path.exists():
        path.unlink()


def _columns(rows: Sequence[dict[str, Any]]) -> list[str]:
    cols: dict[str, None] = dict.fromkeys(BASE_COLUMNS)
    for r in rows:
        cols.update(dict.fromkeys(r))
    return list(cols)


def _csv_text(rows: Sequence[dict[str, Any]]) -> str:
    buf = io.StringIO()
    cols = _columns(rows)
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow(["" if r.get(c) is None else _csv_cell(r[c]) for c in cols])
    return buf.getvalue()


def _csv_cell(v: Any) -> str:
    if isinstance(v, float):
        return repr(v)  # round-trips exactly
    return str(v)


def _arrow_table(rows: Sequence[dict[str, Any]]) -> Any:
    """All rows as one Arrow table; a column mixing types (e.g. a number in one run, text in another)
    is stored as text."""
    import pyarrow as pa

    cols = _columns(rows)
    full = [{c: r.get(c) for c in cols} for r in rows]
    try:
        return pa.Table.from_pylist(full)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        pass
    mixed = set()
    for c in cols:
        kinds = {type(r[c]) for r in full if r[c] is not None}
        if len(kinds - {int, float}) > 0 and len(kinds) > 1:
            mixed.add(c)
    fixed = [{c: (None if v is None else str(v)) if c in mixed else v for c, v in r.items()} for r in full]
    return pa.Table.from_pylist(fixed)


def write_combined(folder: str | Path, rows: Sequence[dict[str, Any]]) -> Path:
    """All rows in one file, ``results.parquet`` (or ``results.csv``), rewritten atomically."""
    if have_pyarrow():
        import pyarrow.parquet as pq

        path = Path(folder) / f"{RESULTS}.parquet"
        with atomic_path(path) as tmp:
            pq.write_table(_arrow_table(rows), tmp)
        return path
    return write_text(Path(folder) / f"{RESULTS}.csv", _csv_text(rows))


# -------------------------------------------------------------------------------------------- read
def _parse_cell(text: str) -> Any:
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        v = float(text)
    except ValueError:
        return text
    return v if math.isfinite(v) or text.lower() in ("nan", "inf", "-inf") else text


def _read_part(path: Path) -> list[dict[str, Any]]:
    if path.suffix == ".parquet":
        if not have_pyarrow():
            raise InputError(f"{path}: reading Parquet needs pyarrow: pip install 'loc2d[dask]'")
        import pyarrow.parquet as pq

        try:
            rows: list[dict[str, Any]] = pq.read_table(path).to_pylist()
        except Exception as exc:  # pyarrow raises assorted errors for a broken file
            raise InputError(f"{path}: not a results part: {exc}") from None
        return rows
    with path.open(newline="", encoding="utf-8") as fh:
        return [{k: _parse_cell(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def read_rows(folder: str | Path, order: Iterable[str] = ()) -> list[dict[str, Any]]:
    """Every row under ``folder/results/``, one per id (the latest ``finished``), in ``order`` (ids)
    first and then by id."""
    parts = Path(folder) / RESULTS
    best: dict[str, dict[str, Any]] = {}
    if parts.is_dir():
        for path in sorted(parts.iterdir()):
            if path.name.startswith(".") or path.suffix not in (".parquet", ".csv"):
                continue
            for row in _read_part(path):
                rid = str(row.get("id"))
                old = best.get(rid)
                if old is None or str(row.get("finished") or "") >= str(old.get("finished") or ""):
                    best[rid] = {k: v for k, v in row.items() if v is not None or k in BASE_COLUMNS}
    rank = {rid: i for i, rid in enumerate(order)}
    return sorted(best.values(), key=lambda r: (rank.get(str(r["id"]), len(rank)), str(r["id"])))
