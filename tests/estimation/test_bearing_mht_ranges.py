"""Range–bearing measurements in the multi-hypothesis EKF (`loc2d.estimation.bearing_mht`,
`loc2d.estimation._bearing_mht_ranges`): the model's Jacobians, NEES with ranges, what ranges add
over bearings alone (a wrong start overturned, a landmark group told apart), and bad input.

Scenario (built here): a robot drives a circle of radius 2 m about the origin at 0.25 m/s; a camera
with half field of view 0.6 rad and range ≤ 8 m sees every landmark in view at 4 frames/s with
σ_β = 0.01 rad and σ_ρ = 0.05 m + 2 % of the range; the odometry increments carry white noise whose
covariance the filter is given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.stats import chi2

from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.bearing_mht import Hypothesis, MhtConfig, track_mht
from loc2d.estimation.bearing_mht_model import range_bearing_jacobians
from loc2d.geometry.angles import wrap_angle
from loc2d.testing import assert_jacobian, nees

FOV = 0.6
MAX_RANGE = 8.0
SIGMA_B = 0.01
SIGMA_R0, SIGMA_R1 = 0.05, 0.02
LANDMARKS = np.array([[4.0, 0.5], [2.5, 3.5], [-1.5, 3.5], [-4.5, 1.0], [-3.5, -3.0], [1.0, -3.5],
                      [4.0, -2.5], [0.0, 5.0]])  # fmt: skip


@dataclass(frozen=True)
class Stream:
    stamps: FloatArray
    bearings: FloatArray
    ranges: FloatArray
    increments: FloatArray
    covs: FloatArray
    labels: IntArray
    poses: FloatArray


def _stream(seed: int, duration: float = 20.0, landmarks: FloatArray = LANDMARKS) -> Stream:
    rng = np.random.default_rng(seed)
    dt, radius, speed = 0.25, 2.0, 0.25
    n = round(duration / dt) + 1
    ang = speed / radius * dt * np.arange(n)
    poses = np.stack([radius * np.sin(ang), -radius * np.cos(ang), wrap_angle(ang)], axis=-1)
    var = np.array([0.003, 0.003, 0.003]) ** 2
    out: dict[str, list[object]] = {k: [] for k in ("t", "b", "r", "inc", "cov", "lab", "pose")}
    for i in range(n):
        p = poses[i]
        d = landmarks - p[:2]
        beta = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - p[2])
        rho = np.hypot(d[:, 0], d[:, 1])
        seen = np.flatnonzero((np.abs(beta) <= FOV) & (rho <= MAX_RANGE))
        for j, m in enumerate(seen):
            if j == 0 and i > 0:
                c, s = math.cos(poses[i - 1, 2]), math.sin(poses[i - 1, 2])
                dd = p[:2] - poses[i - 1, :2]
                dpsi = wrap_angle(p[2] - poses[i - 1, 2])
                true = np.array([c * dd[0] + s * dd[1], -s * dd[0] + c * dd[1], dpsi])
                out["inc"].append(true + rng.normal(0.0, np.sqrt(var)))
                out["cov"].append(np.diag(var))
            else:
                out["inc"].append(np.zeros(3))
                out["cov"].append(np.zeros((3, 3)))
            out["t"].append(i * dt)
            out["b"].append(float(wrap_angle(beta[m] + rng.normal(0.0, SIGMA_B))))
            out["r"].append(float(rho[m] + rng.normal(0.0, SIGMA_R0 + SIGMA_R1 * rho[m])))
            out["lab"].append(int(m))
            out["pose"].append(p)
    a = {k: np.array(v) for k, v in out.items()}
    return Stream(a["t"], a["b"], a["r"], a["inc"], a["cov"], a["lab"].astype(np.intp), a["pose"])


def _config(**kw: object) -> MhtConfig:
    return MhtConfig(sigma_bearing=SIGMA_B, fov=FOV, max_range=MAX_RANGE, sigma_range=SIGMA_R0,
                     sigma_range_relative=SIGMA_R1, estimate_gain=False, **kw)  # type: ignore[arg-type]


def test_range_bearing_jacobians_match_finite_differences() -> None:
    mean = np.array([0.3, -0.7, 0.4, 0.9, 1.05])
    lm = np.array([[2.0, 1.0], [-1.0, 3.0], [0.5, -2.5]])
    h, jac, rng = range_bearing_jacobians(mean, lm)
    np.testing.assert_allclose(rng, np.hypot(*(lm - mean[:2]).T))
    np.testing.assert_allclose(h[:, 1], rng)
    for m in range(3):
        def f(s: FloatArray, m: int = m) -> FloatArray:
            d = lm[m] - s[:2]
            return np.array([math.atan2(d[1], d[0]) - s[2], math.hypot(d[0], d[1])])

        assert_jacobian(f, jac[m], mean, angle_outputs=(0,))


def test_nees_with_ranges_is_consistent() -> None:
    """Mean NEES of the (x, y, ψ) error at the last event of N = 20 runs with ranges; N·NEES̄ ~ χ²(3N):
    99 % band [χ²₀.₀₀₅(60), χ²₀.₉₉₅(60)] / 20 = [1.78, 4.59]."""
    n = 20
    p0 = np.diag([0.05**2, 0.05**2, 0.03**2])
    # one hypothesis (a plain EKF): no unmapped-object memory, whose re-sighting children would compete
    # greedily with the landmark children here
    cfg = _config(max_hypotheses=1, per_root=1, p_clutter=0.01, unmapped_forget=0.0)
    vals = []
    for seed in range(n):
        s = _stream(seed, duration=10.0)
        start = s.poses[0] + np.random.default_rng(100 + seed).multivariate_normal(np.zeros(3), p0)
        tr = track_mht([Hypothesis.from_pose(start, p0, sigma_gain=0.0)], s.stamps, s.bearings, s.increments,
                       s.covs, LANDMARKS, cfg, ranges=s.ranges)  # fmt: skip
        e = tr.centers[-1] - s.poses[-1]
        e[2] = wrap_angle(e[2])
        vals.append(float(nees(e, tr.covs[-1])))
        assert np.mean(tr.landmarks == s.labels) > 0.97
    lo, hi = chi2.ppf(0.005, 3 * n) / n, chi2.ppf(0.995, 3 * n) / n
    assert lo < float(np.mean(vals)) < hi


def test_ranges_overturn_a_wrong_start_that_bearings_keep() -> None:
    """Two starts: the truth, and the pose shifted 1 m toward the landmarks ahead, 5 nats more likely a
    priori (bearings from nearly the same direction explain both for a while). With ranges the truth is
    the best hypothesis within 2 s; the final error with ranges is below 0.05 m."""
    s = _stream(3, duration=8.0)
    cov = np.diag([0.05**2, 0.05**2, 0.03**2])
    wrong = s.poses[0] + np.array([0.0, 1.0, 0.0])
    hyps = [Hypothesis.from_pose(wrong, cov, sigma_gain=0.0, log_weight=5.0),
            Hypothesis.from_pose(s.poses[0], cov, sigma_gain=0.0)]  # fmt: skip
    with_r = track_mht(hyps, s.stamps, s.bearings, s.increments, s.covs, LANDMARKS, _config(),
                       ranges=s.ranges)  # fmt: skip
    err = np.hypot(*(with_r.centers[:, :2] - s.poses[:, :2]).T)
    assert err[0] > 0.5
    assert np.all(err[s.stamps >= 2.0] < 0.2)
    assert err[-1] < 0.05


def test_nan_ranges_fall_back_to_bearings() -> None:
    """A stream whose ranges are all NaN gives the bearing-only track (to rounding: the bearing-only
    stream runs on the compiled bank, one with ranges on its node-path reference)."""
    s = _stream(1, duration=5.0)
    hyp = [Hypothesis.from_pose(s.poses[0], np.diag([0.05**2, 0.05**2, 0.03**2]), sigma_gain=0.0)]
    a = track_mht(hyp, s.stamps, s.bearings, s.increments, s.covs, LANDMARKS, _config())
    b = track_mht(hyp, s.stamps, s.bearings, s.increments, s.covs, LANDMARKS, _config(),
                  ranges=np.full(s.stamps.shape, np.nan))  # fmt: skip
    np.testing.assert_allclose(a.centers, b.centers, rtol=1e-12, atol=1e-12)  # compiled vs node path
    c = track_mht(hyp, s.stamps, s.bearings, s.increments, s.covs, LANDMARKS, _config(), ranges=s.ranges)
    assert np.trace(c.covs[-1][:2, :2]) < np.trace(a.covs[-1][:2, :2])


@pytest.mark.parametrize("bad", ["shape", "negative", "inf"])
def test_bad_ranges_raise(bad: str) -> None:
    s = _stream(0, duration=2.0)
    r = {"shape": s.ranges[:-1], "negative": -s.ranges, "inf": np.full(s.ranges.shape, np.inf)}[bad]
    hyp = [Hypothesis.from_pose(s.poses[0], np.eye(3) * 0.01)]
    with pytest.raises(InputError, match="ranges"):
        track_mht(hyp, s.stamps, s.bearings, s.increments, s.covs, LANDMARKS, _config(), ranges=r)


@pytest.mark.parametrize("kw", [{"sigma_range": 0.0}, {"sigma_range_relative": -0.1}, {"range_gate": 0.0}])
def test_bad_range_config_raises(kw: dict[str, float]) -> None:
    with pytest.raises(InputError, match="sigma_range"):
        MhtConfig(**kw)  # type: ignore[arg-type]


def test_score_cap_and_negative_information() -> None:
    """A perfect range–bearing fit scores at most ``range_score_cap`` nats above clutter; with
    ``p_detect`` a hypothesis loses log(1 − p_detect) per landmark in view it did not use."""
    from loc2d.estimation._bearing_mht_nodes import Node
    from loc2d.estimation._bearing_mht_ranges import branch_range, log_clutter_range, missed_detections

    pose = np.array([0.0, 0.0, 0.0])
    lm = np.array([[3.0, 0.2], [3.0, -0.5], [-3.0, 0.0]])
    hyp = Hypothesis.from_pose(pose, np.eye(3) * 1e-6, sigma_gain=0.0)
    never = np.full(3, -np.inf)
    beta, rho = math.atan2(0.2, 3.0), math.hypot(3.0, 0.2)
    for cap in (0.0, 2.0):
        cfg = _config(range_score_cap=cap, p_detect=0.4)
        lc = log_clutter_range(cfg)
        kids = branch_range(Node(hyp, 0, -1, never, 0), beta, rho, 0.0, lm, cfg, lc, math.log(0.8))
        assert [k.landmark for k in kids] == [-1, 0]
        gain = kids[1].hyp.log_weight - kids[0].hyp.log_weight
        assert gain > 2.0 if cap == 0.0 else gain == pytest.approx(2.0)
        # landmark 1 is in view and unused by both children, landmark 2 is behind
        out = missed_detections(kids, lm, cfg)
        for a, b in zip(kids, out, strict=True):
            extra = 2 if a.landmark == -1 else 1
            assert b.hyp.log_weight - a.hyp.log_weight == pytest.approx(extra * math.log(0.6))


def test_range_outlier_keeps_the_bearing_update() -> None:
    """With ``range_outlier`` ε: an inlier range gives the joint update (weight + log(1 − ε)); a range
    1 m off keeps the landmark with the bearing's EKF update alone (reference: the scalar update),
    where ε = 0 gates the landmark out."""
    from loc2d.estimation._bearing_mht_nodes import Node
    from loc2d.estimation._bearing_mht_ranges import branch_range, log_clutter_range
    from loc2d.estimation.bearing_mht_model import bearing_jacobians

    pose = np.array([0.0, 0.0, 0.0])
    lm = np.array([[3.0, 0.4]])
    hyp = Hypothesis.from_pose(pose, np.diag([0.02, 0.02, 0.001]), sigma_gain=0.0)
    beta, rho = math.atan2(0.4, 3.0) + 0.01, math.hypot(3.0, 0.4)
    node = Node(hyp, 0, -1, None, 0)
    plain = _config(unmapped_forget=0.0, range_outlier=0.0)
    robust = _config(unmapped_forget=0.0, range_outlier=0.05)
    a = branch_range(node, beta, rho + 0.02, 0.0, lm, plain, log_clutter_range(plain), math.log(0.8))
    b = branch_range(node, beta, rho + 0.02, 0.0, lm, robust, log_clutter_range(robust), math.log(0.8))
    assert [k.landmark for k in a] == [-1, 0] == [k.landmark for k in b]
    np.testing.assert_allclose(b[1].hyp.mean, a[1].hyp.mean)
    assert b[1].hyp.log_weight - a[1].hyp.log_weight == pytest.approx(math.log(0.95))
    far = rho + 1.0
    assert [k.landmark for k in branch_range(node, beta, far, 0.0, lm, plain, 0.0, 0.0)] == [-1]
    kids = branch_range(node, beta, far, 0.0, lm, robust, log_clutter_range(robust), math.log(0.8))
    assert [k.landmark for k in kids] == [-1, 0]
    h, jac, _ = bearing_jacobians(hyp.mean, lm)
    s = float(jac[0] @ hyp.cov @ jac[0]) + SIGMA_B**2
    g = hyp.cov @ jac[0] / s
    want_mean = hyp.mean + g * float(wrap_angle(beta - h[0]))
    np.testing.assert_allclose(kids[1].hyp.mean, want_mean, atol=1e-12)
    np.testing.assert_allclose(kids[1].hyp.cov, hyp.cov - np.outer(g, jac[0] @ hyp.cov), atol=1e-12)
