"""Set-membership tracker (Hanebeck & Schmidt §4): propagation, strips, fusion, association, tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.estimation.set_membership import (
    EventStatus,
    TrackerConfig,
    bearing_strip,
    close_bearing_mask,
    fuse_bearing,
    propagate,
    propagation_jacobians,
    track,
    tracker_step,
)
from loc2d.geometry import angle_diff, compose_poses, wrap_angle
from loc2d.maps.landmarks import LandmarkMap, builtin_landmark_map
from loc2d.sensors.goniometer import Goniometer, simulate_scan
from loc2d.sets import Ellipsoid
from loc2d.sim.omni import office_course, simulate_dead_reckoning
from loc2d.testing import assert_jacobian


def _ball(rng: np.random.Generator, e: Ellipsoid, k: int, *, boundary: bool = False) -> np.ndarray:
    u = rng.normal(size=(k, e.dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    if not boundary:
        u *= rng.uniform(size=(k, 1)) ** (1.0 / e.dim)
    return e.center + u @ np.linalg.cholesky(e.shape).T


def test_propagation_jacobians_eq_12_and_10() -> None:
    z = np.array([1.0, 2.0, 0.7])
    dz = np.array([0.3, -0.1, 0.05])
    j, b = propagation_jacobians(z, dz)
    assert_jacobian(lambda x: compose_poses(x, dz), j, z, angle_outputs=(2,))
    assert_jacobian(lambda d: compose_poses(z, d), b, dz, angle_outputs=(2,))
    # with a point-like increment set the propagated shape is exactly J C Jᵀ (eq. (14), Γ = 0)
    c = np.diag([0.01, 0.02, 0.001])
    out = propagate(Ellipsoid(z, c), dz, np.zeros((3, 3)), linearization_margin=False)
    np.testing.assert_allclose(out.shape, j @ c @ j.T, atol=1e-15)
    np.testing.assert_allclose(out.center[:2], compose_poses(z, dz)[:2])


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    size=st.sampled_from(["trace", "M", "volume"]),
    w_psi=st.sampled_from([1e-3, 0.05, 0.3]),
)
def test_propagated_set_contains_exact_compositions(seed: int, size: str, w_psi: float) -> None:
    """Ω^P ⊇ {z ⊕ Δ : z ∈ Ω^E, Δ ∈ Ω^Δ} (eq. (9)), the exact nonlinear set, by sampling."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, 3))
    cor = a @ a.T + 0.1 * np.eye(3)
    d = 1.0 / np.sqrt(np.diag(cor))
    cor = cor * np.outer(d, d)  # a random correlation matrix
    scale = np.array([rng.uniform(0.005, 0.1), rng.uniform(0.005, 0.1), w_psi])
    c = cor * np.outer(scale, scale)
    est = Ellipsoid([rng.uniform(0, 5), rng.uniform(0, 5), rng.uniform(-3, 3)], c)
    dz_hat = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2)])
    cd = np.diag(rng.uniform(1e-6, 1e-3, 3) ** 2) * 3
    pred = propagate(est, dz_hat, cd, size=size)  # type: ignore[arg-type]
    zs = _ball(rng, est, 3000, boundary=True)
    ds = _ball(rng, Ellipsoid(dz_hat, cd), 3000, boundary=True)
    out = compose_poses(zs, ds)
    out[:, 2] = pred.center[2] + angle_diff(out[:, 2], pred.center[2])
    assert np.all(pred.contains(out, tol=1e-9))


