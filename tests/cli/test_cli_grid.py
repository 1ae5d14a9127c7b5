"""``loc2d map from-grid | to-grid | grid-from-log`` and ``--map map.yaml`` in localize."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from loc2d.cli import main
from loc2d.io.linemaps import load_line_map, save_line_map
from loc2d.io.occupancy import read_occupancy_grid
from loc2d.io.tum import read_tum
from loc2d.maps.linemap import LineMap

HEAD = "intel/intel-corrected-head.log.gz"


@pytest.fixture(scope="module")
def slam_grid(test_data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("grid")
    out = d / "head.yaml"
    rc = main(["map", "grid-from-log", "--log", str(test_data_dir / HEAD), "--resolution", "0.05",
               "--out", str(out), "--json", str(d / "g.json"), "--no-progress"])  # fmt: skip
    assert rc == 0
    return out


def test_grid_from_log_writes_a_map_server_grid(slam_grid: Path) -> None:
    summary = json.loads((slam_grid.parent / "g.json").read_text())
    assert summary["scans"] == 16
    assert (slam_grid.parent / "head.pgm").exists()
    g = read_occupancy_grid(slam_grid)
    assert g.shape == tuple(summary["shape"])
    counts = {v: int(np.count_nonzero(g.cells == v)) for v in (-1, 0, 100)}
    assert counts[-1] == summary["unknown_cells"] > 0
    assert counts[0] == summary["free_cells"] > counts[100] == summary["occupied_cells"] > 100


def test_from_grid_and_localize_on_the_yaml(
    slam_grid: Path, test_data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "lines.json"
    rc = main(["map", "from-grid", str(slam_grid), "--out", str(out), "--png", str(tmp_path / "l.png"),
               "--json", str(tmp_path / "s.json")])  # fmt: skip
    assert rc == 0
    lm = load_line_map(out)
    assert len(lm) >= 5
    assert lm.meta["source"] == str(slam_grid)
    assert json.loads((tmp_path / "s.json").read_text())["segments"] == len(lm)
    assert (tmp_path / "l.png").stat().st_size > 10_000
    capsys.readouterr()
    # the YAML itself is accepted as --map: the same lines, the same run
    for name, mp in (("yaml", slam_grid), ("json", out)):
        rc = main(["localize", "--log", str(test_data_dir / HEAD), "--map", str(mp),
                   "--out", str(tmp_path / name), "--no-progress"])  # fmt: skip
        assert rc == 0
    ty, py = read_tum(tmp_path / "yaml" / "trajectory.tum")
    tj, pj = read_tum(tmp_path / "json" / "trajectory.tum")
    np.testing.assert_array_equal(ty, tj)
    np.testing.assert_allclose(py, pj, atol=1e-9)


def test_to_grid_then_from_grid_recovers_the_walls(tmp_path: Path) -> None:
    segs = np.array([[[0.013, 0.021], [4.013, 0.121]], [[4.013, 0.121], [3.94, 3.121]],
                     [[3.94, 3.121], [-0.087, 3.021]]])  # fmt: skip
    src = tmp_path / "room.json"
    save_line_map(LineMap.from_segments(segs, name="room"), src)
    y = tmp_path / "room.yaml"
    assert main(["map", "to-grid", str(src), "--resolution", "0.05", "--out", str(y),
                 "--json", str(tmp_path / "t.json")]) == 0  # fmt: skip
    assert (tmp_path / "room.pgm").read_bytes().startswith(b"P5")
    assert json.loads((tmp_path / "t.json").read_text())["resolution_m"] == 0.05
    back = tmp_path / "back.json"
    assert main(["map", "from-grid", str(y), "--out", str(back)]) == 0
    found = load_line_map(back)
    assert 3 <= len(found) <= 5
    assert abs(found.lengths.sum() - LineMap.from_segments(segs).lengths.sum()) < 0.3
    for s in segs:
        mid = s.mean(axis=0)
        d = min(float(np.min(np.hypot(*(np.linspace(f[0], f[1], 400) - mid).T))) for f in found.segments)
        assert d < 0.05


def test_bad_grid_input_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    y = tmp_path / "bad.yaml"
    y.write_text("image: bad.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\nfree_thresh: 0.2\n")
    assert main(["map", "from-grid", str(y), "--out", str(tmp_path / "o.json")]) == 1
    err = capsys.readouterr().err.strip()
    assert "bad.yaml" in err
    assert "'occupied_thresh'" in err
    assert len(err.splitlines()) == 1
    assert main(["map", "to-grid", str(y), "--resolution", "0.05", "--out", str(tmp_path / "o.png")]) == 1
    assert "--out must name a .yaml" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["map", "to-grid", str(y), "--resolution", "-1", "--out", str(tmp_path / "o.yaml")])
