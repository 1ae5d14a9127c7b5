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
from dataclasses import dataclass
from functools import partial

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chi2

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.bearing_mht import (
    Hypothesis,
    MhtConfig,
    MhtTrack,
    bearing_jacobians,
    predict_hypothesis,
    predict_jacobian,
    track_mht,
)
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
    out[:, 2] = (out[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    return out


def _rel(a: FloatArray, b: FloatArray) -> FloatArray:
    """Pose b (3,) in the frame of pose a (3,)."""
    c, si = math.cos(a[2]), math.sin(a[2])
    d = b[:2] - a[:2]
    dpsi = (b[2] - a[2] + math.pi) % (2.0 * math.pi) - math.pi
    return np.array([c * d[0] + si * d[1], -si * d[0] + c * d[1], dpsi])


@dataclass(frozen=True)
class Scenario:
    """A synthetic bearing stream of K events over M landmarks."""

    stamps: FloatArray  # (K,)
    bearings: FloatArray  # (K,)
    increments: FloatArray  # (K, 3)
    cov_increments: FloatArray  # (K, 3, 3)
    labels: IntArray  # (K,) true landmark index, −1 for a false bearing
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
) -> Scenario:
    """Simulate the loop; ``sigma_xy`` [m] and ``sigma_psi`` [rad] are the odometry noise per frame."""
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
        beta = (np.arctan2(d[:, 1], d[:, 0]) - p[2] + math.pi) % (2.0 * math.pi) - math.pi
        visible = np.flatnonzero((np.abs(beta) <= FOV) & (np.hypot(d[:, 0], d[:, 1]) <= MAX_RANGE))
        seen = visible[rng.uniform(size=visible.size) < p_detect]
        n_false = rng.poisson(clutter_fraction / (1.0 - clutter_fraction) * p_detect * visible.size)
        z = np.concatenate(
            [beta[seen] + rng.normal(0.0, SIGMA_BEARING, seen.size), rng.uniform(-FOV, FOV, n_false)]
        )
        lab = np.concatenate([seen, np.full(n_false, -1)])
        order = rng.permutation(z.size)
        for j, idx in enumerate(order):
            if j == 0:
                m = i - last
                true_inc = _rel(poses[last], p)
                var = np.array([sigma_xy**2, sigma_xy**2, sigma_psi**2]) * m
                noise = rng.normal(0.0, np.sqrt(var))
                incs.append(np.array([true_inc[0], true_inc[1], true_inc[2] / gain]) + noise)
                covs.append(np.diag(var))
                last = i
            else:
                incs.append(np.zeros(3))
                covs.append(np.zeros((3, 3)))
            stamps.append(float(t_frames[i]))
            bearings.append(float((z[idx] + math.pi) % (2.0 * math.pi) - math.pi))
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
    """Reference motion model (independent of the module): (x + R(ψ)(dx, dy), ψ + g·dψ, g)."""
    c, si = math.cos(s[2]), math.sin(s[2])
    psi = (s[2] + s[3] * u[2] + math.pi) % (2.0 * math.pi) - math.pi
    return np.array([s[0] + c * u[0] - si * u[1], s[1] + si * u[0] + c * u[1], psi, s[3]])


finite = st.floats(-5.0, 5.0, allow_nan=False)
angles = st.floats(-math.pi, math.pi, allow_nan=False)
gains = st.floats(0.5, 1.5, allow_nan=False)
small = st.floats(-0.5, 0.5, allow_nan=False)


# ---------------------------------------------------------------- 1. motion Jacobians
@settings(max_examples=60)
@given(finite, finite, angles, gains, small, small, small)
def test_predict_jacobian_matches_finite_differences(
    x: float, y: float, psi: float, g: float, dx: float, dy: float, dpsi: float
) -> None:
    s = np.array([x, y, psi, g])
    u = np.array([dx, dy, dpsi])
    f, gm = predict_jacobian(s, u)
    assert f.shape == (4, 4)
    assert gm.shape == (4, 3)
    assert_jacobian(lambda v: motion(v, u), f, s, angle_outputs=(2,), atol=1e-6)
    assert_jacobian(lambda v: motion(s, v), gm, u, angle_outputs=(2,), atol=1e-6)


# ---------------------------------------------------------------- 2. bearing Jacobians
def _bearings_ref(s: FloatArray, lm: FloatArray) -> FloatArray:
    b = np.arctan2(lm[:, 1] - s[1], lm[:, 0] - s[0]) - s[2]
    return np.asarray((b + math.pi) % (2.0 * math.pi) - math.pi)


def test_bearing_jacobians_match_finite_differences() -> None:
    rng = np.random.default_rng(7)
    for _ in range(30):
        s = np.array([*rng.uniform(-3.0, 3.0, 2), rng.uniform(-math.pi, math.pi), rng.uniform(0.5, 1.5)])
        m = int(rng.integers(1, 8))
        lm = s[:2] + rng.uniform(0.3, 6.0, (m, 1)) * np.stack(
            [np.cos(a := rng.uniform(-math.pi, math.pi, m)), np.sin(a)], axis=-1
        )
        h, jac, rng_ = bearing_jacobians(s, lm)
        assert h.shape == (m,)
        assert jac.shape == (m, 4)
        assert rng_.shape == (m,)
        np.testing.assert_allclose(np.cos(h - _bearings_ref(s, lm)), 1.0, atol=1e-12)
        np.testing.assert_allclose(rng_, np.hypot(*(lm - s[:2]).T), rtol=1e-12)
        assert_jacobian(partial(_bearings_ref, lm=lm), jac, s, angle_outputs=tuple(range(m)), atol=1e-6)


# ---------------------------------------------------------------- 3. predict_hypothesis
@settings(max_examples=60)
@given(finite, finite, angles, gains, small, small, small, st.integers(0, 2**31 - 1), st.booleans())
def test_predict_hypothesis_mean_and_cov(
    x: float, y: float, psi: float, g: float, dx: float, dy: float, dpsi: float, seed: int, est: bool
) -> None:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(4, 4))
    p = a @ a.T * 0.01 + 1e-6 * np.eye(4)
    b = rng.normal(size=(3, 3))
    q = b @ b.T * 1e-4
    if not est:  # a hypothesis that does not estimate g carries no gain variance
        p[3, :] = 0.0
        p[:, 3] = 0.0
    s = np.array([x, y, psi, g])
    u = np.array([dx, dy, dpsi])
    cfg = MhtConfig(estimate_gain=est, gain_walk=0.01)
    out = predict_hypothesis(Hypothesis(s, p, -1.5), u, q, 0.5, cfg)
    ref = motion(s, u)
    np.testing.assert_allclose(out.mean[[0, 1, 3]], ref[[0, 1, 3]], atol=1e-12)
    assert math.cos(out.mean[2] - ref[2]) == pytest.approx(1.0, abs=1e-12)
    assert -math.pi <= out.mean[2] < math.pi
    assert out.log_weight == -1.5
    np.testing.assert_array_equal(out.cov, out.cov.T)
    assert np.linalg.eigvalsh(out.cov).min() >= -1e-12
    f, gm = predict_jacobian(s, u)
    expected = f @ p @ f.T + gm @ q @ gm.T
    if est:
        expected[3, 3] += 0.01**2 * 0.5
        np.testing.assert_allclose(out.cov, expected, atol=1e-12)
    else:
        np.testing.assert_array_equal(out.cov[3, :], 0.0)
        np.testing.assert_array_equal(out.cov[:, 3], 0.0)
        np.testing.assert_allclose(out.cov[:3, :3], expected[:3, :3], atol=1e-12)
        assert out.mean[3] == g


