"""Teslić 2010 §2.4 operation-count model: Tables 1 and 2, eq. (25), Fig. 2."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from loc2d.errors import InputError
from loc2d.features.cost import (
    TABLE1_OLSQ,
    TABLE2_CLSQ,
    cost_clsq,
    cost_olsq,
    cost_ratio,
    fig2_curves,
    table_cost,
)


@given(st.integers(1, 10_000))
def test_table_sums_are_the_published_overall_costs(n):
    # Table 1 "Overall": C_ols1 = 69n + 36, C_ols2 = 58n + 36; Table 2: C_ls = 12n + 52
    assert cost_olsq(n) == 69 * n + 36
    assert cost_olsq(n, zero_theta=True) == 58 * n + 36
    assert cost_clsq(n) == 12 * n + 52
    assert cost_ratio(n) == pytest.approx((69 * n + 36) / (12 * n + 52))


def test_ratios_at_36_points_and_the_papers_ranges():
    # eq. (25) at Table 3's n = 36, printed in the task as C_r1(36) = 5.21, C_r2(36) = 4.39
    assert round(float(cost_ratio(36)), 2) == 5.21
    assert round(float(cost_ratio(36, zero_theta=True)), 2) == 4.39
    # §2.4: 8–25 points "about 4 to 5 times", 25–200 "5 to 5.6"; σθ = 0: 9–50 "3.5 to 4.5",
    # 50–200 "4.5 to 4.7" (the paper's own rounding: C_r1(8) = 3.97, C_r2(9) = 3.49)
    assert 3.9 < cost_ratio(8) < 4.0 < cost_ratio(9)
    assert 4.9 < cost_ratio(25) < 5.1
    assert 5.6 < cost_ratio(200) < 5.7
    assert 3.4 < cost_ratio(9, zero_theta=True) < 3.5
    assert 4.45 < cost_ratio(50, zero_theta=True) < 4.55
    assert 4.7 < cost_ratio(200, zero_theta=True) < 4.8
    # asymptotes 69/12 and 58/12
    assert cost_ratio(1e9) == pytest.approx(69 / 12, rel=1e-6)


def test_rows_and_labels():
    assert [r.label() for r in TABLE1_OLSQ] == [
        "11n / 8n",
        "18n + 19",
        "16n / 8n",
        "9n",
        "3n - 3",
        "12n - 3",
        "23",
    ]
    assert [r.label() for r in TABLE2_CLSQ] == ["5n + 1", "3n - 2", "10", "10", "16", "4n + 4", "13"]
    np.testing.assert_array_equal(table_cost(TABLE2_CLSQ, [1, 2]), [64, 76])


def test_fig2_curves_monotone_and_validated():
    c = fig2_curves()
    assert c["n"][0] == 6
    assert c["n"][-1] == 200
    assert np.all(np.diff(c["C_r1"]) > 0)
    assert np.all(c["C_r1"] > c["C_r2"])
    with pytest.raises(InputError):
        fig2_curves(10, 5)
    with pytest.raises(InputError):
        cost_clsq(0)
