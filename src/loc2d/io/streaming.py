"""Helpers for loops over streamed records: Ctrl-C taken between two records, and a progress display
that starts with the first record.

A SIGINT arriving while a numba dispatcher runs can surface as ``SystemError: ... returned a result
with an exception set`` instead of a `KeyboardInterrupt`; `interruptible` holds the signal and raises
the `KeyboardInterrupt` between two items, where no compiled kernel is running.
"""

from __future__ import annotations

import contextlib
import itertools
import signal
import threading
from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

from loc2d._progress import Progress, track

__all__ = ["deferred_interrupt", "interruptible", "track_records"]

T = TypeVar("T")


@contextlib.contextmanager
def deferred_interrupt() -> Iterator[list[bool]]:
    """Hold SIGINT while the block runs: the handler only sets a flag that `interruptible` checks
    between scans (a signal arriving inside a numba dispatcher call otherwise surfaces as
    ``SystemError: ... returned a result with an exception set``). Outside the main thread: no-op."""
    flag = [False]
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum: int, frame: Any) -> None:
        flag[0] = True

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)
    if flag[0]:
        raise KeyboardInterrupt


def track_records(
    items: Iterable[T], progress: Progress | None, *, total: int | None, desc: str
) -> Iterator[T]:
    """`track`, with the progress display started only once the first item has been read (a log
    that fails on its first record gives its one-line error without a bar before it)."""
    it = iter(items)
    for first in it:
        yield from track(itertools.chain((first,), it), progress, total=total, desc=desc)
        return


def interruptible(items: Iterable[T]) -> Iterator[T]:
    """``items`` with a pending Ctrl-C raised as `KeyboardInterrupt` between two items."""
    with deferred_interrupt() as flag:
        for item in items:
            if flag[0]:
                raise KeyboardInterrupt
            yield item
