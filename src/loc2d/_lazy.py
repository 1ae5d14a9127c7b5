"""Lazy package exports (PEP 562): a package names its public API without importing it up front.

``import loc2d.estimation.ekf`` then does not pull in every sibling module (numba kernels, scipy.stats),
which keeps ``loc2d --help`` and small scripts fast. Attribute access imports the defining module once.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_exports(
    package: str, exports: dict[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package`` whose names ``exports`` maps to defining modules.

    ``exports`` maps each public name to the module (relative to ``package``, e.g. ``"ekf"``) that
    defines it.
    """

    def __getattr__(name: str) -> Any:  # noqa: N807 - the PEP 562 hook
        mod = exports.get(name)
        if mod is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{mod}"), name)
        globals_ = importlib.import_module(package).__dict__
        globals_[name] = value
        return value

    def __dir__() -> list[str]:  # noqa: N807
        return sorted(exports)

    return __getattr__, __dir__
