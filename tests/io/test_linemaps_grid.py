"""`load_line_map` reads a map_server grid (``.yaml``/``.yml``) by extracting its wall lines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from loc2d.errors import MapFormatError
from loc2d.features.grid_lines import extract_grid_lines
from loc2d.io.linemaps import load_line_map
from loc2d.io.occupancy import write_occupancy_grid
from loc2d.maps.grid import render_line_map
from loc2d.maps.linemap import LineMap


@pytest.mark.parametrize("suffix", [".yaml", ".yml", ".YAML"])
def test_a_grid_yaml_loads_as_its_wall_lines(tmp_path: Path, suffix: str) -> None:
    lm = LineMap.from_segments([[[0.01, 0.02], [3.01, 0.32]], [[3.01, 0.32], [2.71, 2.02]]])
    grid = render_line_map(lm, 0.05)
    y, _ = write_occupancy_grid(grid, tmp_path / f"walls{suffix}")
    loaded = load_line_map(y)
    direct = extract_grid_lines(grid).line_map
    np.testing.assert_allclose(loaded.segments, direct.segments)
    np.testing.assert_array_equal(loaded.support, direct.support)
    assert loaded.name == "walls"
    assert loaded.meta["source"] == str(y)
    assert loaded.meta["resolution"] == 0.05


def test_a_grid_yaml_with_a_missing_image_names_it(tmp_path: Path) -> None:
    y = tmp_path / "m.yaml"
    y.write_text("image: gone.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
                 "occupied_thresh: 0.65\nfree_thresh: 0.196\n")  # fmt: skip
    with pytest.raises(MapFormatError, match=r"m.yaml: key 'image' .*gone.pgm.*no such image"):
        load_line_map(y)
