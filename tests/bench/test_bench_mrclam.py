"""The ``mrclam`` bench group (`loc2d.bench.mrclam`): registered, honest without datasets."""

from __future__ import annotations

import math

import pytest

from loc2d import bench
from loc2d.bench import mrclam as bench_mrclam


def test_registered_as_a_group() -> None:
    assert "mrclam" in bench.BENCH_MODULES
    assert ("mrclam", bench_mrclam) in bench.bench_modules()


def test_without_datasets_one_row_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench_mrclam, "find_datasets", lambda: None)
    rows = bench_mrclam.run(quick=True)
    assert len(rows) == 1
    assert math.isnan(rows[0].value)
    assert "datasets not found" in rows[0].note
