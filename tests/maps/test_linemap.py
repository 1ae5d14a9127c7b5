"""Tests of loc2d.maps.linemap: LineMap construction, JSON round trip, errors naming file and field."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loc2d.errors import MapFormatError
from loc2d.geometry.lines import signed_distance
from loc2d.maps.linemap import MAP_FORMAT, LineMap

coord = st.floats(-100.0, 100.0, allow_nan=False)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(coord, coord, coord, coord), min_size=1, max_size=8))
def test_linemap_lines_pass_through_end_points_and_round_trip(
    tmp_path_factory: pytest.TempPathFactory, rows: list[tuple[float, float, float, float]]
) -> None:
    segs = np.array([[[a, b], [c, d]] for a, b, c, d in rows])
    lengths = np.hypot(segs[:, 1, 0] - segs[:, 0, 0], segs[:, 1, 1] - segs[:, 0, 1])
    segs = segs[lengths > 1e-3]
    if len(segs) == 0:
        return
    m = LineMap.from_segments(segs, name="h")
    assert np.all(m.r >= 0)
    for k in range(len(m)):
        d = signed_distance(m.segments[k], m.r[k], m.psi[k])
        np.testing.assert_allclose(d, 0.0, atol=1e-9 * (1 + np.abs(segs).max()))
    path = tmp_path_factory.mktemp("maps") / "m.json"
    m.save(path)
    back = LineMap.load(path)
    np.testing.assert_array_equal(back.segments, m.segments)
    np.testing.assert_array_equal(back.support, m.support)
    np.testing.assert_allclose(back.r, m.r)


def test_linemap_keeps_support_and_meta(tmp_path: Path) -> None:
    m = LineMap.from_segments(
        [[[0, 0], [1, 0]], [[1, 0], [1, 2]]], name="two", support=[3, 7], meta={"k": "v"}
    )
    m.save(tmp_path / "two.json")
    back = LineMap.load(tmp_path / "two.json")
    assert back.support.tolist() == [3, 7]
    assert back.meta == {"k": "v"}
    assert back.name == "two"
    assert back.lengths.tolist() == [1.0, 2.0]


def _write(tmp_path: Path, obj: object) -> Path:
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(obj))
    return p


@pytest.mark.parametrize(
    ("obj", "field"),
    [
        ({"format": "other/1", "segments": []}, "'format'"),
        ({"format": MAP_FORMAT, "segments": [["a", "b"]]}, "'segments'"),
        ({"format": MAP_FORMAT, "segments": [[0, 1, 2]]}, "'segments'"),
        ({"format": MAP_FORMAT, "segments": [[[0, 0], [1, 1]]], "support": [1, 2]}, "'support'"),
    ],
)
def test_linemap_bad_json_names_file_and_field(tmp_path: Path, obj: object, field: str) -> None:
    p = _write(tmp_path, obj)
    with pytest.raises(MapFormatError) as info:
        LineMap.load(p)
    msg = str(info.value)
    assert str(p) in msg
    assert field in msg
    assert "\n" not in msg


def test_linemap_bad_json_syntax_and_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "broken.json"
    p.write_text('{\n "format": \n')
    with pytest.raises(MapFormatError, match=r"broken\.json:\d+: not valid JSON"):
        LineMap.load(p)
    with pytest.raises(MapFormatError, match="cannot read"):
        LineMap.load(tmp_path / "absent.json")
    with pytest.raises(MapFormatError, match="JSON object"):
        LineMap.load(_write(tmp_path, [1, 2]))


def test_linemap_rejects_degenerate_segments(tmp_path: Path) -> None:
    p = _write(tmp_path, {"format": MAP_FORMAT, "segments": [[[0, 0], [1, 1]], [[2, 2], [2, 2]]]})
    with pytest.raises(MapFormatError, match="segment 1 has zero length") as info:
        LineMap.load(p)
    assert str(p) in str(info.value)
    with pytest.raises(MapFormatError, match="finite"):
        LineMap.from_segments([[[0, 0], [np.inf, 1]]])


def test_map_records_its_extraction_config(tmp_path: Path) -> None:
    from loc2d.features.config import ExtractionConfig
    from loc2d.features.segmentation import SegmentationConfig

    ext = ExtractionConfig(method="olsq", sigma_d=0.02, sigma_theta=1e-3, segmentation=SegmentationConfig())
    lm = LineMap.from_segments([[[0, 0], [1, 0]]], name="m", extraction=ext.to_dict())
    lm.save(tmp_path / "m.json")
    back = LineMap.load(tmp_path / "m.json")
    assert back.extraction is not None
    assert ExtractionConfig.from_dict(back.extraction) == ext
    # a map written before the extraction was recorded still loads
    data = json.loads((tmp_path / "m.json").read_text())
    del data["extraction"]
    (tmp_path / "old.json").write_text(json.dumps(data))
    assert LineMap.load(tmp_path / "old.json").extraction is None


def test_ragged_segments_name_the_field_not_numpy(tmp_path: Path) -> None:
    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"format": "loc2d.linemap/1", "segments": [[[0, 0], [1]]]}))
    with pytest.raises(MapFormatError, match="field 'segments'") as info:
        LineMap.load(p)
    assert "inhomogeneous" not in str(info.value)
