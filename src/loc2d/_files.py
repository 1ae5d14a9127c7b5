"""File output and JSON input for every layer: atomic writes, JSON read with one-line errors.

Every writer in loc2d (TUM, CSV, JSON, maps, figures) goes through `atomic_write`: it writes to a
temporary file in the target's folder and renames it over the target when the block ends without an
exception (an interrupt or error leaves the old file untouched and removes the temporary one). It
sits below the layers (beside `loc2d.errors`) so that maps can save themselves atomically too.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from loc2d.errors import InputError, Loc2dError


def atomic_write(path: str | Path) -> contextlib.AbstractContextManager[IO[str]]:
    """Context manager yielding a text file (UTF-8) whose content replaces ``path`` on success.

    Parent folders are created. An `OSError` becomes an `InputError` naming the path.
    """
    return _atomic(Path(path), "w")  # type: ignore[return-value]


def atomic_write_binary(path: str | Path) -> contextlib.AbstractContextManager[IO[bytes]]:
    """As `atomic_write`, for bytes."""
    return _atomic(Path(path), "wb")  # type: ignore[return-value]


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path (same folder and suffix) for writers that take a file name
    (e.g. matplotlib's ``savefig``); it is renamed over ``path`` when the block succeeds."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=target.suffix, dir=target.parent)
        os.close(fd)
        os.chmod(tmp, _umask_mode())
    except OSError as exc:
        raise InputError(f"{target}: cannot write: {exc.strerror}") from None
    try:
        yield Path(tmp)
        os.replace(tmp, target)
    except OSError as exc:
        _remove(tmp)
        raise InputError(f"{target}: cannot write: {exc.strerror}") from None
    except BaseException:
        _remove(tmp)
        raise


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Yield a path (not yet existing, named like ``path``, in a hidden temporary folder beside it) for
    writers that create a whole folder (e.g. a ROS 2 bag); when the block succeeds it replaces ``path``
    (an existing folder there is first moved aside, then removed), else it is removed. Two renames, so
    a reader sees the old folder or the new one, never a half-written one (not atomic against a
    concurrent writer)."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        box = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=target.parent))
    except OSError as exc:
        raise InputError(f"{target}: cannot write: {exc.strerror}") from None
    try:
        yield box / target.name
        old = box / ".old"
        if target.exists():
            os.replace(target, old)
        os.replace(box / target.name, target)
    except OSError as exc:
        _restore(box / ".old", target)
        raise InputError(f"{target}: cannot write: {exc.strerror}") from None
    except BaseException:
        _restore(box / ".old", target)
        raise
    shutil.rmtree(box, ignore_errors=True)


def _restore(old: Path, target: Path) -> None:
    """After a failed `atomic_dir`: put a moved-aside folder back, remove the temporary folder."""
    with contextlib.suppress(OSError):
        if old.exists() and not target.exists():
            os.replace(old, target)
    shutil.rmtree(old.parent, ignore_errors=True)


@contextlib.contextmanager
def _atomic(target: Path, mode: str) -> Iterator[IO[str] | IO[bytes]]:
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write mode must be 'w' or 'wb', got {mode!r}")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
        os.chmod(tmp, _umask_mode())  # mkstemp makes 0600 files
    except OSError as exc:
        raise InputError(f"{target}: cannot write: {exc.strerror}") from None
    try:
        with os.fdopen(fd, mode, encoding=None if mode == "wb" else "utf-8") as fh:
            yield fh
        os.replace(tmp, target)
    except OSError as exc:
        _remove(tmp)
        raise InputError(f"{target}: cannot write: {exc.strerror}") from None
    except BaseException:
        _remove(tmp)
        raise


def _umask_mode() -> int:
    """The mode an ordinary ``open(path, "w")`` would give a new file (0o666 less the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _remove(path: str) -> None:
    with contextlib.suppress(OSError):
        os.unlink(path)


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    p = Path(path)
    with atomic_write(p) as fh:
        fh.write(text)
    return p


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    p = Path(path)
    with atomic_write_binary(p) as fh:
        fh.write(data)
    return p


def read_json(path: str | Path, what: str, error: type[Loc2dError] = InputError) -> Any:
    """The JSON in ``path``; an unreadable file or invalid JSON raises ``error`` naming the file (and
    line), e.g. ``map.json:3: not valid JSON: Expecting ','``. ``what`` names the content."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{p}: cannot read {what}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise error(f"{p}: not a {what} (not UTF-8 text)") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{p}:{exc.lineno}: not valid JSON: {exc.msg}") from None
