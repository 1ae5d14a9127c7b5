"""MCL step functions against known posteriors and reference formulas (seeded Monte Carlo)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from loc2d.errors import InputError
from loc2d.estimation._mcl_kernel import kld_bound, low_variance_indices
from loc2d.estimation.mcl import (
    BeamModel,
    LikelihoodField,
    ParticleSet,
    RecoveryState,
    kld_sample_size,
    mcl_estimate,
    mcl_init_gaussian,
    mcl_init_global,
    mcl_predict,
    mcl_resample,
    mcl_update,
    recovery_step,
)
from loc2d.estimation.mcl_config import (
    BeamCombination,
    KldConfig,
    LikelihoodFieldConfig,
    MclConfig,
    MotionNoise,
    RecoveryConfig,
)
from loc2d.maps.grid import OccupancyGrid
from loc2d.maps.linemap import LineMap


def _wall_field(
    resolution: float = 0.01, max_dist: float = 1.0
) -> tuple[LikelihoodField, LikelihoodFieldConfig]:
    """A single wall on x = 0 (y in [-1, 1]): the field is |x| near it."""
    laser = LikelihoodFieldConfig(
        z_hit=1.0, z_rand=0.0, sigma_hit=0.2, max_dist=max_dist, resolution=resolution,
        combination=BeamCombination.PRODUCT,
    )  # fmt: skip
    lm = LineMap.from_segments([[[0.0, -1.0], [0.0, 1.0]]])
    return LikelihoodField.from_line_map(lm, laser), laser


def test_field_is_the_distance_to_the_wall_within_a_cell():
    field, _ = _wall_field()
    x = np.linspace(-0.8, 0.8, 41)
    pts = np.stack([x, np.zeros_like(x)], axis=-1)
    np.testing.assert_allclose(field.distance_at(pts), np.abs(x), atol=0.015)
    # clipped at max_dist, and max_dist off the grid
    assert field.distance_at([[0.0, 50.0]]) == pytest.approx(1.0)
    assert float(field.distances.max()) == pytest.approx(1.0)


def test_particle_posterior_matches_the_linear_gaussian_posterior():
    """Robot facing the wall (heading π) at x ~ N(2, 0.15²); one beam along the heading measures
    r = 1.8: its end point lies at x − r, the field is |x − r|, so the likelihood is N(x; r, σ²) and
    the posterior is the product of two Gaussians."""
    field, laser = _wall_field()
    model = BeamModel.create(field, laser, max_range=10.0)
    mu0, s0, sigma, r = 2.0, 0.15, laser.sigma_hit, 1.8
    cov = np.diag([s0**2, 0.01**2, 0.0])
    prior = mcl_init_gaussian([mu0, 0.0, math.pi], cov, 40000, rng=1)
    upd = mcl_update(prior, model, [r], [0.0])
    var_post = 1.0 / (1.0 / s0**2 + 1.0 / sigma**2)
    mu_post = var_post * (mu0 / s0**2 + r / sigma**2)
    w, x = upd.particles.weights, upd.particles.poses[:, 0]
    mean = float(w @ x)
    var = float(w @ (x - mean) ** 2)
    ess = 1.0 / float(w @ w)
    se = math.sqrt(var_post / ess)
    assert abs(mean - mu_post) < 4 * se + 0.006  # + the grid's half cell
    assert var == pytest.approx(var_post, rel=0.06)
    assert upd.n_beams == 1


def test_motion_model_moments_match_the_alpha_formulas():
    a = MotionNoise(alpha1=0.1, alpha2=0.05, alpha3=0.02, alpha4=0.05)  # trans stays > 0
    odo0, odo1 = np.array([0.5, -0.2, 0.3]), np.array([1.3, 0.4, 0.9])
    dx, dy = odo1[:2] - odo0[:2]
    trans = math.hypot(dx, dy)
    rot1 = math.atan2(dy, dx) - odo0[2]
    rot2 = odo1[2] - odo0[2] - rot1
    n = 100_000
    start = ParticleSet.uniform_weights(np.zeros((n, 3)))
    moved = mcl_predict(start, odo0, odo1, a, rng=3).poses
    t = np.hypot(moved[:, 0], moved[:, 1])
    r1 = np.arctan2(moved[:, 1], moved[:, 0])
    r2 = np.angle(np.exp(1j * (moved[:, 2] - r1)))
    expect_var = {
        "rot1": a.alpha1 * rot1**2 + a.alpha2 * trans**2,
        "trans": a.alpha3 * trans**2 + a.alpha4 * (rot1**2 + rot2**2),
        "rot2": a.alpha1 * rot2**2 + a.alpha2 * trans**2,
    }
    for name, sample, mean in (("rot1", r1, rot1), ("trans", t, trans), ("rot2", r2, rot2)):
        v = expect_var[name]
        assert float(np.mean(sample)) == pytest.approx(mean, abs=4 * math.sqrt(v / n)), name
        # the variance of a normal sample has relative standard error sqrt(2 / n)
        assert float(np.var(sample)) == pytest.approx(v, rel=4 * math.sqrt(2 / n)), name


def test_driving_backwards_is_not_a_half_turn_in_the_noise():
    a = MotionNoise(alpha1=0.5, alpha2=0.1, alpha3=0.1, alpha4=0.5)
    n = 50_000
    start = ParticleSet.uniform_weights(np.zeros((n, 3)))
    moved = mcl_predict(start, [0.0, 0.0, 0.0], [-0.5, 0.0, 0.0], a, rng=4).poses
    # rotations measured against the reversed heading are 0: heading variance 2 α2 trans²
    assert float(np.var(moved[:, 2])) == pytest.approx(2 * a.alpha2 * 0.25, rel=0.05)
    assert float(np.mean(moved[:, 0])) == pytest.approx(-0.5, abs=0.01)


def test_kld_bound_matches_fox_and_the_chi_square_quantile():
    # Fox 2003 eq. (9) written out for k = 10, ε = 0.01, z = 0.99 (AMCL's kld_err, kld_z)
    a = 2 / 81
    assert kld_bound(10, 0.01, 0.99) == pytest.approx(450.0 * (1 - a + math.sqrt(a) * 0.99) ** 3, rel=1e-12)
    # Wilson–Hilferty: close to the exact χ²_{k−1, 1−δ} / (2ε)
    for k in (5, 50, 500):
        exact = stats.chi2.ppf(0.99, k - 1) / (2 * 0.05)
        assert kld_bound(k, 0.05, stats.norm.ppf(0.99)) == pytest.approx(exact, rel=0.01)
    assert kld_bound(1, 0.01, 0.99) == 0.0


def test_kld_sample_size_follows_the_occupied_bins():
    kld = KldConfig(n_min=100, n_max=3000)
    one_bin = np.tile([0.1, 0.1, 0.05], (1000, 1))
    assert kld_sample_size(one_bin, kld) == (100, 1)
    spread = np.random.default_rng(0).uniform([0, 0, -math.pi], [20, 20, math.pi], (3000, 3))
    size, k = kld_sample_size(spread, kld)
    assert k > 2000
    assert size == 3000
    grid = np.array([[i * 0.5 + 0.1, 0.1, 0.0] for i in range(20)])
    assert kld_sample_size(grid, kld) == (math.ceil(kld_bound(20, kld.err, kld.z)), 20)


def test_low_variance_resampling_is_unbiased_and_systematic():
    rng = np.random.default_rng(5)
    w = rng.random(12)
    w /= w.sum()
    m = 500
    counts = np.zeros(12)
    for u in rng.random(4000):
        c = np.bincount(low_variance_indices(w, m, float(u)), minlength=12)
        assert np.all((c >= np.floor(m * w) - 1e-9) & (c <= np.ceil(m * w) + 1e-9))
        counts += c
    np.testing.assert_allclose(counts / 4000, m * w, atol=0.03)


def test_global_init_is_uniform_over_free_cells():
    cells = np.zeros((6, 8), dtype=np.int8)
    cells[0, :] = 100
    cells[:, 0] = 100
    cells[3, 2:5] = 100
    cells[5, 6:] = -1
    grid = OccupancyGrid.create(cells, 0.5, (1.0, -2.0, 0.0))
    field = LikelihoodField.from_grid(grid, 2.0)
    n = 60_000
    ps = mcl_init_global(field, n, rng=6)
    rows, cols = grid.world_to_cell(ps.poses[:, :2])
    assert np.all(grid.free()[rows, cols])
    flat = rows * 8 + cols
    counts = np.bincount(flat, minlength=48)[field.free_cells]
    assert counts.sum() == n
    assert stats.chisquare(counts).pvalue > 1e-3
    assert stats.kstest(ps.poses[:, 2], stats.uniform(-math.pi, 2 * math.pi).cdf).pvalue > 1e-3
    np.testing.assert_allclose(ps.weights, 1.0 / n)


def test_estimate_picks_the_heavier_cluster():
    rng = np.random.default_rng(7)
    a = rng.normal([2.0, 3.0, 0.5], [0.1, 0.1, 0.02], (400, 3))
    b = rng.normal([9.0, 1.0, -2.0], [0.1, 0.1, 0.02], (600, 3))
    poses = np.vstack([a, b])
    w = np.r_[np.full(400, 2.0), np.full(600, 1.0)]
    est = mcl_estimate(ParticleSet(poses, w / w.sum(), np.zeros(1000, bool)), KldConfig())
    assert est.n_clusters == 2
    assert est.weight == pytest.approx(800 / 1400)
    np.testing.assert_allclose(est.mean, a.mean(axis=0), atol=1e-9)
    np.testing.assert_allclose(est.cov, np.cov(a.T, bias=True), atol=1e-9)


def test_estimate_heading_is_circular_across_pi():
    poses = np.array([[0.0, 0.0, math.pi - 0.01], [0.0, 0.0, -math.pi + 0.01]])
    est = mcl_estimate(ParticleSet.uniform_weights(poses), KldConfig())
    assert est.n_clusters == 1
    assert abs(abs(est.mean[2]) - math.pi) < 1e-9
    assert est.cov[2, 2] == pytest.approx(0.01**2)


def test_recovery_averages_follow_the_linear_recursion():
    cfg = RecoveryConfig(alpha_slow=0.01, alpha_fast=0.3)
    st = recovery_step(RecoveryState(), math.log(0.8), cfg)
    ws = wf = 0.8
    for v in (0.7, 0.2, 0.1, 0.1):
        st = recovery_step(st, math.log(v), cfg)
        ws += cfg.alpha_slow * (v - ws)
        wf += cfg.alpha_fast * (v - wf)
    assert math.exp(st.log_w_slow or 0.0) == pytest.approx(ws, rel=1e-12)
    assert math.exp(st.log_w_fast or 0.0) == pytest.approx(wf, rel=1e-12)
    assert st.injection_probability == pytest.approx(1 - wf / ws, rel=1e-12)


def test_resample_injects_uniform_particles_with_the_given_probability():
    field, _ = _wall_field(resolution=0.05)
    ps = mcl_init_gaussian([0.5, 0.0, 0.0], np.diag([1e-4, 1e-4, 1e-6]), 2000, rng=8)
    out = mcl_resample(ps, KldConfig(n_min=2000, n_max=2000), 9, inject_probability=0.25, field=field)
    assert len(out) == 2000
    frac = float(out.injected.mean())
    assert frac == pytest.approx(0.25, abs=4 * math.sqrt(0.25 * 0.75 / 2000))
    assert np.all(np.abs(out.poses[~out.injected, 0] - 0.5) < 0.1)
    assert np.ptp(out.poses[out.injected, 1]) > 1.0


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: KldConfig(n_min=0), "kld.n_min"),
        (lambda: KldConfig(n_min=600, n_max=500), "kld.n_max"),
        (lambda: LikelihoodFieldConfig(sigma_hit=0.0), "laser.sigma_hit"),
        (lambda: LikelihoodFieldConfig(combination="sum"), "laser.combination"),  # type: ignore[arg-type]
        (lambda: MotionNoise(alpha1=-1.0), "motion.alpha1"),
        (lambda: RecoveryConfig(alpha_slow=0.5, alpha_fast=0.1), "recovery.alpha_fast"),
        (lambda: MclConfig(resample_interval=0), "resample_interval"),
        (lambda: MclConfig(update_min_d=float("nan")), "update_min_d"),
    ],
)
def test_bad_settings_name_their_key(make, match):
    with pytest.raises(InputError, match=match):
        make()


def test_bad_inputs_get_clear_errors():
    field, laser = _wall_field(resolution=0.05)
    model = BeamModel.create(field, laser, 10.0)
    ps = mcl_init_global(field, 10, rng=0)
    with pytest.raises(InputError, match="no beams"):
        mcl_update(ps, model, [], [])
    with pytest.raises(InputError, match="2 ranges but 3 angles"):
        mcl_update(ps, model, [1.0, 2.0], [0.0, 0.1, 0.2])
    with pytest.raises(InputError, match="max_range"):
        BeamModel.create(field, laser, 0.0)
    with pytest.raises(InputError, match="positive semi-definite"):
        mcl_init_gaussian([0, 0, 0], np.diag([1.0, -1.0, 1.0]), 5)
    with pytest.raises(InputError, match="n must be"):
        mcl_init_global(field, 0)
    with pytest.raises(InputError, match="no occupied"):
        LikelihoodField.from_grid(OccupancyGrid.create(np.zeros((3, 3)), 0.1), 1.0)
    with pytest.raises(InputError, match="odometry"):
        mcl_predict(ps, [0, 0], [0, 0, 0], MotionNoise())
    # a scan whose beams all lack a return changes nothing and says so
    upd = mcl_update(ps, model, [np.inf, 10.0], [0.0, 0.1])
    assert upd.n_beams == 0
    assert upd.log_w_avg == -math.inf
    np.testing.assert_array_equal(upd.particles.weights, ps.weights)
