"""Landmark groups (`loc2d.maps.landmark_groups`)."""

from __future__ import annotations

import numpy as np
import pytest

from loc2d.errors import InputError
from loc2d.maps.landmark_groups import cluster_landmarks


def test_cluster_landmarks_groups_close_ones() -> None:
    pos = np.array([[0.0, 0.0], [0.2, 0.0], [5.0, 5.0], [5.0, 5.25], [9.0, 0.0]])
    g = cluster_landmarks(pos, 0.3)
    assert g.member.tolist() == [0, 0, 1, 1, 2]
    np.testing.assert_allclose(g.centroids, [[0.1, 0.0], [5.0, 5.125], [9.0, 0.0]])
    np.testing.assert_allclose(g.radii, [0.1, 0.125, 0.0])
    g0 = cluster_landmarks(pos, 0.0)
    assert np.all(g0.radii == 0.0)
    assert g0.member.tolist() == [0, 1, 2, 3, 4]
    np.testing.assert_allclose(g0.centroids, pos)


def test_mrclam_map_has_six_groups(datasets_dir: object) -> None:
    from pathlib import Path

    from loc2d.io.mrclam import load_dataset

    lm = load_dataset(Path(str(datasets_dir)) / "mrclam_dataset7").landmarks.positions
    g = cluster_landmarks(lm, 0.3)
    assert g.centroids.shape == (6, 2)
    assert np.all(g.radii < 0.3)


def test_bad_input_is_rejected() -> None:
    with pytest.raises(InputError, match="radius"):
        cluster_landmarks(np.zeros((2, 2)), -1.0)
    with pytest.raises(InputError, match="positions"):
        cluster_landmarks(np.zeros((2, 3)), 0.3)
