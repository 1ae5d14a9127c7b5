"""The batch bearing smoother (`loc2d.estimation.bearing_smoother`): the sparse Jacobian against finite
differences, convergence and robustness on a synthetic log, fixed gain/scale, association properties
and bad input.

The synthetic scenario (built here, no src helper): a robot drives the ellipse (2 cos θ, 1.2 sin θ) m,
θ = 2πt/40 s (0.19–0.31 m/s, counter-clockwise, heading along the path) inside a ring of 18 landmarks
(radius 4.5–6.5 m, evenly spaced in angle with ±5° jitter); a forward camera (half field of view
0.6 rad, range ≤ 8 m) gives 4 frames/s, each visible landmark detected with probability 0.8
(σ_β = 0.02 rad). Odometry increments (per 0.25 s frame, odometry noise σ = 3 mm / 3 mrad) are the
true relative poses between frames overstated by the true turn gain g = 0.9 (reported dψ = true
dψ / g) and translation scale k = 0.92 (reported dx, dy = true / k), plus white noise of the
covariance given to the smoother. The initial trajectory is the truth plus a smooth error of
0.3 m / 5°. Clutter bearings are uniform in the field of view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError, Loc2dError
from loc2d.estimation._bearing_smoother_terms import linearize
from loc2d.estimation.bearing_smoother import (
    SmootherConfig,
    SmootherResult,
    associate_bearings,
    smooth_bearings,
)
from loc2d.geometry.angles import wrap_angle
from loc2d.testing import numerical_jacobian

FOV = 0.6
MAX_RANGE = 8.0
SIGMA_BEARING = 0.02
FRAME_DT = 0.25
PERIOD = 40.0  # [s] one loop of the ellipse
TRUE_GAIN = 0.9
TRUE_SCALE = 0.92
SIGMA_ODO_XY = 0.003
SIGMA_ODO_PSI = 0.003

CLEAN_SEED = 3
CLUTTER_SEED = 2
CONFIG = SmootherConfig(sigma_bearing=SIGMA_BEARING, fov=FOV, max_range=MAX_RANGE)


def _wrap(a: FloatArray) -> FloatArray:
    out: FloatArray = wrap_angle(a)
    return out


def _rel(a: FloatArray, b: FloatArray) -> FloatArray:
    """Pose b (3,) in the frame of pose a (3,)."""
    c, si = math.cos(a[2]), math.sin(a[2])
    d = b[:2] - a[:2]
    return np.array([c * d[0] + si * d[1], -si * d[0] + c * d[1], _wrap(np.array(b[2] - a[2]))])


def _landmarks(seed: int, n: int = 18) -> FloatArray:
    """n landmarks (n, 2) on a ring of radius 4.5–6.5 m, evenly spaced in angle with ±5° jitter."""
    rng = np.random.default_rng(seed)
    a = 2.0 * math.pi * np.arange(n) / n + rng.uniform(-1.0, 1.0, n) * math.radians(5.0)
    r = rng.uniform(4.5, 6.5, n)
    out: FloatArray = np.column_stack([r * np.cos(a), r * np.sin(a)])
    return out


def _true_path(duration: float) -> tuple[FloatArray, FloatArray]:
    """Frame times (F,) and true poses (F, 3) on the ellipse (2 cos θ, 1.2 sin θ), θ = 2πt/40 (CCW)."""
    t_f = np.arange(0.0, duration, FRAME_DT)
    th = 2.0 * math.pi * t_f / PERIOD
    heading = np.arctan2(1.2 * np.cos(th), -2.0 * np.sin(th))
    poses: FloatArray = np.column_stack([2.0 * np.cos(th), 1.2 * np.sin(th), heading])
    return t_f, poses


@dataclass(frozen=True)
class Log:
    """A synthetic bearing log of K events over M landmarks."""

    stamps: FloatArray  # (K,)
    bearings: FloatArray  # (K,)
    increments: FloatArray  # (K, 3)
    cov_increments: FloatArray  # (K, 3, 3)
    labels: IntArray  # (K,) true landmark, −1 clutter
    poses: FloatArray  # (K, 3) true pose at each event
    initial: FloatArray  # (K, 3) perturbed initial poses
    landmarks: FloatArray  # (M, 2)


@cache
def make_log(
    seed: int,
    *,
    duration: float = 60.0,
    clutter_fraction: float = 0.0,
    camera: tuple[float, float] = (0.0, 0.0),
) -> Log:
    """``camera``: the camera's position in the robot frame, where the bearings are taken."""
    rng = np.random.default_rng(seed)
    lm = _landmarks(seed + 1000)
    t_f, truth = _true_path(duration)
    stamps: list[float] = []
    bearings: list[float] = []
    labels: list[int] = []
    frame_of: list[int] = []
    for i in range(t_f.size):
        c_i, s_i = math.cos(truth[i, 2]), math.sin(truth[i, 2])
        cam = truth[i, :2] + np.array([c_i * camera[0] - s_i * camera[1], s_i * camera[0] + c_i * camera[1]])
        d = lm - cam
        h = _wrap(np.arctan2(d[:, 1], d[:, 0]) - truth[i, 2])
        vis = np.flatnonzero((np.abs(h) <= FOV) & (np.hypot(d[:, 0], d[:, 1]) <= MAX_RANGE))
        det = vis[rng.random(vis.size) < 0.8]
        for j in det:
            stamps.append(float(t_f[i]))
            bearings.append(float(h[j] + rng.normal(0.0, SIGMA_BEARING)))
            labels.append(int(j))
            frame_of.append(i)
    n_clutter = round(clutter_fraction / (1.0 - clutter_fraction) * len(bearings))
    for i in rng.integers(0, t_f.size, n_clutter):
        stamps.append(float(t_f[i]))
        bearings.append(float(rng.uniform(-FOV, FOV)))
        labels.append(-1)
        frame_of.append(int(i))
    fr = np.array(frame_of)
    order = np.lexsort((rng.random(fr.size), fr))  # by frame, shuffled within a frame
    fr = fr[order]
    st_ = np.array(stamps)[order]
    be = np.array(bearings)[order]
    la = np.array(labels, dtype=np.intp)[order]
    k_all = st_.size
    inc = np.zeros((k_all, 3))
    cov = np.zeros((k_all, 3, 3))
    q_step = np.diag([SIGMA_ODO_XY**2, SIGMA_ODO_XY**2, SIGMA_ODO_PSI**2])
    for e in range(1, k_all):
        if fr[e] == fr[e - 1]:
            continue
        n_steps = int(fr[e] - fr[e - 1])
        true_inc = _rel(truth[fr[e - 1]], truth[fr[e]])
        reported = true_inc / np.array([TRUE_SCALE, TRUE_SCALE, TRUE_GAIN])
        cov[e] = n_steps * q_step
        inc[e] = reported + rng.multivariate_normal(np.zeros(3), cov[e])
    cov[0] = q_step
    poses = truth[fr]
    tt = st_
    err = np.stack(
        [
            0.3 * np.sin(2.0 * math.pi * tt / 20.0 + 0.3),
            0.3 * np.cos(2.0 * math.pi * tt / 27.0),
            math.radians(5.0) * np.sin(2.0 * math.pi * tt / 15.0 + 1.0),
        ],
        axis=1,
    )
    initial = poses + err
    initial[:, 2] = _wrap(initial[:, 2])
    return Log(st_, be, inc, cov, la, poses, initial, lm)