def test_bearing_strip_linearisation_eq_19() -> None:
    z = np.array([2.0, 1.0, 0.4])
    lm = np.array([5.0, 3.0])
    alpha = float(np.arctan2(lm[1] - z[1], lm[0] - z[0]) - z[2])
    strip = bearing_strip(
        Ellipsoid(z, np.eye(3) * 1e-12), alpha, lm, np.eye(2) * 1e-4, 1e-4, linearization_margin=False
    )

    def f(x: np.ndarray) -> float:  # eq. (18): sin(α+ψ)(x_L − x) − cos(α+ψ)(y_L − y)
        return float(math.sin(alpha + x[2]) * (lm[0] - x[0]) - math.cos(alpha + x[2]) * (lm[1] - x[1]))

    # D_k = −∇f (eq. (19)), A = D / e_max
    th = alpha + z[2]
    c3 = math.cos(th) * (lm[0] - z[0]) + math.sin(th) * (lm[1] - z[1])
    e_max = float(np.linalg.norm([math.sin(th), -math.cos(th), -c3]) / np.linalg.norm(strip.normal))
    assert_jacobian(f, -strip.normal * e_max, z)
    # the true pose satisfies it exactly at the centre: |Aᵀz − b| = 0
    assert abs(strip.normal @ z - strip.offset) < 1e-9
    # eq. (20): e_max = √(vᵀ C v) + |c3| δα
    assert e_max == pytest.approx(0.01 + abs(c3) * 1e-4)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), w=st.sampled_from([0.005, 0.05, 0.3]))
def test_bearing_strip_contains_every_compatible_posture(seed: int, w: float) -> None:
    """Any posture of the set that could have produced the bearing (landmark in its bound, |Δα| ≤ δα)
    lies in the strip — eqs. (19)–(20) plus the linearisation margin."""
    rng = np.random.default_rng(seed)
    s = Ellipsoid([1.0, 1.0, 0.3], np.diag([w**2, (0.7 * w) ** 2, (w / 3) ** 2]))
    lm_hat = np.array([rng.uniform(3, 6), rng.uniform(-2, 4)])
    c_lm = np.eye(2) * 0.01**2
    bound_alpha = math.radians(0.02)
    zs = _ball(rng, s, 500)
    dl = _ball(rng, Ellipsoid([0.0, 0.0], c_lm), 500)
    da = rng.uniform(-bound_alpha, bound_alpha, 500)
    true_lm = lm_hat - dl  # x̂ = x̃ + Δx (eq. (1))
    alpha = np.arctan2(true_lm[:, 1] - zs[:, 1], true_lm[:, 0] - zs[:, 0]) - zs[:, 2] + da
    for k in range(0, 500, 25):
        strip = bearing_strip(s, float(alpha[k]), lm_hat, c_lm, bound_alpha)
        assert strip.contains(zs[k], tol=1e-9)


def _office() -> tuple[LandmarkMap, LandmarkMap]:
    nominal = builtin_landmark_map()
    return nominal, nominal.perturbed(5)


def test_fuse_bearing_contains_truth_and_shrinks() -> None:
    nominal, true_map = _office()
    truth = np.array([2.6, 1.1, 0.2])
    prior = Ellipsoid(truth + np.array([0.01, -0.02, 0.003]), np.diag([0.05**2, 0.05**2, 0.01**2]))
    j = 7
    lm = true_map.positions[j]
    alpha = float(np.arctan2(lm[1] - truth[1], lm[0] - truth[0]) - truth[2])
    out = fuse_bearing(prior, alpha, nominal.positions[j], nominal.shape_bounds[j], math.radians(0.02))
    assert out
    assert out.contains(truth)
    assert np.linalg.det(out.shape[:2, :2]) < np.linalg.det(prior.shape[:2, :2])
    relin = fuse_bearing(
        prior,
        alpha,
        nominal.positions[j],
        nominal.shape_bounds[j],
        math.radians(0.02),
        TrackerConfig(n_iterations=3),
    )
    assert relin.contains(truth)


def test_tracker_step_associates_the_right_landmark() -> None:
    nominal, true_map = _office()
    truth0 = np.array([5.4, 1.1, 0.0])
    dz = np.array([0.02, 0.0, 0.001])
    truth1 = compose_poses(truth0, dz)
    state = Ellipsoid(truth0, np.diag([0.02**2, 0.02**2, 0.005**2]))
    vis = np.flatnonzero(true_map.visible(truth1[:2]))
    j = int(vis[0])
    lm = true_map.positions[j]
    alpha = float(wrap_angle(np.arctan2(lm[1] - truth1[1], lm[0] - truth1[0]) - truth1[2]))
    res = tracker_step(state, dz, np.diag([1e-4, 1e-4, 1e-5]) ** 2 * 3, alpha, nominal, math.radians(0.02))
    assert res.status in (EventStatus.FUSED, EventStatus.NO_REDUCTION)
    assert res.landmark == j
    assert res.state.contains(truth1)
    # a bearing pointing at nothing is inconsistent and leaves the predicted set
    bad = tracker_step(state, dz, np.diag([1e-4, 1e-4, 1e-5]) ** 2 * 3, alpha + 0.3, nominal, 3e-4)
    assert bad.status == EventStatus.INCONSISTENT
    assert bad.landmark == -1


