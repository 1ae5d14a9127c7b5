"""The bearing trackers' integrity monitors (`loc2d.estimation.bearing_integrity`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binom, chi2

from loc2d.errors import InputError
from loc2d.estimation.bearing_integrity import (
    STATUS_CODES,
    BankMonitor,
    BearingIntegrityConfig,
    IntegrityTrace,
    SetMonitor,
    posterior_nis,
)
from loc2d.estimation.localizer_config import LocalizerStatus

SMALL = np.diag([0.01**2, 0.01**2, 0.005**2])


def test_posterior_nis_equals_the_innovation_nis_of_the_update() -> None:
    """r⁺² / (σ² − H P⁺ Hᵀ) = ν² / (H P⁻ Hᵀ + σ²) for one EKF bearing update (up to the change of
    the linearisation point between prior and posterior)."""
    rng = np.random.default_rng(3)
    lm = np.array([4.0, 3.0])
    sigma = 0.02
    for _ in range(20):
        x = np.array([rng.uniform(0, 2), rng.uniform(0, 2), rng.uniform(-1, 1)])
        p = np.diag(rng.uniform(0.005, 0.03, 3) ** 2)
        dx, dy = lm - x[:2]
        q = dx * dx + dy * dy
        h = np.array([dy / q, -dx / q, -1.0])
        s = float(h @ p @ h) + sigma**2
        nu = rng.normal(0.0, math.sqrt(s))
        beta = math.atan2(dy, dx) - x[2] + nu
        gain = p @ h / s
        x_post = x + gain * nu
        p_post = p - np.outer(gain, gain) * s
        assert posterior_nis(x_post, p_post, beta, lm, sigma) == pytest.approx(
            nu * nu / s, rel=0.03, abs=1e-4
        )


def test_k_sigma_is_the_2d_gaussian_disc_radius() -> None:
    for p in (0.9, 0.99, 0.999):
        assert BearingIntegrityConfig(protection_probability=p).k_sigma == pytest.approx(
            math.sqrt(chi2.ppf(p, 2))
        )


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"window": 1}, "window"),
        ({"dominance": 1.0}, "dominance"),
        ({"lost_explained": 1.5}, "lost_explained"),
        ({"alert_limit": 0.0}, "alert_limit"),
        ({"margin": -0.1}, "margin"),
        ({"nis_risk": 0.0}, "nis_risk"),
        ({"ambiguous_hold": -1.0}, "ambiguous_hold"),
    ],
)
def test_config_names_the_bad_setting(kw: dict[str, float], name: str) -> None:
    with pytest.raises(InputError, match=name):
        BearingIntegrityConfig(**kw)  # type: ignore[arg-type]


def test_bank_nis_test_false_alarm_rate_by_monte_carlo() -> None:
    """A consistent EKF's NIS is χ²₁ per bearing: the windowed test fails at its stated rate."""
    rng = np.random.default_rng(11)
    cfg = BearingIntegrityConfig(nis_risk=0.01, window=12)
    mon = BankMonitor(cfg)
    n = 30_000
    fails = 0
    for v in rng.chisquare(1, n):
        step = mon.update(SMALL, candidate=True, associated=True, nis=float(v))
        fails += "nis" in step.reasons
    rate = fails / n
    assert 0.5 * cfg.nis_risk < rate < 2.0 * cfg.nis_risk


def test_bank_explained_test_false_alarm_rate_is_the_binomial_tail() -> None:
    """Bearings associated independently with probability p: the window's share test fails at the
    binomial tail P(Bin(W, p) < degraded_explained · W)."""
    rng = np.random.default_rng(5)
    cfg = BearingIntegrityConfig()
    p = 0.8
    mon = BankMonitor(cfg)
    n = 40_000
    fails = 0
    for a in rng.random(n) < p:
        fails += "explained" in mon.update(SMALL, candidate=True, associated=bool(a), nis=1.0).reasons
    w = cfg.window
    expected = binom.cdf(math.ceil(cfg.degraded_explained * w) - 1, w, p)
    assert fails / n == pytest.approx(expected, rel=0.3)


def test_bank_status_words() -> None:
    cfg = BearingIntegrityConfig()
    mon = BankMonitor(cfg)
    first = mon.update(SMALL, candidate=True, associated=True, nis=1.0)
    assert first.status == LocalizerStatus.INITIALIZING
    for _ in range(cfg.window):
        step = mon.update(SMALL, candidate=True, associated=True, nis=1.0)
    assert step.status == LocalizerStatus.TRACKING
    assert step.protection == pytest.approx(cfg.k_sigma * 0.01)
    # a runner-up as heavy as the best: no hypothesis dominates
    amb = mon.update(SMALL, candidate=True, associated=True, nis=1.0, runner_up=0.0, stamp=10.0)
    assert amb.status == LocalizerStatus.AMBIGUOUS
    assert mon.update(SMALL, candidate=True, associated=True, nis=1.0, runner_up=-5.0).status == "tracking"
    # a switch to a distinct hypothesis (a jump beyond the odometry) holds ambiguous for ambiguous_hold
    switched = mon.update(SMALL, candidate=True, associated=True, nis=1.0, stamp=10.0, jump=2.0)
    assert switched.status == LocalizerStatus.AMBIGUOUS
    held = mon.update(SMALL, candidate=True, associated=True, nis=1.0, stamp=10.0 + cfg.ambiguous_hold)
    assert held.status == LocalizerStatus.AMBIGUOUS
    after = mon.update(SMALL, candidate=True, associated=True, nis=1.0, stamp=10.1 + cfg.ambiguous_hold)
    assert after.status == LocalizerStatus.TRACKING
    # an EKF step (a jump within k σ) is no switch
    assert (
        mon.update(SMALL, candidate=True, associated=True, nis=1.0, stamp=40.0, jump=0.02).status
        == "tracking"
    )
    # a spread beyond lost_sigma, or a window of unexplained bearings: lost
    assert mon.update(np.eye(3), candidate=True, associated=True, nis=1.0).status == LocalizerStatus.LOST
    for _ in range(cfg.window):
        step = mon.update(SMALL, candidate=True, associated=False)
    assert step.status == LocalizerStatus.LOST
    assert mon.lost(SMALL)
    # bearings that do not count leave the window alone
    assert mon.update(SMALL, candidate=False, associated=False).status == LocalizerStatus.LOST


