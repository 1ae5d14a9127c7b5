"""MCL over logs: a simulated office log, the Intel fixture, the global-evaluation runner."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.mcl import LikelihoodField
from loc2d.estimation.mcl_config import MclConfig
from loc2d.experiments.mcl_log import MclLogConfig, localize_mcl, mcl_runner, run
from loc2d.geometry.poses import compose_poses, relative_pose
from loc2d.io.records import LaserRecord
from loc2d.io.scanlog import LogSource
from loc2d.maps.builtin import builtin_line_map
from loc2d.maps.linemap import LineMap
from loc2d.sensors.lrf import LaserScanner, simulate

HEAD = "intel/intel-corrected-head.log.gz"
MOUNT = (0.0, 0.0, -math.pi / 2)


@functools.cache
def _office_field() -> LikelihoodField:
    return LikelihoodField.from_line_map(builtin_line_map("office"), MclConfig().laser)


def _office_log(n: int, seed: int) -> tuple[list[LaserRecord], np.ndarray]:
    """A drive along the south corridor (0.1 m per scan), an LMS200 (the paper's mounting), odometry
    3 % long and turning 0.05 rad/m too far."""
    rng = np.random.default_rng(seed)
    office = builtin_line_map("office")
    sc = LaserScanner.lms200(resolution_deg=1.0, mode="cm", sigma_d=0.01)
    x = np.linspace(3.0, 3.0 + 0.1 * (n - 1), n)
    truth = np.stack([x, 1.25 + 0.2 * np.sin(x / 2), 0.1 * np.cos(x / 2)], axis=-1)
    inc = relative_pose(truth[:-1], truth[1:])
    inc[:, :2] *= 1.03
    inc[:, 2] += 0.05 * np.hypot(inc[:, 0], inc[:, 1])
    odo = [np.zeros(3)]
    for d in inc:
        odo.append(compose_poses(odo[-1], d))
    log = []
    for k, (p, o) in enumerate(zip(truth, odo, strict=True)):
        s = simulate(sc, office, p, rng=rng)
        log.append(
            LaserRecord(0.1 * k, np.where(s.no_return, 80.0, s.ranges), s.angles, 80.0, pose_odometry=o)
        )
    return log, truth


def test_localize_mcl_tracks_the_office_drive_from_a_prior():
    log, truth = _office_log(150, seed=1)
    r = localize_mcl(log, _office_field(), rng=2, initial_pose=truth[0], mounting_pose=MOUNT)
    assert len(r) == 150
    assert r.poses.shape == (150, 3)
    assert r.covs.shape == (150, 3, 3)
    assert r.status.shape == (150,)
    err = np.hypot(*(r.poses[:, :2] - truth[:, :2]).T)
    dth = np.abs(np.angle(np.exp(1j * (r.poses[:, 2] - truth[:, 2]))))
    assert np.median(err) < 0.1
    assert np.degrees(np.median(dth)) < 2.0
    # the odometry alone drifts 3 % + 0.05 rad/m; MCL does not
    dead = compose_poses(truth[0], relative_pose(r.odometry[0], r.odometry))
    assert err[-1] < 0.5 * np.hypot(*(dead[-1, :2] - truth[-1, :2]))
    s = r.summary()
    assert s["status_share"]["tracking"] > 0.8
    assert 500 <= s["particles_median"] <= 2000
    # an update every 0.25 m (or 0.2 rad): about one scan in 2.5 at 0.1 m per scan
    assert 45 <= s["n_updates"] <= 75
    assert r.update_seconds.shape == (s["n_updates"],)
    assert r.seconds > 0
    np.testing.assert_allclose(r.protection, 3 * r.sigma_position)
    # a simulated scan of the map itself: nearly every used beam ends on a wall at the estimate
    assert np.all(r.n_beams > 30)
    assert np.median(r.n_explained / r.n_beams) > 0.9
    np.testing.assert_array_equal(r.n_matched, r.n_explained)


def test_localize_mcl_is_reproducible_from_its_seed():
    log, truth = _office_log(40, seed=3)
    a = localize_mcl(log, _office_field(), rng=5, initial_pose=truth[0], mounting_pose=MOUNT)
    b = localize_mcl(iter(log), _office_field(), rng=5, initial_pose=truth[0], mounting_pose=MOUNT)
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.n_particles, b.n_particles)


def test_run_on_the_intel_fixture(test_data_dir: Path, tmp_path: Path):
    from loc2d.experiments.logs import MapFromLogConfig, build_map
    from loc2d.io.linemaps import save_line_map
    from loc2d.io.scanlog import open_scan_log

    src = LogSource(str(test_data_dir / HEAD))
    mp = save_line_map(build_map(MapFromLogConfig(src)).line_map, tmp_path / "m.json")
    with open_scan_log(test_data_dir / HEAD) as stream:
        first = next(iter(stream))
    assert first.pose_sensor is not None
    x0 = tuple(float(v) for v in first.pose_sensor)
    out = run(MclLogConfig(src, str(mp), initial_pose=x0), rng=0)  # type: ignore[arg-type]
    assert len(out.run) == 16
    assert out.summary()["summary"]["n_scans"] == 16
    assert out.tables()[0].rows[0] == ("scans", 16)
    # the corrected log: the estimate stays near the corrected laser poses
    with open_scan_log(test_data_dir / HEAD) as stream:
        ref = np.array([rec.pose_sensor for rec in stream])
    assert np.median(np.hypot(*(out.run.poses[:, :2] - ref[:, :2]).T)) < 0.3
    empty = save_line_map(LineMap.from_segments(np.zeros((0, 2, 2))), tmp_path / "e.json")
    with pytest.raises(InputError, match="no segments"):
        run(MclLogConfig(src, str(empty)))
    with pytest.raises(InputError, match="initial sigma"):
        run(MclLogConfig(src, str(mp), initial_pose=x0, initial_sigma=(0.1, -1.0, 0.1)))  # type: ignore[arg-type]


def test_runner_gives_the_global_evaluation_a_trace():
    log, truth = _office_log(30, seed=4)
    runner = mcl_runner(_office_field(), MclConfig(n_global=2000), seed=1)
    glob = runner(log, None)
    assert len(glob) == 30
    assert glob.status[0] == "initializing"
    assert glob.global_cpu.size >= 1
    assert glob.cpu > 0
    prior = runner(log, Gaussian(truth[0], np.diag([0.1, 0.1, 0.05]) ** 2))
    assert prior.status.shape == (30,)
    assert prior.global_cpu.size < glob.global_cpu.size
