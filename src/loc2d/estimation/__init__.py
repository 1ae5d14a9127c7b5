"""Estimation: EKF steps, the line-map EKF localizer, the closed-form bearing solution, the
interpretation-tree initialisation, the set-membership tracker and its EKF baseline, metrics."""

from loc2d.estimation.association import InitFailure, Initialization, initialize_pose
from loc2d.estimation.bearings import BearingSolution, position_from_bearings, solve_bearings
from loc2d.estimation.ekf import Gaussian, Update, predict, update
from loc2d.estimation.metrics import absolute_trajectory_error

__all__ = [
    "BearingSolution",
    "Gaussian",
    "InitFailure",
    "Initialization",
    "Update",
    "absolute_trajectory_error",
    "initialize_pose",
    "position_from_bearings",
    "predict",
    "solve_bearings",
    "update",
]