def test_bank_protection_inflates_with_the_window_nis() -> None:
    cfg = BearingIntegrityConfig(nis_risk=1e-9)
    mon = BankMonitor(cfg)
    for _ in range(cfg.window):
        step = mon.update(SMALL, candidate=True, associated=True, nis=4.0)
    assert step.protection == pytest.approx(cfg.k_sigma * 2.0 * 0.01)


def test_set_monitor_status_and_protection_radius() -> None:
    cfg = BearingIntegrityConfig(margin=0.05, settle=3, lost_inconsistent=4)
    shape = np.array([[0.09, 0.0, 0.0], [0.0, 0.04, 0.0], [0.0, 0.0, 0.01]])
    mon = SetMonitor(cfg, np.array([0.3, 0.4]))
    steps = [mon.update(shape, candidate=True, fused=True, inconsistent=False, cm=0.8) for _ in range(3)]
    assert [s.status for s in steps[:2]] == [LocalizerStatus.INITIALIZING] * 2
    assert steps[2].status == LocalizerStatus.TRACKING
    # the bounding set's largest position semi-axis, the camera lever |o|·√C_ψψ and the margin
    assert steps[2].protection == pytest.approx(0.3 + 0.5 * 0.1 + 0.05)
    assert steps[2].sigma_xy == pytest.approx(0.3)
    low_cm = [mon.update(shape, candidate=True, fused=True, inconsistent=False, cm=0.05) for _ in range(12)]
    assert low_cm[-1].status == LocalizerStatus.DEGRADED
    assert "consistency" in low_cm[-1].reasons
    mon.restart()
    for _ in range(3):
        mon.update(shape, candidate=True, fused=True, inconsistent=False, cm=0.8)
    runs = [mon.update(shape, candidate=True, fused=False, inconsistent=True) for _ in range(4)]
    assert runs[-1].status == LocalizerStatus.LOST
    assert "inconsistent" in runs[-1].reasons
    mon.restart()
    assert (
        mon.update(shape, candidate=True, fused=False, inconsistent=False, contradicted=True).status == "lost"
    )
    big = np.diag([4.0, 1.0, 0.01])
    for _ in range(4):
        step = mon.update(big, candidate=True, fused=True, inconsistent=False, cm=0.9, stamp=5.0)
    assert step.status == LocalizerStatus.INITIALIZING  # re-acquiring for relock_hold after lost
    assert "relocking" in step.reasons
    step = mon.update(
        big, candidate=True, fused=True, inconsistent=False, cm=0.9, stamp=cfg.relock_hold + 0.1
    )
    assert step.status == LocalizerStatus.DEGRADED  # radius 2 m > the 1 m alert limit
    kw = {"candidate": True, "fused": True, "inconsistent": False, "cm": 0.9, "stamp": cfg.relock_hold + 1.0}
    assert mon.update(big, source_settling=True, **kw).status == LocalizerStatus.INITIALIZING
    assert mon.update(shape, ambiguous=True, **kw).status == LocalizerStatus.AMBIGUOUS


def test_trace_collects_steps() -> None:
    mon = BankMonitor(BearingIntegrityConfig(settle=1))
    steps = [mon.update(SMALL, candidate=True, associated=bool(i % 2), nis=1.0) for i in range(6)]
    tr = IntegrityTrace.collect(steps, np.array([bool(i % 2) for i in range(6)]))
    assert tr.names() == [str(s.status) for s in steps]
    assert set(tr.names()) <= {str(s) for s in STATUS_CODES}
    part = tr.rows(slice(2, 5))
    assert part.status.shape == (3,)
    assert part.reasons == tr.reasons[2:5]
    np.testing.assert_allclose(part.protection, tr.protection[2:5])


def test_bank_twin_evidence_missing_is_ambiguous() -> None:
    from loc2d.estimation.bearing_integrity import BankMonitor, BearingIntegrityConfig

    mon = BankMonitor(BearingIntegrityConfig(settle=0))
    cov = np.diag([1e-4, 1e-4, 1e-5])
    for k in range(12):
        step = mon.update(cov, candidate=True, associated=True, nis=1.0, stamp=0.1 * k)
    assert step.status == LocalizerStatus.TRACKING
    step = mon.update(cov, candidate=True, associated=True, nis=1.0, stamp=1.3, twin=True)
    assert step.status == LocalizerStatus.AMBIGUOUS
    assert "twin" in step.reasons
