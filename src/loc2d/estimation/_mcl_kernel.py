"""Compiled kernels of Monte-Carlo localization (front end: `loc2d.estimation.mcl`).

Each kernel is one loop over particles or beams; numba cannot take closures or objects, so the
parameters arrive packed in float arrays. Random numbers are drawn by the front end from the
caller's ``numpy.random.Generator`` and passed in, so a run is reproducible from its seed.

- `sample_motion_odometry`: Thrun, Burgard, Fox, *Probabilistic Robotics* (2005), Table 5.6.
- `sum_beam_terms`: the likelihood-field range-finder model, Table 6.3, over a precomputed
  per-cell table (a function of the mixture z_hit·N(d; 0, σ_hit) + z_rand / z_max of each cell's
  clipped distance d to the nearest occupied cell).
- `low_variance_indices`: low-variance (systematic) resampling, Table 4.4.
- `bin_particles`, `cluster_bins`: the (x, y, θ) histogram of KLD-sampling (Fox 2003, Table 8.4
  of the book) in an open-addressing hash table, and its connected components (26-neighbourhood, θ
  cyclic) for the estimate of the dominant cluster.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from loc2d._kernels.core import TWO_PI, jit, wrap
from loc2d._typing import FloatArray, IntArray

__all__ = [
    "ALPHA1",
    "ALPHA2",
    "ALPHA3",
    "ALPHA4",
    "MotionParam",
    "bin_particles",
    "cluster_bins",
    "kld_bound",
    "low_variance_indices",
    "sample_motion_odometry",
    "sum_beam_terms",
    "weighted_pose_stats",
]


class MotionParam(IntEnum):
    """Index of each odometry noise parameter in the packed ``alphas`` array (Table 5.6)."""

    ALPHA1 = 0  # rotation noise from rotation
    ALPHA2 = 1  # rotation noise from translation
    ALPHA3 = 2  # translation noise from translation
    ALPHA4 = 3  # translation noise from rotation


ALPHA1, ALPHA2, ALPHA3, ALPHA4 = (int(m) for m in MotionParam)

#: Below this translation [m] the first rotation is taken as 0 (a turn on the spot has no direction).
_MIN_TRANS_FOR_ROT1 = 0.01
#: Offset that makes the (x, y) bin indices non-negative inside the packed key.
_KEY_OFFSET = 1 << 20


@jit(error_model="numpy")
def sample_motion_odometry(
    particles: FloatArray, odo_prev: FloatArray, odo_now: FloatArray, alphas: FloatArray, normals: FloatArray
) -> FloatArray:  # pragma: no cover - compiled
    """Move every particle by a noisy copy of the odometry increment (Table 5.6).

    The increment ``odo_prev`` (3,) → ``odo_now`` (3,) is decomposed as rot1, trans, rot2; each
    particle gets ``δ̂ = δ − ε`` with ``ε ~ N(0, σ²)``::

        σ²_rot1  = α1 δrot1² + α2 δtrans²
        σ²_trans = α3 δtrans² + α4 (δrot1² + δrot2²)
        σ²_rot2  = α1 δrot2² + α2 δtrans²

    ``normals`` (P, 3) are standard normal draws. Driving backwards, the rotations in the noise
    terms are measured against the reversed heading (min(|δ|, |π − |δ||)), so reversing is not
    mistaken for a half turn. Returns the moved particles (P, 3), headings wrapped.
    """
    dx = odo_now[0] - odo_prev[0]
    dy = odo_now[1] - odo_prev[1]
    trans = math.sqrt(dx * dx + dy * dy)
    rot1 = 0.0 if trans < _MIN_TRANS_FOR_ROT1 else wrap(math.atan2(dy, dx) - odo_prev[2])
    rot2 = wrap(odo_now[2] - odo_prev[2] - rot1)
    r1n = min(abs(rot1), abs(math.pi - abs(rot1)))
    r2n = min(abs(rot2), abs(math.pi - abs(rot2)))
    a1 = alphas[ALPHA1]
    a2 = alphas[ALPHA2]
    a3 = alphas[ALPHA3]
    a4 = alphas[ALPHA4]
    s_rot1 = math.sqrt(a1 * r1n * r1n + a2 * trans * trans)
    s_trans = math.sqrt(a3 * trans * trans + a4 * (r1n * r1n + r2n * r2n))
    s_rot2 = math.sqrt(a1 * r2n * r2n + a2 * trans * trans)
    n = particles.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        h1 = rot1 - s_rot1 * normals[i, 0]
        ht = trans - s_trans * normals[i, 1]
        h2 = rot2 - s_rot2 * normals[i, 2]
        th = particles[i, 2]
        out[i, 0] = particles[i, 0] + ht * math.cos(th + h1)
        out[i, 1] = particles[i, 1] + ht * math.sin(th + h1)
        out[i, 2] = wrap(th + h1 + h2)
    return out


@jit(error_model="numpy")
def sum_beam_terms(
    particles: FloatArray,
    mount: FloatArray,
    end_in_sensor: FloatArray,
    table: np.ndarray,
    outside: float,
    grid_origin: FloatArray,
    resolution: float,
) -> FloatArray:  # pragma: no cover - compiled
    """Σ over beams of the table term of each beam's end point, for each particle, (P,): the
    log-likelihood of the book's product (Table 6.3 in the log domain) or AMCL's Σ p³.

    ``end_in_sensor`` (K, 2) are the used beams' end points in the sensor frame (r cos a, r sin a);
    ``mount`` (3,) the sensor in the robot frame; ``table`` (H, W) the per-cell term of an end point
    in that cell; ``outside`` its value off the grid (the clipped maximum distance);
    ``grid_origin`` (3,) the grid's lower-left corner pose; ``resolution`` the cell size [m]. An end
    point is looked up in the cell that contains it (nearest cell, as AMCL).
    """
    n = particles.shape[0]
    k = end_in_sensor.shape[0]
    h = table.shape[0]
    w = table.shape[1]
    inv_res = 1.0 / resolution
    cg = math.cos(grid_origin[2])
    sg = math.sin(grid_origin[2])
    out = np.empty(n)
    for i in range(n):
        c = math.cos(particles[i, 2])
        s = math.sin(particles[i, 2])
        sx = particles[i, 0] + c * mount[0] - s * mount[1] - grid_origin[0]
        sy = particles[i, 1] + s * mount[0] + c * mount[1] - grid_origin[1]
        cs = math.cos(particles[i, 2] + mount[2])
        ss = math.sin(particles[i, 2] + mount[2])
        # sensor frame -> grid frame in one rotation: R(-yaw_grid) R(θ_sensor)
        rc = cg * cs + sg * ss
        rs = cg * ss - sg * cs
        ox = cg * sx + sg * sy
        oy = -sg * sx + cg * sy
        acc = 0.0
        for j in range(k):
            ex = end_in_sensor[j, 0]
            ey = end_in_sensor[j, 1]
            u = (ox + rc * ex - rs * ey) * inv_res
            v = (oy + rs * ex + rc * ey) * inv_res
            if u >= 0.0 and v >= 0.0 and u < w and v < h:
                acc += table[int(v), int(u)]
            else:
                acc += outside
        out[i] = acc
    return out


@jit
def low_variance_indices(weights: FloatArray, m: int, u0: float) -> IntArray:  # pragma: no cover - compiled
    """Low-variance resampling (Table 4.4): ``m`` indices into ``weights`` (P,) (normalised, Σ = 1)
    at the comb ``(u0 + j) / m``, ``u0 ∈ [0, 1)``. Particle i is drawn ⌊m wᵢ⌋ or ⌈m wᵢ⌉ times."""
    n = weights.shape[0]
    out = np.empty(m, dtype=np.intp)
    c = weights[0]
    i = 0
    for j in range(m):
        u = (u0 + j) / m
        while u > c and i < n - 1:
            i += 1
            c += weights[i]
        out[j] = i
    return out


@jit
def kld_bound(k: int, err: float, z: float) -> float:  # pragma: no cover - compiled
    """Fox 2003 eq. (9): samples needed so that, with k occupied bins, the K-L divergence between the
    sample-based and the true posterior stays below ``err`` with probability 1 − δ, ``z`` = z_{1−δ}::

        n = (k − 1) / (2 ε) · (1 − 2 / (9 (k − 1)) + sqrt(2 / (9 (k − 1))) · z)³

    (the Wilson–Hilferty approximation of χ²_{k−1, 1−δ} / (2 ε)); 0 for k ≤ 1.
    """
    if k <= 1:
        return 0.0
    a = 2.0 / (9.0 * (k - 1))
    b = 1.0 - a + math.sqrt(a) * z
    return (k - 1) / (2.0 * err) * b * b * b


@jit
def _hash(key: int, mask: int) -> int:  # pragma: no cover - compiled
    h = key * 0x9E3779B1
    h ^= h >> 16
    return h & mask


@jit
def _find(keys: np.ndarray, key: int, mask: int) -> int:  # pragma: no cover - compiled
    """Slot of ``key`` in the open-addressing table ``keys`` (-1: empty), or of the empty slot
    where it would go."""
    slot = _hash(key, mask)
    while keys[slot] != -1 and keys[slot] != key:
        slot = (slot + 1) & mask
    return slot


@jit
def _pack(ix: int, iy: int, it: int) -> int:  # pragma: no cover - compiled
    return ((ix + _KEY_OFFSET) * (2 * _KEY_OFFSET) + (iy + _KEY_OFFSET)) * 1024 + it


@jit(error_model="numpy")
def bin_particles(
    particles: FloatArray, bin_xy: float, n_heading_bins: int
) -> tuple[IntArray, IntArray, np.ndarray, IntArray]:  # pragma: no cover - compiled
    """The (x, y, θ) histogram of KLD-sampling: bins of ``bin_xy`` [m] × ``bin_xy`` × 2π/n_heading_bins.

    Returns ``(bin_of (P,), cells (B, 3), keys, slots)``: each particle's bin id, each occupied bin's
    integer cell (ix, iy, iθ), and the hash table (keys (T,), slot → bin id (T,)) that
    `cluster_bins` looks neighbours up in. B is the number of occupied bins (k of Fox 2003).
    """
    n = particles.shape[0]
    size = 16
    while size < 2 * n:
        size *= 2
    mask = size - 1
    keys = np.full(size, -1, dtype=np.int64)
    slots = np.full(size, -1, dtype=np.intp)
    cells = np.empty((n, 3), dtype=np.intp)
    bin_of = np.empty(n, dtype=np.intp)
    inv = 1.0 / bin_xy
    th_step = TWO_PI / n_heading_bins
    nb = 0
    for i in range(n):
        ix = math.floor(particles[i, 0] * inv)
        iy = math.floor(particles[i, 1] * inv)
        it = math.floor((particles[i, 2] + math.pi) / th_step) % n_heading_bins
        key = _pack(ix, iy, it)
        slot = _find(keys, key, mask)
        if keys[slot] == -1:
            keys[slot] = key
            slots[slot] = nb
            cells[nb, 0] = ix
            cells[nb, 1] = iy
            cells[nb, 2] = it
            nb += 1
        bin_of[i] = slots[slot]
    return bin_of, cells[:nb].copy(), keys, slots


@jit
def _root(parent: IntArray, a: int) -> int:  # pragma: no cover - compiled
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@jit
def cluster_bins(
    cells: IntArray, keys: np.ndarray, slots: IntArray, n_heading_bins: int
) -> IntArray:  # pragma: no cover - compiled
    """Connected components of the occupied bins ``cells`` (B, 3): two bins touch when their cells
    differ by at most one in each index (θ cyclic over ``n_heading_bins``). Returns a label in
    0..C−1 per bin, (B,)."""
    nb = cells.shape[0]
    mask = keys.shape[0] - 1
    parent = np.arange(nb)
    for b in range(nb):
        for di in range(-1, 2):
            for dj in range(-1, 2):
                for dk in range(-1, 2):
                    if di == 0 and dj == 0 and dk == 0:
                        continue
                    it = (cells[b, 2] + dk) % n_heading_bins
                    key = _pack(cells[b, 0] + di, cells[b, 1] + dj, it)
                    slot = _find(keys, key, mask)
                    if keys[slot] == -1:
                        continue
                    ra = _root(parent, b)
                    rb = _root(parent, slots[slot])
                    if ra != rb:
                        parent[max(ra, rb)] = min(ra, rb)
    labels = np.full(nb, -1, dtype=np.intp)
    out = np.empty(nb, dtype=np.intp)
    nc = 0
    for b in range(nb):
        r = _root(parent, b)
        if labels[r] == -1:
            labels[r] = nc
            nc += 1
        out[b] = labels[r]
    return out


@jit(error_model="numpy")
def weighted_pose_stats(
    poses: FloatArray, weights: FloatArray, labels: IntArray, label: int
) -> tuple[FloatArray, FloatArray, float]:  # pragma: no cover - compiled
    """Weighted mean (3,) (heading: the circular mean atan2(Σ w sin θ, Σ w cos θ)), covariance
    (3, 3) (heading differences wrapped) and total weight of the particles whose ``labels`` (P,)
    equal ``label`` (all particles for ``label`` = -1)."""
    n = poses.shape[0]
    sw = 0.0
    sx = 0.0
    sy = 0.0
    ss = 0.0
    sc = 0.0
    for i in range(n):
        if label >= 0 and labels[i] != label:
            continue
        w = weights[i]
        sw += w
        sx += w * poses[i, 0]
        sy += w * poses[i, 1]
        ss += w * math.sin(poses[i, 2])
        sc += w * math.cos(poses[i, 2])
    mean = np.zeros(3)
    cov = np.zeros((3, 3))
    if sw <= 0.0:
        return mean, cov, 0.0
    mean[0] = sx / sw
    mean[1] = sy / sw
    mean[2] = math.atan2(ss, sc)
    d = np.empty(3)
    for i in range(n):
        if label >= 0 and labels[i] != label:
            continue
        w = weights[i] / sw
        d[0] = poses[i, 0] - mean[0]
        d[1] = poses[i, 1] - mean[1]
        d[2] = wrap(poses[i, 2] - mean[2])
        for a in range(3):
            for b in range(a, 3):
                cov[a, b] += w * d[a] * d[b]
    for a in range(3):
        for b in range(a):
            cov[a, b] = cov[b, a]
    return mean, cov, sw
