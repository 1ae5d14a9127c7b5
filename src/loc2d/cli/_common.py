"""Shared CLI helpers: argument types, JSON output, the one table formatter, progress bars, "wrote".

Every subcommand module imports only this, `loc2d.errors` and the standard library at its top; it
imports experiments (numpy, numba, matplotlib) inside its ``run`` functions, so that ``loc2d --help``
stays fast.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from loc2d.errors import InputError

if TYPE_CHECKING:
    from loc2d._progress import Progress
    from loc2d._result import Result, Table

T = TypeVar("T")


# -- arguments ----------------------------------------------------------------------------------


def add_json_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="PATH", default=None, help="write the figures as JSON here")


def add_out_arg(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument(
        "--out", metavar="DIR", default=default, help=f"output folder (default ./{default} in this folder)"
    )


def add_progress_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _number(
    kind: Callable[[str], float], test: Callable[[float], bool], what: str
) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not (math.isfinite(v) and test(v)):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v

    parse.__name__ = what  # argparse names the type in its messages
    return parse


#: argparse ``type=`` values: finite numbers in a range (NaN and inf are rejected everywhere).
finite_float = _number(float, lambda v: True, "a finite number")
positive_float = _number(float, lambda v: v > 0, "a number > 0")
nonnegative_float = _number(float, lambda v: v >= 0, "a number >= 0")
fraction = _number(float, lambda v: 0 <= v <= 1, "a number in [0, 1]")
positive_int = _number(int, lambda v: v > 0, "an integer > 0")
nonnegative_int = _number(int, lambda v: v >= 0, "an integer >= 0")


def parse_numbers(text: str | Sequence[str], count: int, flag: str, what: str) -> tuple[float, ...]:
    """``count`` finite numbers from ``"a,b,c"`` or ``["a", "b", "c"]`` (an option with ``nargs="+"``).

    Raises `InputError` naming ``flag`` and the expected form ``what`` (e.g. ``"X,Y,DEG"``).
    """
    parts = [text] if isinstance(text, str) else list(text)
    tokens = [t.strip() for part in parts for t in part.replace(",", " ").split()]
    try:
        values = tuple(float(t) for t in tokens)
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        shown = " ".join(parts)
        raise InputError(f"{flag}: expected {count} finite numbers {what}, got {shown!r}")
    return values


#: Options whose values may start with "-" (a negative coordinate) and may come as one "a,b,c"
#: token or as separate tokens; `join_value_options` rewrites them before argparse sees them.
VALUE_OPTIONS = {"--initial-pose": 3, "--camera-offset": 2}


def join_value_options(argv: Sequence[str], options: dict[str, int] | None = None) -> list[str]:
    """Rewrite ``--opt -1.5,2,90`` and ``--opt -1.5 2 90`` as ``--opt=-1.5,2,90``.

    argparse takes a token starting with "-" that is not a plain negative number for an option, so
    ``--initial-pose -0.09,-0.09,6`` failed. Up to ``n`` following number-like tokens are joined.
    """
    opts = VALUE_OPTIONS if options is None else options
    out: list[str] = []
    i = 0
    args = list(argv)
    while i < len(args):
        a = args[i]
        n = opts.get(a)
        if n is None or i + 1 >= len(args):
            out.append(a)
            i += 1
            continue
        vals: list[str] = []
        j = i + 1
        while j < len(args) and len(vals) < n and _number_like(args[j]):
            vals.append(args[j])
            if "," in args[j]:
                break
            j += 1
        if vals:
            out.append(f"{a}={','.join(vals)}")
            i = i + 1 + len(vals)
        else:
            out.append(a)
            i += 1
    return out


def _number_like(token: str) -> bool:
    parts = token.replace(",", " ").split()
    if not parts:
        return False
    try:
        for t in parts:
            float(t)
    except ValueError:
        return False
    return True


# -- progress -----------------------------------------------------------------------------------


def progress_from_args(args: argparse.Namespace) -> Progress | None:
    """A tqdm bar factory on stderr, or None with ``--no-progress`` or without tqdm installed."""
    if getattr(args, "no_progress", False):
        return None
    try:
        from tqdm import tqdm
    except ModuleNotFoundError:
        return None

    def bar(iterable: Iterable[T], *, total: int | None = None, desc: str = "") -> Iterable[T]:
        shown: Iterable[T] = tqdm(
            iterable, total=total, desc=desc, file=sys.stderr, leave=False, dynamic_ncols=True
        )
        return shown

    return bar


# -- output -------------------------------------------------------------------------------------


def wrote(path: str | Path) -> None:
    """The one message every command prints for each file it wrote."""
    print(f"wrote {path}")


def _jsonable(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | None, data: Any) -> None:
    """Write ``data`` as JSON to ``path`` atomically (NaN/inf become null) and say so; no-op for None."""
    if path is None:
        return
    from loc2d._files import write_text

    wrote(write_text(path, json.dumps(_jsonable(data), indent=2)))


def ensure_dir(path: str | Path) -> Path:
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{p}: exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{p}: cannot create folder: {exc.strerror}") from None
    return p


def _cell(v: Any) -> str:
    if isinstance(v, float) or type(v).__name__.startswith("float"):
        f = float(v)
        if f == 0 or not math.isfinite(f):
            return f"{f:g}"
        a = abs(f)
        if a >= 1e4 or a < 1e-3:
            return f"{f:.3g}"
        return f"{f:.4g}"
    return str(v)


def format_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A plain fixed-width text table (the one formatter of the CLI)."""
    cells = [[_cell(v) for v in row] for row in rows]
    widths = [len(h) for h in headers]
    for row in cells:
        for i, c in enumerate(row):
            widths[i] = max(widths[i], len(c))
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    for row in cells:
        lines.append("  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)))
    return "\n".join(lines)


def format_tables(tables: Sequence[Table]) -> str:
    """Each `Table` as its title, the table, then its notes; blank lines between tables."""
    blocks = []
    for t in tables:
        lines = [t.title] if t.title else []
        lines.append(format_table(t.headers, t.rows))
        lines.extend(t.notes)
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def print_result(result: Result, json_path: str | None = None) -> None:
    """Print a result's tables and write its summary as JSON where asked."""
    print(format_tables(result.tables()))
    write_json(json_path, result.summary())
