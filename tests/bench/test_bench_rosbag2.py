"""The ``rosbag2`` bench group (`loc2d.bench.rosbag2`): registered, honest without datasets, its rows."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from loc2d import bench
from loc2d.bench import rosbag2 as bench_rosbag2
from loc2d.io.rosbag2_out import BagSummary


def test_registered_as_a_group() -> None:
    assert "rosbag2" in bench.BENCH_MODULES
    assert ("rosbag2", bench_rosbag2) in bench.bench_modules()


def test_without_datasets_one_row_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench_rosbag2, "find_datasets", lambda: None)
    rows = bench_rosbag2.run(quick=True)
    assert len(rows) == 1
    assert math.isnan(rows[0].value)
    assert "datasets not found" in rows[0].note


def test_rows_added_share_from_medians() -> None:
    summary = BagSummary(Path("b"), {"/scan": 10, "/loc2d/pose": 10, "/map": 1}, 2_500_000, 0.5)
    rows = bench_rosbag2.rows_from_timings(
        [(10.0, 20.0), (12.0, 30.0)], [(12.1, 25.0), (13.1, 26.0)], summary, 10
    )
    by_name = {r.name: r for r in rows}
    added = by_name["time added by the bag (CPU)"]
    assert added.value == pytest.approx(12.6 / 11.0 - 1.0)
    assert added.met is True
    assert by_name["bag size"].value == pytest.approx(2.5)
    assert by_name["one pose per scan"].met is True
    bad = bench_rosbag2.rows_from_timings([(10.0, 1.0)], [(12.5, 1.0)], summary, 11)
    assert {r.name: r.met for r in bad}["time added by the bag (CPU)"] is False
    assert {r.name: r.met for r in bad}["one pose per scan"] is False