def _run(log: Log, cfg: SmootherConfig = CONFIG) -> SmootherResult:
    return smooth_bearings(
        log.stamps, log.bearings, log.increments, log.cov_increments, log.landmarks, log.initial, cfg
    )


def _pos_rms(est: FloatArray, truth: FloatArray) -> float:
    return float(np.sqrt(np.mean(np.sum((est[:, :2] - truth[:, :2]) ** 2, axis=1))))


# ---------------------------------------------------------------------------------------------------
# 1. the sparse Jacobian of linearize against central differences


Problem = tuple[
    FloatArray, int, int, FloatArray, FloatArray, IntArray, FloatArray, IntArray, IntArray, FloatArray
]


def _small_problem(seed: int, cfg: SmootherConfig) -> Problem:
    """6 frames (3 with two bearings), 4 landmarks, 2 segments; headings in (−2, 2), residuals small."""
    rng = np.random.default_rng(seed)
    n_f = 6
    t_f = FRAME_DT * np.arange(n_f)
    seg_f = np.floor((t_f - t_f[0]) / cfg.segment).astype(np.intp)
    n_s = int(seg_f[-1]) + 1
    poses = np.zeros((n_f, 3))
    poses[:, :2] = rng.uniform(-1.0, 1.0, (n_f, 2))
    poses[:, 2] = rng.uniform(-2.0, 2.0, n_f)
    lm = rng.uniform(-4.0, 4.0, (4, 2))
    u = np.zeros((n_f, 3))
    for f in range(1, n_f):
        u[f] = _rel(poses[f - 1], poses[f]) + rng.normal(0.0, 0.05, 3)
    u[:, 2] = np.clip(u[:, 2], -0.5, 0.5)
    # keep the heading differences small so that no residual wraps
    for f in range(1, n_f):
        poses[f, 2] = poses[f - 1, 2] + 0.9 * u[f, 2] + rng.normal(0.0, 0.05)
    frame = np.array([0, 0, 1, 2, 2, 3, 4, 5, 5], dtype=np.intp)
    assoc = np.array([0, 1, 2, 3, 0, -1, 1, 2, 3], dtype=np.intp)
    b = np.zeros(frame.size)
    for e in range(frame.size):
        p = poses[frame[e]]
        j = max(int(assoc[e]), 0)
        h = math.atan2(lm[j, 1] - p[1], lm[j, 0] - p[0]) - p[2]
        b[e] = float(_wrap(np.array(h + rng.normal(0.0, 0.05))))
    wsd = 1.0 / rng.uniform(0.01, 0.1, (n_f, 3))
    xv = np.concatenate([poses.reshape(-1), rng.uniform(0.85, 1.1, n_s), rng.uniform(0.85, 1.1, n_s),
                         rng.uniform(-0.15, 0.15, 2)])  # fmt: skip
    return xv, n_f, n_s, u, wsd, seg_f, b, frame, assoc, lm


