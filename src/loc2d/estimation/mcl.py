"""Monte-Carlo localization (MCL) on a likelihood field: AMCL's design as pure step functions.

Thrun, Burgard, Fox, *Probabilistic Robotics* (2005): ``sample_motion_model_odometry`` (Table 5.6),
``likelihood_field_range_finder_model`` (Table 6.3), low-variance resampling (Table 4.4), Augmented
MCL (Table 8.3); KLD-sampling of the sample size (Fox 2003, eq. (9); the book's Table 8.4). The
settings and AMCL's defaults are `loc2d.estimation.mcl_config.MclConfig`; a stateful wrapper that
takes odometry and scans is `loc2d.estimation.mcl_localizer.MonteCarloLocalizer`.

The likelihood field is the Euclidean distance transform of the occupied cells of an occupancy grid
(`LikelihoodField.from_line_map` renders a line map at the configured resolution, 5 cm by default,
as AMCL maps usually are), clipped at ``max_dist``. Weights are kept normalised; likelihoods are
summed in the log domain (60 beams multiply to numbers far outside a float's range otherwise).

One choice beyond the book, stated where it acts: the recovery's w_avg (Table 8.3 averages the
particles' likelihoods) is the best particle's per-beam likelihood (geometric mean of its beams for
``product``, mean of p³ for ``cube_sum``). The mean over particles falls whenever the cloud widens
(AMCL's motion noise spreads it by ~10° in heading) or holds injected particles, so w_fast / w_slow
then says "lost" of a filter that tracks, and the injection feeds itself; the best particle's fit
falls only when no hypothesis explains the scan, and a per-beam score does not swing with the number
of valid beams.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from loc2d._kernels.core import readonly
from loc2d._rng import RngLike, as_generator
from loc2d._typing import ArrayLike, BoolArray, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation._mcl_kernel import (
    bin_particles,
    cluster_bins,
    kld_bound,
    low_variance_indices,
    sample_motion_odometry,
    sum_beam_terms,
    weighted_pose_stats,
)
from loc2d.estimation.mcl_config import (
    BeamCombination,
    KldConfig,
    LikelihoodFieldConfig,
    MotionNoise,
    RecoveryConfig,
)
from loc2d.geometry.angles import wrap_angle
from loc2d.maps.grid import OccupancyGrid, render_line_map
from loc2d.maps.linemap import LineMap

__all__ = [
    "BeamModel",
    "LikelihoodField",
    "MclPose",
    "MclUpdate",
    "ParticleSet",
    "RecoveryState",
    "kld_sample_size",
    "mcl_estimate",
    "mcl_init_gaussian",
    "mcl_init_global",
    "mcl_predict",
    "mcl_resample",
    "mcl_update",
    "recovery_step",
]


# ------------------------------------------------------------------------------------------- field
@dataclass(frozen=True, eq=False)
class LikelihoodField:
    """Distance to the nearest occupied cell, per cell of an axis-aligned or rotated grid.

    Attributes
    ----------
    distances : ndarray, shape (H, W)
        Euclidean distance [m] from each cell centre to the nearest occupied cell centre, clipped
        at ``max_dist`` (ROS cell order: row 0 at the origin).
    resolution : float
        Cell size [m].
    origin : ndarray, shape (3,)
        Pose of the lower-left corner of cell (0, 0).
    free_cells : ndarray of intp, shape (F,)
        Flat indices of the cells a uniform global start samples from.
    max_dist : float
    """

    distances: FloatArray
    resolution: float
    origin: FloatArray
    free_cells: IntArray
    max_dist: float

    @classmethod
    def from_grid(
        cls, grid: OccupancyGrid, max_dist: float, *, free: BoolArray | None = None
    ) -> LikelihoodField:
        """The field of ``grid``'s occupied cells (≥ 65 %); global starts sample ``free`` (H, W)
        (default: the grid's free cells, ≤ 20 %)."""
        from scipy.ndimage import distance_transform_edt

        if not (math.isfinite(max_dist) and max_dist > 0):
            raise InputError(f"likelihood field: max_dist must be > 0, got {max_dist}")
        occ = grid.occupied()
        if not occ.any():
            raise InputError("likelihood field: the grid has no occupied cell")
        d = np.minimum(np.asarray(distance_transform_edt(~occ)) * grid.resolution, max_dist)
        mask = grid.free() if free is None else np.asarray(free, dtype=bool)
        if mask.shape != occ.shape:
            raise InputError(f"likelihood field: free mask shape {mask.shape} is not the grid's {occ.shape}")
        cells = np.flatnonzero(mask & ~occ)
        if cells.size == 0:
            raise InputError("likelihood field: the grid has no free cell to start from")
        d.setflags(write=False)
        return cls(d, grid.resolution, np.array(grid.origin, dtype=np.float64), cells, float(max_dist))

    @classmethod
    def from_line_map(cls, line_map: LineMap, config: LikelihoodFieldConfig | None = None) -> LikelihoodField:
        """Render ``line_map`` at ``config.resolution`` (`loc2d.maps.grid.render_line_map`, a margin
        of ``max_dist``), take its distance transform; global starts sample the free cells inside the
        segments' bounding box (a line map says nothing of what lies outside its walls), or all free
        cells where that box has no area."""
        cfg = config or LikelihoodFieldConfig()
        if len(line_map) == 0:
            raise InputError(f"map {line_map.name!r} has no segments")
        grid = render_line_map(line_map, cfg.resolution, margin=cfg.max_dist)
        centres = grid.cell_centers()
        pts = line_map.segments.reshape(-1, 2)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        inside = grid.free() & np.all((centres >= lo) & (centres <= hi), axis=-1)
        return cls.from_grid(grid, cfg.max_dist, free=inside if inside.any() else None)

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.distances.shape[0]), int(self.distances.shape[1]))

    def _to_grid(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        c, s = math.cos(self.origin[2]), math.sin(self.origin[2])
        dx, dy = points[..., 0] - self.origin[0], points[..., 1] - self.origin[1]
        return (c * dx + s * dy) / self.resolution, (-s * dx + c * dy) / self.resolution

    def distance_at(self, points: ArrayLike) -> FloatArray:
        """The field at world points ``(..., 2)`` (the cell containing each; ``max_dist`` off the grid)."""
        p = np.asarray(points, dtype=np.float64)
        u, v = self._to_grid(p)
        h, w = self.shape
        ok = (u >= 0) & (v >= 0) & (u < w) & (v < h)
        out = np.full(p.shape[:-1], self.max_dist)
        out[ok] = self.distances[v[ok].astype(np.intp), u[ok].astype(np.intp)]
        return out

    def sample_free(self, n: int, rng: np.random.Generator) -> FloatArray:
        """``n`` poses (n, 3) uniform over the free cells' area and uniform in heading."""
        _h, w = self.shape
        cell = self.free_cells[rng.integers(0, self.free_cells.size, size=n)]
        uv = (np.stack([cell % w, cell // w], axis=-1) + rng.random((n, 2))) * self.resolution
        c, s = math.cos(self.origin[2]), math.sin(self.origin[2])
        out = np.empty((n, 3))
        out[:, 0] = self.origin[0] + c * uv[:, 0] - s * uv[:, 1]
        out[:, 1] = self.origin[1] + s * uv[:, 0] + c * uv[:, 1]
        out[:, 2] = rng.uniform(-math.pi, math.pi, size=n)
        return out


@dataclass(frozen=True, eq=False)
class BeamModel:
    """The likelihood-field beam model for one scanner: ``table`` (H, W) float32, per cell the term a
    beam ending there adds (``product``: log(z_hit · N(d; 0, σ_hit²) + z_rand / z_max); ``cube_sum``:
    (z_hit · exp(−d² / 2σ_hit²) + z_rand / z_max)³), ``outside`` its value off the grid."""

    field: LikelihoodField
    laser: LikelihoodFieldConfig
    max_range: float
    mounting_pose: FloatArray
    table: np.ndarray
    outside: float

    @classmethod
    def create(
        cls,
        field: LikelihoodField,
        laser: LikelihoodFieldConfig,
        max_range: float,
        mounting_pose: ArrayLike = (0.0, 0.0, 0.0),
    ) -> BeamModel:
        """Precompute the table for scans with maximum range ``max_range`` [m] (z_max)."""
        if not (math.isfinite(max_range) and max_range > 0):
            raise InputError(f"beam model: max_range must be a finite number > 0, got {max_range}")
        mount = np.array(mounting_pose, dtype=np.float64).reshape(-1)
        if mount.shape != (3,) or not np.all(np.isfinite(mount)):
            raise InputError("beam model: mounting_pose must be 3 finite numbers (x, y, yaw)")
        product = laser.combination is BeamCombination.PRODUCT
        hit = laser.z_hit / (math.sqrt(2.0 * math.pi) * laser.sigma_hit) if product else laser.z_hit
        rand = laser.z_rand / max_range

        def term(d: FloatArray | float) -> FloatArray:
            p = hit * np.exp(-0.5 * (np.asarray(d) / laser.sigma_hit) ** 2) + rand
            return np.asarray(np.log(np.maximum(p, 1e-300)) if product else p**3)

        table = term(field.distances).astype(np.float32)
        table.setflags(write=False)
        mount.setflags(write=False)
        return cls(field, laser, float(max_range), mount, table, float(term(field.max_dist)))

    def explained(
        self, pose: ArrayLike, ranges: ArrayLike, angles: ArrayLike, within: float
    ) -> tuple[int, int]:
        """(beams used, beams whose end point lies within ``within`` [m] of an occupied cell) of a
        scan seen from the robot ``pose`` (3,)."""
        ends = self.end_points(ranges, angles)
        if ends.shape[0] == 0:
            return 0, 0
        p = np.asarray(pose, dtype=np.float64).reshape(3)
        m = self.mounting_pose
        c, s = math.cos(p[2]), math.sin(p[2])
        sx, sy = p[0] + c * m[0] - s * m[1], p[1] + s * m[0] + c * m[1]
        cs, ss = math.cos(p[2] + m[2]), math.sin(p[2] + m[2])
        world = np.stack(
            [sx + cs * ends[:, 0] - ss * ends[:, 1], sy + ss * ends[:, 0] + cs * ends[:, 1]], axis=-1
        )
        return int(ends.shape[0]), int(np.count_nonzero(self.field.distance_at(world) <= within))

    def log_likelihoods(self, sums: FloatArray, n_beams: int) -> tuple[FloatArray, FloatArray]:
        """From the kernel's per-particle sums of table terms (P,): (log q (P,), the log per-beam
        score (P,) of the recovery: the geometric-mean beam likelihood for ``product``, the mean
        cubed beam likelihood for ``cube_sum``)."""
        if self.laser.combination is BeamCombination.PRODUCT:
            return sums, sums / n_beams
        return np.log1p(sums), np.log(np.maximum(sums / n_beams, 1e-300))

    def end_points(self, ranges: ArrayLike, angles: ArrayLike) -> FloatArray:
        """The used beams' end points in the sensor frame (K, 2): ``max_beams`` beams evenly spread
        over the scan, those without a return (non-finite, ≤ 0 or ≥ z_max) left out."""
        r = np.asarray(ranges, dtype=np.float64).reshape(-1)
        a = np.asarray(angles, dtype=np.float64).reshape(-1)
        if r.shape != a.shape:
            raise InputError(f"scan: {r.shape[0]} ranges but {a.shape[0]} angles")
        if r.size == 0:
            raise InputError("scan: no beams")
        if not np.all(np.isfinite(a)):
            raise InputError("scan: beam angles must be finite")
        n = r.size
        pick = np.unique(np.round(np.linspace(0, n - 1, min(self.laser.max_beams, n))).astype(np.intp))
        rr, aa = r[pick], a[pick]
        ok = np.isfinite(rr) & (rr > 0) & (rr < self.max_range)
        return np.ascontiguousarray(np.stack([rr[ok] * np.cos(aa[ok]), rr[ok] * np.sin(aa[ok])], axis=-1))


# --------------------------------------------------------------------------------------- particles
@dataclass(frozen=True, eq=False)
class ParticleSet:
    """Particles ``poses`` (P, 3), normalised ``weights`` (P,), and ``injected`` (P,) bool: drawn
    uniformly by the recovery at the last resampling (not from the posterior)."""

    poses: FloatArray
    weights: FloatArray
    injected: BoolArray

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    @classmethod
    def uniform_weights(cls, poses: FloatArray, injected: BoolArray | None = None) -> ParticleSet:
        n = poses.shape[0]
        inj = np.zeros(n, dtype=bool) if injected is None else injected
        return cls(np.ascontiguousarray(poses, dtype=np.float64), np.full(n, 1.0 / n), inj)


def _count(n: object, name: str) -> int:
    if not isinstance(n, int | np.integer) or int(n) < 1:
        raise InputError(f"{name} must be an integer >= 1, got {n!r}")
    return int(n)


def mcl_init_global(field: LikelihoodField, n: int, rng: RngLike = None) -> ParticleSet:
    """``n`` particles uniform over the field's free cells and uniform in heading (global start)."""
    return ParticleSet.uniform_weights(field.sample_free(_count(n, "n"), as_generator(rng)))


def mcl_init_gaussian(mean: ArrayLike, cov: ArrayLike, n: int, rng: RngLike = None) -> ParticleSet:
    """``n`` particles from N(mean (3,), cov (3, 3)) (a pose prior; cov may be singular), headings
    wrapped."""
    m = np.asarray(mean, dtype=np.float64).reshape(-1)
    c = np.asarray(cov, dtype=np.float64)
    if m.shape != (3,) or not np.all(np.isfinite(m)):
        raise InputError(f"initial pose must be 3 finite numbers (x, y, heading), got shape {m.shape}")
    if c.shape != (3, 3) or not np.all(np.isfinite(c)) or not np.allclose(c, c.T, atol=1e-12):
        raise InputError("initial covariance must be a finite symmetric 3x3 matrix")
    ev, vec = np.linalg.eigh(c)
    if ev[0] < -1e-12 * max(1.0, float(ev[-1])):
        raise InputError("initial covariance must be positive semi-definite")
    gen = as_generator(rng)
    z = gen.standard_normal((_count(n, "n"), 3)) * np.sqrt(np.maximum(ev, 0.0))
    poses = m + z @ vec.T
    poses[:, 2] = wrap_angle(poses[:, 2])
    return ParticleSet.uniform_weights(poses)


def mcl_predict(
    particles: ParticleSet, odo_prev: ArrayLike, odo_now: ArrayLike, noise: MotionNoise, rng: RngLike = None
) -> ParticleSet:
    """Move each particle by a noisy copy of the odometry increment ``odo_prev`` → ``odo_now``
    (both (3,), the odometry frame), Table 5.6; weights unchanged."""
    a = np.asarray(odo_prev, dtype=np.float64).reshape(-1)
    b = np.asarray(odo_now, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or b.shape != (3,) or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise InputError("odometry poses must be 3 finite numbers (x, y, heading)")
    alphas = np.array([noise.alpha1, noise.alpha2, noise.alpha3, noise.alpha4])
    normals = as_generator(rng).standard_normal((len(particles), 3))
    moved = sample_motion_odometry(readonly(particles.poses), readonly(a), readonly(b), alphas, normals)
    return ParticleSet(moved, particles.weights, particles.injected)


@dataclass(frozen=True, eq=False)
class MclUpdate:
    """A measurement update: the reweighted ``particles``, each particle's ``log_likelihood`` (P,),
    the number of beams used ``n_beams``, and ``log_w_avg``: log of the recovery's w_avg, the best
    particle's per-beam score (module notes; -inf when no beam was usable, and then the weights are
    unchanged)."""

    particles: ParticleSet
    log_likelihood: FloatArray
    n_beams: int
    log_w_avg: float


def mcl_update(particles: ParticleSet, model: BeamModel, ranges: ArrayLike, angles: ArrayLike) -> MclUpdate:
    """Weight the particles by the likelihood field of a scan (``ranges``, ``angles`` (n,), the sensor
    frame): wᵢ ∝ wᵢ · qᵢ, normalised, qᵢ by the model's `BeamCombination` (the book's product over
    beams, Table 6.3, in the log domain, or AMCL's 1 + Σ p³)."""
    ends = model.end_points(ranges, angles)
    n = len(particles)
    if ends.shape[0] == 0:
        return MclUpdate(particles, np.zeros(n), 0, -math.inf)
    f = model.field
    sums = sum_beam_terms(
        readonly(particles.poses), model.mounting_pose, ends, model.table, model.outside, f.origin,
        f.resolution,
    )  # fmt: skip
    ll, per_beam = model.log_likelihoods(sums, ends.shape[0])
    lw = np.log(np.maximum(particles.weights, 1e-300)) + ll
    lw -= lw.max()
    w = np.exp(lw)
    w /= w.sum()
    log_avg = float(per_beam.max())
    return MclUpdate(ParticleSet(particles.poses, w, particles.injected), ll, int(ends.shape[0]), log_avg)


# -------------------------------------------------------------------------------------- resampling
@dataclass(frozen=True)
class RecoveryState:
    """log w_slow and log w_fast of Augmented MCL (Table 8.3), None before the first update."""

    log_w_slow: float | None = None
    log_w_fast: float | None = None

    @property
    def injection_probability(self) -> float:
        """max(0, 1 − w_fast / w_slow) (0 before the first update)."""
        if self.log_w_slow is None or self.log_w_fast is None:
            return 0.0
        return max(0.0, 1.0 - math.exp(min(self.log_w_fast - self.log_w_slow, 50.0)))


def _log_blend(old: float, new: float, alpha: float) -> float:
    """log((1 − α) e^old + α e^new)."""
    if alpha >= 1.0:
        return new
    a, b = math.log1p(-alpha) + old, math.log(alpha) + new
    top = max(a, b)
    return top + math.log(math.exp(a - top) + math.exp(b - top))


def recovery_step(state: RecoveryState, log_w_avg: float, config: RecoveryConfig) -> RecoveryState:
    """w_slow += α_slow (w_avg − w_slow), w_fast += α_fast (w_avg − w_fast), in the log domain; the
    first update starts both at w_avg; an update without usable beams (−inf) changes nothing."""
    if not config.enabled or not math.isfinite(log_w_avg):
        return state
    if state.log_w_slow is None or state.log_w_fast is None:
        return RecoveryState(log_w_avg, log_w_avg)
    return RecoveryState(
        _log_blend(state.log_w_slow, log_w_avg, config.alpha_slow),
        _log_blend(state.log_w_fast, log_w_avg, config.alpha_fast),
    )


def kld_sample_size(poses: FloatArray, kld: KldConfig, n_cap: int | None = None) -> tuple[int, int]:
    """Fox 2003 eq. (9) for ``poses`` (P, 3): (the bound for its number of occupied bins, clipped to
    [kld.n_min, n_cap or kld.n_max]; that number of bins k)."""
    _, cells, _, _ = bin_particles(readonly(poses), kld.bin_xy, kld.n_heading_bins)
    k = int(cells.shape[0])
    cap = kld.n_max if n_cap is None else max(n_cap, kld.n_min)
    return int(min(max(math.ceil(kld_bound(k, kld.err, kld.z)), kld.n_min), cap)), k


def mcl_resample(
    particles: ParticleSet,
    kld: KldConfig,
    rng: RngLike = None,
    *,
    n_cap: int | None = None,
    inject_probability: float = 0.0,
    field: LikelihoodField | None = None,
) -> ParticleSet:
    """Low-variance resampling (Table 4.4) to the KLD sample size (Fox 2003), with recovery.

    The size M is found by fixed point: resample M (from kld.n_min), count the bins k the resampled
    set occupies, M ← bound(k) clipped to [kld.n_min, n_cap]; stop when the bound no longer exceeds
    M (k grows with M, so M only grows). Then each of the M particles is replaced with probability
    ``inject_probability`` by a uniform pose over ``field``'s free cells (Augmented MCL, Table 8.3).
    Weights become uniform.
    """
    gen = as_generator(rng)
    if not (0.0 <= inject_probability <= 1.0):
        raise InputError(f"inject_probability must lie in [0, 1], got {inject_probability}")
    cap = kld.n_max if n_cap is None else max(int(n_cap), kld.n_min)
    w = readonly(particles.weights)
    u0 = float(gen.random())
    m = kld.n_min
    while True:
        idx = low_variance_indices(w, m, u0)
        target, _ = kld_sample_size(particles.poses[idx], kld, cap)
        if target <= m:
            break
        m = target
    poses = particles.poses[idx]
    injected = np.zeros(m, dtype=bool)
    if inject_probability > 0.0:
        if field is None:
            raise InputError("mcl_resample: injecting random particles needs the likelihood field")
        injected = gen.random(m) < inject_probability
        n_inj = int(injected.sum())
        if n_inj:
            poses[injected] = field.sample_free(n_inj, gen)
    return ParticleSet.uniform_weights(poses, injected)


# -------------------------------------------------------------------------------------------- pose
@dataclass(frozen=True, eq=False)
class MclPose:
    """``mean`` (3,) and ``cov`` (3, 3) of the dominant cluster (largest weight), its ``weight``,
    the number of clusters, and ``spread`` (3, 3): the covariance of all particles."""

    mean: FloatArray
    cov: FloatArray
    weight: float
    n_clusters: int
    spread: FloatArray


def mcl_estimate(particles: ParticleSet, kld: KldConfig) -> MclPose:
    """The pose: weighted mean (circular in heading) and covariance of the dominant cluster, the
    connected components of the occupied KLD bins (26-neighbourhood, heading cyclic)."""
    poses = particles.poses
    bin_of, cells, keys, slots = bin_particles(readonly(poses), kld.bin_xy, kld.n_heading_bins)
    labels = cluster_bins(cells, keys, slots, kld.n_heading_bins)[bin_of]
    n_clusters = int(labels.max()) + 1
    mass = np.bincount(labels, weights=particles.weights, minlength=n_clusters)
    best = int(np.argmax(mass))
    w = readonly(particles.weights)
    mean, cov, _ = weighted_pose_stats(readonly(poses), w, labels, best)
    _, spread, _ = weighted_pose_stats(readonly(poses), w, labels, -1)
    return MclPose(mean, cov, float(mass[best]), n_clusters, spread)
