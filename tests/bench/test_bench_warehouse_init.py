"""Bench parameters of the ``initialisation`` and ``warehouse`` groups (the runs themselves are the
bench's, not the tests')."""

from __future__ import annotations

import pytest

from loc2d import bench
from loc2d.bench import initialisation as bench_init
from loc2d.bench import warehouse as bench_warehouse
from loc2d.errors import InputError


def test_registered() -> None:
    assert "initialisation" in bench.BENCH_MODULES
    assert "warehouse" in bench.BENCH_MODULES


def test_trial_count_from_argument_environment_and_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(bench_init.TRIALS_ENV, raising=False)
    assert bench_init.trial_count(False) == 100
    assert bench_init.trial_count(True) == 20
    assert bench_init.trial_count(False, 7) == 7
    monkeypatch.setenv(bench_init.TRIALS_ENV, "3")
    assert bench_init.trial_count(False) == 3
    with pytest.raises(InputError):
        bench_init.trial_count(False, 0)


def test_warehouse_duration(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(bench_warehouse.DURATION_ENV, raising=False)
    assert bench_warehouse.duration(False) == 600.0
    assert bench_warehouse.duration(True) == 60.0
    monkeypatch.setenv(bench_warehouse.DURATION_ENV, "12.5")
    assert bench_warehouse.duration(False) == 12.5
    monkeypatch.setenv(bench_warehouse.DURATION_ENV, "fast")
    with pytest.raises(InputError):
        bench_warehouse.duration(False)
    monkeypatch.setenv(bench_warehouse.DURATION_ENV, "1")
    with pytest.raises(InputError):
        bench_warehouse.duration(False)
