"""The chunked, self-calibrating tracker (`loc2d.estimation.calibrated_tracking`): one chunk is `track`
on the prior-calibrated increments; a re-initialisation valid beyond its chunk is carried over; the
true pose stays inside the sets; bad settings are refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.calibrated_tracking import CalibrationConfig, CalibrationSource, track_calibrated
from loc2d.estimation.odometry_calibration import HeadingBiasBounds, calibrate_increments
from loc2d.estimation.set_membership import EventStatus, track
from loc2d.maps.landmarks import LandmarkMap
from loc2d.sets.ellipsoid import Ellipsoid
from loc2d.sim.omni import DeadReckoningModel, OmniCourse, simulate_dead_reckoning

MODEL = DeadReckoningModel()
BOUNDS = HeadingBiasBounds.periodic(MODEL.bound_scale_turn, MODEL.bound_drift, MODEL.bound_noise_turn,
                                    MODEL.bias_period)  # fmt: skip
ALPHA = math.radians(0.02)


def _scenario(seed: int, seconds: float = 8.0):  # type: ignore[no-untyped-def]
    """Bearings to a ring of landmarks around a rectangular course, one per 5 ms, with dead reckoning."""
    rng = np.random.default_rng(seed)
    course = OmniCourse.from_waypoints([(0, 0), (6, 0), (6, 4), (0, 4)], speed=2.0, corner_radius=0.5)
    ang = np.linspace(0, 2 * np.pi, 14, endpoint=False)
    lms = np.c_[3 + 5 * np.cos(ang), 2 + 4 * np.sin(ang)]
    lmap = LandmarkMap.from_arrays(lms, bound_radius=0.005)
    t = np.arange(1, int(seconds / 0.005) + 1) * 0.005
    poses = course.pose_at(t)
    ids = np.arange(t.size) % len(lms)
    rel = lms[ids] - poses[:, :2]
    bearings = np.arctan2(rel[:, 1], rel[:, 0]) - poses[:, 2] + rng.uniform(-ALPHA, ALPHA, t.size)
    dr = simulate_dead_reckoning(course.pose_at, np.r_[0.0, t], MODEL, rng)
    start = course.pose_at(np.array([0.0]))[0]
    initial = Ellipsoid(start, np.diag([0.02**2, 0.02**2, math.radians(0.5) ** 2]))
    return initial, bearings, dr, lmap, t, poses


def _inside(centers: np.ndarray, shapes: np.ndarray, truth: np.ndarray) -> np.ndarray:
    d = truth - centers
    d[:, 2] = (d[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return np.einsum("ki,ki->k", d, np.linalg.solve(shapes, d[..., None])[..., 0]) <= 1 + 1e-9


@pytest.mark.parametrize("source", list(CalibrationSource))
def test_one_chunk_is_track_on_the_prior_calibrated_increments(source: CalibrationSource) -> None:
    initial, bearings, dr, lmap, t, _ = _scenario(1, seconds=3.0)
    cal = CalibrationConfig(BOUNDS, chunk=100.0, source=source)
    got = track_calibrated(
        initial, bearings, dr.increments, dr.shape_bounds, lmap, ALPHA, stamps=t, calibration=cal
    )
    prior = [BOUNDS.scale_turn, BOUNDS.drift]
    dz, cd = calibrate_increments(dr.increments, dr.shape_bounds, [0.0, 0.0], prior, BOUNDS.noise_turn)
    ref = track(initial, bearings, dz, cd, lmap, ALPHA, stamps=t)
    assert np.array_equal(got.track.status, ref.status)
    assert np.allclose(got.track.centers, ref.centers)
    assert np.allclose(got.track.shapes, ref.shapes)
    assert got.stamps.size == 1
    assert got.resets == 0


@pytest.mark.parametrize("source", list(CalibrationSource))
def test_calibrated_sets_contain_the_true_pose_and_the_drift_box_shrinks(source: CalibrationSource) -> None:
    for seed in (2, 3):
        initial, bearings, dr, lmap, t, truth = _scenario(seed)
        cal = CalibrationConfig(BOUNDS, chunk=0.5, baselines=(0.5, 1.0, 2.0), source=source)
        got = track_calibrated(initial, bearings, dr.increments, dr.shape_bounds, lmap, ALPHA, stamps=t,
                               calibration=cal)  # fmt: skip
        assert np.all(_inside(got.track.centers, got.track.shapes, truth))
        assert got.strips > 0
        assert got.resets == 0
        assert np.all(got.lo <= got.hi)
        half = 0.5 * (got.hi - got.lo)
        assert half[-1, 1] < BOUNDS.drift  # the drift is calibrated


@pytest.mark.parametrize("source", list(CalibrationSource))
def test_reinitialisation_beyond_the_chunk_is_carried_over(source: CalibrationSource) -> None:
    _initial, bearings, dr, lmap, t, truth = _scenario(4, seconds=3.0)
    calls: list[int] = []
    far = int(np.searchsorted(t, 2.0))

    def reinit(k: int) -> tuple[Ellipsoid, int] | None:
        calls.append(k)
        return Ellipsoid(truth[far], np.diag([0.02**2, 0.02**2, math.radians(0.5) ** 2])), far

    wrong = Ellipsoid(truth[0] + [1.0, 0.5, 0.3], np.diag([1e-4, 1e-4, 1e-4]))  # lost soon
    cal = CalibrationConfig(BOUNDS, chunk=0.5, source=source)
    got = track_calibrated(wrong, bearings, dr.increments, dr.shape_bounds, lmap, ALPHA, stamps=t,
                           calibration=cal, reinitialize=reinit)  # fmt: skip
    assert len(calls) == (2 if source == CalibrationSource.REFERENCE else 1)  # the reference's, the output's
    assert calls[0] < int(np.searchsorted(t, 0.5))
    assert got.track.reinit_events == (far,)
    assert got.track.status[far] == EventStatus.REINITIALIZED
    assert np.all(got.track.status[calls[0] + 1 : far] == EventStatus.SKIPPED)
    assert np.all(_inside(got.track.centers[far:], got.track.shapes[far:], truth[far:]))
    first = int(np.searchsorted(got.stamps, t[far]))  # the box went back to the prior at the loss
    assert np.allclose(got.hi[first], [BOUNDS.scale_turn, BOUNDS.drift])
    assert np.allclose(got.lo[first], [-BOUNDS.scale_turn, -BOUNDS.drift])


def test_bad_settings_are_refused() -> None:
    with pytest.raises(InputError, match="chunk"):
        CalibrationConfig(BOUNDS, chunk=0.0)
    with pytest.raises(InputError, match="source"):
        CalibrationConfig(BOUNDS, source="both")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="baselines"):
        CalibrationConfig(BOUNDS, baselines=())
    initial, bearings, dr, lmap, t, _ = _scenario(5, seconds=0.5)
    with pytest.raises(InputError, match="stamps"):
        track_calibrated(initial, bearings, dr.increments, dr.shape_bounds, lmap, ALPHA, stamps=t[:-1],
                         calibration=CalibrationConfig(BOUNDS))  # fmt: skip
