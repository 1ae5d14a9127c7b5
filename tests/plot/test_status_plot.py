"""The status figure draws each status in its colour."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")
Image = pytest.importorskip("PIL.Image")

from loc2d.maps.builtin import builtin_line_map  # noqa: E402
from loc2d.plot.logs import plot_status  # noqa: E402


def _has_colour(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 12) -> bool:
    return bool(np.any(np.all(np.abs(img[..., :3].astype(int) - np.array(rgb)) <= tol, axis=-1)))


def test_status_figure_shows_tracking_and_lost(tmp_path: Path) -> None:
    n = 400
    t = np.arange(n) * 0.1
    poses = np.stack([2 + 0.05 * np.arange(n), np.full(n, 6.5), np.zeros(n)], axis=-1)
    status = np.array(["tracking"] * 300 + ["lost"] * 100)
    prot = np.where(status == "tracking", 0.2, np.inf)
    out = plot_status(tmp_path / "status.png", t, poses, status, prot, line_map=builtin_line_map("office"))
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[0] > 300
    assert _has_colour(img, (0x2C, 0xA0, 0x2C))  # C2: tracking
    assert _has_colour(img, (0xD6, 0x27, 0x28))  # C3: lost
    assert not _has_colour(img, (0x94, 0x67, 0xBD), tol=3)  # C4: ambiguous never occurred
