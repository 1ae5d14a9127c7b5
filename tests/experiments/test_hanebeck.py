"""A short reproduction of Hanebeck & Schmidt §5 pinned to the paper's figures.

Paper (§5, Fig. 4): "Absolute accuracy has found to be about ±2 cm and ±0.5°" at 2 m/s, 20 scans/s,
δα = 0.02°. Pinned: set-membership position error max ≤ 2 cm and heading max ≤ 0.5°, RMS ≤ 1 cm /
0.2°, the true pose inside the bounding set at 100 % of the steps.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from loc2d._result import Table
from loc2d.errors import InputError
from loc2d.experiments.hanebeck import HanebeckConfig, HanebeckResult, run, score
from loc2d.sensors.goniometer import Goniometer


@pytest.fixture(scope="module")
def one_cycle():  # type: ignore[no-untyped-def]
    return run(HanebeckConfig(cycles=1, seed=3, variants=True))


def test_one_cycle_meets_the_paper_figures(one_cycle) -> None:  # type: ignore[no-untyped-def]
    r = one_cycle
    assert r.init.ok, r.init.reason
    assert r.init.nodes > 0
    sm = r.metrics["set_membership"]
    assert sm["pos_max_m"] <= 0.02  # paper: ±2 cm
    assert sm["head_max_deg"] <= 0.5  # paper: ±0.5°
    assert sm["pos_rms_m"] <= 0.01
    assert sm["head_rms_deg"] <= 0.2
    assert sm["inside"] == 1.0
    # the simulated dead-reckoning errors respect their bounds (precondition of the 100 %)
    dr = r.run.dr
    m2 = np.einsum("ki,ki->k", dr.errors, np.linalg.solve(dr.shape_bounds, dr.errors[..., None])[..., 0])
    assert np.all(m2 <= 1.0)
    # dead reckoning alone drifts far beyond the tracker's errors
    assert r.metrics["dead_reckoning"]["pos_max_m"] > 5 * sm["pos_max_m"]
    assert all(r.summary()["goals"].values())


def test_table_and_json(one_cycle) -> None:  # type: ignore[no-untyped-def]
    rows = one_cycle.table_rows()
    assert [row[0] for row in rows] == ["dead reckoning", "set-membership", "EKF"]
    assert all(len(row) == 10 for row in rows)
    data = one_cycle.summary()
    assert data["metrics"]["ekf"]["pos_rms_m"] > 0
    assert data["init"]["nodes_visited"] == one_cycle.init.nodes
    tables = one_cycle.tables()
    assert all(isinstance(t, Table) for t in tables)
    assert tables[0].title.startswith("Hanebeck & Schmidt office run: 1 cycles")
    assert any(n.startswith("tracker: ") for n in tables[0].notes)
    assert tables[1].title.startswith("tracker variants")
    assert len(tables[1].rows) == 7


def test_tracker_variants_run_on_the_same_data(one_cycle) -> None:  # type: ignore[no-untyped-def]
    v = one_cycle.variants
    assert len(v) == 7
    paper = v["default (logistic weighting, xy-projection λ, κ by trace)"]
    assert paper["pos_rms_m"] == pytest.approx(one_cycle.metrics["set_membership"]["pos_rms_m"])
    for m in v.values():  # every variant is a valid bound without outliers
        assert m["inside"] == 1.0
    # the x, y-projection criterion gives smaller x, y sets than minimum volume (§4.3)
    assert paper["area_m2"] < v["minimum-volume λ, eq. (26)"]["area_m2"]


def test_score_figures() -> None:
    truth = np.zeros((4, 3))
    est = np.array([[0.03, 0.04, 0.0], [0.0, 0.0, math.radians(1.0)], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    shapes = np.broadcast_to(np.diag([0.01**2, 0.01**2, 0.1**2]), (4, 3, 3)).copy()
    m = score(est, truth, shapes)
    assert m["pos_max_m"] == pytest.approx(0.05)
    assert m["head_max_deg"] == pytest.approx(1.0)
    assert m["inside"] == pytest.approx(0.75)
    assert m["area_m2"] == pytest.approx(math.pi * 1e-4)
    assert m["head_width_deg"] == pytest.approx(math.degrees(0.2))


def test_bad_config() -> None:
    with pytest.raises(InputError):
        HanebeckConfig(cycles=0)
    with pytest.raises(InputError):
        HanebeckConfig(speed=-1.0)
    with pytest.raises(InputError):
        HanebeckConfig(goniometer=Goniometer(p_miss=1.0))
    with pytest.raises(InputError):
        Goniometer(p_miss=1.5)


def test_format_percent_never_rounds_up_to_100() -> None:
    from loc2d.experiments.hanebeck import format_percent

    assert format_percent(0.9999763) == "99.997"
    assert format_percent(1.0) == "100"
    assert format_percent(math.nan) == "-"


def test_score_reports_a_saturated_set_as_unbounded() -> None:
    truth = np.zeros((4, 3))
    est = np.full((4, 3), 0.01)
    shapes = np.broadcast_to(np.diag([0.02**2, 0.02**2, 0.1**2]), (4, 3, 3)).copy()
    shapes[2:] = np.diag([np.inf, np.inf, np.inf])
    m = score(est, truth, shapes)
    assert m["unbounded"] == 0.5
    assert m["inside"] == 1.0  # an unbounded set contains every pose
    assert m["area_m2"] == math.inf
    assert m["head_width_deg"] == math.inf


def test_dead_reckoning_bound_saturates_instead_of_overflowing(one_cycle) -> None:  # type: ignore[no-untyped-def]
    """The dead-reckoning-only set overflowed (1.6e55° heading width, then NaN): it now saturates."""
    dr: HanebeckResult = one_cycle
    shapes = dr.dead_reckoning.shapes
    assert not np.any(np.isnan(shapes))
    finite = np.all(np.isfinite(shapes.reshape(len(shapes), -1)), axis=1)
    # every finite shape is a bound with heading variance below (2π)², the rest is exactly unbounded
    assert np.all(shapes[finite, 2, 2] < (2 * math.pi) ** 2)
    assert np.all(np.linalg.eigvalsh(shapes[finite]) > 0)
    m = dr.metrics["dead_reckoning"]
    assert (m["unbounded"] > 0) == (not np.all(finite))
    row = dr.table_rows()[0]
    if m["unbounded"] > 0:
        assert row[6] == "unbounded"
        assert row[7] == "unbounded"


def test_rng_argument_overrides_the_seed() -> None:
    a = run(HanebeckConfig(cycles=1, seed=5), rng=3)
    assert a.seed == 3
    assert a.summary()["config"]["seed"] == 3
