"""Say when loc2d's numba kernels compile, and how long it took.

Numba broadcasts a ``"numba:compile"`` event only when a function is compiled, never when it is
loaded from the on-disk cache. `watch_compilation` registers a listener that prints one line the
first time one of loc2d's kernels compiles (a cold cache: a fresh install, or a kernel changed by an
upgrade) and adds up the compile time, so that no run reports compile time as run speed.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

MESSAGE = "compiling loc2d kernels (first run only) …"


class _Watch:
    """Counts outermost compile events of loc2d functions; prints `MESSAGE` once."""

    def __init__(self, say: Callable[[str], None]) -> None:
        self.say = say
        self.seconds = 0.0
        self.count = 0
        self._depth = 0
        self._t0 = 0.0
        self.announced = False

    @staticmethod
    def _ours(event: Any) -> bool:
        dispatcher = (event.data or {}).get("dispatcher")
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
        return str(module).startswith("loc2d")

    def start(self, event: Any) -> None:
        if self._depth == 0:
            if not self._ours(event):
                return
            self._t0 = time.perf_counter()
            if not self.announced:
                self.announced = True
                self.say(MESSAGE)
        self._depth += 1

    def end(self, event: Any) -> None:
        if self._depth == 0:
            return
        self._depth -= 1
        if self._depth == 0:
            self.seconds += time.perf_counter() - self._t0
            self.count += 1


_WATCH: _Watch | None = None


def _stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def watch_compilation(say: Callable[[str], None] = _stderr) -> None:
    """Start watching (idempotent). Imports numba."""
    global _WATCH
    if _WATCH is not None:
        return
    from numba.core import event

    watch = _Watch(say)

    class _Listener(event.Listener):
        def on_start(self, ev: Any) -> None:
            watch.start(ev)

        def on_end(self, ev: Any) -> None:
            watch.end(ev)

    event.register("numba:compile", _Listener())  # type: ignore[no-untyped-call]
    _WATCH = watch


def compile_seconds() -> float:
    """Seconds spent compiling loc2d kernels since `watch_compilation` (0 when not watching)."""
    return 0.0 if _WATCH is None else _WATCH.seconds


def compiled_count() -> int:
    """How many loc2d kernels were compiled since `watch_compilation`."""
    return 0 if _WATCH is None else _WATCH.count


class Stopwatch:
    """Wall time of a block without the kernel compilation inside it.

    ``with Stopwatch() as sw: ...`` then ``sw.seconds`` (run time) and ``sw.compile_seconds`` (the
    part spent compiling loc2d kernels, counted when `watch_compilation` is on, as under the CLI).
    ``Stopwatch(cpu=True)`` measures the process's CPU time instead of wall time (for comparing two
    methods on a shared machine: a busy machine stretches wall time, not CPU time).
    """

    def __init__(self, *, cpu: bool = False) -> None:
        self.seconds = 0.0
        self.compile_seconds = 0.0
        self._t0 = 0.0
        self._c0 = 0.0
        self._clock = time.process_time if cpu else time.perf_counter

    def __enter__(self) -> Stopwatch:
        self._c0 = compile_seconds()
        self._t0 = self._clock()
        return self

    def __exit__(self, *exc: object) -> None:
        wall = self._clock() - self._t0
        self.compile_seconds = compile_seconds() - self._c0
        self.seconds = max(wall - self.compile_seconds, 0.0)
