"""Registering each scan of a dense reference to the map: the reference's heading where odometry fails.

`loc2d.experiments.global_reference.dense_reference` moves the nearest corrected pose to every scan by
the raw odometry. On the Intel bag the odometry at a scan is interpolated at the scan's stamp, and the
stamps come in bursts (scans delivered 1 ms apart after a gap), so in turns the odometry at a scan can
be several degrees from the pose the scan was taken at: against the map, the best heading of a scan
0.5 s or more from its corrected pose is a median 1.5° and a p99 12° away from the dense reference's
(at the corrected poses themselves: 0.5° and 4.8°). Judged against such a reference, a right pose in a
turn counts as a wrong lock.

`register_scan` moves a pose to where the scan's beam end points lie best on the map's walls: it
maximises ``Σ_i exp(−d_i² / 2σ²)`` (``d_i`` the distance of end point i to the nearest wall, read from
a distance transform of the map rendered at ``resolution``: the likelihood field of
`loc2d.estimation.mcl`) by a coarse-to-fine search on three joint grids of heading and position —
±``max_turn_deg`` in 2° steps × ±``max_shift_m`` (h) in h/2 steps, then ±2° in 0.5° × ±0.3 h in
0.1 h, then ±0.5° in 0.125° × ±2 cm in 1 cm — with σ = ``sigma_coarse``, their mean, and
``sigma``. The result is kept only where the scan fits (``min_fit`` of its end points within
``fit_within`` of a wall at the registered pose) and the optimum lies inside the coarse search box
(otherwise the right pose may be beyond it); elsewhere the scan has no reference. The registration
uses the scan's beams and the map only, not the line features of the line EKF, so it is an
independent estimate in the same map frame (map errors are shared, as for any map-frame reference).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from loc2d._typing import BoolArray, FloatArray
from loc2d.errors import InputError
from loc2d.estimation.mcl import LikelihoodField
from loc2d.estimation.mcl_config import LikelihoodFieldConfig
from loc2d.experiments._global_reference_fit_kernel import fit_scores
from loc2d.experiments.global_reference import DenseReference
from loc2d.geometry.angles import wrap_angle
from loc2d.io.records import LaserRecord
from loc2d.maps.linemap import LineMap

__all__ = ["RegisteredReference", "RegistrationConfig", "register_reference", "register_scan", "wall_field"]


@dataclass(frozen=True)
class RegistrationConfig:
    """How each reference scan is registered to the map (see the module docstring).

    Attributes
    ----------
    resolution : cell size [m] of the distance transform (0.02)
    sigma_coarse, sigma : the score's kernel width [m] in the coarse and the fine stages (0.1, 0.04)
    max_turn_deg, max_shift_m : the coarse search box around the dense reference (±20°, ±0.25 m)
    max_range : beams at or beyond this range [m] are not used (20)
    beam_step : every k-th beam is used (2)
    fit_within, min_fit : a registered scan needs ``min_fit`` of its end points within ``fit_within``
        [m] of a wall (0.1 m, 0.5)
    min_beams : scans with fewer usable beams get no reference (20)
    """

    resolution: float = 0.02
    sigma_coarse: float = 0.1
    sigma: float = 0.04
    max_turn_deg: float = 20.0
    max_shift_m: float = 0.25
    max_range: float = 20.0
    beam_step: int = 2
    fit_within: float = 0.1
    min_fit: float = 0.5
    min_beams: int = 20

    def __post_init__(self) -> None:
        for key in ("resolution", "sigma_coarse", "sigma", "max_turn_deg", "max_shift_m", "max_range",
                    "fit_within"):  # fmt: skip
            v = float(getattr(self, key))
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"reference registration: {key} must be positive, got {v}")
        if not 0.0 <= self.min_fit <= 1.0:
            raise InputError(f"reference registration: min_fit must be in [0, 1], got {self.min_fit}")
        if self.beam_step < 1 or self.min_beams < 1:
            raise InputError("reference registration: beam_step and min_beams must be ≥ 1")


def wall_field(line_map: LineMap, config: RegistrationConfig | None = None) -> LikelihoodField:
    """The distance transform of ``line_map`` rendered at ``config.resolution``."""
    cfg = config or RegistrationConfig()
    lf = LikelihoodFieldConfig(resolution=cfg.resolution, max_dist=max(1.0, 4 * cfg.sigma_coarse))
    return LikelihoodField.from_line_map(line_map, lf)


def _ends(ranges: FloatArray, angles: FloatArray, cfg: RegistrationConfig) -> FloatArray:
    z = np.asarray(ranges, dtype=np.float64).reshape(-1)[:: cfg.beam_step]
    a = np.asarray(angles, dtype=np.float64).reshape(-1)[:: cfg.beam_step]
    ok = np.isfinite(z) & (z > 0) & (z < cfg.max_range)
    return np.stack([z[ok] * np.cos(a[ok]), z[ok] * np.sin(a[ok])], axis=-1)


def _distances(field: LikelihoodField, ends: FloatArray, poses: FloatArray) -> FloatArray:
    """Distances (P, K) of the end points (K, 2) seen from the sensor poses (P, 3) to the walls."""
    c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    x = poses[:, 0:1] + c * ends[:, 0] - s * ends[:, 1]
    y = poses[:, 1:2] + s * ends[:, 0] + c * ends[:, 1]
    return np.asarray(field.distance_at(np.stack([x, y], axis=-1)))


def _best(field: LikelihoodField, ends: FloatArray, poses: FloatArray, sigma: float) -> int:
    d = field.distances
    scores = fit_scores(np.ascontiguousarray(poses), np.ascontiguousarray(ends), d, field.origin,
                        field.resolution, field.max_dist, sigma)  # fmt: skip
    return int(np.argmax(scores))


def _grid(center: FloatArray, half_xy: float, step_xy: float, half_th: float, step_th: float) -> FloatArray:
    xy = np.arange(-half_xy, half_xy + 0.5 * step_xy, step_xy) if half_xy > 0 else np.zeros(1)
    th = np.arange(-half_th, half_th + 0.5 * step_th, step_th) if half_th > 0 else np.zeros(1)
    gx, gy, gt = np.meshgrid(xy, xy, th, indexing="ij")
    return np.asarray(center + np.stack([gx.ravel(), gy.ravel(), gt.ravel()], axis=-1))


def register_scan(
    field: LikelihoodField, ranges: FloatArray, angles: FloatArray, pose: FloatArray,
    config: RegistrationConfig | None = None, mounting_pose: FloatArray | None = None,
) -> tuple[FloatArray, float, bool]:  # fmt: skip
    """The robot pose (3,) near ``pose`` (3,) at which the scan (ranges, angles (n,)) fits the map
    best, the share of its end points within ``fit_within`` of a wall there, and whether it is
    kept (enough beams, the fit, the optimum inside the coarse box)."""
    cfg = config or RegistrationConfig()
    p0 = np.asarray(pose, dtype=np.float64).reshape(3)
    ends = _ends(ranges, angles, cfg)
    if ends.shape[0] < cfg.min_beams:
        return p0.copy(), 0.0, False
    if mounting_pose is not None:  # end points in the robot frame
        m = np.asarray(mounting_pose, dtype=np.float64).reshape(3)
        c, s = math.cos(m[2]), math.sin(m[2])
        ends = np.stack([m[0] + c * ends[:, 0] - s * ends[:, 1], m[1] + s * ends[:, 0] + c * ends[:, 1]], -1)
    turn = math.radians(cfg.max_turn_deg)
    deg = math.radians(1.0)
    h = cfg.max_shift_m
    stages = (  # (half xy, step xy, half θ, step θ, σ): joint grids, coarse to fine
        (h, 0.5 * h, turn, 2.0 * deg, cfg.sigma_coarse),
        (0.3 * h, 0.1 * h, 2.0 * deg, 0.5 * deg, 0.5 * (cfg.sigma_coarse + cfg.sigma)),
        (0.02, 0.01, 0.5 * deg, 0.125 * deg, cfg.sigma),
    )
    p = p0.copy()
    for hxy, sxy, hth, sth, sig in stages:
        cand = _grid(p, hxy, sxy, hth, sth)
        p = cand[_best(field, ends, cand, sig)]
    off = p - p0
    inside = abs(float(off[2])) < turn - deg and max(abs(float(off[0])), abs(float(off[1]))) < h - 0.05 * h
    p[2] = float(wrap_angle(p[2]))
    fit = float(np.mean(_distances(field, ends, p[None])[0] <= cfg.fit_within))
    return p, fit, bool(inside and fit >= cfg.min_fit)


@dataclass(frozen=True, eq=False)
class RegisteredReference:
    """The registered reference and, per scan (N,), the fit and the correction applied to the dense
    reference: position [m] and heading [rad] (NaN where the dense reference had no pose)."""

    reference: DenseReference
    fit: FloatArray
    shift_m: FloatArray
    turn_rad: FloatArray
    kept: BoolArray


def register_reference(
    reference: DenseReference, records: Sequence[LaserRecord], line_map: LineMap,
    config: RegistrationConfig | None = None, *, mounting_pose: FloatArray | None = None,
) -> RegisteredReference:  # fmt: skip
    """Register every scan of ``records`` (one per reference stamp, in the same order) that has a
    dense reference pose; scans that do not register lose their reference."""
    cfg = config or RegistrationConfig()
    n = len(records)
    if reference.poses.shape != (n, 3):
        got = reference.poses.shape[0]
        raise InputError(f"reference registration: {n} records for {got} reference poses")
    field = wall_field(line_map, cfg)
    poses = reference.poses.copy()
    fit = np.zeros(n)
    shift = np.full(n, np.nan)
    turn = np.full(n, np.nan)
    kept = np.zeros(n, dtype=bool)
    for k in np.flatnonzero(reference.valid):
        rec = records[int(k)]
        p, f, ok = register_scan(field, rec.ranges_inf(), rec.angles, reference.poses[k], cfg, mounting_pose)
        fit[k], kept[k] = f, ok
        shift[k] = float(np.hypot(*(p[:2] - reference.poses[k, :2])))
        turn[k] = float(wrap_angle(p[2] - reference.poses[k, 2]))
        poses[k] = p
    valid = reference.valid & kept
    ref = DenseReference(reference.stamps, poses, valid, np.where(valid, reference.gap, np.inf))
    return RegisteredReference(ref, fit, shift, turn, kept)
