"""The ``localizer`` bench group (`loc2d.bench.localizer`): registered, and honest without datasets."""

from __future__ import annotations

import math

import pytest

from loc2d import bench
from loc2d.bench import localizer as bench_localizer


def test_registered_as_a_group() -> None:
    assert "localizer" in bench.BENCH_MODULES
    assert ("localizer", bench_localizer) in bench.bench_modules()


def test_without_datasets_one_row_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench_localizer, "find_datasets", lambda: None)
    rows = bench_localizer.run(quick=True)
    assert len(rows) == 1
    assert rows[0].group == "localizer"
    assert math.isnan(rows[0].value)
    assert rows[0].met is None
    assert "datasets not found" in rows[0].note