@pytest.mark.parametrize("estimate", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_linearize_jacobian_matches_finite_differences(estimate: bool, seed: int) -> None:
    cfg = replace(CONFIG, segment=0.75, estimate_gain=estimate, estimate_scale=estimate,
                  estimate_camera_offset=estimate, camera_offset=(0.05, -0.03))  # fmt: skip
    xv, n_f, n_s, u, wsd, seg_f, b, frame, assoc, lm = _small_problem(seed, cfg)
    assert n_s == 2

    def resid(x: FloatArray) -> FloatArray:
        return linearize(x, n_f, n_s, u, wsd, seg_f, b, frame, assoc, lm, cfg)[0]

    r, jac = linearize(xv, n_f, n_s, u, wsd, seg_f, b, frame, assoc, lm, cfg)
    n_assoc = int(np.count_nonzero(assoc >= 0))
    n_rows = 3 * (n_f - 1) + n_assoc + 2 * (2 * n_s - 1) + 2
    assert r.shape == (n_rows,)
    assert jac.shape == (n_rows, xv.size)
    # no residual near the wrap: the finite differences are valid everywhere
    heading_res = r[2 : 3 * (n_f - 1) : 3] / wsd[1:, 2]
    bearing_res = r[3 * (n_f - 1) : 3 * (n_f - 1) + n_assoc] * cfg.sigma_bearing
    assert np.all(np.abs(heading_res) < 1.0)
    assert np.all(np.abs(bearing_res) < 1.0)
    dense = jac.toarray()
    num = numerical_jacobian(resid, xv, eps=1e-6)
    n_pose = 3 * n_f
    n_odo = 3 * (n_f - 1)
    # step size relative to the whitening (up to 1e6 for the stiff fixed priors)
    scale = np.maximum(1.0, np.abs(num))
    if estimate:
        np.testing.assert_allclose(dense, num, rtol=1e-5, atol=1e-5 * float(np.max(scale)))
    else:
        # pose columns: every row
        np.testing.assert_allclose(dense[:, :n_pose], num[:, :n_pose], rtol=1e-5, atol=1e-4)
        # gain/scale columns: the stiff walk/prior rows match; the odometry rows are deliberately left
        # out (a fixed gain/scale is held by the stiff prior, Gauss–Newton sees it as a constant)
        n_gs = n_pose + 2 * n_s
        np.testing.assert_allclose(dense[n_odo:, n_pose:n_gs], num[n_odo:, n_pose:n_gs], rtol=1e-6, atol=1e-3)
        assert np.all(dense[:n_odo, n_pose:n_gs] == 0.0)
        # ...while the residual does depend on them there (so the check above is not vacuous)
        assert float(np.max(np.abs(num[:n_odo, n_pose:n_gs]))) > 0.1
        # a fixed camera offset likewise: its stiff prior rows match, the bearing rows leave it out
        n_b = n_odo + n_assoc
        np.testing.assert_allclose(dense[-2:, n_gs:], num[-2:, n_gs:], rtol=1e-6, atol=1e-3)
        assert np.all(dense[n_odo:n_b, n_gs:] == 0.0)
        assert float(np.max(np.abs(num[n_odo:n_b, n_gs:]))) > 0.1


# ---------------------------------------------------------------------------------------------------
# 2. convergence with correct data


@pytest.fixture(scope="module")
def clean_result() -> tuple[Log, SmootherResult]:
    log = make_log(CLEAN_SEED)
    return log, _run(log)


def test_synthetic_log_is_sane() -> None:
    log = make_log(CLEAN_SEED)
    assert log.stamps.size > 400
    assert np.all(np.diff(log.stamps) >= 0)
    n_frames = np.unique(log.stamps).size
    assert n_frames > 200
    # initial error as specified (~0.3 m, ~5°)
    assert 0.2 < _pos_rms(log.initial, log.poses) < 0.45
    assert float(np.max(np.abs(_wrap(log.initial[:, 2] - log.poses[:, 2])))) > math.radians(4.0)


def test_smoother_converges_on_clean_log(clean_result: tuple[Log, SmootherResult]) -> None:
    log, res = clean_result
    k_all = log.stamps.size
    assert res.poses.shape == (k_all, 3)
    assert res.landmarks.shape == (k_all,)
    assert res.weights.shape == (k_all,)
    assert res.segment_of.shape == (k_all,)
    assert np.all(np.isfinite(res.poses))
    assert math.isfinite(res.cost)
    rms = _pos_rms(res.poses, log.poses)
    head = float(np.sqrt(np.mean(_wrap(res.poses[:, 2] - log.poses[:, 2]) ** 2)))
    agree = float(np.mean(res.landmarks == log.labels))
    # measured (seed 3): position RMS 0.030 m (start 0.30 m), heading RMS 0.0051 rad, association
    # 99.5 %, gain 0.902, scale 0.919. Over seeds 1, 3, 7 the RMS is 0.030–0.051 m: the bearings
    # (σ 0.02 rad at 3–8 m) and the odometry noise set that floor (the smoother started at the truth
    # ends at the same poses, see below), so the bound is 0.06 m, not tighter.
    assert rms < 0.06, rms
    assert head < 0.015, head
    assert agree >= 0.95, agree
    assert res.gains.shape == (1,)
    assert res.scales.shape == (1,)
    assert abs(float(res.gains[0]) - TRUE_GAIN) < 0.03, res.gains
    assert abs(float(res.scales[0]) - TRUE_SCALE) < 0.03, res.scales
    # the smoother improves much on its start
    assert rms < 0.25 * _pos_rms(log.initial, log.poses)
    # ...and reaches the minimum it reaches from the truth (convergence, not just a small error)
    ref = smooth_bearings(
        log.stamps,
        log.bearings,
        log.increments,
        log.cov_increments,
        log.landmarks,
        log.poses,
        CONFIG,
        initial_gain=TRUE_GAIN,
        initial_scale=TRUE_SCALE,
    )
    assert float(np.max(np.hypot(*(res.poses[:, :2] - ref.poses[:, :2]).T))) < 0.015
    assert abs(res.cost - ref.cost) < 0.01 * ref.cost


def test_initial_association_is_worse_than_final(clean_result: tuple[Log, SmootherResult]) -> None:
    """Re-association at smoothed poses matters: the association at the initial poses is worse."""
    log, res = clean_result
    frame = np.cumsum(np.r_[True, np.diff(log.stamps) > 0]) - 1
    a0 = associate_bearings(log.initial, log.bearings, frame, log.landmarks, CONFIG)
    assert float(np.mean(a0 == log.labels)) < float(np.mean(res.landmarks == log.labels))


# ---------------------------------------------------------------------------------------------------
# 3. robustness to clutter


def test_smoother_robust_to_clutter() -> None:
    log = make_log(CLUTTER_SEED, clutter_fraction=0.2)
    clutter = log.labels < 0
    assert 0.17 < float(np.mean(clutter)) < 0.23
    res = _run(log)
    rms = _pos_rms(res.poses, log.poses)
    real = ~clutter
    agree = float(np.mean(res.landmarks[real] == log.labels[real]))
    harmless = (res.landmarks[clutter] < 0) | (res.weights[clutter] < 0.5)
    # measured (seed 2): position RMS 0.030 m, real-bearing association 97.4 %, clutter unassociated or
    # weight < 0.5: 87.7 %, gain 0.901, scale 0.922 (seeds 2, 5, 11: RMS 0.027–0.043 m, association
    # 97.1–97.5 %, harmless 85.5–87.7 %)
    assert rms < 0.06, rms
    assert agree >= 0.95, agree
    assert float(np.mean(harmless)) >= 0.75, float(np.mean(harmless))
    assert abs(float(res.gains[0]) - TRUE_GAIN) < 0.03, res.gains
    assert abs(float(res.scales[0]) - TRUE_SCALE) < 0.03, res.scales
    # unassociated bearings carry weight 0; associated ones a Cauchy weight in (0, 1]
    assert np.all(res.weights[res.landmarks < 0] == 0.0)
    assert np.all((res.weights[res.landmarks >= 0] > 0.0) & (res.weights[res.landmarks >= 0] <= 1.0))


# ---------------------------------------------------------------------------------------------------
# 4. fixed gain and scale


def test_fixed_gain_and_scale_stay_at_priors() -> None:
    log = make_log(CLEAN_SEED)
    cfg = replace(
        CONFIG, estimate_gain=False, estimate_scale=False, prior_gain=0.95, prior_scale=1.05, segment=20.0
    )
    res = _run(log, cfg)
    assert res.gains.shape == (3,)
    assert res.scales.shape == (3,)
    np.testing.assert_allclose(res.gains, 0.95, atol=1e-6)
    np.testing.assert_allclose(res.scales, 1.05, atol=1e-6)
    # the same log with estimation on moves them (so the check above is not vacuous)
    free = _run(log, replace(cfg, estimate_gain=True, estimate_scale=True))
    assert float(np.max(np.abs(free.gains - 0.95))) > 0.02
    assert float(np.max(np.abs(free.scales - 1.05))) > 0.05
    assert np.all(np.isfinite(res.poses))


# ---------------------------------------------------------------------------------------------------
# 5. associate_bearings


def _bearing_to(pose: FloatArray, lm: FloatArray) -> FloatArray:
    h: FloatArray = _wrap(np.arctan2(lm[:, 1] - pose[1], lm[:, 0] - pose[0]) - pose[2])
    return h


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_lm=st.integers(1, 8), n_frames=st.integers(1, 5))
def test_associate_bearings_properties(seed: int, n_lm: int, n_frames: int) -> None:
    rng = np.random.default_rng(seed)
    cfg = SmootherConfig(fov=0.6, max_range=6.0, assoc_gate=0.15)
    lm = rng.uniform(-6.0, 6.0, (n_lm, 2))
    frame_list: list[int] = []
    bear: list[float] = []
    poses_f = np.column_stack([rng.uniform(-2, 2, (n_frames, 2)), rng.uniform(-math.pi, math.pi, n_frames)])
    for f in range(n_frames):
        h = _bearing_to(poses_f[f], lm)
        for _ in range(int(rng.integers(1, 5))):
            frame_list.append(f)
            if rng.random() < 0.6:  # near some landmark (maybe outside the fov)
                bear.append(float(_wrap(np.array(h[rng.integers(n_lm)] + rng.normal(0, 0.05)))))
            else:
                bear.append(float(rng.uniform(-1.0, 1.0)))
    frame = np.array(frame_list, dtype=np.intp)
    b = np.array(bear)
    poses = poses_f[frame]
    out = associate_bearings(poses, b, frame, lm, cfg)
    assert out.shape == b.shape
    assert np.all((out >= -1) & (out < n_lm))
    for f in range(n_frames):
        used = out[(frame == f) & (out >= 0)]
        assert used.size == np.unique(used).size  # a landmark at most once per frame
    for e in range(b.size):
        d = lm - poses[e, :2]
        h = _bearing_to(poses[e], lm)
        visible = (np.abs(h) <= cfg.fov) & (np.hypot(d[:, 0], d[:, 1]) <= cfg.max_range)
        in_gate = visible & (np.abs(_wrap(b[e] - h)) <= cfg.assoc_gate)
        if not np.any(in_gate):
            assert out[e] == -1
        if out[e] >= 0:
            assert in_gate[out[e]]  # chosen landmark visible and within the gate
            if np.sum(frame == frame[e]) == 1:  # alone in its frame: the nearest in bearing
                res = np.where(in_gate, np.abs(_wrap(b[e] - h)), np.inf)
                assert out[e] == int(np.argmin(res))


