"""MRCLAM reader: fixtures cut from Dataset 7 (robot 1), corrupt rows, the full dataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from loc2d.errors import InputError, LogFormatError
from loc2d.io.mrclam import iter_rows, load_dataset, load_robot, read_measurements
from loc2d.io.records import ReadReport


def test_fixture_dataset_and_robot(test_data_dir: Path) -> None:
    d = load_dataset(test_data_dir / "mrclam")
    assert len(d.barcodes) == 20
    assert d.barcodes[61] == 14  # dataset README: barcode 61 is subject 14
    assert d.landmarks.positions.shape == (15, 2)
    assert d.landmarks.subjects.tolist() == list(range(6, 21))
    np.testing.assert_allclose(d.landmarks.positions[0], [0.58842660, -4.28209684])
    r = load_robot(d.folder, 1, d.barcodes)
    # README: first GT row 1248446182.116 2.2139091 4.2288659 -1.7634;
    # first measurement "…189.249 61 1.682 0.032"
    assert r.groundtruth_stamps[0] == pytest.approx(1248446182.116)
    np.testing.assert_allclose(r.groundtruth[0], [2.2139091, 4.2288659, -1.7634])
    m = r.measurements
    assert m.stamps[0] == pytest.approx(1248446189.249)
    assert (m.barcodes[0], m.subjects[0]) == (61, 14)
    assert m.ranges[0] == pytest.approx(1.682)
    assert m.bearings[0] == pytest.approx(0.032)
    assert r.odometry.shape == (2000, 2)
    assert len(m) == 120
    assert np.all(np.diff(r.odometry_stamps) >= 0)


def test_unknown_barcodes_dropped_and_counted(tmp_path: Path) -> None:
    p = tmp_path / "m.dat"
    p.write_text("# header\n1.0 61 1.0 0.1\n2.0 99 1.0 0.1\n3.0 5 2.0 -0.2\n")
    rep = ReadReport()
    m = read_measurements(p, {61: 14, 5: 1}, report=rep)
    assert m.subjects.tolist() == [14, 1]
    assert rep.n_skipped["unknown barcode"] == 1


def test_corrupt_rows_skipped_and_counted(tmp_path: Path) -> None:
    p = tmp_path / "odo.dat"
    p.write_text("# t v w\n1.0 0.1 0.2\n2.0 0.1\n3.0 x 0.2\n4.0 nan 0.2\n5.0 0.1 0.2 9\n6.0 0.3 0.4\n")
    rep = ReadReport()
    rows = [v for _, v in iter_rows(p, ("t", "v", "w"), report=rep)]
    assert [r[0] for r in rows] == [1.0, 6.0]
    assert rep.total_skipped == 4
    assert rep.n_skipped == {
        "truncated": 1,
        "non-numeric field": 1,
        "non-finite value": 1,
        "extra columns": 1,
    }
    with pytest.raises(LogFormatError, match=r"odo\.dat:3"):
        list(iter_rows(p, ("t", "v", "w"), on_error="error"))


def test_not_a_table_and_missing_files(tmp_path: Path) -> None:
    p = tmp_path / "x.dat"
    p.write_text("lorem ipsum dolor\nsit amet consectetur\nadipiscing elit sed\nfoo\n")
    with pytest.raises(LogFormatError, match=r"not an MRCLAM table|no valid rows"):
        list(iter_rows(p, ("t", "v", "w")))
    with pytest.raises(InputError, match="Barcodes"):
        load_dataset(tmp_path)


def test_full_dataset_counts(datasets_dir: Path) -> None:
    folder = datasets_dir / "mrclam_dataset7"
    d = load_dataset(folder)
    r = load_robot(folder, 3, d.barcodes)
    # dataset README: robot 3 has 53,545 GT rows, 55,085 odometry rows, 5,399 measurements of which 9
    # carry a barcode not in Barcodes.dat
    assert r.groundtruth.shape == (53545, 3)
    assert r.odometry.shape == (55085, 2)
    assert len(r.measurements) == 5399 - 9
    assert r.reports[1].n_skipped["unknown barcode"] == 9
    to_landmarks = np.count_nonzero(r.measurements.subjects >= 6)
    assert to_landmarks == 4425