def _short_run(seconds: float, *, false_rate: float = 0.0, p_miss: float = 0.0, seed: int = 1):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    nominal, true_map = builtin_landmark_map(), None
    true_map = nominal.perturbed(rng)
    course = office_course(2.0)
    gonio = Goniometer(false_rate=false_rate, p_miss=p_miss)
    scans = [
        simulate_scan(gonio, true_map, course.pose_at, k * gonio.period, rng)
        for k in range(int(seconds / gonio.period))
    ]
    stamps = np.concatenate([s.stamps for s in scans])
    bearings = np.concatenate([s.bearings for s in scans])
    ids = np.concatenate([s.landmark_ids for s in scans])
    dr = simulate_dead_reckoning(course.pose_at, np.concatenate([[0.0], stamps]), rng=rng)
    return nominal, course, gonio, stamps, bearings, ids, dr


@pytest.mark.parametrize(("false_rate", "p_miss"), [(0.0, 0.0), (0.05, 0.1)])
def test_track_short_run_meets_paper_figures(false_rate: float, p_miss: float) -> None:
    nominal, course, gonio, stamps, bearings, ids, dr = _short_run(6.0, false_rate=false_rate, p_miss=p_miss)
    p0 = course.pose_at(np.array([0.0]))[0]
    init = Ellipsoid(p0 + np.array([0.02, -0.01, 0.003]), np.diag([0.05**2, 0.05**2, math.radians(1.0) ** 2]))
    res = track(init, bearings, dr.increments, dr.shape_bounds, nominal, gonio.bound_alpha, stamps=stamps)
    truth = course.pose_at(stamps)
    err = res.centers - truth
    err[:, 2] = angle_diff(res.centers[:, 2], truth[:, 2])
    m2 = np.einsum("ki,ki->k", err, np.linalg.solve(res.shapes, err[..., None])[..., 0])
    assert np.all(m2 <= 1.0 + 1e-9)  # the true pose is inside the bounding set at every step
    settled = stamps > 1.0
    pos = np.hypot(err[settled, 0], err[settled, 1])
    assert pos.max() <= 0.02
    assert np.degrees(np.abs(err[settled, 2]).max()) <= 0.5
    assert np.sqrt(np.mean(pos**2)) <= 0.01
    counts = res.counts()
    assert counts["fused"] > 0.8 * len(stamps)
    # false bearings are skipped (inconsistent or ambiguous), never lose the set
    assert counts["lost"] == 0
    assert np.count_nonzero((res.landmarks >= 0) & (res.landmarks != ids)) <= 0.01 * len(stamps)