def test_associate_bearings_deterministic_cases() -> None:
    cfg = SmootherConfig(fov=0.6, max_range=8.0, assoc_gate=0.12)
    pose = np.array([0.0, 0.0, 0.0])
    # 0: ahead at 0.0 rad; 1: at 0.05 rad; 2: behind the fov at exactly bearing 0.9; 3: out of range
    lm = np.array([[5.0, 0.0], [5.0, 5.0 * math.tan(0.05)], [2.0 * math.cos(0.9), 2.0 * math.sin(0.9)],
                   [20.0, 20.0 * math.tan(-0.3)]])  # fmt: skip
    h = _bearing_to(pose, lm)
    b = np.array([0.01, 0.02, 0.9, -0.3, 0.4])
    frame = np.array([0, 0, 1, 2, 3])
    out = associate_bearings(np.tile(pose, (5, 1)), b, frame, lm, cfg)
    # both frame-0 bearings want landmark 0; the better (0.01) keeps it, the other takes landmark 1
    assert out[0] == 0
    assert out[1] == 1
    assert abs(h[2] - 0.9) < 1e-12
    assert out[2] == -1
    assert out[3] == -1  # exact bearing, but out of range
    assert out[4] == -1  # farther than the gate from every visible landmark
    # three bearings on two landmarks in one frame: one stays unassociated
    out3 = associate_bearings(np.tile(pose, (3, 1)), np.array([0.0, 0.04, 0.03]), np.zeros(3), lm, cfg)
    assert sorted(out3.tolist()) == [-1, 0, 1]
    assert out3[0] == 0
    assert out3[1] == 1


