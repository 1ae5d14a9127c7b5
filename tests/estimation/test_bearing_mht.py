"""The multi-hypothesis bearing EKF (`loc2d.estimation.bearing_mht`): Jacobians, the motion model,
tracking with clutter and grouped landmarks, NEES, multi-modal starts, seeding, temporal confirmation
and bad input.

The synthetic scenario (built here, no src helper): a robot drives a 3 m × 2 m rounded rectangle
(corner radius 0.5 m) at 0.2 m/s; a forward camera (half field of view 0.6 rad, range ≤ 8 m) gives
4 frames/s; each visible landmark is detected with probability 0.6 (σ_β = 0.01 rad) and false bearings
uniform in the field of view make ~20 % of all bearings. The map has tight groups of 2–3 landmarks a
few decimetres apart (like MRCLAM) plus singles. Odometry increments come from the true motion with
the heading increment divided by the true turn gain g = 0.9, plus white noise whose covariance is
given to the filter.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chi2

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation._bearing_mht_nodes import Node, merged, prune
from loc2d.estimation.bearing_mht import (
    OBJECT_BASE,
    Hypothesis,
    MhtConfig,
    MhtTrack,
    bearing_jacobians,
    predict_hypothesis,
    predict_jacobian,
    track_mht,
)
from loc2d.geometry.angles import wrap_angle
from loc2d.testing import assert_jacobian, nees

FOV = 0.6
MAX_RANGE = 8.0
SIGMA_BEARING = 0.01
FRAME_DT = 0.25
SPEED = 0.2
TRUE_GAIN = 0.9

# groups of 2–3 landmarks a few decimetres apart, and singles, around the loop
GROUPED_MAP = np.array(
    [
        [4.0, 0.5], [4.3, 0.7], [4.1, 0.2],
        [2.5, 3.5], [2.8, 3.4],
        [-1.5, 3.5], [-1.2, 3.7], [-1.7, 3.8],
        [-4.5, 1.0], [-4.6, 1.3],
        [-3.5, -3.0], [-3.2, -3.2], [-3.7, -3.3],
        [1.0, -3.5], [1.3, -3.6],
        [4.0, -2.5], [4.2, -2.2],
        [5.5, 2.0], [-5.5, -1.0], [0.0, 5.0], [-2.0, -5.0], [6.0, -1.0],
    ]
)  # fmt: skip
# well separated singles (for the consistency test, where association must not be the issue)
SINGLES_MAP = np.array(
    [[4.0, 0.5], [2.5, 3.5], [-1.5, 3.5], [-4.5, 1.0], [-3.5, -3.0], [1.0, -3.5], [4.0, -2.5], [0.0, 5.0]]
)


def _loop_pose(s: FloatArray) -> FloatArray:
    """True pose (N, 3) at arc lengths s (N,) on the rounded rectangle, start (−1, −1) heading 0, CCW."""
    r = 0.5
    segs = [(2.0, 0.0), (0.5 * math.pi * r, 1.0 / r), (1.0, 0.0), (0.5 * math.pi * r, 1.0 / r)] * 2
    perimeter = sum(length for length, _ in segs)
    s = np.mod(s, perimeter)
    out = np.zeros((s.shape[0], 3))
    x, y, psi, s0 = -1.0, -1.0, 0.0, 0.0
    for length, kappa in segs:
        inside = (s >= s0) & (s < s0 + length + 1e-12)
        ds = np.concatenate([s[inside] - s0, [length]])
        if kappa == 0.0:
            pp = psi + 0.0 * ds
            px, py = x + ds * math.cos(psi), y + ds * math.sin(psi)
        else:
            pp = psi + kappa * ds
            px = x + (np.sin(pp) - math.sin(psi)) / kappa
            py = y - (np.cos(pp) - math.cos(psi)) / kappa
        out[inside] = np.stack([px[:-1], py[:-1], pp[:-1]], axis=-1)
        x, y, psi = float(px[-1]), float(py[-1]), float(pp[-1])
        s0 += length
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def _rel(a: FloatArray, b: FloatArray) -> FloatArray:
    """Pose b (3,) in the frame of pose a (3,)."""
    c, si = math.cos(a[2]), math.sin(a[2])
    d = b[:2] - a[:2]
    dpsi = wrap_angle(b[2] - a[2])
    return np.array([c * d[0] + si * d[1], -si * d[0] + c * d[1], dpsi])


@dataclass(frozen=True)
class Scenario:
    """A synthetic bearing stream of K events over M landmarks."""

    stamps: FloatArray  # (K,)
    bearings: FloatArray  # (K,)
    increments: FloatArray  # (K, 3)
    cov_increments: FloatArray  # (K, 3, 3)
    labels: IntArray  # (K,) true landmark index, −1 for a false bearing, OBJECT_BASE − j for object j
    poses: FloatArray  # (K, 3) true pose at each event
    start: FloatArray  # (3,) true pose at t = 0
    landmarks: FloatArray  # (M, 2)


def make_scenario(
    seed: int,
    *,
    duration: float = 60.0,
    landmarks: FloatArray = GROUPED_MAP,
    p_detect: float = 0.6,
    clutter_fraction: float = 0.2,
    gain: float = TRUE_GAIN,
    sigma_xy: float = 0.003,
    sigma_psi: float = 0.003,
    scale: float = 1.0,
    objects: Callable[[float], FloatArray] | None = None,
    p_detect_object: float = 0.9,
) -> Scenario:
    """Simulate the loop; ``sigma_xy`` [m] and ``sigma_psi`` [rad] are the odometry noise per frame.

    The reported translation increment is the true one divided by ``scale`` (the true k), the heading
    increment the true one divided by ``gain``. ``objects(t)`` gives the positions (J, 2) of moving
    unmapped objects at time t: each one in the field of view gives a bearing with probability
    ``p_detect_object``, labelled ``OBJECT_BASE − j``."""
    rng = np.random.default_rng(seed)
    n_frames = round(duration / FRAME_DT) + 1
    t_frames = FRAME_DT * np.arange(n_frames, dtype=np.float64)
    poses = _loop_pose(SPEED * t_frames)
    # false bearings per frame: Poisson with mean f/(1−f) × expected true ones, so they are ~f of all
    stamps: list[float] = []
    bearings: list[float] = []
    labels: list[int] = []
    incs: list[FloatArray] = []
    covs: list[FloatArray] = []
    ev_poses: list[FloatArray] = []
    last = 0  # frame of the previous event (the filter starts at frame 0)
    for i in range(n_frames):
        p = poses[i]
        d = landmarks - p[:2]
        beta = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - p[2])
        visible = np.flatnonzero((np.abs(beta) <= FOV) & (np.hypot(d[:, 0], d[:, 1]) <= MAX_RANGE))
        seen = visible[rng.uniform(size=visible.size) < p_detect]
        n_false = rng.poisson(clutter_fraction / (1.0 - clutter_fraction) * p_detect * visible.size)
        z = np.concatenate(
            [beta[seen] + rng.normal(0.0, SIGMA_BEARING, seen.size), rng.uniform(-FOV, FOV, n_false)]
        )
        lab = np.concatenate([seen, np.full(n_false, -1)])
        if objects is not None:  # (drawn only here, so that the streams without objects do not change)
            do = np.asarray(objects(float(t_frames[i])), dtype=np.float64).reshape(-1, 2) - p[:2]
            b_o = wrap_angle(np.arctan2(do[:, 1], do[:, 0]) - p[2])
            vis_o = np.flatnonzero((np.abs(b_o) <= FOV) & (np.hypot(do[:, 0], do[:, 1]) <= MAX_RANGE))
            seen_o = vis_o[rng.uniform(size=vis_o.size) < p_detect_object]
            z = np.concatenate([z, b_o[seen_o] + rng.normal(0.0, SIGMA_BEARING, seen_o.size)])
            lab = np.concatenate([lab, OBJECT_BASE - seen_o])
        order = rng.permutation(z.size)
        for j, idx in enumerate(order):
            if j == 0:
                m = i - last
                true_inc = _rel(poses[last], p)
                var = np.array([sigma_xy**2, sigma_xy**2, sigma_psi**2]) * m
                noise = rng.normal(0.0, np.sqrt(var))
                incs.append(np.array([true_inc[0] / scale, true_inc[1] / scale, true_inc[2] / gain]) + noise)
                covs.append(np.diag(var))
                last = i
            else:
                incs.append(np.zeros(3))
                covs.append(np.zeros((3, 3)))
            stamps.append(float(t_frames[i]))
            bearings.append(float(wrap_angle(z[idx])))
            labels.append(int(lab[idx]))
            ev_poses.append(p)
    return Scenario(
        np.array(stamps), np.array(bearings), np.array(incs), np.array(covs), np.array(labels, dtype=np.intp),
        np.array(ev_poses), poses[0].copy(), np.asarray(landmarks, dtype=np.float64),
    )  # fmt: skip


def run(sc: Scenario, hyps: list[Hypothesis], cfg: MhtConfig, **kw: object) -> MhtTrack:
    return track_mht(hyps, sc.stamps, sc.bearings, sc.increments, sc.cov_increments, sc.landmarks, cfg, **kw)  # type: ignore[arg-type]


def base_config(**kw: object) -> MhtConfig:
    return MhtConfig(sigma_bearing=SIGMA_BEARING, fov=FOV, max_range=MAX_RANGE, **kw)  # type: ignore[arg-type]


def pos_err(track: MhtTrack, sc: Scenario) -> FloatArray:
    return np.asarray(np.hypot(*(track.centers[:, :2] - sc.poses[:, :2]).T))


def start_hyp(
    pose: FloatArray, *, sigma_xy: float = 0.02, sigma_psi: float = 0.02, **kw: float
) -> Hypothesis:
    return Hypothesis.from_pose(pose, np.diag([sigma_xy**2, sigma_xy**2, sigma_psi**2]), **kw)


def motion(s: FloatArray, u: FloatArray) -> FloatArray:
    """Reference motion model (independent of the module): (x + k·R(ψ)(dx, dy), ψ + g·dψ, g, k)."""
    c, si = math.cos(s[2]), math.sin(s[2])
    k = s[4]
    psi = wrap_angle(s[2] + s[3] * u[2])
    return np.array([s[0] + k * (c * u[0] - si * u[1]), s[1] + k * (si * u[0] + c * u[1]), psi, s[3], k])


finite = st.floats(-5.0, 5.0, allow_nan=False)
angles = st.floats(-math.pi, math.pi, allow_nan=False)
gains = st.floats(0.5, 1.5, allow_nan=False)
scales = st.floats(0.7, 1.3, allow_nan=False)
small = st.floats(-0.5, 0.5, allow_nan=False)


# ---------------------------------------------------------------- 1. motion Jacobians
@settings(max_examples=60)
@given(finite, finite, angles, gains, scales, small, small, small)
def test_predict_jacobian_matches_finite_differences(
    x: float, y: float, psi: float, g: float, k: float, dx: float, dy: float, dpsi: float
) -> None:
    s = np.array([x, y, psi, g, k])
    u = np.array([dx, dy, dpsi])
    f, gm = predict_jacobian(s, u)
    assert f.shape == (5, 5)
    assert gm.shape == (5, 3)
    assert_jacobian(lambda v: motion(v, u), f, s, angle_outputs=(2,), atol=1e-6)
    assert_jacobian(lambda v: motion(s, v), gm, u, angle_outputs=(2,), atol=1e-6)


# ---------------------------------------------------------------- 2. bearing Jacobians
def _bearings_ref(s: FloatArray, lm: FloatArray) -> FloatArray:
    b = np.arctan2(lm[:, 1] - s[1], lm[:, 0] - s[0]) - s[2]
    return np.asarray(wrap_angle(b))


def test_bearing_jacobians_match_finite_differences() -> None:
    rng = np.random.default_rng(7)
    for _ in range(30):
        psi, g, k = rng.uniform(-math.pi, math.pi), rng.uniform(0.5, 1.5), rng.uniform(0.7, 1.3)
        s = np.array([*rng.uniform(-3.0, 3.0, 2), psi, g, k])
        m = int(rng.integers(1, 8))
        lm = s[:2] + rng.uniform(0.3, 6.0, (m, 1)) * np.stack(
            [np.cos(a := rng.uniform(-math.pi, math.pi, m)), np.sin(a)], axis=-1
        )
        h, jac, rng_ = bearing_jacobians(s, lm)
        assert h.shape == (m,)
        assert jac.shape == (m, 5)
        assert rng_.shape == (m,)
        np.testing.assert_allclose(np.cos(h - _bearings_ref(s, lm)), 1.0, atol=1e-12)
        np.testing.assert_allclose(rng_, np.hypot(*(lm - s[:2]).T), rtol=1e-12)
        assert_jacobian(partial(_bearings_ref, lm=lm), jac, s, angle_outputs=tuple(range(m)), atol=1e-6)


# ---------------------------------------------------------------- 3. predict_hypothesis
@settings(max_examples=80)
@given(
    finite, finite, angles, gains, scales, small, small, small, st.integers(0, 2**31 - 1), st.booleans(),
    st.booleans(),
)  # fmt: skip
def test_predict_hypothesis_mean_and_cov(
    x: float, y: float, psi: float, g: float, k: float, dx: float, dy: float, dpsi: float, seed: int,
    est: bool, est_k: bool,
) -> None:  # fmt: skip
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(5, 5))
    p = a @ a.T * 0.01 + 1e-6 * np.eye(5)
    b = rng.normal(size=(3, 3))
    q = b @ b.T * 1e-4
    fixed = [i for i, e in ((3, est), (4, est_k)) if not e]
    # a hypothesis that does not estimate g (or k) carries no variance for it
    p[fixed, :] = 0.0
    p[:, fixed] = 0.0
    s = np.array([x, y, psi, g, k])
    u = np.array([dx, dy, dpsi])
    cfg = MhtConfig(estimate_gain=est, gain_walk=0.01, estimate_scale=est_k, scale_walk=0.02)
    out = predict_hypothesis(Hypothesis(s, p, -1.5), u, q, 0.5, cfg)
    ref = motion(s, u)
    np.testing.assert_allclose(out.mean[[0, 1, 3, 4]], ref[[0, 1, 3, 4]], atol=1e-12)
    assert math.cos(out.mean[2] - ref[2]) == pytest.approx(1.0, abs=1e-12)
    assert -math.pi <= out.mean[2] < math.pi
    assert out.log_weight == -1.5
    np.testing.assert_array_equal(out.cov, out.cov.T)
    assert np.linalg.eigvalsh(out.cov).min() >= -1e-12
    f, gm = predict_jacobian(s, u)
    expected = f @ p @ f.T + gm @ q @ gm.T
    if est:
        expected[3, 3] += 0.01**2 * 0.5
    else:
        assert out.mean[3] == g
    if est_k:
        expected[4, 4] += 0.02**2 * 0.5
    else:
        assert out.mean[4] == k
    np.testing.assert_array_equal(out.cov[fixed, :], 0.0)
    np.testing.assert_array_equal(out.cov[:, fixed], 0.0)
    np.testing.assert_allclose(out.cov, expected, atol=1e-12)


def test_fixed_gain_prior_variance_does_not_leak_into_heading() -> None:
    h = Hypothesis.from_pose([0.0, 0.0, 0.0], np.diag([1e-4, 1e-4, 1e-4]))  # default sigma_gain = 0.1
    q = np.diag([1e-6, 1e-6, 1e-6])
    out = predict_hypothesis(h, [0.1, 0.0, 0.5], q, 0.25, MhtConfig(estimate_gain=False))
    # known gain 1: var ψ' = var ψ + g²·var dψ = 1e-4 + 1e-6; got 1e-4 + 1e-6 + 0.5²·0.1² = 2.601e-3
    assert out.cov[2, 2] == pytest.approx(1e-4 + 1e-6, rel=1e-9)


# ---------------------------------------------------------------- 4. tracking with clutter and groups
def _figures(sc: Scenario, cfg: MhtConfig) -> tuple[float, float, float, float, float]:
    """Median and max position error, agreement of the fused associations with the truth, fraction of
    false bearings labelled clutter, final gain."""
    tr = run(sc, [start_hyp(sc.start)], cfg)
    err = pos_err(tr, sc)
    used = tr.landmarks >= 0
    return (
        float(np.median(err)),
        float(err.max()),
        float(np.mean(tr.landmarks[used] == sc.labels[used])),
        float(np.mean(tr.landmarks[sc.labels < 0] == -1)),
        float(tr.gains[-1]),
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tracks_grouped_landmarks_with_clutter(seed: int) -> None:
    sc = make_scenario(seed)
    assert 0.15 < float(np.mean(sc.labels < 0)) < 0.25  # the generator gives ~20 % false bearings
    figures = {
        name: _figures(sc, cfg)
        for name, cfg in (("bank", base_config()), ("single", base_config(max_hypotheses=1, per_root=1)))
    }
    med, worst, agree, rejected, gain = figures["bank"]
    # measured over seeds 0–11: median 0.013–0.026 m, max 0.037–0.061 m, agreement 0.871–0.909,
    # false bearings → −1 0.762–0.851, |g − 0.9| ≤ 0.0085
    assert med < 0.05
    assert worst < 0.15
    assert agree > 0.8
    assert rejected > 0.65
    assert abs(gain - TRUE_GAIN) < 0.03
    # the bank is not worse than a single hypothesis (measured: equal within ±0.008 m, ±0.004 agreement)
    s_med, _, s_agree, _, _ = figures["single"]
    assert med <= s_med + 0.01
    assert agree >= s_agree - 0.02


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_moment_merge_tracks_grouped_landmarks_with_clutter(seed: int) -> None:
    """The accuracy test above with ``moment_merge=True``, same thresholds. Measured over seeds 0–11:
    median 0.012–0.026 m, max 0.032–0.063 m, agreement 0.867–0.909, false bearings → −1 0.756–0.851,
    |g − 0.9| ≤ 0.0086 (within ±0.002 m / ±0.007 agreement of the drop-the-worse merge)."""
    sc = make_scenario(seed)
    med, worst, agree, rejected, gain = _figures(sc, base_config(moment_merge=True))
    assert med < 0.05
    assert worst < 0.15
    assert agree > 0.8
    assert rejected > 0.65
    assert abs(gain - TRUE_GAIN) < 0.03


# ---------------------------------------------------------------- 4b. translation scale k
TRUE_SCALE = 0.9


@pytest.mark.parametrize("seed", [0, 1])
def test_estimates_translation_scale(seed: int) -> None:
    """The odometry overstates the translation by 1/0.9 (k = 0.9, as MRCLAM's commanded speeds).
    With ``estimate_scale`` and a prior k = 1 ± 0.1 the final k is within 0.03 of 0.9 and the position
    error is far smaller than with k fixed at 1. Measured over seeds 0–15: |k − 0.9| ≤ 0.0171; median
    error 0.012–0.032 m estimated vs 0.083–0.131 m fixed (ratio ≤ 0.33), max 0.059–0.105 vs 0.19–0.28 m."""
    sc = make_scenario(seed, scale=TRUE_SCALE)
    hyp = start_hyp(sc.start, sigma_scale=0.1)
    est = run(sc, [hyp], base_config(estimate_scale=True))
    fixed = run(sc, [hyp], base_config(estimate_scale=False))
    assert abs(float(est.scales[-1]) - TRUE_SCALE) < 0.03
    assert np.all(np.isfinite(est.scales))
    e_est, e_fix = pos_err(est, sc), pos_err(fixed, sc)
    assert float(np.median(e_est)) < 0.05
    assert float(np.median(e_est)) < 0.5 * float(np.median(e_fix))
    assert float(e_est.max()) < float(e_fix.max())
    assert abs(float(est.gains[-1]) - TRUE_GAIN) < 0.03  # the gain is still estimated alongside


def test_fixed_scale_stays_at_its_initial_value() -> None:
    sc = make_scenario(5, duration=20.0, scale=TRUE_SCALE)
    tr = run(sc, [start_hyp(sc.start, scale=0.95, sigma_scale=0.1)], base_config(estimate_scale=False))
    assert tr.scales.shape == (sc.stamps.size,)
    np.testing.assert_array_equal(tr.scales, 0.95)
    # the default hypothesis has k = 1 and the default config does not estimate it
    np.testing.assert_array_equal(run(sc, [start_hyp(sc.start)], base_config()).scales, 1.0)


def test_fixed_scale_prior_variance_does_not_leak_into_position() -> None:
    h = Hypothesis.from_pose([0.0, 0.0, 0.0], np.diag([1e-4, 1e-4, 1e-4]), sigma_scale=0.1)
    q = np.diag([1e-6, 1e-6, 1e-6])
    out = predict_hypothesis(h, [1.0, 0.0, 0.0], q, 0.25, MhtConfig(estimate_scale=False))
    # known scale 1: var x' = var x + var dx = 1e-4 + 1e-6; a leak would add dx²·0.1² = 1e-2
    assert out.cov[0, 0] == pytest.approx(1e-4 + 1e-6, rel=1e-9)
    assert out.cov[4, 4] == 0.0
    est = predict_hypothesis(h, [1.0, 0.0, 0.0], q, 0.25, MhtConfig(estimate_scale=True, scale_walk=0.0))
    assert est.cov[0, 0] == pytest.approx(1e-4 + 1e-6 + 1e-2, rel=1e-9)
    assert est.cov[0, 4] == pytest.approx(1e-2, rel=1e-9)


# ---------------------------------------------------------------- 4c. moving objects
def _leader(t: float) -> FloatArray:
    """Another robot (J = 1) driving 1.5 m ahead on a 1.6× larger copy of the loop: mostly in view, it
    crosses the sight lines of the landmarks as the robot turns."""
    return np.asarray(_loop_pose(np.array([SPEED * t + 1.5]))[:, :2] * 1.6)


COV_LEADER = np.array([np.eye(2) * 0.01**2])


@pytest.mark.parametrize("seed", [0, 1])
def test_objects_explain_the_bearings_of_another_robot(seed: int) -> None:
    """Measured over seeds 0–11 (~190 leader bearings each, ~1/7 of all): with ``objects`` the best
    hypothesis labels 0.849–0.915 of them ``OBJECT_BASE − 0`` and fuses 13–22 as landmarks; without, it
    fuses 38–51 as landmarks; mean position error with − without ≤ +0.0013 m (−0.004 m at best)."""
    sc = make_scenario(seed, objects=_leader)
    is_obj = sc.labels == OBJECT_BASE
    assert is_obj.sum() > 150
    calls: list[int] = []

    def objects(k: int) -> tuple[FloatArray, FloatArray]:
        calls.append(k)
        return _leader(float(sc.stamps[k])), COV_LEADER

    with_obj = run(sc, [start_hyp(sc.start)], base_config(), objects=objects)
    without = run(sc, [start_hyp(sc.start)], base_config())
    assert calls == _frame_starts(sc.stamps)  # once per frame, at its first event
    assert float(np.mean(with_obj.landmarks[is_obj] == OBJECT_BASE)) >= 0.8
    assert not np.any(without.landmarks < -1)  # without objects no object code appears
    fused_without = int(np.sum(without.landmarks[is_obj] >= 0))
    fused_with = int(np.sum(with_obj.landmarks[is_obj] >= 0))
    assert fused_without >= 25
    assert fused_with < 0.6 * fused_without
    e_with, e_without = pos_err(with_obj, sc), pos_err(without, sc)
    assert float(np.mean(e_with)) <= float(np.mean(e_without)) + 0.003
    assert float(np.median(e_with)) < 0.05


def test_object_explains_one_bearing_per_frame() -> None:
    """A static robot at the origin looking along +x, no landmark in view, an object at (3, 0): of two
    bearings at it in one frame one is the object, the other clutter; the state is not updated."""
    lm = np.array([[0.0, 5.0]])
    hyp = Hypothesis.from_pose([0.0, 0.0, 0.0], np.diag([1e-4, 1e-4, 1e-4]))
    t, b, inc, qinc = _static_stream([0.0, 0.0, 0.25])
    obj = (np.array([[3.0, 0.0]]), np.array([np.eye(2) * 1e-4]))
    tr = track_mht([hyp], t, b, inc, qinc, lm, MhtConfig(), objects=lambda k: obj)
    assert sorted(tr.landmarks[:2].tolist()) == [OBJECT_BASE, -1]
    assert tr.landmarks[2] == OBJECT_BASE
    np.testing.assert_array_equal(tr.centers, 0.0)
    np.testing.assert_array_equal(tr.covs, np.broadcast_to(hyp.cov[:3, :3], (3, 3, 3)))
    # None and an empty set mean no objects
    for ret in (None, (np.zeros((0, 2)), np.zeros((0, 2, 2)))):
        tr0 = track_mht([hyp], t, b, inc, qinc, lm, MhtConfig(), objects=lambda k, r=ret: r)  # type: ignore[misc]
        np.testing.assert_array_equal(tr0.landmarks, -1)


@pytest.mark.parametrize(
    "ret",
    [
        (np.zeros((1, 3)), np.zeros((1, 2, 2))), (np.zeros(2), np.zeros((1, 2, 2))),
        (np.zeros((2, 2)), np.zeros((1, 2, 2))), (np.zeros((1, 2)), np.zeros((1, 2))),
        (np.array([[np.nan, 0.0]]), np.zeros((1, 2, 2))), (np.zeros((1, 2)), np.full((1, 2, 2), np.inf)),
    ],
)  # fmt: skip
def test_bad_objects_raise(ret: tuple[FloatArray, FloatArray]) -> None:
    hyps, t, b, inc, qinc, lm = _good()
    with pytest.raises(InputError):
        track_mht(hyps, t, b, inc, qinc, lm, objects=lambda k: ret)


# ---------------------------------------------------------------- 4d. moment-matched merge
def _node(mean: list[float], cov: FloatArray, lw: float, landmark: int = -1, root: int = 0) -> Node:
    return Node(Hypothesis(np.array(mean), cov, lw), 0, landmark, None, root)


def test_merged_is_the_moment_matched_mixture_across_pi() -> None:
    """Three nodes, log-weights (0, 0, log ½) → weights (0.4, 0.4, 0.2), headings π − 0.01, −π + 0.03,
    −π + 0.05 (offsets 0, 0.04, 0.06 from the head across ±π): mixture heading π − 0.01 + 0.028 →
    −π + 0.018; log-weight log(1 + 1 + ½) = log 2.5 (log-sum-exp); covariance Σ wᵢ (Pᵢ + eᵢ eᵢᵀ)."""
    rng = np.random.default_rng(3)
    covs = []
    for _ in range(3):
        a = rng.normal(size=(5, 5)) * 0.01
        covs.append(a @ a.T + 1e-6 * np.eye(5))
    head = _node([1.0, 2.0, math.pi - 0.01, 0.9, 1.0], covs[0], 0.0, landmark=4, root=2)
    n2 = _node([1.1, 2.0, -math.pi + 0.03, 0.92, 0.95], covs[1], 0.0, landmark=5)
    n3 = _node([1.0, 1.7, -math.pi + 0.05, 0.9, 1.1], covs[2], math.log(0.5))
    # unwrapped means (heading offsets 0, 0.04, 0.06 from the head's) and weights, by hand
    w = np.array([0.4, 0.4, 0.2])
    mu = np.array(
        [[1.0, 2.0, math.pi - 0.01, 0.9, 1.0], [1.1, 2.0, math.pi + 0.03, 0.92, 0.95],
         [1.0, 1.7, math.pi + 0.05, 0.9, 1.1]]
    )  # fmt: skip
    mean = np.array([1.04, 1.94, math.pi + 0.018, 0.908, 1.0])
    np.testing.assert_allclose(w @ mu, mean, atol=1e-12)  # the hand figures
    cov = sum(wi * (ci + np.outer(m - mean, m - mean)) for wi, ci, m in zip(w, covs, mu, strict=True))
    out = merged([head, n2, n3])
    got = out.hyp.mean.copy()
    assert got[2] == pytest.approx(-math.pi + 0.018, abs=1e-12)
    got[2] += 2.0 * math.pi
    np.testing.assert_allclose(got, mean, atol=1e-12)
    np.testing.assert_allclose(out.hyp.cov, cov, atol=1e-15)
    np.testing.assert_array_equal(out.hyp.cov, out.hyp.cov.T)
    assert out.hyp.log_weight == pytest.approx(math.log(2.5), abs=1e-12)
    assert (out.landmark, out.root) == (4, 2)  # the head's association and root
    # log-sum-exp is stable for large log-weights and independent of their offset
    big = merged([_node(list(n.hyp.mean), n.hyp.cov, n.hyp.log_weight - 800.0) for n in (head, n2, n3)])
    assert big.hyp.log_weight == pytest.approx(math.log(2.5) - 800.0, abs=1e-9)
    np.testing.assert_allclose(big.hyp.mean, out.hyp.mean, atol=1e-12)
    # two nodes: a one-node group is returned as is
    assert merged([head]) is head
    two = merged([head, n2])
    assert two.hyp.mean[2] == pytest.approx(math.pi + 0.01 - 2.0 * math.pi, abs=1e-12)  # π − 0.01 + 0.02
    assert two.hyp.log_weight == pytest.approx(math.log(2.0), abs=1e-12)


def test_prune_moment_merge_adds_the_mass_of_duplicates() -> None:
    """Two coincident children A, A′ and a distant B, all log-weight 0: dropping A′ leaves B level with
    A; moment matching gives A + A′ the mass 2, so B is log 2 below it."""
    cov = np.diag([1e-4, 1e-4, 1e-4, 1e-6, 1e-6])
    a = _node([0.0, 0.0, 0.0, 1.0, 1.0], cov, 0.0, landmark=0)
    a2 = _node([0.0, 0.0, 1e-4, 1.0, 1.0], cov, 0.0, landmark=1)
    b = _node([1.0, 0.0, 0.0, 1.0, 1.0], cov, 0.0, landmark=2)
    drop = prune([a, a2, b], MhtConfig(moment_merge=False))
    merge = prune([a, a2, b], MhtConfig(moment_merge=True))
    assert len(drop) == len(merge) == 2
    assert [n.hyp.log_weight for n in drop] == [0.0, 0.0]
    assert merge[0].landmark in (0, 1)
    assert merge[0].hyp.log_weight == 0.0
    assert merge[1].landmark == 2
    assert merge[1].hyp.log_weight == pytest.approx(-math.log(2.0), abs=1e-12)
    assert merge[0].hyp.mean[2] == pytest.approx(0.5e-4, abs=1e-15)
    assert merge[0].hyp.cov[2, 2] == pytest.approx(1e-4 + 0.25e-8, rel=1e-12)


# ---------------------------------------------------------------- 5. NEES
def test_nees_single_hypothesis_is_consistent() -> None:
    """Mean NEES of the (x, y, ψ) error at the last event of N = 30 runs (20 s each, singles map, no
    clutter, every landmark detected, known gain 1.0). N·NEES̄ ~ χ²(3N) for a consistent filter: the 99 %
    two-sided band is [χ²₀.₀₀₅(90), χ²₀.₉₉₅(90)] / 30 = [1.97, 4.28]. Measured mean over seed blocks
    0–29 … 150–179: 2.42, 3.03, 3.99, 3.21, 2.70, 2.31."""
    n = 30
    p0 = np.diag([0.02**2, 0.02**2, 0.02**2])
    cfg = base_config(max_hypotheses=1, per_root=1, p_clutter=0.01, estimate_gain=False)
    vals = []
    for seed in range(n):
        sc = make_scenario(
            seed, duration=20.0, landmarks=SINGLES_MAP, p_detect=1.0, clutter_fraction=0.0, gain=1.0
        )
        rng = np.random.default_rng(1000 + seed)
        start = sc.start + rng.multivariate_normal(np.zeros(3), p0)
        tr = run(sc, [Hypothesis.from_pose(start, p0, gain=1.0, sigma_gain=0.0)], cfg)
        np.testing.assert_array_equal(tr.gains, 1.0)
        e = tr.centers[-1] - sc.poses[-1]
        e[2] = wrap_angle(e[2])
        vals.append(float(nees(e, tr.covs[-1])))
    lo, hi = chi2.ppf(0.005, 3 * n) / n, chi2.ppf(0.995, 3 * n) / n
    assert lo < float(np.mean(vals)) < hi


# ---------------------------------------------------------------- 6. multi-modal start
WRONG_OFFSETS = np.array([[2.5, 0.0, 0.0], [0.0, -2.5, 0.5], [-2.0, 2.0, -1.0]])


@pytest.mark.parametrize("per_root", [1, 3])
def test_multimodal_start_resolves_to_truth(per_root: int) -> None:
    """The true start and three wrong ones (2.5–2.8 m away) that are 10 nats *more* likely a priori, so
    the bearings must overturn them. Measured (seeds 0–7): the best hypothesis is within 0.1 m of the
    truth from ≤ 0.25 s on, final error 0.005–0.048 m, one hypothesis left at the end."""
    sc = make_scenario(3, duration=20.0)
    wrong = sc.start + WRONG_OFFSETS
    assert np.hypot(*(wrong[:, :2] - sc.start[:2]).T).min() > 2.0
    hyps = [start_hyp(p, sigma_xy=0.05, sigma_psi=0.05, log_weight=10.0) for p in wrong]
    hyps.append(start_hyp(sc.start, sigma_xy=0.05, sigma_psi=0.05))
    tr = run(sc, hyps, base_config(per_root=per_root))
    err = pos_err(tr, sc)
    assert err[0] > 2.0  # a wrong start is the best one at first
    assert err[-1] < 0.1
    assert np.median(err[sc.stamps > 5.0]) < 0.1
    assert tr.n_hypotheses[0] > 1
    if per_root == 1:  # one hypothesis per root: a single survivor means the wrong roots are gone
        assert tr.n_hypotheses[-1] == 1
    else:
        assert tr.n_hypotheses[-1] <= per_root


# ---------------------------------------------------------------- 7. seed callback
def _frame_starts(stamps: FloatArray) -> list[int]:
    return [k for k in range(stamps.size) if k == 0 or stamps[k] > stamps[k - 1]]


def test_seed_callback_rescues_a_wrong_start() -> None:
    sc = make_scenario(4, duration=20.0)
    wrong = start_hyp(sc.start + WRONG_OFFSETS[0])
    cfg = base_config()
    firsts = _frame_starts(sc.stamps)
    k_seed = next(k for k in firsts if sc.stamps[k] >= 2.0)
    calls: list[tuple[int, int, float]] = []

    def seed_fn(k: int, best: Hypothesis, assoc: IntArray) -> list[Hypothesis]:
        calls.append((k, assoc.shape[0], float(best.log_weight)))
        if k == k_seed:
            return [start_hyp(sc.poses[k])]
        return []

    tr = run(sc, [wrong], cfg, seed=seed_fn)
    assert [c[0] for c in calls] == firsts  # once per frame, at its first event
    assert all(n == k for k, n, _ in calls)  # the associations so far
    assert all(lw == 0.0 for _, _, lw in calls)  # the best hypothesis, log-weights relative to it
    np.testing.assert_array_equal(tr.seeded_at, [k_seed])
    err = pos_err(tr, sc)
    assert err[-1] < 0.1
    assert np.median(err[sc.stamps > 5.0]) < 0.1
    # without the seed the wrong start is not rescued
    err0 = pos_err(run(sc, [wrong], cfg), sc)
    assert err0[-1] > 1.0
    # a callback that never returns anything seeds nothing and changes nothing
    tr_none = run(sc, [wrong], cfg, seed=lambda k, b, a: [])
    assert tr_none.seeded_at.size == 0
    np.testing.assert_array_equal(pos_err(tr_none, sc), err0)


# ---------------------------------------------------------------- 8. temporal confirmation
def _static_stream(stamps: list[float]) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    k = len(stamps)
    return np.array(stamps), np.zeros(k), np.zeros((k, 3)), np.zeros((k, 3, 3))


def test_confirm_window_needs_a_second_sighting() -> None:
    lm = np.array([[5.0, 0.0], [0.0, 5.0]])  # the robot at the origin looking along +x sees only the first
    hyp = Hypothesis.from_pose([0.0, 0.0, 0.0], np.diag([1e-4, 1e-4, 1e-4]))
    stamps = [0.0, 0.25, 0.5, 5.0, 5.25]
    t, b, inc, qinc = _static_stream(stamps)
    plain = track_mht([hyp], t, b, inc, qinc, lm, MhtConfig())
    np.testing.assert_array_equal(plain.landmarks, [0, 0, 0, 0, 0])
    conf = track_mht([hyp], t, b, inc, qinc, lm, MhtConfig(confirm_window=1.0))
    # first bearing only confirms; the next within 1 s is fused; after a 4.5 s gap it must confirm again
    np.testing.assert_array_equal(conf.landmarks, [-1, 0, 0, -1, 0])
    np.testing.assert_array_equal(conf.covs[0], hyp.cov[:3, :3])  # nothing fused at the first bearing
    assert conf.covs[1][2, 2] < hyp.cov[2, 2]


# ---------------------------------------------------------------- 9. bad input
def _good() -> tuple[list[Hypothesis], FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    t, b, inc, qinc = _static_stream([0.0, 0.25, 0.5])
    hyp = Hypothesis.from_pose([0.0, 0.0, 0.0], np.eye(3) * 1e-4)
    return [hyp], t, b, inc, qinc, np.array([[5.0, 0.0]])


def test_good_input_runs() -> None:
    tr = track_mht(*_good())
    assert tr.centers.shape == (3, 3)
    assert tr.covs.shape == (3, 3, 3)
    assert tr.gains.shape == tr.landmarks.shape == tr.n_hypotheses.shape == tr.runner_up.shape == (3,)
    assert tr.scales.shape == (3,)


@pytest.mark.parametrize(
    "case",
    [
        "bearings_shape", "increments_shape", "cov_shape", "stamps_nan", "bearings_inf", "increments_nan",
        "cov_nan", "decreasing", "no_hypotheses", "landmarks_nan", "too_many_landmarks",
    ],
)  # fmt: skip
def test_bad_stream_raises(case: str) -> None:
    hyps, t, b, inc, qinc, lm = _good()
    if case == "bearings_shape":
        b = b[:2]
    elif case == "increments_shape":
        inc = inc[:, :2]
    elif case == "cov_shape":
        qinc = qinc[:2]
    elif case == "stamps_nan":
        t[1] = np.nan
    elif case == "bearings_inf":
        b[0] = np.inf
    elif case == "increments_nan":
        inc[2, 0] = np.nan
    elif case == "cov_nan":
        qinc[1, 0, 0] = np.nan
    elif case == "decreasing":
        t = np.array([0.0, 0.5, 0.25])
    elif case == "no_hypotheses":
        hyps = []
    elif case == "landmarks_nan":
        lm = np.array([[5.0, np.nan]])
    elif case == "too_many_landmarks":
        lm = np.stack([np.arange(63.0), np.ones(63)], axis=-1)
    with pytest.raises(InputError):
        track_mht(hyps, t, b, inc, qinc, lm)


def test_landmarks_of_wrong_shape_raise() -> None:
    hyps, t, b, inc, qinc, _ = _good()
    with pytest.raises(InputError):
        track_mht(hyps, t, b, inc, qinc, np.arange(12.0).reshape(4, 3))


@pytest.mark.parametrize(
    "kw",
    [
        {"sigma_bearing": 0.0}, {"sigma_bearing": np.nan}, {"gate": -1.0}, {"fov": 0.0}, {"fov": 4.0},
        {"max_range": 0.0}, {"p_clutter": 0.0}, {"p_clutter": 1.0}, {"p_clutter": np.nan},
        {"max_hypotheses": 0}, {"per_root": 0}, {"merge_threshold": -1.0}, {"prune_log_ratio": 0.0},
        {"gain_walk": -0.1}, {"scale_walk": -0.1}, {"confirm_window": -1.0},
    ],
)  # fmt: skip
def test_bad_config_raises(kw: dict[str, float]) -> None:
    with pytest.raises(InputError):
        MhtConfig(**kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["gain_walk", "scale_walk", "confirm_window", "merge_threshold"])
def test_nan_config_raises(name: str) -> None:
    with pytest.raises(InputError):
        MhtConfig(**{name: float("nan")})  # type: ignore[arg-type]


def test_bad_hypothesis_pose_raises() -> None:
    with pytest.raises(InputError):
        Hypothesis.from_pose([0.0, 0.0], np.eye(3))
    with pytest.raises(InputError):
        Hypothesis.from_pose([0.0, 0.0, 0.0], np.eye(2))
    with pytest.raises(InputError):
        Hypothesis.from_pose([0.0, np.nan, 0.0], np.eye(3))
    with pytest.raises(InputError):
        Hypothesis.from_pose([0.0, 0.0, 0.0], np.eye(3), gain=np.inf)
    for kw in ({"scale": np.inf}, {"sigma_scale": np.nan}, {"sigma_gain": np.nan}):
        with pytest.raises(InputError):
            Hypothesis.from_pose([0.0, 0.0, 0.0], np.eye(3), **kw)
    h = Hypothesis.from_pose([0.0, 0.0, 4.0], np.eye(3) * 1e-4, gain=0.9, sigma_gain=0.05, scale=1.1,
                             sigma_scale=0.2)  # fmt: skip
    assert h.mean.shape == (5,)
    assert h.cov.shape == (5, 5)
    np.testing.assert_allclose(h.mean, [0.0, 0.0, 4.0 - 2.0 * math.pi, 0.9, 1.1], atol=1e-12)
    np.testing.assert_allclose(np.diag(h.cov), [1e-4, 1e-4, 1e-4, 0.05**2, 0.2**2], rtol=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_known_identities_fix_the_association(seed: int) -> None:
    sc = make_scenario(seed)
    blind = run(sc, [start_hyp(sc.start)], base_config())
    ident = run(sc, [start_hyp(sc.start)], base_config(), known=sc.labels)
    used = ident.landmarks >= 0
    # only the given landmark can be fused, false bearings (−1) never are
    assert np.all(ident.landmarks[used] == sc.labels[used])
    assert not np.any(used & (sc.labels < 0))
    # nearly every true bearing passes the gate (the clutter child is still there for outliers)
    assert float(np.mean(used[sc.labels >= 0])) > 0.95
    # association solved: not worse than the blind bank (measured seeds 0–1: ≤ blind's median)
    assert float(np.median(pos_err(ident, sc))) <= float(np.median(pos_err(blind, sc))) + 0.002


def test_known_identity_is_still_gated() -> None:
    sc = make_scenario(3, duration=10.0)
    lab = sc.labels.copy()
    k = int(np.flatnonzero(lab >= 0)[5])
    # name a landmark the bearing cannot be from: the farthest from the one it really sees
    d = np.hypot(*(sc.landmarks - sc.landmarks[lab[k]]).T)
    lab[k] = int(np.argmax(d))
    tr = run(sc, [start_hyp(sc.start)], base_config(), known=lab)
    assert tr.landmarks[k] == -1


@pytest.mark.parametrize("case", ["shape", "float", "too_big", "too_small"])
def test_bad_known_raises(case: str) -> None:
    hyps, t, b, inc, qinc, lm = _good()
    known: object = {
        "shape": np.zeros(2, dtype=np.intp),
        "float": np.zeros(3),
        "too_big": np.array([0, 1, 0]),
        "too_small": np.array([0, -2, 0]),
    }[case]
    with pytest.raises(InputError, match="known"):
        track_mht(hyps, t, b, inc, qinc, lm, known=known)  # type: ignore[arg-type]


# ---------------------------------------------------------------- 10. compiled bank = node path
def _node_path(sc: Scenario, hyps: list[Hypothesis], cfg: MhtConfig, **kw: object) -> MhtTrack:
    """The node path: an ``objects`` callback that never reports an object runs it."""
    return run(sc, hyps, cfg, objects=lambda k: None, **kw)


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"moment_merge": True},
        {"confirm_window": 0.6, "per_root": 1},
        {"estimate_gain": False, "estimate_scale": True, "max_hypotheses": 5},
    ],
)
def test_compiled_bank_equals_the_node_path(kw: dict[str, object]) -> None:
    """Several hypotheses (a true and three wrong starts), grouped landmarks, clutter and a seed callback:
    the compiled bank and the node path make the same associations and keep the same hypotheses,
    and their poses agree to rounding."""
    sc = make_scenario(5, duration=20.0)
    hyps = [start_hyp(p, sigma_xy=0.05, sigma_psi=0.05, log_weight=2.0) for p in sc.start + WRONG_OFFSETS]
    hyps.append(start_hyp(sc.start, sigma_xy=0.05, sigma_psi=0.05))
    firsts = _frame_starts(sc.stamps)
    k_seed = firsts[len(firsts) // 2]

    def seed_fn(k: int, best: Hypothesis, assoc: IntArray) -> list[Hypothesis]:
        return [start_hyp(sc.poses[k] + [0.3, -0.2, 0.1], log_weight=-1.0)] if k == k_seed else []

    cfg = base_config(**kw)
    fast = run(sc, hyps, cfg, seed=seed_fn)
    slow = _node_path(sc, hyps, cfg, seed=seed_fn)
    np.testing.assert_array_equal(fast.landmarks, slow.landmarks)
    np.testing.assert_array_equal(fast.n_hypotheses, slow.n_hypotheses)
    np.testing.assert_array_equal(fast.seeded_at, [k_seed])
    np.testing.assert_array_equal(slow.seeded_at, [k_seed])
    np.testing.assert_allclose(fast.centers, slow.centers, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.covs, slow.covs, rtol=1e-7, atol=1e-14)
    np.testing.assert_allclose(fast.gains, slow.gains, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.runner_up, slow.runner_up, rtol=0, atol=1e-7)
    assert np.max(fast.n_hypotheses) > 1
    # identities given: the same again
    known = np.where(sc.labels >= 0, sc.labels, -1)
    fast_k = run(sc, hyps, cfg, known=known)
    slow_k = _node_path(sc, hyps, cfg, known=known)
    np.testing.assert_array_equal(fast_k.landmarks, slow_k.landmarks)
    np.testing.assert_allclose(fast_k.centers, slow_k.centers, rtol=0, atol=1e-9)