def test_track_detects_kidnapping_and_resumes_after_reinit() -> None:
    nominal, course, gonio, stamps, bearings, ids, dr = _short_run(3.0)
    p0 = course.pose_at(np.array([0.0]))[0]
    init = Ellipsoid(p0, np.diag([0.03**2, 0.03**2, 0.01**2]))
    # kidnap: from 1 s on the bearings come from a pose shifted by (3 m, 0)
    shift = np.array([3.0, 0.0, 0.0])
    truth = course.pose_at(stamps)
    moved = stamps >= 1.0
    lm_true = nominal.positions
    # re-simulate the bearings of the kidnapped part from the shifted pose (nominal landmarks suffice)
    bearings = bearings.copy()
    for k in np.flatnonzero(moved):
        if ids[k] >= 0:
            p = truth[k] + shift
            lm = lm_true[ids[k]]
            bearings[k] = wrap_angle(np.arctan2(lm[1] - p[1], lm[0] - p[0]) - p[2])
    calls: list[int] = []

    def reinit(k: int) -> tuple[Ellipsoid, int]:
        calls.append(k)
        kk = min(k + 5, len(stamps) - 1)
        return Ellipsoid(truth[kk] + shift, np.diag([0.05**2, 0.05**2, 0.01**2])), kk

    res = track(
        init,
        bearings,
        dr.increments,
        dr.shape_bounds,
        nominal,
        gonio.bound_alpha,
        stamps=stamps,
        reinitialize=reinit,
    )
    assert calls
    assert stamps[calls[0]] >= 1.0
    assert stamps[calls[0]] < 1.5
    assert res.reinit_events
    assert res.status[res.reinit_events[0]] == EventStatus.REINITIALIZED
    assert np.count_nonzero(res.status == EventStatus.LOST) >= 1
    # after the re-initialisation it tracks the shifted truth again
    late = stamps > stamps[res.reinit_events[-1]] + 0.5
    err = np.hypot(*(res.centers[late, :2] - (truth[late, :2] + shift[:2])).T)
    assert err.max() < 0.02


def test_close_bearing_mask() -> None:
    a = np.array([0.0, 0.01, 1.0, 2.0, 2.001])
    t = np.array([0.0, 0.001, 0.01, 0.02, 0.08])
    m = close_bearing_mask(a, t, min_separation=math.radians(1.0), scan_period=0.05)
    np.testing.assert_array_equal(m, [True, True, False, False, False])


def test_bad_input() -> None:
    nominal = builtin_landmark_map()
    e2 = Ellipsoid([0.0, 0.0], np.eye(2))
    e3 = Ellipsoid([1.0, 1.0, 0.0], np.eye(3) * 1e-4)
    with pytest.raises(InputError):
        propagate(e2, [0.0, 0.0, 0.0], np.eye(3))
    with pytest.raises(InputError):
        propagate(e3, [0.0, 0.0], np.eye(3))
    with pytest.raises(InputError):
        propagate(e3, [0.0, 0.0, np.nan], np.eye(3))
    with pytest.raises(InputError):
        bearing_strip(e3, math.nan, [1.0, 2.0], np.eye(2), 1e-4)
    with pytest.raises(InputError):
        track(e3, [0.1, 0.2], np.zeros((3, 3)), np.zeros((2, 3, 3)), nominal, 1e-4)
    with pytest.raises(InputError):
        track(e3, [0.1], np.zeros((1, 3)), np.zeros((1, 3, 3)), nominal, -1.0)
    with pytest.raises(InputError):
        TrackerConfig(size="area")  # type: ignore[arg-type]
    with pytest.raises(InputError):
        TrackerConfig(n_iterations=0)
    # NaN bearings are skipped, not fused
    res = track(e3, [math.nan], np.zeros((1, 3)), np.eye(3)[None] * 1e-8, nominal, 1e-4)
    assert res.status[0] == EventStatus.SKIPPED


def test_false_bearing_matching_an_undetected_landmark_is_not_fused() -> None:
    """One landmark's real detection is replaced by a false bearing 0.3° off it.

    The false bearing lies inside that landmark's strip and is consistent with the predicted set, so
    the single-bearing association accepts it; only the landmark's previous bearing can tell.
    """
    nominal, course, gonio, stamps, bearings, ids, dr = _short_run(3.0)
    k = int(np.flatnonzero((stamps > 2.0) & (ids >= 0))[0])
    bearings = bearings.copy()
    bearings[k] = wrap_angle(bearings[k] + math.radians(0.3))
    p0 = course.pose_at(np.array([0.0]))[0]
    init = Ellipsoid(p0 + np.array([0.02, -0.01, 0.003]), np.diag([0.05**2, 0.05**2, math.radians(1.0) ** 2]))
    args = (init, bearings, dr.increments, dr.shape_bounds, nominal, gonio.bound_alpha)
    off = track(*args, stamps=stamps, config=TrackerConfig(temporal="off"))
    # the single-bearing tests pair it with the landmark whose detection it replaced ...
    assert off.landmarks[k] == ids[k]
    assert off.status[k] == EventStatus.FUSED
    # ... the temporal test against that landmark's bearing of the previous scan does not
    for mode in ("check", "confirm"):
        res = track(*args, stamps=stamps, config=TrackerConfig(temporal=mode))
        assert res.status[k] == EventStatus.UNCONFIRMED
        assert res.landmarks[k] == -1
        truth = course.pose_at(stamps)
        err = res.centers - truth
        err[:, 2] = angle_diff(res.centers[:, 2], truth[:, 2])
        m2 = np.einsum("ki,ki->k", err, np.linalg.solve(res.shapes, err[..., None])[..., 0])
        assert np.all(m2 <= 1.0 + 1e-9)
        # the next scan's real bearing of that landmark is compared with the false one: deferred once,
        # then confirmed again
        later = np.flatnonzero((ids == ids[k]) & (np.arange(len(ids)) > k))[:3]
        assert res.status[later[-1]] == EventStatus.FUSED