# ---------------------------------------------------------------------------------------------------
# 6. bad input


def _tiny() -> dict[str, FloatArray]:
    log = make_log(CLEAN_SEED, duration=5.0)
    return {
        "stamps": log.stamps,
        "bearings": log.bearings,
        "increments": log.increments,
        "cov_increments": log.cov_increments,
        "landmarks": log.landmarks,
        "initial": log.initial,
    }


def _call(a: dict[str, FloatArray]) -> SmootherResult:
    return smooth_bearings(
        a["stamps"], a["bearings"], a["increments"], a["cov_increments"], a["landmarks"], a["initial"], CONFIG
    )


def test_tiny_log_runs() -> None:
    res = _call(_tiny())
    assert np.all(np.isfinite(res.poses))


@pytest.mark.parametrize(
    ("field", "bad"),
    [
        ("bearings", lambda a: a[:-1]),
        ("stamps", lambda a: a[:-1]),
        ("increments", lambda a: a[:, :2]),
        ("cov_increments", lambda a: a[:, :2, :2]),
        ("initial", lambda a: a[:-1]),
        ("landmarks", lambda a: a[:, :1]),
        ("landmarks", lambda a: a[:0]),
        ("bearings", lambda a: np.where(np.arange(a.size) == 3, np.nan, a)),
        ("increments", lambda a: np.where(np.arange(a.size).reshape(a.shape) == 4, np.inf, a)),
        ("initial", lambda a: np.where(np.arange(a.size).reshape(a.shape) == 4, np.nan, a)),
        ("landmarks", lambda a: np.where(np.arange(a.size).reshape(a.shape) == 0, np.nan, a)),
        ("stamps", lambda a: a[::-1].copy()),
        ("stamps", lambda a: np.r_[a[:3], a[2] - 0.1, a[4:]]),
    ],
)
def test_bad_input_raises(field: str, bad: object) -> None:
    args = _tiny()
    assert callable(bad)
    args[field] = np.asarray(bad(args[field]), dtype=np.float64)
    with pytest.raises(InputError):
        _call(args)


