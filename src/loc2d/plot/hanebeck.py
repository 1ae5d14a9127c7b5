"""Figures of the Hanebeck & Schmidt reproduction (Fig. 4 map and paths, errors, Fig. 2 fusion).

matplotlib is optional: it is imported inside each function (Agg backend); every function writes a
PNG and returns its path.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from loc2d._typing import ArrayLike, FloatArray
from loc2d.maps.landmarks import LandmarkMap
from loc2d.plot._mpl import pyplot as _pyplot
from loc2d.sets.ellipsoid import Ellipsoid
from loc2d.sets.strips import intersect_strip


def _ellipse_xy(center: ArrayLike, shape: ArrayLike, n: int = 100) -> FloatArray:
    c = np.asarray(center, dtype=np.float64)[:2]
    p = np.asarray(shape, dtype=np.float64)[:2, :2]
    w, v = np.linalg.eigh(p)
    t = np.linspace(0.0, 2.0 * np.pi, n)
    circ = np.stack([np.cos(t), np.sin(t)], axis=-1) * np.sqrt(np.maximum(w, 0.0))
    return np.asarray(c + circ @ v.T)


def plot_course(
    landmark_map: LandmarkMap,
    path: str | Path,
    *,
    true_xy: ArrayLike,
    set_membership_xy: ArrayLike,
    dead_reckoning_xy: ArrayLike | None = None,
    ekf_xy: ArrayLike | None = None,
    sets: Sequence[tuple[ArrayLike, ArrayLike]] = (),
    magnify: float = 20.0,
) -> Path:
    """Fig. 4: map (walls, landmarks), paths and a few bounding ellipses (xy projections, magnified)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 6))
    for w in landmark_map.walls:
        ax.plot(w[:, 0], w[:, 1], color="k", lw=2)
    lm = landmark_map.positions
    ax.plot(lm[:, 0], lm[:, 1], "s", color="C3", ms=5, label="landmarks")
    tr = np.asarray(true_xy)
    ax.plot(tr[:, 0], tr[:, 1], color="0.6", lw=3, alpha=0.6, label="true path")
    if dead_reckoning_xy is not None:
        dr = np.asarray(dead_reckoning_xy)
        ax.plot(dr[:, 0], dr[:, 1], color="C1", lw=0.8, label="dead reckoning only")
    if ekf_xy is not None:
        ek = np.asarray(ekf_xy)
        ax.plot(ek[:, 0], ek[:, 1], color="C2", lw=0.8, ls="--", label="EKF")
    sm = np.asarray(set_membership_xy)
    ax.plot(sm[:, 0], sm[:, 1], color="C0", lw=0.8, label="set-membership")
    for k, (c, p) in enumerate(sets):
        e = _ellipse_xy(c, np.asarray(p)[:2, :2] * magnify**2)
        ax.plot(e[:, 0], e[:, 1], color="C4", lw=1.0, label=f"bounding sets ×{magnify:g}" if k == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Office run: map, paths and bounding sets (Hanebeck & Schmidt Fig. 4)")
    ax.legend(loc="upper right", fontsize=8)
    out = Path(path)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def plot_errors(
    path: str | Path,
    *,
    t: ArrayLike,
    error: ArrayLike,
    bound: ArrayLike,
    ekf_error: ArrayLike | None = None,
    ekf_bound: ArrayLike | None = None,
) -> Path:
    """Errors x, y [cm] and ψ [deg] vs time with the set's half-widths (and the EKF's 3σ)."""
    plt = _pyplot()
    tt = np.asarray(t)
    e = np.asarray(error)
    b = np.asarray(bound)
    scale = (100.0, 100.0, 180.0 / np.pi)
    labels = ("x error [cm]", "y error [cm]", "heading error [deg]")
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for i, ax in enumerate(axes):
        ax.fill_between(
            tt, -b[:, i] * scale[i], b[:, i] * scale[i], color="C0", alpha=0.2, label="set half-width"
        )
        ax.plot(tt, e[:, i] * scale[i], color="C0", lw=0.6, label="set-membership")
        if ekf_error is not None:
            ax.plot(tt, np.asarray(ekf_error)[:, i] * scale[i], color="C2", lw=0.5, alpha=0.8, label="EKF")
        if ekf_bound is not None:
            eb = np.asarray(ekf_bound)[:, i] * scale[i]
            ax.plot(tt, eb, color="C2", lw=0.5, ls=":", label="EKF 3σ")
            ax.plot(tt, -eb, color="C2", lw=0.5, ls=":")
        # keep the tracker's band readable when another curve diverges (e.g. the EKF after a kidnapping)
        lim = 1.5 * max(float(np.percentile(np.abs(e[:, i]), 99.0)), float(np.percentile(b[:, i], 99.0)))
        if lim > 0 and np.isfinite(lim):
            ax.set_ylim(-lim * scale[i], lim * scale[i])
        ax.set_ylabel(labels[i])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=4)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Posture error and bounding set vs time")
    out = Path(path)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def plot_fusion_comparison(path: str | Path, *, offsets: Sequence[float] = (0.0, 0.5, 0.9, 1.25)) -> Path:
    """Fig. 2: bounds of ellipse ∩ strip by the common scheme (λ_OPT) and with consistency weighting.

    A unit-disc prediction and a strip of half-width 0.35 at increasing offsets (ever less consistent).
    """
    plt = _pyplot()
    disc = Ellipsoid([0.0, 0.0], np.eye(2))
    half = 0.35
    fig, axes = plt.subplots(2, len(offsets), figsize=(3.2 * len(offsets), 6.4), sharex=True, sharey=True)
    for j, off in enumerate(offsets):
        normal = np.array([1.0 / half, 0.0])
        b = off / half
        for i, weighting in enumerate(("none", "logistic")):
            ax = axes[i, j]
            ax.axvspan(off - half, off + half, color="C1", alpha=0.25, lw=0)
            d = _ellipse_xy(disc.center, disc.shape)
            ax.plot(d[:, 0], d[:, 1], color="k", lw=1.0)
            res = intersect_strip(disc, normal, b, weighting=weighting)
            if res:
                e = _ellipse_xy(res.center, res.shape)
                ax.plot(e[:, 0], e[:, 1], color="C0", lw=1.5)
                ax.set_title(f"CM={res.cm:.2f} λ={res.lam:.2f}", fontsize=9)
            else:
                ax.set_title("inconsistent", fontsize=9)
            ax.set_aspect("equal")
            ax.set_xlim(-1.6, 2.1)
            ax.set_ylim(-1.6, 1.6)
        axes[0, j].text(-1.5, 1.35, f"offset {off:g}", fontsize=8)
    axes[0, 0].set_ylabel("common scheme")
    axes[1, 0].set_ylabel("consistency weighting")
    fig.suptitle("Ellipsoid ∩ strip bounds (Hanebeck & Schmidt Fig. 2)")
    out = Path(path)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
