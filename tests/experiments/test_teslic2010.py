"""Teslić 2010 Tables 4 and 5 reproduction, pinned to the published numbers.

Goal: every published cell within max(10 %, one unit of its last printed digit). The test runs
N_tr = 3000 trials (the paper: 10,000) to stay fast. Tolerance argument: the reference σ_ru and
the mean(·) rows are estimated with relative standard error ≈ 1/√(2·N_tr) ≈ 1.3 % and the std(·)
rows with ≈ 1.3–2 %, far inside the 10 % band; the a-priori std rows are one-digit numbers
(e.g. 3e-7) whose tolerance is a whole unit. At 10,000 trials (seeds 0–3) the worst cell uses 62 %
of its tolerance, at 2000 trials 81 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.experiments.teslic2010 import (
    LINES,
    PUBLISHED,
    ROWS,
    Teslic2010Config,
    published_tolerance,
    run,
    simulate_line_points,
)
from loc2d.features.linefit import fit_line


@pytest.fixture(scope="module")
def result():
    return run(Teslic2010Config(trials=3000, seed=0))


def test_every_published_cell_of_tables_4_and_5_is_reproduced(result):
    # Table 4 (σθ = 0) has 90 cells; Table 5 (σθ = 0.0017 rad) 72 (oLSQ's eq. 31 cells are empty)
    assert result.failures == 0
    assert result.n_compared == 162
    bad = [
        (c.table, c.line, c.method, c.row, c.value, c.published)
        for c in result.cells
        if c.within is not None and not c.within
    ]
    assert bad == []
    assert result.n_within == 162


def test_empty_cells_stay_empty(result):
    for row in ("mean_sigma_r", "std_sigma_r", "mean_sigma_psi", "std_sigma_psi", "mean_cov", "std_cov"):
        for line in (1, 2, 3):
            cell = result.cell(5, row, line, "olsq")
            assert cell.published is None
            assert cell.value is None
    assert sum(v is None for v in PUBLISHED[5].values()) == 18
    assert len(PUBLISHED[4]) == len(ROWS) * 6


def test_spot_values(result):
    # Table 4 line 2 σ_ru = 11.9 mm; Table 5 line 2 σ_ru = 26.9 mm (DESIGN note: σθ = 0.0017 rad)
    assert result.cell(4, "sigma_ru", 2, "clsq").value == pytest.approx(11.9, rel=0.03)
    assert result.cell(5, "sigma_ru", 2, "olsq").value == pytest.approx(26.9, rel=0.03)
    # Table 5 line 2: the paper's cLSQ a-priori formula (eqs. 28-30) overestimates: 29.5 mm
    assert result.cell(5, "ap_mean_sigma_r", 2, "clsq").value == pytest.approx(29.5, rel=0.02)


def test_propagated_clsq_covariance_matches_the_reference_scatter(result):
    # the calibrated default: mean propagated σ_r within 3 % of σ_ru on all six (table, line)
    for (table, line), vals in result.propagated.items():
        ref = result.cell(table, "sigma_ru", line, "clsq").value
        assert vals["mean_sigma_r"] == pytest.approx(ref, rel=0.03), (table, line)
    # while the paper's eq. (28) misses by ~10 % on Table 5 line 2
    paper = result.cell(5, "ap_mean_sigma_r", 2, "clsq").value
    ref = result.cell(5, "sigma_ru", 2, "clsq").value
    assert paper / ref > 1.07


def test_published_tolerance():
    assert published_tolerance("7.8") == pytest.approx(0.78)
    assert published_tolerance("9e-4") == pytest.approx(1e-4)
    assert published_tolerance("0.001") == pytest.approx(1e-3)
    assert published_tolerance("-0.076") == pytest.approx(0.0076)
    assert published_tolerance("4.0") == pytest.approx(0.4)


def test_simulated_points_noise_free_and_nominal_angles():
    r, psi, first = LINES[2]
    theta = np.deg2rad(first + np.arange(36))
    x, y = simulate_line_points(r, psi, theta, 0.0, 0.0, 3, 0)
    fit = fit_line(x, y, "olsq", sigma_d=0.03)
    assert np.all(fit.ok)
    np.testing.assert_allclose(fit.r, r, rtol=1e-12)
    xn, yn = simulate_line_points(r, psi, theta, 0.03, 0.0017, 4, 1)
    # the reported (nominal) beam angles are the 1° grid; noise only moves points along beams
    np.testing.assert_allclose(np.arctan2(yn, xn), np.broadcast_to(theta, (4, 36)), atol=1e-12)


def test_reproducible_and_validated():
    a = run(Teslic2010Config(trials=50, seed=3))
    b = run(Teslic2010Config(trials=50, seed=3))
    assert [c.value for c in a.cells] == [c.value for c in b.cells]
    with pytest.raises(InputError):
        Teslic2010Config(trials=1)
