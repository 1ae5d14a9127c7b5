"""TUM trajectory round trip and malformed-file errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import InputError, LogFormatError
from loc2d.geometry.angles import angle_diff
from loc2d.io.tum import poses_to_tum_rows, read_tum, write_tum


@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-np.pi, np.pi - 1e-9)),
        min_size=1,
        max_size=20,
    )
)
def test_tum_round_trip(
    tmp_path_factory: pytest.TempPathFactory, rows: list[tuple[float, float, float]]
) -> None:
    poses = np.asarray(rows)
    stamps = np.arange(len(rows)) * 0.1 + 1e9
    path = tmp_path_factory.mktemp("tum") / "t.txt"
    write_tum(path, stamps, poses, header="test\nsecond")
    t, p = read_tum(path)
    np.testing.assert_allclose(t, stamps, atol=1e-6)
    np.testing.assert_allclose(p[:, :2], poses[:, :2], atol=1e-8)
    np.testing.assert_allclose(angle_diff(p[:, 2], poses[:, 2]), 0.0, atol=1e-8)


def test_tum_yaw_only_quaternion() -> None:
    rows = poses_to_tum_rows([0.0], [[1.0, 2.0, np.pi / 2]])
    np.testing.assert_allclose(rows[0], [0, 1, 2, 0, 0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)])


def test_tum_reads_general_quaternion_yaw(tmp_path: Path) -> None:
    # a non-unit quaternion about z with yaw 0.3 (scaled by 2)
    q = 2.0 * np.array([0.0, 0.0, np.sin(0.15), np.cos(0.15)])
    (tmp_path / "a.txt").write_text("# c\n\n" + "5 1 2 0.5 " + " ".join(map(str, q)) + "\n")
    t, p = read_tum(tmp_path / "a.txt")
    assert t.tolist() == [5.0]
    np.testing.assert_allclose(p, [[1.0, 2.0, 0.3]], atol=1e-12)


def test_tum_empty_file(tmp_path: Path) -> None:
    (tmp_path / "e.txt").write_text("# only a comment\n")
    t, p = read_tum(tmp_path / "e.txt")
    assert t.shape == (0,)
    assert p.shape == (0, 3)


@pytest.mark.parametrize(
    ("line", "field"),
    [
        ("1 2 3 0 0 0 0", None),
        ("1 2 x 0 0 0 0 1", "y"),
        ("1 2 3 0 0 0 0 0", "qw"),
        ("1 nan 3 0 0 0 0 1", "x"),
    ],
)
def test_tum_malformed_names_line_and_field(tmp_path: Path, line: str, field: str | None) -> None:
    path = tmp_path / "bad.txt"
    path.write_text("0 0 0 0 0 0 0 1\n" + line + "\n")
    with pytest.raises(LogFormatError) as info:
        read_tum(path)
    assert info.value.line == 2
    assert info.value.field == field
    assert str(path) in str(info.value)


def test_tum_missing_file(tmp_path: Path) -> None:
    with pytest.raises(LogFormatError, match="cannot read"):
        read_tum(tmp_path / "nope.txt")


def test_write_tum_rejects_bad_shapes(tmp_path: Path) -> None:
    with pytest.raises(InputError):
        write_tum(tmp_path / "x.txt", [0.0, 1.0], [[0.0, 0.0, 0.0]])
    with pytest.raises(InputError):
        write_tum(tmp_path / "x.txt", [0.0], [[0.0, 0.0]])
    with pytest.raises(InputError):
        write_tum(tmp_path / "x.txt", [0.0], [[np.nan, 0.0, 0.0]])
