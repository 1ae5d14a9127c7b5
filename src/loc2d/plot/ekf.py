"""Figures of a simulated line-EKF run (`loc2d.experiments.ekf_sim.EkfSimResult`).

matplotlib is imported inside the functions (Agg backend), never at module import. The figures take
any value with the fields they draw (`SimulatedRun`, a structural type), so this layer does not
import the experiments layer above it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np
from scipy import stats

from loc2d._files import atomic_path
from loc2d._typing import FloatArray
from loc2d.estimation.metrics import Consistency, pose_difference
from loc2d.maps.linemap import LineMap
from loc2d.plot._mpl import pyplot as _pyplot


class _Method(Protocol):
    @property
    def method(self) -> str: ...


class EstimatorPath(Protocol):
    """One estimator's output at the processed scans: means (S, 3), covariances (S, 3, 3), NEES (S,)."""

    @property
    def name(self) -> str: ...
    @property
    def means(self) -> FloatArray: ...
    @property
    def covs(self) -> FloatArray: ...
    @property
    def nees(self) -> FloatArray: ...
    @property
    def consistency(self) -> Consistency: ...


class SimulatedRun(Protocol):
    """What the figures draw: the map, stamps (S,), truth (S, 3), dead reckoning and EKF paths."""

    @property
    def line_map(self) -> LineMap: ...
    @property
    def stamps(self) -> FloatArray: ...
    @property
    def truth(self) -> FloatArray: ...
    @property
    def dead_reckoning(self) -> EstimatorPath: ...
    @property
    def ekf(self) -> EstimatorPath: ...
    @property
    def config(self) -> _Method: ...


def ellipse_points(center: FloatArray, cov: FloatArray, n_sigma: float = 3.0, n: int = 60) -> FloatArray:
    """Points (n, 2) of the ``n_sigma`` ellipse of a 2-D Gaussian (centre (2,), covariance (2, 2))."""
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    vals = np.maximum(vals, 0.0)
    t = np.linspace(0.0, 2.0 * np.pi, n)
    circle = np.stack([np.cos(t), np.sin(t)], axis=-1)
    return np.asarray(center + n_sigma * (circle * np.sqrt(vals)) @ vecs.T)


def plot_paths(
    result: SimulatedRun, path: str | Path, *, ellipse_every_s: float = 5.0, ekf_ellipse_scale: float = 100.0
) -> Path:
    """Map + true, dead-reckoned and EKF paths, with 3σ position ellipses every few seconds.

    The EKF's ellipses (millimetres) are drawn magnified by ``ekf_ellipse_scale`` (said in the legend).
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 5.6))
    for seg in result.line_map.segments:
        ax.plot(seg[:, 0], seg[:, 1], color="0.2", lw=1.2)
    t = result.stamps
    ax.plot(result.truth[:, 0], result.truth[:, 1], color="k", lw=1.0, ls="--", label="ground truth")
    dr = result.dead_reckoning.means
    ax.plot(dr[:, 0], dr[:, 1], color="tab:orange", lw=1.0, label="dead reckoning")
    ekf = result.ekf.means
    ax.plot(ekf[:, 0], ekf[:, 1], color="tab:blue", lw=1.0, label=f"EKF ({result.config.method})")
    if t.size:
        marks = np.searchsorted(t, np.arange(t[0], t[-1] + 1e-9, ellipse_every_s))
        marks = marks[marks < t.size]
        for name, track, color in (
            ("dr", result.dead_reckoning, "tab:orange"),
            ("ekf", result.ekf, "tab:blue"),
        ):
            for i, k in enumerate(marks):
                scale = ekf_ellipse_scale if name == "ekf" else 1.0
                e = ellipse_points(track.means[k, :2], track.covs[k, :2, :2] * scale**2)
                lab = None
                if i == 0:
                    lab = f"3σ (EKF, magnified ×{scale:g})" if name == "ekf" else "3σ (dead reckoning)"
                ax.plot(e[:, 0], e[:, 1], color=color, lw=0.7, alpha=0.8, label=lab)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{result.line_map.name}: paths and 3σ position ellipses")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    out = Path(path)
    try:
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return out


def plot_errors(result: SimulatedRun, path: str | Path) -> Path:
    """EKF error vs time (x, y [m], heading [deg]) with ±3σ bands."""
    plt = _pyplot()
    t = result.stamps
    err = pose_difference(result.ekf.means, result.truth)
    sig = np.sqrt(np.maximum(np.diagonal(result.ekf.covs, axis1=1, axis2=2), 0.0))
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    labels = ("x error [m]", "y error [m]", "heading error [deg]")
    scale = (1.0, 1.0, 180.0 / np.pi)
    for i, ax in enumerate(axes):
        ax.fill_between(
            t, -3 * sig[:, i] * scale[i], 3 * sig[:, i] * scale[i], color="tab:blue", alpha=0.2, label="±3σ"
        )
        ax.plot(t, err[:, i] * scale[i], color="tab:blue", lw=0.8, label="EKF error")
        ax.axhline(0.0, color="0.5", lw=0.5)
        ax.set_ylabel(labels[i])
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"EKF ({result.config.method}) error against ground truth")
    fig.tight_layout()
    out = Path(path)
    try:
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return out


def plot_nees(result: SimulatedRun, path: str | Path) -> Path:
    """NEES vs time (3 dof) with the per-step 95 % χ² band, the running mean and the band of the mean."""
    plt = _pyplot()
    t = result.stamps
    fig, ax = plt.subplots(figsize=(9, 4))
    for track, color in ((result.ekf, "tab:blue"), (result.dead_reckoning, "tab:orange")):
        ax.semilogy(
            t, np.maximum(track.nees, 1e-6), color=color, lw=0.6, alpha=0.8, label=f"NEES {track.name}"
        )
    lo, hi = stats.chi2.ppf([0.025, 0.975], 3)
    ax.axhspan(lo, hi, color="tab:green", alpha=0.15, label="95% χ²₃ band (one step)")
    c = result.ekf.consistency
    ax.axhline(c.nees_mean, color="tab:blue", ls="--", lw=1.0, label=f"EKF mean {c.nees_mean:.2f}")
    ax.axhspan(
        c.band[0],
        c.band[1],
        color="tab:blue",
        alpha=0.15,
        label=f"band of the mean (n_eff={c.n_independent})",
    )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("NEES")
    ax.set_title("normalised estimation error squared")
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    out = Path(path)
    try:
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return out
