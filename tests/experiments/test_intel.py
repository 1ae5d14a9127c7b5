"""The Intel Research Lab run (`loc2d.experiments.intel`); the generic log pipelines it uses are tested
in tests/experiments/test_logs_pipeline.py."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.metrics import pose_errors
from loc2d.experiments.intel import IntelConfig, initial_pose_from_reference, run
from loc2d.experiments.logs import MapFromLogConfig, build_map, localize
from loc2d.io.carmen import read_carmen
from loc2d.io.scanlog import open_scan_log


def test_initial_pose_from_reference() -> None:
    stamps = np.array([0.0, 1.0, 2.0])
    odo = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.5]])
    ref_pose = np.array([[5.0, 5.0, math.pi / 2]])
    x0 = initial_pose_from_reference(stamps, odo, np.array([1.0]), ref_pose, 0.01)
    assert x0 is not None
    np.testing.assert_allclose(x0, [5.0, 4.0, math.pi / 2], atol=1e-12)
    assert initial_pose_from_reference(stamps, odo, np.array([7.0]), ref_pose, 0.01) is None


def test_run_needs_the_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="the Intel bag is not there"):
        run(IntelConfig(str(tmp_path)))


def test_intel_first_scans(datasets_dir: Path) -> None:
    """Full data: map from the corrected log, the first 1,500 bag scans localized with raw odometry.

    The issue's goals are for the full log and measured by ``loc2d bench --only logs``.
    """
    from loc2d.io.scanlog import LogSource

    d = datasets_dir / "intel_lab"
    mres = build_map(MapFromLogConfig(LogSource(str(d / "intel-corrected.log.gz"))))
    assert 300 <= len(mres.line_map) <= 1000
    with open_scan_log(d / "intel.orig.bag", beam_angles="carmen") as stream:
        # dataset README: 13,631 scans x 180 beams, 26,915 odometry messages; first ranges 1.07 1.07 1.08 ...
        assert stream.n_scans == 13631
        assert stream.stamps is not None
        assert stream.odometry is not None
        ref = read_carmen(d / "intel-corrected.log.gz", odometry=False)
        rt = ref.scan_stamps + 976052857.337
        x0 = initial_pose_from_reference(stream.stamps, stream.odometry, rt, ref.scan_poses, 0.02)
        scans = iter(stream)
        first = next(scans)
        np.testing.assert_allclose(first.ranges[:5], [1.07, 1.07, 1.08, 1.08, 1.08], atol=1e-6)
        assert first.stamp == pytest.approx(976052857.337530, abs=1e-5)
        assert stream.report.n_read["odometry"] == 26915
        assert stream.report.n_out_of_order["laser"] > 0  # the bag's stamps jump in seq order
        head = [first] + [next(scans) for _ in range(1499)]
    assert stream.report.total_skipped == 0
    assert all(r.ranges.shape == (180,) for r in head)
    run_ = localize(head, mres.line_map, initial_pose=x0)
    err = pose_errors(run_.stamps, run_.poses, rt, ref.scan_poses, max_dt=0.02)
    assert err.n_used >= 70
    s = err.summary()
    # a prefix check against divergence (the full-log goals are measured in the bench, not here)
    assert s["position_median_m"] < 0.08
    assert s["position_p90_m"] < 0.3
    assert s["heading_median_deg"] < 1.5
    # "lost" is now the integrity status (a failed test held 5 s, measured 1.2 % of these scans), not
    # divergence
    assert np.mean(run_.lost) <= 0.02
    assert run_.sigma_position.max() < 1.0
    # the whole path stays in the map's bounding box (no divergence)
    lo, hi = mres.line_map.bounds
    assert np.all(run_.poses[:, :2] > lo - 1.0)
    assert np.all(run_.poses[:, :2] < hi + 1.0)
