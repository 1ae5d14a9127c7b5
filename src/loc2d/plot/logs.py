"""Figures for real logs: a built line map over the scan points, trajectories, error curves.

matplotlib is optional: it is imported inside each function (Agg backend) and every function writes a
PNG (atomically) and returns its path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from loc2d._files import atomic_path
from loc2d._typing import ArrayLike
from loc2d.maps.linemap import LineMap
from loc2d.plot._mpl import pyplot as _pyplot


def _segments(ax: Any, line_map: LineMap, color: str = "C3", lw: float = 1.2) -> None:
    from matplotlib.collections import LineCollection

    if len(line_map):
        ax.add_collection(LineCollection(list(line_map.segments), colors=color, linewidths=lw, label="map"))


def plot_map(
    line_map: LineMap,
    path: str | Path,
    *,
    points: ArrayLike | None = None,
    poses: ArrayLike | None = None,
    title: str | None = None,
) -> Path:
    """The map's segments (red) over scan points ``(N, 2)`` (grey) and the poses ``(K, 3)`` (blue)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 9))
    if points is not None:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        ax.plot(pts[:, 0], pts[:, 1], ",", color="0.55", alpha=0.6)
    if poses is not None:
        ps = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        ax.plot(ps[:, 0], ps[:, 1], "-", color="C0", lw=0.6, label="poses")
    _segments(ax, line_map)
    ax.set_aspect("equal")
    ax.autoscale()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"{line_map.name}: {len(line_map)} segments")
    ax.legend(loc="upper right")
    p = Path(path)
    with atomic_path(p) as tmp:
        fig.savefig(tmp, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return p


#: Paths with more poses are drawn through every k-th pose (a 9-inch figure shows ~1,200 pixels; the
#: full path only costs memory in the renderer).
MAX_PLOTTED_POSES = 20_000


def _thin(poses: ArrayLike) -> np.ndarray:
    a = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    step = -(-a.shape[0] // MAX_PLOTTED_POSES)
    return a if step <= 1 else np.concatenate([a[::step], a[-1:]])


def plot_trajectories(
    path: str | Path,
    estimate: ArrayLike,
    *,
    reference: ArrayLike | None = None,
    odometry: ArrayLike | None = None,
    line_map: LineMap | None = None,
    landmarks: ArrayLike | None = None,
    title: str = "trajectory",
) -> Path:
    """Estimated path ``(K, 3)`` with optional reference, raw odometry, map and landmarks ``(M, 2)``
    (paths of more than `MAX_PLOTTED_POSES` poses drawn through every k-th pose and the last)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 9))
    if line_map is not None:
        _segments(ax, line_map, color="0.4", lw=0.8)
    if landmarks is not None:
        lm = np.asarray(landmarks, dtype=np.float64).reshape(-1, 2)
        ax.plot(lm[:, 0], lm[:, 1], "k^", ms=6, label="landmarks")
    if odometry is not None:
        od = _thin(odometry)
        ax.plot(od[:, 0], od[:, 1], "-", color="C7", lw=0.6, label="odometry")
    if reference is not None:
        ref = _thin(reference)
        ax.plot(ref[:, 0], ref[:, 1], ".", color="C2", ms=2, label="reference")
    est = _thin(estimate)
    ax.plot(est[:, 0], est[:, 1], "-", color="C0", lw=0.8, label="estimate")
    ax.set_aspect("equal")
    ax.autoscale()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="upper right")
    p = Path(path)
    with atomic_path(p) as tmp:
        fig.savefig(tmp, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return p


def plot_errors(
    path: str | Path,
    stamps: ArrayLike,
    position_error: ArrayLike,
    heading_error: ArrayLike,
    *,
    title: str = "errors",
) -> Path:
    """Position error [m] and |heading error| [deg] against time [s] (from the first stamp)."""
    plt = _pyplot()
    t = np.asarray(stamps, dtype=np.float64).reshape(-1)
    t = t - (t.min() if t.size else 0.0)
    fig, axes = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    axes[0].plot(t, np.asarray(position_error), ".", ms=2)
    axes[0].set_ylabel("position error [m]")
    axes[1].plot(t, np.degrees(np.abs(np.asarray(heading_error))), ".", ms=2, color="C1")
    axes[1].set_ylabel("|heading error| [deg]")
    axes[1].set_xlabel("time [s]")
    axes[0].set_title(title)
    p = Path(path)
    with atomic_path(p) as tmp:
        fig.savefig(tmp, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return p


#: Colour of each integrity status in the status figure.
STATUS_COLORS = {
    "initializing": "0.6",
    "tracking": "C2",
    "degraded": "C1",
    "lost": "C3",
    "ambiguous": "C4",
}


def plot_status(
    path: str | Path,
    stamps: ArrayLike,
    poses: ArrayLike,
    status: ArrayLike,
    protection: ArrayLike,
    *,
    line_map: LineMap | None = None,
    title: str = "integrity status",
) -> Path:
    """The path ``(N, 3)`` coloured by status (N,) over the map, and the protection radius [m] (N,)
    against time with the status below it (radii that are infinite, i.e. not ``tracking``, are not
    drawn)."""
    plt = _pyplot()
    t = np.asarray(stamps, dtype=np.float64).reshape(-1)
    t = t - (t.min() if t.size else 0.0)
    ps = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    st = np.asarray(status).astype(str).reshape(-1)
    prot = np.asarray(protection, dtype=np.float64).reshape(-1)
    fig = plt.figure(figsize=(14, 7))
    ax = fig.add_subplot(1, 2, 1)
    if line_map is not None:
        _segments(ax, line_map, color="0.4", lw=0.8)
    step = max(1, -(-ps.shape[0] // MAX_PLOTTED_POSES))
    for name, color in STATUS_COLORS.items():
        sel = np.flatnonzero(st == name)[::step]
        if sel.size:
            share = f"{np.mean(st == name):.1%}"
            ax.plot(ps[sel, 0], ps[sel, 1], ".", ms=2, color=color, label=f"{name} ({share})")
    ax.set_aspect("equal")
    ax.autoscale()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="upper right", markerscale=5)
    top = fig.add_subplot(2, 2, 2)
    fin = np.isfinite(prot)
    top.plot(t[fin], prot[fin], ".", ms=2, color="C0")
    top.set_ylabel("protection radius [m]")
    top.set_yscale("log")
    bottom = fig.add_subplot(2, 2, 4, sharex=top)
    names = list(STATUS_COLORS)
    level = np.array([names.index(s) if s in STATUS_COLORS else -1 for s in st])
    for i, color in enumerate(STATUS_COLORS.values()):
        sel = level == i
        bottom.plot(t[sel], level[sel], "|", ms=8, color=color)
    bottom.set_yticks(range(len(names)), names)
    bottom.set_xlabel("time [s]")
    p = Path(path)
    with atomic_path(p) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return p
