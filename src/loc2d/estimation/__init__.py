"""Estimation: EKF steps, the line-map EKF localizer, the closed-form bearing (and range–bearing)
solution, the interpretation-tree initialisation, global localization on a line map, the
set-membership tracker and its EKF baseline, metrics."""

from __future__ import annotations

from typing import TYPE_CHECKING

from loc2d._lazy import lazy_exports

if TYPE_CHECKING:
    from loc2d.estimation.association import InitFailure as InitFailure
    from loc2d.estimation.association import Initialization as Initialization
    from loc2d.estimation.association import initialize_pose as initialize_pose
    from loc2d.estimation.bearings import BearingSolution as BearingSolution
    from loc2d.estimation.bearings import position_from_bearings as position_from_bearings
    from loc2d.estimation.bearings import solve_bearings as solve_bearings
    from loc2d.estimation.ekf import Gaussian as Gaussian
    from loc2d.estimation.ekf import Update as Update
    from loc2d.estimation.ekf import predict as predict
    from loc2d.estimation.ekf import update as update
    from loc2d.estimation.global_lines import GlobalConfig as GlobalConfig
    from loc2d.estimation.global_lines import GlobalFailure as GlobalFailure
    from loc2d.estimation.global_lines import GlobalResult as GlobalResult
    from loc2d.estimation.global_lines import global_localize as global_localize
    from loc2d.estimation.global_lines_window import global_localize_window as global_localize_window
    from loc2d.estimation.metrics import (
        absolute_trajectory_error as absolute_trajectory_error,
    )
    from loc2d.estimation.range_bearings import RangeBearingSolution as RangeBearingSolution
    from loc2d.estimation.range_bearings import solve_range_bearings as solve_range_bearings

#: public name -> defining module (imported on first access)
_EXPORTS = {
    "BearingSolution": "bearings",
    "Gaussian": "ekf",
    "GlobalConfig": "global_lines",
    "GlobalFailure": "global_lines",
    "GlobalResult": "global_lines",
    "InitFailure": "association",
    "Initialization": "association",
    "RangeBearingSolution": "range_bearings",
    "Update": "ekf",
    "absolute_trajectory_error": "metrics",
    "global_localize": "global_lines",
    "global_localize_window": "global_lines_window",
    "initialize_pose": "association",
    "position_from_bearings": "bearings",
    "predict": "ekf",
    "solve_bearings": "bearings",
    "solve_range_bearings": "range_bearings",
    "update": "ekf",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = [
    "BearingSolution",
    "Gaussian",
    "GlobalConfig",
    "GlobalFailure",
    "GlobalResult",
    "InitFailure",
    "Initialization",
    "RangeBearingSolution",
    "Update",
    "absolute_trajectory_error",
    "global_localize",
    "global_localize_window",
    "initialize_pose",
    "position_from_bearings",
    "predict",
    "solve_bearings",
    "solve_range_bearings",
    "update",
]
