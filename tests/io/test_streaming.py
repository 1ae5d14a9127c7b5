"""Loop helpers over streamed records: Ctrl-C between items, the progress display after the first."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterable, Iterator
from typing import Any

import pytest

from loc2d.io.streaming import interruptible, track_records


def test_sigint_is_raised_between_items_and_the_handler_restored() -> None:
    before = signal.getsignal(signal.SIGINT)
    seen: list[object] = []

    def loop() -> None:
        for i in interruptible(range(10)):
            seen.append(i)
            if i == 3:
                os.kill(os.getpid(), signal.SIGINT)  # held: the loop body finishes
                seen.append("after")

    with pytest.raises(KeyboardInterrupt):
        loop()
    assert seen == [0, 1, 2, 3, "after"]
    assert signal.getsignal(signal.SIGINT) is before
    assert list(interruptible(range(3))) == [0, 1, 2]
    assert signal.getsignal(signal.SIGINT) is before


def test_track_records_starts_the_display_after_the_first_item() -> None:
    calls: list[tuple[int | None, str]] = []

    def progress(items: Iterable[Any], *, total: int | None = None, desc: str = "") -> Iterable[Any]:
        calls.append((total, desc))
        return items

    def failing() -> Iterator[int]:
        raise ValueError("bad first record")
        yield 0  # pragma: no cover

    with pytest.raises(ValueError, match="bad first record"):
        list(track_records(failing(), progress, total=5, desc="x"))
    assert calls == []
    assert list(track_records(iter([1, 2, 3]), progress, total=3, desc="read")) == [1, 2, 3]
    assert calls == [(3, "read")]
    assert list(track_records([], progress, total=0, desc="none")) == []
    assert list(track_records([4], None, total=None, desc="")) == [4]
