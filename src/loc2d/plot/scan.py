"""Figures of one laser scan: points, extracted segments and their 3σ bands.

matplotlib is optional: it is imported inside the functions (Agg backend), never at module import.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from loc2d._files import atomic_path
from loc2d._typing import ArrayLike, FloatArray
from loc2d.features.extract import ExtractedLines
from loc2d.geometry.poses import transform_points
from loc2d.plot._mpl import pyplot as _pyplot


def band_polygon(
    r: float, psi: float, cov: ArrayLike, endpoints: ArrayLike, *, n_sigma: float = 3.0, n: int = 24
) -> FloatArray:
    """Outline of the ``n_sigma`` band of a fitted line ``(r, ψ)`` with covariance ``cov`` (2, 2)
    over the stretch between its ``endpoints`` (2, 2), sensor frame.

    At position t along the line (t = 0 at the foot of the normal) the line's normal offset is
    ``Δr − t Δψ`` to first order, so its standard deviation is ``sqrt(σr² − 2 t σrψ + t² σψ²)``.
    Returns the polygon ``(2 n, 2)``: the upper edge then the lower edge reversed.
    """
    c = np.asarray(cov, dtype=np.float64)
    e = np.asarray(endpoints, dtype=np.float64)
    normal = np.array([np.cos(psi), np.sin(psi)])
    direction = np.array([-np.sin(psi), np.cos(psi)])
    t_ends = e @ direction
    t = np.linspace(t_ends[0], t_ends[1], n)
    var = c[0, 0] - 2.0 * t * c[0, 1] + t * t * c[1, 1]
    half = n_sigma * np.sqrt(np.maximum(var, 0.0))
    centre = r * normal[None, :] + t[:, None] * direction[None, :]
    upper = centre + half[:, None] * normal[None, :]
    lower = centre - half[:, None] * normal[None, :]
    return np.concatenate([upper, lower[::-1]])


def _draw_lines(
    ax: Any, cmap: Any, lines: ExtractedLines, to_plot: Callable[[FloatArray], FloatArray],
    n_sigma: float, band_scale: float,
) -> None:  # fmt: skip
    """Each segment with its band (numbered), and the band's legend entry."""
    fits = lines.fits
    for k in range(len(lines)):
        color = cmap(k % 10)
        cov = np.asarray(fits.cov[k]) * band_scale**2
        band = band_polygon(float(fits.r[k]), float(fits.psi[k]), cov, lines.endpoints[k], n_sigma=n_sigma)
        poly = to_plot(band)
        ax.fill(poly[:, 0], poly[:, 1], color=color, alpha=0.3, lw=0, zorder=2)
        e = to_plot(np.asarray(lines.endpoints[k]))
        ax.plot(e[:, 0], e[:, 1], color=color, lw=2.2, zorder=4)
        ax.annotate(str(k), e.mean(axis=0), color=color, fontsize=9, zorder=6)
    label = f"{n_sigma:g}σ band" + (f" (×{band_scale:g})" if band_scale != 1 else "")
    ax.fill([], [], color="0.5", alpha=0.3, label=label)


def plot_scan(
    path: str | Path,
    ranges: ArrayLike,
    angles: ArrayLike,
    lines: ExtractedLines | None = None,
    *,
    pose_sensor_in_world: ArrayLike | None = None,
    map_segments: ArrayLike | None = None,
    title: str = "",
    n_sigma: float = 3.0,
    band_scale: float = 1.0,
) -> Path:
    """Write a PNG of a scan, its extracted segments and their ``n_sigma`` bands.

    Parameters
    ----------
    path : str or Path
        Output PNG.
    ranges, angles : array_like, shape (n,)
        The scan (sensor frame); non-finite ranges are not drawn.
    lines : ExtractedLines, optional
        Output of `loc2d.features.extract.extract_lines` on this scan.
    pose_sensor_in_world : array_like (3,), optional
        Draw in the world frame (with ``map_segments``) instead of the sensor frame.
    map_segments : array_like (M, 2, 2), optional
        Map walls (world frame) drawn in grey; needs ``pose_sensor_in_world``.
    band_scale : float
        Widen the bands by this factor for visibility (noted in the legend when ≠ 1).
    """
    plt = _pyplot()
    r = np.asarray(ranges, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    ok = np.isfinite(r) & np.isfinite(a)
    pts = np.stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])], axis=-1)
    pose = None if pose_sensor_in_world is None else np.asarray(pose_sensor_in_world, dtype=np.float64)

    def to_plot(p: FloatArray) -> FloatArray:
        return p if pose is None else transform_points(pose, p)

    fig, ax = plt.subplots(figsize=(9, 7))
    try:
        if map_segments is not None and pose is not None:
            for seg in np.asarray(map_segments, dtype=np.float64):
                ax.plot(seg[:, 0], seg[:, 1], color="0.7", lw=1.5, zorder=1)
        if len(pts):
            q = to_plot(pts)
            ax.scatter(q[:, 0], q[:, 1], s=3, color="k", zorder=3, label="scan points")
        origin = to_plot(np.zeros((1, 2)))[0]
        ax.plot(origin[0], origin[1], marker="^", color="tab:red", ms=9, zorder=5, label="sensor")
        if lines is not None and len(lines):
            _draw_lines(ax, plt.get_cmap("tab10"), lines, to_plot, n_sigma, band_scale)
        if len(pts):  # frame the scan (and the sensor) with a margin
            q = np.concatenate([to_plot(pts), origin[None, :]])
            lo, hi = q.min(axis=0) - 1.0, q.max(axis=0) + 1.0
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(title)
        ax.grid(True, lw=0.3)
        ax.legend(loc="upper right", fontsize=8)
        out = Path(path)
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=120, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out
