"""A warehouse-scale landmark world: identical reflectors along rack aisles, racks as walls.

Layout (all from `WarehouseConfig`): ``n_aisles`` aisles run along x, each ``aisle_width`` wide,
separated by rack blocks ``rack_depth`` deep; every rack row is cut into blocks of ``block_length``
by cross aisles ``cross_aisle`` wide (and a cross aisle at both ends). Reflectors sit on both faces
of every aisle, ``inset`` into the aisle, on a grid of pitch ``pitch`` along x, each moved by a
uniform jitter of ±``jitter`` in x and y. The four sides of every rack block are occluding walls,
so a goniometer in an aisle sees the reflectors of its own aisle (and, at a cross aisle, some of
the next). The robot drives a serpentine through all aisles at ``speed`` (the paper's 2 m/s); the
goniometer is the office run's (20 Hz, δα = 0.02°) with 10 % missed and 5 % false bearings.
Everything random comes from the ``rng`` argument.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from loc2d._rng import RngLike, as_generator
from loc2d._typing import FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.maps.landmarks import LandmarkMap
from loc2d.sensors.goniometer import BearingScan, Goniometer, simulate_scan
from loc2d.sim.omni import OmniCourse

__all__ = [
    "WarehouseConfig",
    "WarehouseScans",
    "simulate_local_scans",
    "simulate_warehouse",
    "warehouse_course",
    "warehouse_gonio",
    "warehouse_map",
]


@dataclass(frozen=True)
class WarehouseConfig:
    """Geometry and sensor of the warehouse (lengths in m).

    ``n_landmarks`` fixes the number of reflectors on the aisle faces: the aisle length follows
    from it (two faces per aisle, one reflector per ``pitch``). The default geometry gives
    2 / (pitch · (aisle_width + rack_depth)) ≈ 0.28 reflectors per m². ``end_reflectors`` adds that
    many reflectors on each end face of every rack block (facing the cross aisles, spread over the
    rack depth, jittered along it); 0 by default (none: the cross aisles see only what the aisle
    openings show).
    """

    n_landmarks: int = 1000
    n_aisles: int = 10
    aisle_width: float = 3.0
    rack_depth: float = 2.4
    pitch: float = 1.32
    jitter: float = 0.3
    inset: float = 0.05
    block_length: float = 12.0
    cross_aisle: float = 3.0
    bound_radius: float = 0.01
    speed: float = 2.0
    max_range: float = 4.0
    p_miss: float = 0.1
    false_rate: float = 0.05
    end_reflectors: int = 0

    def __post_init__(self) -> None:
        if self.n_landmarks < 2 * self.n_aisles or self.n_aisles < 1:
            raise InputError("warehouse: need n_aisles ≥ 1 and n_landmarks ≥ 2 · n_aisles")
        for name in ("aisle_width", "rack_depth", "pitch", "block_length", "cross_aisle", "bound_radius",
                     "speed", "max_range"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"warehouse {name} must be positive, got {v}")
        if not 0 <= self.jitter < 0.5 * self.pitch:
            raise InputError("warehouse jitter must lie in [0, pitch / 2)")
        if not 0 <= self.end_reflectors <= 20:
            raise InputError("warehouse end_reflectors must lie in [0, 20]")
        if not 0 < self.inset + self.jitter < 0.5 * self.aisle_width:
            raise InputError("warehouse inset + jitter must lie in (0, aisle_width / 2)")

    @property
    def period_y(self) -> float:
        """Aisle + rack, m."""
        return self.aisle_width + self.rack_depth

    @property
    def per_face(self) -> int:
        """Reflectors per aisle face."""
        return max(1, round(self.n_landmarks / (2 * self.n_aisles)))

    @property
    def length(self) -> float:
        """Length of the aisles (and rack rows), m."""
        return self.per_face * self.pitch


def _aisle_y(cfg: WarehouseConfig, k: int) -> float:
    """Centreline of aisle k."""
    return k * cfg.period_y + 0.5 * cfg.aisle_width


def _rack_walls(cfg: WarehouseConfig) -> FloatArray:
    """Four sides of every rack block, shape (W, 2, 2)."""
    x0, x1 = cfg.cross_aisle, cfg.cross_aisle + cfg.length
    starts = np.arange(x0, x1, cfg.block_length + cfg.cross_aisle)
    walls = []
    for r in range(cfg.n_aisles - 1):
        ylo = r * cfg.period_y + cfg.aisle_width
        yhi = ylo + cfg.rack_depth
        for xs in starts:
            xe = min(xs + cfg.block_length, x1)
            c = [(xs, ylo), (xe, ylo), (xe, yhi), (xs, yhi)]
            walls += [(c[q], c[(q + 1) % 4]) for q in range(4)]
    return np.asarray(walls, dtype=np.float64).reshape(-1, 2, 2)


def warehouse_map(cfg: WarehouseConfig, rng: RngLike = None) -> LandmarkMap:
    """The nominal map: jittered reflector grid on the aisle faces, rack blocks as walls.

    The outermost faces (below aisle 0, above the last aisle) are outer walls with reflectors too.
    """
    g = as_generator(rng)
    xs = cfg.cross_aisle + (np.arange(cfg.per_face) + 0.5) * cfg.pitch
    pts = []
    for k in range(cfg.n_aisles):
        yc = _aisle_y(cfg, k)
        for side in (-1.0, 1.0):
            y = yc + side * (0.5 * cfg.aisle_width - cfg.inset)
            pts.append(np.stack([xs, np.full_like(xs, y)], axis=1))
    pos = np.concatenate(pts)
    jit = g.uniform(-1.0, 1.0, pos.shape) * cfg.jitter
    jit[:, 1] = np.clip(jit[:, 1], -cfg.jitter, cfg.jitter)
    pos = pos + jit
    # keep every reflector inside its aisle (off the rack face it is mounted on)
    for k in range(cfg.n_aisles):
        yc = _aisle_y(cfg, k)
        band = np.abs(pos[:, 1] - yc) < 0.5 * cfg.aisle_width + cfg.jitter + 1e-9
        lim = 0.5 * cfg.aisle_width - 1e-3
        pos[band, 1] = np.clip(pos[band, 1], yc - lim, yc + lim)
    pos = pos[: cfg.n_landmarks] if pos.shape[0] > cfg.n_landmarks else pos
    if cfg.end_reflectors:
        pos = np.concatenate([pos, _end_reflectors(cfg, g)])
    return LandmarkMap.from_arrays(
        pos, bound_radius=cfg.bound_radius, walls=_rack_walls(cfg), name=f"warehouse_{pos.shape[0]}"
    )


def _end_reflectors(cfg: WarehouseConfig, g: np.random.Generator) -> FloatArray:
    """``end_reflectors`` per end face of every rack block, ``inset`` outside the face, evenly over
    the rack depth with a jitter of ±min(jitter, a quarter of their spacing) along it, shape (E, 2)."""
    x0, x1 = cfg.cross_aisle, cfg.cross_aisle + cfg.length
    step = cfg.rack_depth / cfg.end_reflectors
    amp = min(cfg.jitter, 0.25 * step)
    out = []
    for r in range(cfg.n_aisles - 1):
        ylo = r * cfg.period_y + cfg.aisle_width
        ys = ylo + (np.arange(cfg.end_reflectors) + 0.5) * step
        for xs in np.arange(x0, x1, cfg.block_length + cfg.cross_aisle):
            xe = min(xs + cfg.block_length, x1)
            for x in (xs - cfg.inset, xe + cfg.inset):
                out.append(np.stack([np.full_like(ys, x), ys + g.uniform(-amp, amp, ys.size)], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 2))


def warehouse_course(cfg: WarehouseConfig) -> OmniCourse:
    """A closed serpentine through every aisle's centreline (back through the end cross aisles)."""
    x_lo = 0.5 * cfg.cross_aisle
    x_hi = cfg.cross_aisle + cfg.length + 0.5 * cfg.cross_aisle
    way = []
    for k in range(cfg.n_aisles):
        y = _aisle_y(cfg, k)
        way += [(x_lo, y), (x_hi, y)] if k % 2 == 0 else [(x_hi, y), (x_lo, y)]
    if cfg.n_aisles % 2 == 1:  # end on the far side: come back along the last aisle, off-centre
        way.append((x_lo, _aisle_y(cfg, cfg.n_aisles - 1) + 0.25 * cfg.aisle_width))
    way.append((x_lo - 0.25 * cfg.cross_aisle, _aisle_y(cfg, 0) + 0.25 * cfg.aisle_width))
    return OmniCourse.from_waypoints(np.asarray(way), speed=cfg.speed, corner_radius=0.5)


