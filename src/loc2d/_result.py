"""The shape every experiment result has: ``.summary()`` for JSON, ``.tables()`` for text.

Experiments return frozen results implementing `Result`; the CLI formats `Table` values with its one
formatter and writes ``summary()`` as JSON. Nothing here prints or writes files.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol


@dataclass(frozen=True)
class Table:
    """A titled table of plain values (str, int, float, None); ``notes`` are lines printed below it."""

    title: str
    headers: tuple[str, ...]
    rows: tuple[tuple[Any, ...], ...]
    notes: tuple[str, ...] = ()

    @classmethod
    def of(
        cls,
        title: str,
        headers: Sequence[str],
        rows: Sequence[Sequence[Any]],
        notes: Sequence[str] = (),
    ) -> Table:
        """Build from any sequences (rows must have one value per header)."""
        hs = tuple(str(h) for h in headers)
        rs = tuple(tuple(r) for r in rows)
        for r in rs:
            if len(r) != len(hs):
                raise ValueError(f"table {title!r}: row of {len(r)} values for {len(hs)} headers")
        return cls(title, hs, rs, tuple(notes))


class Result(Protocol):
    """What an experiment returns (a frozen dataclass in practice)."""

    def summary(self) -> dict[str, Any]:
        """The figures as JSON-ready plain data (what ``--json`` writes)."""
        ...

    def tables(self) -> tuple[Table, ...]:
        """The figures as tables for the terminal."""
        ...
