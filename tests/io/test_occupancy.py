"""ROS map_server grids: YAML rules, pixel interpretation (negate, thresholds, modes), PGM/PNG, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st
from PIL import Image

from loc2d.errors import MapFormatError
from loc2d.io.occupancy import (
    MapMode,
    MapYaml,
    pixels_to_cells,
    read_map_yaml,
    read_occupancy_grid,
    write_occupancy_grid,
)
from loc2d.maps.grid import OccupancyGrid

YAML = """image: {image}
resolution: 0.1
origin: [1.0, -2.0, 0.0]
negate: {negate}
occupied_thresh: 0.65
free_thresh: 0.196
{extra}"""


def _write(tmp: Path, pixels: np.ndarray, *, name: str = "m.pgm", negate: int = 0, extra: str = "") -> Path:
    mode = {2: "L", 3: "RGB"}[pixels.ndim] if pixels.ndim != 3 or pixels.shape[-1] != 4 else "RGBA"
    if pixels.ndim == 3 and pixels.shape[-1] == 2:
        mode = "LA"
    Image.fromarray(pixels.astype(np.uint8), mode=mode).save(tmp / name)
    y = tmp / "m.yaml"
    y.write_text(YAML.format(image=name, negate=negate, extra=extra))
    return y


def _meta(mode: str = "trinary", negate: bool = False, occ: float = 0.65, free: float = 0.196) -> MapYaml:
    return MapYaml(Path("m.yaml"), Path("m.pgm"), 0.1, (0.0, 0.0, 0.0), negate, occ, free, MapMode(mode))


def test_bottom_image_row_is_grid_row_zero_at_the_origin(tmp_path: Path) -> None:
    px = np.full((3, 4), 254)
    px[2, 0] = 0  # bottom-left pixel occupied
    px[0, 3] = 205  # top-right unknown
    g = read_occupancy_grid(_write(tmp_path, px))
    assert g.shape == (3, 4)
    assert g.cells[0, 0] == 100
    assert g.cells[2, 3] == -1
    assert np.count_nonzero(g.cells == 0) == 10
    np.testing.assert_allclose(g.origin, [1.0, -2.0, 0.0])
    assert g.resolution == 0.1
    assert g.world_to_cell(np.array([1.05, -1.95])) == (0, 0)


def test_trinary_thresholds_are_strict() -> None:
    meta = _meta()
    # p = (255 - x) / 255: x = 0 -> 1, 255 -> 0; 205 -> 0.196078 (not < 0.196: unknown)
    x = np.array([[0.0, 89.0, 90.0, 205.0, 206.0, 255.0]])
    p = (255 - x[0]) / 255
    cells = pixels_to_cells(x, None, meta)[0]
    expect = np.where(p > 0.65, 100, np.where(p < 0.196, 0, -1))
    np.testing.assert_array_equal(cells, expect)
    assert cells[0] == 100
    assert cells[3] == -1
    assert cells[4] == 0


def test_negate_reverses_black_and_white() -> None:
    x = np.array([[0.0, 255.0, 128.0]])
    plain = pixels_to_cells(x, None, _meta())[0]
    neg = pixels_to_cells(x, None, _meta(negate=True))[0]
    np.testing.assert_array_equal(plain, [100, 0, -1])
    np.testing.assert_array_equal(neg, [0, 100, -1])


def test_scale_mode_is_linear_between_thresholds_and_alpha_is_unknown() -> None:
    meta = _meta("scale", occ=0.8, free=0.2)
    x = 255.0 * (1.0 - np.array([[0.1, 0.2, 0.5, 0.8, 0.9]]))
    cells = pixels_to_cells(x, None, meta)[0]
    assert cells[0] == 0
    assert cells[-1] == 100
    assert cells[2] == int(99 * (0.5 - 0.2) / 0.6)
    assert 0 <= cells[1] <= cells[2] <= cells[3] <= 99
    alpha = np.array([[255.0, 255.0, 128.0, 255.0, 0.0]])
    with_alpha = pixels_to_cells(x, alpha, meta)[0]
    np.testing.assert_array_equal(with_alpha[[2, 4]], [-1, -1])
    np.testing.assert_array_equal(with_alpha[[0, 1, 3]], cells[[0, 1, 3]])


def test_raw_mode_takes_values_and_rejects_the_rest(tmp_path: Path) -> None:
    x = np.array([[0.0, 42.0, 100.0, 255.0]])
    np.testing.assert_array_equal(pixels_to_cells(x, None, _meta("raw"))[0], [0, 42, 100, -1])
    with pytest.raises(MapFormatError, match=r"raw.*value 150"):
        pixels_to_cells(np.array([[150.0]]), None, _meta("raw"))
    y = _write(tmp_path, np.array([[0, 255], [100, 7]]), extra="mode: raw\n")
    g = read_occupancy_grid(y)
    np.testing.assert_array_equal(g.cells, [[100, 7], [0, -1]])


def test_png_rgb_and_la_images_average_colour_channels(tmp_path: Path) -> None:
    rgb = np.zeros((2, 2, 3))
    rgb[0, 0] = (254, 254, 254)
    rgb[0, 1] = (255, 0, 0)  # average 85 -> p = 0.667 > 0.65: occupied
    rgb[1] = (205, 205, 205)
    g = read_occupancy_grid(_write(tmp_path, rgb, name="m.png"))
    np.testing.assert_array_equal(g.cells, [[-1, -1], [0, 100]])
    la = np.zeros((1, 2, 2))
    la[0, 0] = (0, 255)
    la[0, 1] = (254, 10)  # alpha ignored outside scale mode
    g2 = read_occupancy_grid(_write(tmp_path, la, name="la.png"))
    np.testing.assert_array_equal(g2.cells, [[100, 0]])


def test_image_path_relative_to_the_yaml_folder_or_absolute(tmp_path: Path) -> None:
    sub = tmp_path / "maps"
    sub.mkdir()
    Image.fromarray(np.zeros((2, 2), np.uint8)).save(sub / "a.pgm")
    (sub / "rel.yaml").write_text(YAML.format(image="a.pgm", negate=0, extra=""))
    (tmp_path / "abs.yaml").write_text(YAML.format(image=str(sub / "a.pgm"), negate=0, extra=""))
    assert read_map_yaml(sub / "rel.yaml").image == sub / "a.pgm"
    assert read_map_yaml(tmp_path / "abs.yaml").image == sub / "a.pgm"
    assert read_map_yaml(sub / "rel.yaml").mode is MapMode.TRINARY
    assert np.all(read_occupancy_grid(tmp_path / "abs.yaml").cells == 100)


GOOD = {
    "image": "m.pgm",
    "resolution": 0.1,
    "origin": [0, 0, 0],
    "negate": 0,
    "occupied_thresh": 0.65,
    "free_thresh": 0.2,
}
DROP = object()


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("image", DROP, "missing key 'image'"),
        ("resolution", DROP, "missing key 'resolution'"),
        ("origin", DROP, "missing key 'origin'"),
        ("negate", DROP, "missing key 'negate'"),
        ("occupied_thresh", DROP, "missing key 'occupied_thresh'"),
        ("free_thresh", DROP, "missing key 'free_thresh'"),
        ("image", 3, "key 'image'"),
        ("resolution", -1, "key 'resolution'"),
        ("resolution", "x", "key 'resolution'"),
        ("resolution", True, "key 'resolution'"),
        ("origin", [0, 0], "key 'origin'"),
        ("origin", [0, "a", 0], "key 'origin'"),
        ("negate", 2, "key 'negate'"),
        ("occupied_thresh", 1.5, "key 'occupied_thresh'"),
        ("free_thresh", 0.9, "key 'free_thresh'"),
        ("mode", "fancy", "key 'mode'"),
    ],
)
def test_bad_yaml_names_file_and_key(tmp_path: Path, key: str, value: object, match: str) -> None:
    doc = dict(GOOD)
    if value is DROP:
        del doc[key]
    else:
        doc[key] = value
    y = tmp_path / "bad.yaml"
    y.write_text(yaml.safe_dump(doc))
    with pytest.raises(MapFormatError, match=match) as err:
        read_map_yaml(y)
    assert "bad.yaml" in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("text", "match"), [("- just\n- a list\n", "mapping"), ("image: [unclosed\n", "YAML")]
)
def test_not_a_yaml_mapping(tmp_path: Path, text: str, match: str) -> None:
    y = tmp_path / "bad.yaml"
    y.write_text(text)
    with pytest.raises(MapFormatError, match=match):
        read_map_yaml(y)


def test_missing_unreadable_or_wrong_image(tmp_path: Path) -> None:
    y = tmp_path / "m.yaml"
    y.write_text(YAML.format(image="nothere.pgm", negate=0, extra=""))
    with pytest.raises(MapFormatError, match=r"m.yaml: key 'image'.*no such image"):
        read_occupancy_grid(y)
    (tmp_path / "junk.pgm").write_bytes(b"not an image at all")
    y.write_text(YAML.format(image="junk.pgm", negate=0, extra=""))
    with pytest.raises(MapFormatError, match=r"key 'image'.*cannot read"):
        read_occupancy_grid(y)
    (tmp_path / "deep.pgm").write_bytes(b"P5\n2 2\n65535\n" + bytes(8))  # a 16-bit PGM
    y.write_text(YAML.format(image="deep.pgm", negate=0, extra=""))
    with pytest.raises(MapFormatError, match="8-bit"):
        read_occupancy_grid(y)
    with pytest.raises(MapFormatError, match="no such file"):
        read_occupancy_grid(tmp_path / "absent.yaml")
    with pytest.raises(MapFormatError, match="folder"):
        read_occupancy_grid(tmp_path)


@given(st.lists(st.lists(st.sampled_from([-1, 0, 100]), min_size=1, max_size=6), min_size=1, max_size=6))
def test_write_read_round_trip_is_exact(
    tmp_path_factory: pytest.TempPathFactory, rows: list[list[int]]
) -> None:
    width = min(len(r) for r in rows)
    cells = np.array([r[:width] for r in rows])
    g = OccupancyGrid.create(cells, 0.05, (-3.25, 7.5, 0.1))
    d = tmp_path_factory.mktemp("rt")
    for image in (None, "g.png"):
        y, img = write_occupancy_grid(g, d / "g.yaml", image=image)
        assert img.exists()
        assert img.parent == y.parent
        back = read_occupancy_grid(y)
        np.testing.assert_array_equal(back.cells, g.cells)
        np.testing.assert_allclose(back.origin, g.origin)
        assert back.resolution == g.resolution


def test_written_pgm_uses_map_saver_values(tmp_path: Path) -> None:
    g = OccupancyGrid.create([[100, 0], [-1, 50]], 0.1)
    _, img = write_occupancy_grid(g, tmp_path / "s.yaml")
    assert img.name == "s.pgm"
    assert img.read_bytes().startswith(b"P5")
    px = np.asarray(Image.open(img))
    np.testing.assert_array_equal(px, [[205, 205], [0, 254]])  # top row = grid row 1; 50 % -> unknown
    with pytest.raises(MapFormatError, match=r"\.pgm or \.png"):
        write_occupancy_grid(g, tmp_path / "s.yaml", image="s.bmp")