def warehouse_gonio(cfg: WarehouseConfig) -> Goniometer:
    """The office run's goniometer (20 Hz, δα = 0.02°) with the warehouse range and error rates."""
    return Goniometer(max_range=cfg.max_range, p_miss=cfg.p_miss, false_rate=cfg.false_rate)


@dataclass(frozen=True, eq=False)
class WarehouseScans:
    """Scans of a warehouse drive.

    Attributes
    ----------
    nominal_map, true_map : LandmarkMap
        The map the robot knows and the one that made the bearings (each reflector moved within its
        bound).
    course : OmniCourse
    scans : list of BearingScan
    true_poses : ndarray, shape (K, 3)
        Pose at the end of each scan.
    scan_index : ndarray of int, shape (B,)
        Scan of every bearing of the flattened stream (``bearings``, ``landmark_ids``, ``stamps``).
    """

    nominal_map: LandmarkMap
    true_map: LandmarkMap
    course: OmniCourse
    scans: list[BearingScan]
    true_poses: FloatArray
    scan_index: IntArray
    bearings: FloatArray
    landmark_ids: IntArray
    stamps: FloatArray


def simulate_local_scans(
    gonio: Goniometer,
    true_map: LandmarkMap,
    pose_at: Callable[[FloatArray], FloatArray],
    starts: FloatArray,
    rng: RngLike = None,
    *,
    chunk: int = 20,
) -> list[BearingScan]:
    """Goniometer scans starting at ``starts`` (K,), each simulated against the landmarks near the
    robot only: per ``chunk`` consecutive scans, the landmarks within range (plus 1 m) of any pose
    sampled every 10 ms. The same scans as `simulate_scan` on the whole map (landmark ids refer to
    ``true_map``), at a cost that does not grow with the map."""
    g = as_generator(rng)
    t0 = np.asarray(starts, dtype=np.float64).reshape(-1)
    pos = true_map.positions
    reach = gonio.max_range + 1.0 if math.isfinite(gonio.max_range) else math.inf
    out: list[BearingScan] = []
    for c0 in range(0, t0.size, chunk):
        ts = t0[c0 : c0 + chunk]
        if not math.isfinite(reach):
            sub, local = np.arange(pos.shape[0]), true_map
        else:
            probe = np.asarray(pose_at(np.arange(ts[0], ts[-1] + gonio.period + 0.01, 0.01)))[:, :2]
            lo = probe.min(axis=0) - reach
            hi = probe.max(axis=0) + reach
            box = np.flatnonzero(np.all((pos >= lo) & (pos <= hi), axis=1))
            d = np.min(np.linalg.norm(pos[box, None, :] - probe[None, ::5, :], axis=2), axis=1)
            sub = box[d <= reach + 0.05 * max(1.0, float(np.max(np.ptp(probe, axis=0))))]
            if sub.size == 0:
                sub = box[:1] if box.size else np.zeros(1, dtype=np.int64)
            local = LandmarkMap.from_arrays(
                pos[sub], shape_bounds=true_map.shape_bounds[sub], walls=true_map.walls, name=true_map.name
            )
        near_pose = _local_pose_at(pose_at, float(ts[0]), float(ts[-1]) + gonio.period)
        for t in ts:
            scan = simulate_scan(gonio, local, near_pose, float(t), g)
            ids = np.where(scan.landmark_ids >= 0, sub[np.maximum(scan.landmark_ids, 0)], -1)
            out.append(replace(scan, landmark_ids=ids.astype(scan.landmark_ids.dtype)))
    return out


