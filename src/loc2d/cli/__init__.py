"""The ``loc2d`` command line. Thin: parses arguments, calls experiments, prints, writes files.

Each subcommand lives in its own module ``loc2d.cli.<name>`` exposing ``register(subparsers)``;
the ``reproduce`` and ``simulate`` groups collect modules exposing ``register_reproduce`` or
``register_simulate``. Subcommand modules import only the standard library and `loc2d.cli._common`
at their top (their work is imported inside ``run``), so building the parser imports neither numba
nor matplotlib and ``loc2d --help`` is fast.

Errors: a `Loc2dError` becomes a one-line message and exit code 1; Ctrl-C becomes "interrupted" and
exit code 130 (never a traceback); a closed output pipe ends quietly. The first time a kernel
compiles (a cold numba cache) one line says so.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from types import ModuleType

from loc2d import __version__
from loc2d.cli._common import join_value_options
from loc2d.errors import Loc2dError

#: Subcommand modules, in the order they appear in ``--help``.
COMMAND_MODULES = (
    "demo", "reproduce", "simulate", "localize", "mrclam", "mapping", "evaluate", "campaign", "bench"
)  # fmt: skip
#: Modules that add to the ``reproduce`` and ``simulate`` groups.
REPRODUCE_MODULES = ("teslic", "hanebeck")
SIMULATE_MODULES = ("simulate_ekf",)


def _optional_module(name: str) -> ModuleType | None:
    full = f"loc2d.cli.{name}"
    try:
        return importlib.import_module(full)
    except ModuleNotFoundError as exc:
        if exc.name == full:
            return None
        raise


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="loc2d",
        description="2D mobile-robot localization against a known map.",
    )
    parser.add_argument("--version", action="version", version=f"loc2d {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        if name == "reproduce":
            group = sub.add_parser("reproduce", help="reproduce a paper's published results")
            gsub = group.add_subparsers(dest="paper", metavar="PAPER", required=True)
            for mod_name in REPRODUCE_MODULES:
                mod = _optional_module(mod_name)
                if mod is not None:
                    mod.register_reproduce(gsub)
            continue
        if name == "simulate":
            group = sub.add_parser("simulate", help="simulated runs with ground truth")
            gsub = group.add_subparsers(dest="what", metavar="WHAT", required=True)
            for mod_name in SIMULATE_MODULES:
                mod = _optional_module(mod_name)
                if mod is not None:
                    mod.register_simulate(gsub)
            continue
        mod = _optional_module(name)
        if mod is not None:
            mod.register(sub)
    return parser


def _interrupted(exc: BaseException) -> bool:
    """A KeyboardInterrupt, also when a compiled kernel wrapped it (``SystemError ... exception set``)."""
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


def times_kernels(args: argparse.Namespace) -> bool:
    """Whether a command runs (and times) loc2d's kernels, so that their compilation is watched and
    left out of its timings: every command but the plain trajectory `evaluate` (no numba there)."""
    return bool(args.command != "evaluate" or getattr(args, "evaluate_kind", None) == "global")


def main(argv: Sequence[str] | None = None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(join_value_options(sys.argv[1:] if argv is None else argv))
        func = getattr(args, "func", None)
        if func is None:
            parser.print_help()
            return 2
        if times_kernels(args):
            from loc2d._kernels.compile_watch import watch_compilation

            watch_compilation()
        rc = func(args)
    except Loc2dError as exc:
        print(f"loc2d: error: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        sys.stderr.close()  # output closed early (e.g. `| head`): no message, no traceback
        return 1
    except BaseException as exc:
        if _interrupted(exc):
            print("loc2d: interrupted", file=sys.stderr)
            return 130
        raise
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
