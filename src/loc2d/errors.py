"""The one exception hierarchy of loc2d: everything raised on purpose derives from `Loc2dError`.

The CLI maps a `Loc2dError` to a one-line message and exit code 1; anything else is a bug.
"""

from __future__ import annotations


class Loc2dError(Exception):
    """Root of every error loc2d raises on purpose."""


class InputError(Loc2dError, ValueError):
    """An argument or array has the wrong shape, type or value."""


class LogFormatError(Loc2dError):
    """A log or data file is malformed. The message names the file, line and field."""

    def __init__(self, path: str, line: int | None, field: str | None, message: str) -> None:
        self.path = path
        self.line = line
        self.field = field
        where = path if line is None else f"{path}:{line}"
        what = message if field is None else f"field {field!r}: {message}"
        super().__init__(f"{where}: {what}")


class MapFormatError(Loc2dError):
    """A map file is malformed."""
