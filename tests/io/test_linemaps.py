"""Line-map files: atomic save, load round trip, malformed files named by field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from loc2d.errors import MapFormatError
from loc2d.io.linemaps import load_line_map, save_line_map
from loc2d.maps.linemap import LineMap


def test_round_trip(tmp_path: Path) -> None:
    lm = LineMap.from_segments(np.array([[[0.0, 0.0], [1.0, 0.0]], [[1.0, 0.0], [1.0, 2.0]]]), name="box")
    p = save_line_map(lm, tmp_path / "m.json")
    back = load_line_map(p)
    np.testing.assert_array_equal(back.segments, lm.segments)
    assert list(tmp_path.iterdir()) == [p]  # no temporary file left


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{"format": "loc2d.linemap/1", "segments": [[[0, 0], [1]]]}', r"segments\[0\]\[1\]"),
        ('{"format": "loc2d.linemap/1", "segments": [[[0, 0]]]}', r"segments\[0\]' must be two points"),
        ('{"format": "loc2d.linemap/1", "segments": [[[0, 0], [1, "a"]]]}', "not a finite number"),
        ('{"format": "loc2d.linemap/1", "segments": 3}', "must be a list"),
        ("{nope", "not valid JSON"),
    ],
)
def test_malformed_maps_name_the_field(tmp_path: Path, text: str, message: str) -> None:
    p = tmp_path / "bad.json"
    p.write_text(text)
    with pytest.raises(MapFormatError, match=message) as exc:
        load_line_map(p)
    assert "inhomogeneous" not in str(exc.value)
    assert str(p) in str(exc.value)


def test_missing_folder_and_binary(tmp_path: Path) -> None:
    with pytest.raises(MapFormatError, match="no such file"):
        load_line_map(tmp_path / "none.json")
    with pytest.raises(MapFormatError, match="is a folder"):
        load_line_map(tmp_path)
    b = tmp_path / "b.json"
    b.write_bytes(b"\xbe\xef\x00\xff")
    with pytest.raises(MapFormatError, match="not a text"):
        load_line_map(b)
