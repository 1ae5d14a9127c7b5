"""MRCLAM robots in parallel processes (`loc2d.experiments.mrclam.run` with ``jobs`` > 1).

Each robot's run is independent and deterministic, so running robots in separate processes gives the
same result as running them one after the other. The workers are started with ``spawn`` (a fresh
interpreter: no state copied from the parent, and no threads forked). Their progress reaches the
caller's `loc2d._progress.Progress` through a queue: a worker's bar sends its start, its steps (in
batches) and its end; in the parent one thread per bar replays them through ``progress``.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

from loc2d._progress import Progress, track
from loc2d.errors import InputError, Loc2dError

__all__ = ["QueueProgress", "run_robots"]

T = TypeVar("T")

#: A worker's bar reports its steps in batches of this many (fewer messages between processes).
BATCH = 25


class QueueProgress:
    """A `Progress` for a worker process: reports each bar as messages ``(bar id, kind, value)`` on a
    queue (kind "start" with (desc, total), "step" with a step count, "end")."""

    def __init__(self, q: Any, prefix: str) -> None:
        self.q, self.prefix, self.count = q, prefix, 0

    def __call__(self, iterable: Iterable[T], *, total: int | None = None, desc: str = "") -> Iterator[T]:
        self.count += 1
        bar = f"{self.prefix}:{self.count}"
        self.q.put((bar, "start", (desc, total)))
        n = 0
        try:
            for item in iterable:
                yield item
                n += 1
                if n == BATCH:
                    self.q.put((bar, "step", n))
                    n = 0
        finally:
            if n:
                self.q.put((bar, "step", n))
            self.q.put((bar, "end", None))


class _Relay:
    """Replays the workers' bars through the parent's ``progress``: one thread per bar."""

    def __init__(self, q: Any, progress: Progress) -> None:
        self.q, self.progress = q, progress
        self.bars: dict[str, queue.Queue[int | None]] = {}
        self.threads: list[threading.Thread] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        while True:
            msg = self.q.get()
            if msg is None:
                return
            bar, kind, value = msg
            if kind == "start":
                steps: queue.Queue[int | None] = queue.Queue()
                self.bars[bar] = steps
                th = threading.Thread(target=self._show, args=(steps, *value), daemon=True)
                th.start()
                self.threads.append(th)
            elif kind == "step":
                self.bars[bar].put(int(value))
            else:
                self.bars.pop(bar).put(None)

    def _show(self, steps: queue.Queue[int | None], desc: str, total: int | None) -> None:
        for _ in track(self._ticks(steps), self.progress, total=total, desc=desc):
            pass

    @staticmethod
    def _ticks(steps: queue.Queue[int | None]) -> Iterator[None]:
        while (n := steps.get()) is not None:
            for _ in range(n):
                yield None

    def close(self) -> None:
        self.q.put(None)
        self.reader.join()
        for steps in self.bars.values():  # bars of a worker that died before its end
            steps.put(None)
        for th in self.threads:
            th.join()


def _job(run_robot: Callable[..., Any], dataset: str, robot: int, cfg: Any, on_error: str, q: Any) -> Any:
    """One robot in a worker; a loc2d error comes back as its one-line message (exceptions with their
    own constructor arguments do not always survive pickling)."""
    progress = None if q is None else QueueProgress(q, f"robot{robot}")
    try:
        return run_robot(dataset, robot, cfg, progress=progress, on_error=on_error)
    except Loc2dError as exc:
        return str(exc)


def run_robots(
    run_robot: Callable[..., Any],
    dataset: str | Path,
    robots: tuple[int, ...],
    cfg: Any,
    progress: Progress | None,
    on_error: str,
    jobs: int,
) -> tuple[Any, ...]:
    """``run_robot(dataset, robot, cfg, progress=, on_error=)`` for each robot, ``jobs`` processes at a
    time; results in the order of ``robots``. A loc2d error in a worker is raised here as `InputError`
    with the worker's message."""
    ctx = mp.get_context("spawn")
    with ctx.Manager() as manager:
        q = manager.Queue() if progress is not None else None
        relay = _Relay(q, progress) if progress is not None else None
        try:
            with ProcessPoolExecutor(jobs, mp_context=ctx) as pool:
                futures = [pool.submit(_job, run_robot, str(dataset), r, cfg, on_error, q) for r in robots]
                out = tuple(f.result() for f in futures)
        finally:
            if relay is not None:
                relay.close()
    for r, res in zip(robots, out, strict=True):
        if isinstance(res, str):
            raise InputError(res if f"robot {r}" in res else f"robot {r}: {res}")
    return out
