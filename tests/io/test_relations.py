"""The ``.relations`` reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from loc2d.io.relations import read_relations


def test_read_fixture(test_data_dir: Path) -> None:
    rel = read_relations(test_data_dir / "intel" / "intel-head.relations")
    assert len(rel) == 60
    # first line: 976052905.167303 976052911.885496 -0.056990 -0.128430 0 0 0 -1.682210
    assert rel.t1[0] == pytest.approx(976052905.167303)
    np.testing.assert_allclose(rel.delta[0], [-0.05699, -0.12843, -1.68221])


def test_full_relations_file(datasets_dir: Path) -> None:
    rel = read_relations(datasets_dir / "intel_lab" / "intel.relations")
    assert len(rel) == 2984  # dataset README