def test_fixed_gain_prior_variance_does_not_leak_into_heading() -> None:
    h = Hypothesis.from_pose([0.0, 0.0, 0.0], np.diag([1e-4, 1e-4, 1e-4]))  # default sigma_gain = 0.1
    q = np.diag([1e-6, 1e-6, 1e-6])
    out = predict_hypothesis(h, [0.1, 0.0, 0.5], q, 0.25, MhtConfig(estimate_gain=False))
    # known gain 1: var ψ' = var ψ + g²·var dψ = 1e-4 + 1e-6; got 1e-4 + 1e-6 + 0.5²·0.1² = 2.601e-3
    assert out.cov[2, 2] == pytest.approx(1e-4 + 1e-6, rel=1e-9)


# ---------------------------------------------------------------- 4. tracking with clutter and groups
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tracks_grouped_landmarks_with_clutter(seed: int) -> None:
    sc = make_scenario(seed)
    assert 0.15 < float(np.mean(sc.labels < 0)) < 0.25  # the generator gives ~20 % false bearings
    figures = {}
    for name, cfg in (("bank", base_config()), ("single", base_config(max_hypotheses=1, per_root=1))):
        tr = run(sc, [start_hyp(sc.start)], cfg)
        err = pos_err(tr, sc)
        used = tr.landmarks >= 0
        figures[name] = (
            float(np.median(err)),
            float(err.max()),
            float(np.mean(tr.landmarks[used] == sc.labels[used])),
            float(np.mean(tr.landmarks[sc.labels < 0] == -1)),
            float(tr.gains[-1]),
        )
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
        e[2] = (e[2] + math.pi) % (2.0 * math.pi) - math.pi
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
        {"gain_walk": -0.1}, {"confirm_window": -1.0},
    ],
)  # fmt: skip
def test_bad_config_raises(kw: dict[str, float]) -> None:
    with pytest.raises(InputError):
        MhtConfig(**kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["gain_walk", "confirm_window", "merge_threshold"])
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
