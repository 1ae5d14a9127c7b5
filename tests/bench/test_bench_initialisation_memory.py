"""The initialisation bench's peak-memory row measures the child itself, not its parent."""

from __future__ import annotations

import numpy as np


def test_the_child_peak_memory_does_not_include_the_parent() -> None:
    # getrusage's ru_maxrss survives fork + exec on Linux: a child of a 400 MB parent would report
    # ≥ 400 MB; the child's own high-water mark is that of a small interpreter and search
    from loc2d.bench.initialisation import _child_rss

    small = _child_rss(22, 2)["rss_mb"]
    ballast = np.ones((400, 1024, 128))  # 400 MB, touched
    assert float(ballast.sum()) > 0
    big = _child_rss(22, 2)["rss_mb"]
    assert 20.0 < big < 350.0
    assert abs(big - small) < 30.0
