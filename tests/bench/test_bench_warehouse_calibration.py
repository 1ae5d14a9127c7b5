"""The warehouse bench's calibration switch (`loc2d.bench.warehouse.calibration`) and the run's
calibration settings built from the dead-reckoning model."""

from __future__ import annotations

import math

import pytest

from loc2d.bench.warehouse import CALIBRATION_ENV, calibration
from loc2d.errors import InputError
from loc2d.experiments.warehouse import CalibrationMode, WarehouseRunConfig, calibration_config
from loc2d.sim.omni import DeadReckoningModel


def test_the_switch_reads_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(CALIBRATION_ENV, raising=False)
    assert calibration() == WarehouseRunConfig().calibration
    monkeypatch.setenv(CALIBRATION_ENV, " Heading ")
    assert calibration() == CalibrationMode.HEADING
    monkeypatch.setenv(CALIBRATION_ENV, "both")
    with pytest.raises(InputError, match=CALIBRATION_ENV):
        calibration()


def test_calibration_bounds_follow_the_model() -> None:
    model = DeadReckoningModel(bound_scale_turn=0.02, bound_drift=0.004, bias_period=30.0)
    cal = calibration_config(model, 0.5)
    assert cal.chunk == 0.5
    assert cal.bounds.scale_turn == 0.02
    assert cal.bounds.rate_drift == pytest.approx(2 * math.pi * 0.004 / 30.0)
    assert cal.bounds.noise_turn == model.bound_noise_turn