def _local_pose_at(
    pose_at: Callable[[FloatArray], FloatArray], t0: float, t1: float, step: float = 5e-4
) -> Callable[[FloatArray], FloatArray]:
    """``pose_at`` tabulated on [t0, t1] every ``step`` s and linearly interpolated (heading
    unwrapped): one call to a long course's lookup per chunk instead of one per query. At 2 m/s
    on a 0.5 m corner radius the chord error is v² step² / (8 r) ≈ 2.5e-7 m."""
    tt = np.arange(t0 - step, t1 + 2 * step, step)
    tab = np.asarray(pose_at(tt), dtype=np.float64).copy()
    tab[:, 2] = np.unwrap(tab[:, 2])

    def local(t: FloatArray) -> FloatArray:
        q = np.asarray(t, dtype=np.float64)
        out = np.stack([np.interp(q, tt, tab[:, c]) for c in range(3)], axis=-1)
        out[..., 2] = np.mod(out[..., 2] + np.pi, 2 * np.pi) - np.pi
        return np.asarray(out)

    return local


def simulate_warehouse(
    cfg: WarehouseConfig, duration: float, rng: RngLike = None, *, t0: float = 0.0
) -> WarehouseScans:
    """Drive the serpentine for ``duration`` s from ``t0`` and record every goniometer scan."""
    if not (math.isfinite(duration) and duration > 0):
        raise InputError("warehouse duration must be positive")
    g = as_generator(rng)
    nominal = warehouse_map(cfg, g)
    truth = nominal.perturbed(g)
    course = warehouse_course(cfg)
    gonio = warehouse_gonio(cfg)
    n_scans = max(1, int(duration * gonio.rate_hz))
    starts = np.asarray(t0 + np.arange(n_scans) * gonio.period, dtype=np.float64)
    scans = simulate_local_scans(gonio, truth, course.pose_at, starts, g)
    ends = t0 + (np.arange(n_scans) + 1) * gonio.period
    idx = np.concatenate([np.full(len(s), q, dtype=np.int64) for q, s in enumerate(scans)])
    return WarehouseScans(
        nominal,
        truth,
        course,
        scans,
        course.pose_at(ends),
        idx,
        np.concatenate([s.bearings for s in scans]),
        np.concatenate([s.landmark_ids for s in scans]).astype(np.int64),
        np.concatenate([s.stamps for s in scans]),
    )