def test_temporal_confirmation_keeps_true_bearings() -> None:
    """No outliers: the temporal test rejects no true bearing that has a previous-scan reference."""
    nominal, course, gonio, stamps, bearings, ids, dr = _short_run(3.0)
    p0 = course.pose_at(np.array([0.0]))[0]
    init = Ellipsoid(p0 + np.array([0.02, -0.01, 0.003]), np.diag([0.05**2, 0.05**2, math.radians(1.0) ** 2]))
    args = (init, bearings, dr.increments, dr.shape_bounds, nominal, gonio.bound_alpha)
    check = track(*args, stamps=stamps, config=TrackerConfig(temporal="check"))
    assert np.count_nonzero(check.status == EventStatus.UNCONFIRMED) == 0
    confirm = track(*args, stamps=stamps)
    unconf = confirm.status == EventStatus.UNCONFIRMED
    # "confirm" defers only bearings without a reference: the landmark's first sighting, or none of
    # its bearings associated within the last 1.5 scan periods
    associated = np.isin(
        confirm.status, [EventStatus.FUSED, EventStatus.NO_REDUCTION, EventStatus.UNCONFIRMED]
    )
    age = TrackerConfig().temporal_max_age
    for k in np.flatnonzero(unconf):
        ref = (ids == ids[k]) & associated & (stamps < stamps[k]) & (stamps >= stamps[k] - age)
        assert not np.any(ref)
    assert np.count_nonzero(unconf) < 0.1 * len(stamps)
    with pytest.raises(InputError):
        TrackerConfig(temporal="always")  # type: ignore[arg-type]
    with pytest.raises(InputError):
        TrackerConfig(temporal_max_age=0.0)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), w_psi=st.sampled_from([0.05, 0.3, 0.8]))
