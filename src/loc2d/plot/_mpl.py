"""The one place loc2d imports matplotlib (an optional extra), with the non-interactive Agg backend."""

from __future__ import annotations

from typing import Any

from loc2d.errors import Loc2dError


class PlotDependencyError(Loc2dError):
    """matplotlib is not installed."""


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend, or a one-line `Loc2dError` naming the extra to install."""
    try:
        import matplotlib
    except ImportError:  # pragma: no cover - depends on the installation
        raise PlotDependencyError("figures need matplotlib: pip install 'loc2d[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
