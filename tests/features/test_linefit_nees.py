"""Monte Carlo calibration of the a-priori line covariances (mean NEES of (r, ψ) ≈ 2).

Random lines (r 0.5–20 m, any ψ), n = 8…200 beams at 0.25°/0.5°/1°, incidence within ±70°,
σd 2–50 mm, σθ 0 or up to 5 mrad; one noisy scan per configuration. Configurations whose
first-order σ_ψ exceeds 0.05 rad (segments barely longer than the noise, ~1 % of draws) are
outside the first-order regime and are redrawn. Both noise models are used: eq. (26) with noisy
reported angles ("A") and the paper's simulation with nominal reported angles and a deviating
true beam ("B", see loc2d.experiments.teslic2010.simulate_line_points).

With N configurations the mean of χ²(2) NEES values has standard error 2/√N; N = 3000 gives
0.037, so the band [1.8, 2.2] is ±5 standard errors around 2 (the seeds are fixed).
"""

from __future__ import annotations

import numpy as np
import pytest

from loc2d.features.linefit import OK, fit_ranges
from loc2d.geometry.angles import wrap_angle
from loc2d.testing import nees

N_CONFIGS = 3000


def _draw(rng: np.random.Generator, model: str, n_configs: int):
    xs, ys, starts, stops, truth, sds, sts = [], [], [], [], [], [], []
    offset = 0
    while len(truth) < n_configs:
        n = int(rng.integers(8, 201))
        res = min(np.deg2rad(rng.choice([0.25, 0.5, 1.0])), np.deg2rad(139) / n)
        span = (n - 1) * res
        r = rng.uniform(0.5, 20.0)
        psi = rng.uniform(-np.pi, np.pi)
        start = rng.uniform(-np.deg2rad(70), np.deg2rad(70) - span)
        theta = psi + start + res * np.arange(n)
        sd = rng.uniform(0.002, 0.05)
        st = 0.0 if rng.random() < 0.5 else rng.uniform(0.0, 0.005)
        d0 = r / np.cos(theta - psi)
        # first-order σ_ψ at the true points (oLSQ, eq. 21): keep the first-order regime
        _, _, cov0, status0 = fit_ranges(d0 * np.cos(theta), d0 * np.sin(theta), [0], [n], "olsq", sd, st)
        if status0[0] != OK or np.sqrt(cov0[0, 1, 1]) > 0.05:
            continue
        if model == "A":
            d = d0 + rng.normal(0, sd, n)
            t = theta + rng.normal(0, st, n)
        else:
            d = r / np.cos(theta + rng.normal(0, st, n) - psi) + rng.normal(0, sd, n)
            t = theta
        xs.append(d * np.cos(t))
        ys.append(d * np.sin(t))
        starts.append(offset)
        offset += n
        stops.append(offset)
        truth.append((r, psi))
        sds.append(sd)
        sts.append(st)
    return (
        np.concatenate(xs),
        np.concatenate(ys),
        np.array(starts),
        np.array(stops),
        np.array(truth),
        np.array(sds),
        np.array(sts),
    )


@pytest.fixture(scope="module", params=["A", "B"])
def scans(request):
    rng = np.random.default_rng(20100 + ord(request.param))
    return _draw(rng, request.param, N_CONFIGS)


@pytest.mark.parametrize("method", ["clsq", "olsq"])
def test_mean_nees_of_propagated_apriori_covariance_is_two(scans, method):
    x, y, starts, stops, truth, sds, sts = scans
    r, psi, cov, status = fit_ranges(x, y, starts, stops, method, sds, sts)
    assert np.all(status == OK)
    err = np.stack([r - truth[:, 0], wrap_angle(psi - truth[:, 1])], axis=-1)
    values = nees(err, cov)
    assert 1.8 <= float(np.mean(values)) <= 2.2
    # the median of χ²(2) is 2 ln 2 = 1.386
    assert 1.25 <= float(np.median(values)) <= 1.52


def test_paper_clsq_apriori_is_miscalibrated_on_table4_line1():
    # Teslić Table 4, line 1: the eq. (28) a-priori σ_r is 7.4 mm while the fits scatter by
    # 7.8 mm; the propagated covariance is calibrated there, the paper's is ~10 % too small in r.
    rng = np.random.default_rng(7)
    theta = np.deg2rad(60 + np.arange(36))
    trials = 4000
    d = 2.0 / np.cos(theta - np.pi / 2) + rng.normal(0, 0.03, (trials, 36))
    x = (d * np.cos(theta)).ravel()
    y = (d * np.sin(theta)).ravel()
    starts = np.arange(trials) * 36
    out = {}
    for mode in ("propagated", "paper"):
        r, _psi, cov, status = fit_ranges(x, y, starts, starts + 36, "clsq", 0.03, 0.0, covariance=mode)
        assert np.all(status == OK)
        err_r = r - 2.0
        out[mode] = float(np.mean(err_r**2 / cov[:, 0, 0]))  # 1-D NEES of r
    assert 0.93 <= out["propagated"] <= 1.07
    assert out["paper"] > 1.07
