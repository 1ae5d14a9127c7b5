"""The CLI's shared pieces: option joining, number parsing, argparse types, tables, atomic writes,
the compile notice and the interrupt mapping."""

from __future__ import annotations

import argparse
import types

import pytest

from loc2d._files import atomic_path, atomic_write, write_text
from loc2d._result import Table
from loc2d.cli import _interrupted, main
from loc2d.cli._common import (
    finite_float,
    format_tables,
    fraction,
    join_value_options,
    nonnegative_int,
    parse_numbers,
    positive_float,
)
from loc2d.errors import InputError


@pytest.mark.parametrize(
    ("argv", "joined"),
    [
        (["--initial-pose", "-0.0952,-0.0929,6.088"], ["--initial-pose=-0.0952,-0.0929,6.088"]),
        (["--initial-pose", "-1.5", "2", "90", "--out", "d"], ["--initial-pose=-1.5,2,90", "--out", "d"]),
        (["--initial-pose", "1,2,3"], ["--initial-pose=1,2,3"]),
        (["--camera-offset", "-0.1,0"], ["--camera-offset=-0.1,0"]),
        (["--camera-offset", "-0.1", "0", "7"], ["--camera-offset=-0.1,0", "7"]),
        (["--initial-pose", "--out", "d"], ["--initial-pose", "--out", "d"]),
        (["--initial-pose", ""], ["--initial-pose", ""]),
        (["--other", "-1"], ["--other", "-1"]),
    ],
)
def test_join_value_options(argv, joined):
    assert join_value_options(argv) == joined


def test_parse_numbers_accepts_both_forms_and_names_the_flag():
    assert parse_numbers("-1.5,2,90", 3, "--initial-pose", "X,Y,DEG") == (-1.5, 2.0, 90.0)
    assert parse_numbers(["-1.5", "2", "90"], 3, "--initial-pose", "X,Y,DEG") == (-1.5, 2.0, 90.0)
    for bad in ("", "1,2", "1,2,x", "1,2,nan", "1,2,3,4"):
        with pytest.raises(InputError, match="--initial-pose: expected 3 finite numbers X,Y,DEG"):
            parse_numbers(bad, 3, "--initial-pose", "X,Y,DEG")


def test_number_types_reject_out_of_range_and_nan():
    assert positive_float("2.5") == 2.5
    assert nonnegative_int("0") == 0
    assert fraction("1") == 1.0
    assert finite_float("-3") == -3.0
    for parse, text in [
        (positive_float, "0"),
        (positive_float, "-3"),
        (finite_float, "nan"),
        (finite_float, "inf"),
        (nonnegative_int, "-1"),
        (nonnegative_int, "1.5"),
        (fraction, "1.01"),
    ]:
        with pytest.raises(argparse.ArgumentTypeError):
            parse(text)


def test_a_bad_number_flag_is_a_one_line_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "teslic2010", "--seed", "-3"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--seed" in err
    assert "an integer >= 0" in err


def test_format_tables_prints_title_table_and_notes():
    t = Table.of("T", ["a", "b"], [(1, 0.123456), ("x", 1e5)], notes=["note"])
    text = format_tables([t, t])
    lines = text.splitlines()
    assert lines[0] == "T"
    assert lines[1].split() == ["a", "b"]
    assert lines[3].split() == ["1", "0.1235"]
    assert lines[4].split() == ["x", "1e+05"]
    assert lines[5] == "note"
    assert text.count("\n\nT\n") == 1
    with pytest.raises(ValueError, match="row of 1 values for 2 headers"):
        Table.of("T", ["a", "b"], [(1,)])


def test_atomic_write_keeps_the_old_file_when_interrupted(tmp_path):
    target = tmp_path / "sub" / "f.txt"
    write_text(target, "old")

    def interrupted_write():
        with atomic_write(target) as fh:
            fh.write("half of the new")
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        interrupted_write()
    assert target.read_text() == "old"
    assert [p.name for p in target.parent.iterdir()] == ["f.txt"]
    with atomic_write(target) as fh:
        fh.write("new")
    assert target.read_text() == "new"


def test_atomic_path_renames_on_success_only(tmp_path):
    target = tmp_path / "fig.png"
    with atomic_path(target) as tmp:
        assert tmp.suffix == ".png"
        assert tmp.parent == tmp_path
        tmp.write_bytes(b"png")
    assert target.read_bytes() == b"png"

    def failed_write():
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"broken")
            raise RuntimeError

    with pytest.raises(RuntimeError):
        failed_write()
    assert target.read_bytes() == b"png"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png"]


def test_atomic_write_into_a_file_as_folder_is_an_input_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match="cannot write"), atomic_write(blocker / "f.txt"):
        pass


