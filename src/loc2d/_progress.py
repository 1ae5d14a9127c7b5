"""Progress reporting as an explicit argument: experiments and pipelines take ``progress=None``.

A `Progress` is a callable that wraps an iterable and reports it (the CLI passes a tqdm bar
factory; a library user may pass their own). ``None`` means silent. Lower layers never import tqdm.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Protocol, TypeVar

T = TypeVar("T")


class Progress(Protocol):
    """Wraps ``iterable`` (``total`` items, or unknown) in a progress display labelled ``desc``."""

    def __call__(self, iterable: Iterable[T], *, total: int | None = None, desc: str = "") -> Iterable[T]: ...


def track(
    iterable: Iterable[T], progress: Progress | None, *, total: int | None = None, desc: str = ""
) -> Iterator[T]:
    """Iterate ``iterable``, reported through ``progress`` when one is given."""
    if progress is None:
        yield from iterable
    else:
        yield from progress(iterable, total=total, desc=desc)
