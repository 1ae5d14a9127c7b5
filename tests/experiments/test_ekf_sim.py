"""The simulated EKF experiment: accuracy on a short office run, reproducibility, outputs, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.estimation.line_ekf import LineEkfConfig
from loc2d.experiments.ekf_sim import EkfSimConfig, default_filter, resolve_map
from loc2d.experiments.ekf_sim import run as run_ekf_simulation
from loc2d.features.config import ExtractionConfig
from loc2d.maps.linemap import LineMap


@pytest.fixture(scope="module")
def result():  # type: ignore[no-untyped-def]
    return run_ekf_simulation(EkfSimConfig(seconds=20.0, seed=3))


def test_ekf_beats_dead_reckoning_and_meets_accuracy(result) -> None:  # type: ignore[no-untyped-def]
    ekf, dr = result.ekf.ate, result.dead_reckoning.ate
    assert ekf.position_rms < 0.02
    assert np.rad2deg(ekf.heading_rms) < 0.5
    assert dr.position_rms > 3 * ekf.position_rms
    assert result.n_matched.min() >= 1
    assert np.all(np.isfinite(result.ekf.covs))
    # the filter is not fed the truth: its start differs from the true start
    assert np.linalg.norm(result.ekf.means[0, :2] - result.truth[0, :2]) > 1e-4
    s = result.summary()
    assert s["n_scans_processed"] == 1501  # every scan of 20 s at 75 Hz, plus the first
    assert s["ekf"]["position_rms_m"] == pytest.approx(ekf.position_rms)
    (table,) = result.tables()
    assert [row[0] for row in table.rows] == ["dead_reckoning", "ekf (clsq)"]
    assert "scans/s" in table.title
    assert "kernels compiled before" in table.title


def test_seeded_and_olsq_comparable(result) -> None:  # type: ignore[no-untyped-def]
    again = run_ekf_simulation(EkfSimConfig(seconds=20.0, seed=3))
    np.testing.assert_array_equal(again.ekf.means, result.ekf.means)
    olsq = run_ekf_simulation(EkfSimConfig(seconds=20.0, seed=3, filter=default_filter("olsq")))
    assert olsq.ekf.ate.position_rms < 0.02
    assert olsq.ekf.ate.position_rms == pytest.approx(result.ekf.ate.position_rms, rel=0.25)


def test_clutter_is_gated_out() -> None:
    r = run_ekf_simulation(EkfSimConfig(seconds=15.0, seed=2, clutter_boxes=3, process_every=3))
    assert r.meta["clutter_segments"] == 12
    assert np.sum(r.n_lines - r.n_matched) > 0
    assert r.ekf.ate.position_rms < 0.02


def test_run_takes_a_seed_and_writes_nothing(result, tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.chdir(tmp_path)
    again = run_ekf_simulation(EkfSimConfig(seconds=20.0, seed=0), rng=3)
    assert again.config.seed == 3
    np.testing.assert_array_equal(again.ekf.means, result.ekf.means)
    assert not list(tmp_path.iterdir())


def test_map_resolution(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="waypoint"):
        resolve_map("teslic_room")
    with pytest.raises(InputError, match="neither"):
        resolve_map(str(tmp_path / "missing.json"))
    square = [[[0, 0], [6, 0]], [[6, 0], [6, 4]], [[6, 4], [0, 4]], [[0, 4], [0, 0]], [[2, 1.5], [4, 1.5]]]
    lm = LineMap.from_segments(
        square, name="room", meta={"waypoints": [[1, 0.75], [5, 0.75], [5, 3], [1, 3]]}
    )
    lm.save(tmp_path / "room.json")
    m, wp = resolve_map(str(tmp_path / "room.json"))
    assert len(m) == 5
    assert wp.shape == (4, 2)
    r = run_ekf_simulation(EkfSimConfig(map=str(tmp_path / "room.json"), seconds=8.0, process_every=2))
    assert r.ekf.ate.position_rms < 0.02
    LineMap.from_segments(square, name="nowp").save(tmp_path / "nowp.json")
    with pytest.raises(InputError, match=r"meta\.waypoints"):
        resolve_map(str(tmp_path / "nowp.json"))


def test_config_validation() -> None:
    with pytest.raises(InputError):
        EkfSimConfig(filter=default_filter("foo"))  # type: ignore[arg-type]
    with pytest.raises(InputError):
        EkfSimConfig(filter=ExtractionConfig())  # type: ignore[arg-type]
    assert EkfSimConfig().filter.extraction.min_points == 15
    assert EkfSimConfig().method == "clsq"
    with pytest.raises(InputError):
        EkfSimConfig(seconds=-1.0)
    with pytest.raises(InputError):
        EkfSimConfig(process_every=0)


def test_summary_is_json_serialisable(result) -> None:  # type: ignore[no-untyped-def]
    from loc2d.cli._common import _jsonable

    text = json.dumps(_jsonable(result.summary()))
    assert "nees_band_95" in text


def test_filter_consistency_over_seeds() -> None:
    """Monte Carlo over 3 seeds × 40 s: the EKF's NEES averages near 3 and ~97 % of poses lie in 3σ."""
    nees, inside = [], []
    for seed in (11, 12, 13):
        r = run_ekf_simulation(EkfSimConfig(seconds=40.0, seed=seed))
        nees.append(r.ekf.consistency.nees_mean)
        inside.append(r.ekf.consistency.inside_3sigma)
        assert r.ekf.ate.position_rms < 0.02
    # every scan at 75 Hz, R unscaled . 3 runs × ~25 effective samples each: the 95 % band
    # of the mean is about [2.3, 3.8]; measured 2.35, 2.67, 4.30 (mean 3.1)
    assert 2.0 < float(np.mean(nees)) < 4.0
    assert float(np.mean(inside)) > 0.95


def test_paper_pipeline_at_the_full_rate_is_over_confident() -> None:
    """The paper's fits and covariances, every scan, R unscaled → NEES ≫ 3
    (over 40 s, seed 11: ≈ 8); the default pipeline on the same run is inside [2, 4]."""
    paper = EkfSimConfig(seconds=40.0, seed=11, filter=LineEkfConfig.paper())
    bad = run_ekf_simulation(paper)
    good = run_ekf_simulation(EkfSimConfig(seconds=40.0, seed=11))
    assert bad.ekf.consistency.nees_mean > 5.0
    assert 2.0 < good.ekf.consistency.nees_mean < 4.0
    assert good.ekf.ate.position_rms < 0.02


def test_progress_is_reported_and_the_config_is_nested() -> None:
    seen: list[tuple[int | None, str]] = []

    def progress(iterable, *, total=None, desc=""):  # type: ignore[no-untyped-def]
        seen.append((total, desc))
        return iterable

    r = run_ekf_simulation(EkfSimConfig(seconds=2.0, seed=1), progress=progress)
    assert seen == [(r.n_ticks + 1, "EKF")]
    cfg = r.summary()["config"]
    assert cfg["filter"]["extraction"]["min_points"] == 15
    assert "min_points" not in cfg  # one place per setting