def test_interrupt_is_recognised_through_a_kernel_wrapper():
    wrapped = SystemError("CPUDispatcher(<function k>) returned a result with an exception set")
    wrapped.__context__ = KeyboardInterrupt()
    assert _interrupted(wrapped)
    assert not _interrupted(SystemError("other"))
    assert not _interrupted(ValueError())


def test_main_maps_an_interrupt_to_exit_130(monkeypatch, capsys):
    import loc2d.cli.teslic as mod

    def boom(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(mod, "run", boom)
    rc = main(["reproduce", "teslic2010", "--trials", "10"])
    assert rc == 130
    assert capsys.readouterr().err.strip() == "loc2d: interrupted"


def test_compile_watch_announces_once_and_counts_only_loc2d_kernels():
    from loc2d._kernels.compile_watch import MESSAGE, _Watch

    said: list[str] = []
    w = _Watch(said.append)

    def event(module):
        func = types.SimpleNamespace(__module__=module)
        return types.SimpleNamespace(data={"dispatcher": types.SimpleNamespace(py_func=func)})

    w.start(event("other.pkg"))
    w.end(event("other.pkg"))
    assert said == []
    assert w.count == 0
    for _ in range(2):
        w.start(event("loc2d.features.linefit"))
        w.start(event("loc2d.features.linefit"))  # nested compile of a callee
        w.end(event("loc2d.features.linefit"))
        w.end(event("loc2d.features.linefit"))
    assert said == [MESSAGE]
    assert w.count == 2
    assert w.seconds >= 0.0


def test_compile_watch_sees_a_real_compile(tmp_path, monkeypatch):
    import numba

    from loc2d._kernels import compile_watch

    said: list[str] = []
    monkeypatch.setattr(compile_watch, "_WATCH", None)
    compile_watch.watch_compilation(said.append)

    def f(x):
        return x + 1

    f.__module__ = "loc2d.tests_fake"
    numba.njit(f)(1)
    assert said == [compile_watch.MESSAGE]
    assert compile_watch.compiled_count() == 1
    assert compile_watch.compile_seconds() > 0


def test_atomic_files_get_the_ordinary_mode(tmp_path):
    import os
    import stat

    mask = os.umask(0o022)
    try:
        write_text(tmp_path / "a.txt", "x")
        with atomic_path(tmp_path / "b.png") as tmp:
            tmp.write_bytes(b"x")
    finally:
        os.umask(mask)
    for name in ("a.txt", "b.png"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o644


def test_stopwatch_leaves_compilation_out(monkeypatch):
    import time

    import numba

    from loc2d._kernels import compile_watch

    monkeypatch.setattr(compile_watch, "_WATCH", None)
    compile_watch.watch_compilation(lambda text: None)

    def g(x):
        return x * 2.0

    g.__module__ = "loc2d.tests_fake_stopwatch"
    t0 = time.perf_counter()
    with compile_watch.Stopwatch() as sw:
        numba.njit(g)(1.0)
    wall = time.perf_counter() - t0
    assert sw.compile_seconds > 0
    assert sw.seconds + sw.compile_seconds == pytest.approx(wall, abs=0.05)
    assert sw.seconds < 0.5 * wall


def test_cpu_stopwatch_does_not_count_sleeping() -> None:
    import time

    from loc2d._kernels import compile_watch

    with compile_watch.Stopwatch(cpu=True) as cpu, compile_watch.Stopwatch() as wall:
        time.sleep(0.2)
        sum(i * i for i in range(200_000))  # some CPU work
    assert wall.seconds >= 0.2
    assert 0.0 < cpu.seconds < wall.seconds - 0.15


def test_every_output_folder_defaults_to_loc2d_command_in_the_current_folder():
    from loc2d.cli import build_parser

    parser = build_parser()
    argv = {
        "loc2d_demo": ["demo"],
        "loc2d_teslic2010": ["reproduce", "teslic2010"],
        "loc2d_hanebeck": ["reproduce", "hanebeck"],
        "loc2d_simulate_ekf": ["simulate", "ekf"],
        "loc2d_localize": ["localize", "--log", "x.log", "--map", "m.json"],
        "loc2d_mrclam": ["mrclam", "d"],
    }
    for default, args in argv.items():
        assert parser.parse_args(args).out == default, args


def test_evaluate_global_watches_compilation_and_plain_evaluate_does_not() -> None:
    from loc2d.cli import build_parser, times_kernels

    p = build_parser()
    glob = p.parse_args(["evaluate", "global", "--bag", "b.bag", "--map", "m.json", "--reference", "r.log"])
    plain = p.parse_args(["evaluate", "--estimate", "a.tum", "--reference", "b.tum"])
    assert times_kernels(glob)
    assert not times_kernels(plain)
    assert times_kernels(p.parse_args(["demo"]))