def test_bearing_strip_margin_holds_for_wide_correlated_sets(seed: int, w_psi: float) -> None:
    """The tightened linearisation margin (third order in the heading width, joint ψ–p cross
    term) still contains every compatible posture, including boundary postures of wide, correlated
    sets, an uncertain landmark and a large δα."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, 3))
    a[2] *= w_psi / max(float(np.linalg.norm(a[2])), 1e-9)
    a[:2] *= rng.uniform(0.02, 0.6) / max(float(np.linalg.norm(a[:2])), 1e-9)
    s = Ellipsoid(rng.normal(size=3), a @ a.T + 1e-8 * np.eye(3))
    lm_hat = s.center[:2] + rng.uniform(-6.0, 6.0, 2)
    c_lm = np.eye(2) * rng.uniform(0.0, 0.05) ** 2
    bound_alpha = rng.uniform(0.0, 0.03)
    zs = np.vstack([_ball(rng, s, 200, boundary=True), _ball(rng, s, 200)])
    dl = _ball(rng, Ellipsoid([0.0, 0.0], c_lm + 1e-12 * np.eye(2)), 400, boundary=True)
    da = rng.choice([-1.0, 1.0], 400) * bound_alpha
    true_lm = lm_hat - dl
    alpha = np.arctan2(true_lm[:, 1] - zs[:, 1], true_lm[:, 0] - zs[:, 0]) - zs[:, 2] + da
    for k in range(0, 400, 8):
        strip = bearing_strip(s, float(alpha[k]), lm_hat, c_lm, bound_alpha)
        assert strip.contains(zs[k], tol=1e-9)


def _sparse_course(
    rng: np.random.Generator, n: int, b_inc: float, bound_alpha: float
) -> tuple[np.ndarray, ...]:
    """Robot on a 2 m circle inside a ring of 8 landmarks at 6 m; one bearing (±δα) per 0.25 s event."""
    lm = np.array([[6.0 * math.cos(t), 6.0 * math.sin(t)] for t in np.linspace(0, 2 * np.pi, 9)[:-1]])
    t = np.arange(n) * 0.25
    truth = np.stack([2.0 * np.cos(0.1 * t), 2.0 * np.sin(0.1 * t), 0.1 * t + np.pi / 2], axis=-1)
    prev = np.vstack([truth[:1], truth[:-1]])
    c, s = np.cos(prev[:, 2]), np.sin(prev[:, 2])
    d = truth[:, :2] - prev[:, :2]
    inc = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], truth[:, 2] - prev[:, 2]], axis=-1)
    inc = inc + rng.uniform(-b_inc, b_inc, (n, 3))
    alphas = np.zeros(n)
    ids = np.zeros(n, dtype=np.intp)
    for k in range(n):
        h = wrap_angle(np.arctan2(lm[:, 1] - truth[k, 1], lm[:, 0] - truth[k, 0]) - truth[k, 2])
        ids[k] = rng.choice(np.flatnonzero(np.abs(h) < 0.9))
        alphas[k] = wrap_angle(h[ids[k]] + rng.uniform(-bound_alpha, bound_alpha))
    return lm, truth, inc, alphas, ids


def test_track_sparse_landmarks_one_degree_stays_bounded() -> None:
    """Regression: few landmarks, one bearing per event, δα = 1°. With the old ½Φ²ρ + Φ·r_p
    margin the strip stopped cutting once the heading width reached ~0.1 rad, association became
    ambiguous and the set grew to 6–7 m semi-axes; now every bearing is fused, the truth stays inside
    and the set stays below 1.5 m."""
    b_inc, bound_alpha, n = 0.002, math.radians(1.0), 240
    lm, truth, inc, alphas, ids = _sparse_course(np.random.default_rng(3), n, b_inc, bound_alpha)
    lmap = LandmarkMap.from_arrays(lm, shape_bounds=np.tile(1e-6 * np.eye(2), (len(lm), 1, 1)), name="ring")
    x0 = compose_poses(truth[0], np.array([0.05, -0.05, 0.03]))
    start = Ellipsoid(x0, np.diag([0.15**2, 0.15**2, 0.08**2]))
    shapes = np.tile(3.0 * np.eye(3) * b_inc**2, (n, 1, 1))
    res = track(
        start,
        alphas,
        inc,
        shapes,
        lmap,
        bound_alpha,
        stamps=np.arange(n) * 0.25,
        config=TrackerConfig(scan_period=0.25, temporal="off"),
    )
    assert res.counts()["fused"] == n
    assert np.all(res.landmarks == ids)
    d = truth - res.centers
    d[:, 2] = wrap_angle(d[:, 2])
    m2 = np.einsum("ki,ki->k", d, np.linalg.solve(res.shapes, d[..., None])[..., 0])
    assert np.all(m2 <= 1.0 + 1e-9)
    semi = np.sqrt(np.linalg.eigvalsh(res.shapes[:, :2, :2])[:, -1])
    assert semi.max() < 1.5
    assert np.sqrt(res.shapes[-1, 2, 2]) < 0.3


def test_tracker_step_is_the_first_event_of_track() -> None:
    """One per-event implementation: `tracker_step` equals `track` on a single event (no stamps)."""
    nominal, course, gonio, _stamps, bearings, _ids, dr = _short_run(0.5)
    cfg = TrackerConfig(temporal="off")
    start = course.pose_at(np.array([0.0]))[0]
    init = Ellipsoid(start, np.diag([0.02**2, 0.02**2, math.radians(0.5) ** 2]))
    for k in range(5):
        one = tracker_step(
            init, dr.increments[k], dr.shape_bounds[k], float(bearings[k]), nominal, gonio.bound_alpha, cfg
        )
        tr = track(
            init,
            bearings[k : k + 1],
            dr.increments[k : k + 1],
            dr.shape_bounds[k : k + 1],
            nominal,
            gonio.bound_alpha,
            config=cfg,
        )
        assert one.status == EventStatus(int(tr.status[0]))
        assert one.landmark == int(tr.landmarks[0])
        np.testing.assert_array_equal(one.state.center, tr.centers[0])
        np.testing.assert_array_equal(one.state.shape, tr.shapes[0])


def test_a_saturated_set_is_unbounded_not_overflowing() -> None:
    """A runaway heading bound saturates to `Ellipsoid.unbounded` (it overflowed to NaN before)."""
    from loc2d.estimation._set_membership_ops import HEADING_SATURATION

    wide = Ellipsoid([1.0, 2.0, 0.0], np.diag([1.0, 1.0, 2.0 * HEADING_SATURATION]))
    out = propagate(wide, [0.5, 0.0, 0.1], np.diag([1e-4, 1e-4, 1e-4]))
    assert not out.bounded
    np.testing.assert_allclose(out.center, [1.5, 2.0, 0.1])
    again = propagate(out, [0.5, 0.0, 0.0], np.diag([1e-4, 1e-4, 1e-4]))
    assert not again.bounded
    np.testing.assert_allclose(again.center[:2], [1.5 + 0.5 * math.cos(0.1), 2.0 + 0.5 * math.sin(0.1)])
    nominal = builtin_landmark_map()
    step = tracker_step(wide, [0.5, 0.0, 0.1], np.diag([1e-4, 1e-4, 1e-4]), 0.3, nominal, 1e-3)
    assert step.status == EventStatus.UNBOUNDED
    assert not step.state.bounded
    # a track meeting a bearing with a saturated set is lost there
    res = track(wide, [0.3, 0.4], np.zeros((2, 3)), np.zeros((2, 3, 3)) + 1e-6 * np.eye(3), nominal, 1e-3)
    assert res.status[0] == EventStatus.LOST
    assert np.all(np.isinf(np.diagonal(res.shapes[0])))


def test_dead_reckoning_only_track_saturates_and_stays_finite_elsewhere() -> None:
    nominal, course, gonio, _stamps, bearings, _ids, dr = _short_run(1.0)
    init = Ellipsoid(course.pose_at(np.array([0.0]))[0], np.diag([0.01, 0.01, 3.0**2]))
    grow = dr.shape_bounds * 1e6  # a very loose odometry bound: the heading bound runs away
    res = track(init, np.full(len(bearings), np.nan), dr.increments, grow, nominal, gonio.bound_alpha)
    assert not np.any(np.isnan(res.shapes))
    sat = np.isinf(res.shapes[:, 2, 2])
    assert np.any(sat)
    first = int(np.argmax(sat))
    assert np.all(sat[first:])  # once unbounded, unbounded
    from loc2d.estimation._set_membership_ops import HEADING_SATURATION

    assert np.all(res.shapes[:first, 2, 2] < HEADING_SATURATION)
    assert np.all(res.status == EventStatus.SKIPPED)


def test_modes_are_enums_and_bad_modes_name_the_setting() -> None:
    from loc2d.estimation.set_membership import TemporalTest
    from loc2d.sets import Criterion, SizeMeasure, Weighting

    cfg = TrackerConfig(size="M", criterion="volume", weighting="none", temporal="check")
    assert cfg.size is SizeMeasure.M
    assert cfg.criterion is Criterion.VOLUME
    assert cfg.weighting is Weighting.NONE
    assert cfg.temporal is TemporalTest.CHECK
    assert TrackerConfig.paper().size is SizeMeasure.M
    with pytest.raises(InputError, match="tracker size"):
        TrackerConfig(size="area")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="size must be one of"):
        propagate(Ellipsoid(np.zeros(3), np.eye(3)), np.zeros(3), np.eye(3) * 1e-6, size="area")