def test_single_event_raises() -> None:
    args = {k: v[:1] if k != "landmarks" else v for k, v in _tiny().items()}
    with pytest.raises(InputError):
        _call(args)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"sigma_bearing": 0.0},
        {"sigma_bearing": -0.01},
        {"sigma_bearing": math.nan},
        {"robust_scale": math.inf},
        {"assoc_gate": 0.0},
        {"fov": math.nan},
        {"max_range": -1.0},
        {"segment": 0.0},
        {"sigma_gain_walk": 0.0},
        {"min_variance": 0.0},
        {"outer_iterations": 0},
        {"inner_iterations": 0},
        {"odometry_robust_scale": 0.0},
        {"odometry_robust_scale": math.nan},
    ],
)
def test_bad_config_raises(kwargs: dict[str, float]) -> None:
    with pytest.raises(InputError) as info:
        SmootherConfig(**kwargs)  # type: ignore[arg-type]
    assert isinstance(info.value, Loc2dError)


def test_odometry_robust_scale_accepts_inf_and_absorbs_a_heading_jump() -> None:
    """One reported increment 0.4 rad off (the robot bumped and turned): with a Gaussian odometry term
    the error is spread over the neighbouring frames; with a finite odometry Cauchy scale it stays at
    that increment, so the trajectory fits the truth better."""
    assert math.isinf(SmootherConfig().odometry_robust_scale)
    log = make_log(CLEAN_SEED)
    inc = log.increments.copy()
    moved = np.flatnonzero(np.any(inc != 0.0, axis=1))
    inc[moved[moved.size // 2], 2] += 0.4
    bumped = replace(log, increments=inc)
    gauss = _run(bumped)
    robust = _run(bumped, replace(CONFIG, odometry_robust_scale=3.0))
    e_g = _pos_rms(gauss.poses, log.poses)
    e_r = _pos_rms(robust.poses, log.poses)
    assert e_r < 0.06, e_r
    assert e_r < e_g, (e_r, e_g)


def test_associate_bearings_empty_landmarks() -> None:
    """Public function: with no landmarks every bearing is unassociated, not an IndexError."""
    out = associate_bearings(np.zeros((2, 3)), np.zeros(2), np.array([0, 1]), np.zeros((0, 2)), CONFIG)
    np.testing.assert_array_equal(out, [-1, -1])


def test_associate_bearings_rejects_mismatched_shapes() -> None:
    with pytest.raises(InputError):
        associate_bearings(np.zeros((3, 3)), np.zeros(2), np.array([0, 1]), np.zeros((2, 2)), CONFIG)
    with pytest.raises(InputError):
        associate_bearings(np.zeros((2, 3)), np.zeros(2), np.array([0, 1]), np.zeros((2, 3)), CONFIG)


def test_known_identities_fix_the_association() -> None:
    log = make_log(CLUTTER_SEED, clutter_fraction=0.2)
    blind = _run(log)
    res = smooth_bearings(
        log.stamps, log.bearings, log.increments, log.cov_increments, log.landmarks, log.initial, CONFIG,
        known=log.labels,
    )  # fmt: skip
    assert np.array_equal(res.landmarks, log.labels)
    assert res.n_changed == 0
    # association solved: not worse than re-associating by bearing, and the clutter carries no weight
    assert _pos_rms(res.poses, log.poses) <= _pos_rms(blind.poses, log.poses) + 0.002
    assert np.all(res.weights[log.labels < 0] == 0.0)


@pytest.mark.parametrize("bad", ["shape", "float", "range"])
def test_bad_known_raises(bad: str) -> None:
    a = _tiny()
    k = a["stamps"].shape[0]
    known = {"shape": np.zeros(3, dtype=np.intp), "float": np.zeros(k),
             "range": np.full(k, a["landmarks"].shape[0])}[bad]  # fmt: skip
    with pytest.raises(InputError, match="known"):
        smooth_bearings(
            a["stamps"], a["bearings"], a["increments"], a["cov_increments"], a["landmarks"], a["initial"],
            CONFIG, known=known,
        )  # fmt: skip


@pytest.mark.parametrize("seed", [3, 11])
def test_camera_offset_is_self_calibrated(seed: int) -> None:
    """Bearings taken 0.25 m ahead of and 0.05 m left of the robot's reference point. Assumed at the
    reference point, the poses are biased; estimated, the offset is recovered and the bias goes.
    Measured (seeds 1, 3, 7, 11): offset x 0.238–0.250, y 0.000–0.076 (the lateral part is the weaker
    one); position RMS 0.029–0.041 m estimated, 0.027–0.041 m with the true offset given, 0.10–0.13 m
    assumed zero. With a 0.12 m offset the forward part came out 0.097–0.119."""
    log = make_log(seed, camera=(0.25, 0.05))
    args = (log.stamps, log.bearings, log.increments, log.cov_increments, log.landmarks, log.initial)
    est = smooth_bearings(*args, replace(CONFIG, estimate_camera_offset=True))
    zero = smooth_bearings(*args, CONFIG)
    given = smooth_bearings(*args, replace(CONFIG, camera_offset=(0.25, 0.05)))
    assert abs(float(est.camera_offset[0]) - 0.25) < 0.03, est.camera_offset
    assert abs(float(est.camera_offset[1]) - 0.05) < 0.06, est.camera_offset
    np.testing.assert_array_equal(zero.camera_offset, [0.0, 0.0])
    np.testing.assert_allclose(given.camera_offset, [0.25, 0.05], atol=1e-6)  # fixed: stays
    rms_est, rms_zero = _pos_rms(est.poses, log.poses), _pos_rms(zero.poses, log.poses)
    assert rms_est < 0.06, rms_est
    assert _pos_rms(given.poses, log.poses) < 0.06
    assert rms_zero > 2.0 * rms_est, (rms_zero, rms_est)


@pytest.mark.parametrize("off", [(math.nan, 0.0), (0.0,), (0.0, math.inf)])
def test_bad_camera_offset_raises(off: tuple[float, ...]) -> None:
    with pytest.raises(InputError, match="camera_offset"):
        SmootherConfig(camera_offset=off)  # type: ignore[arg-type]
