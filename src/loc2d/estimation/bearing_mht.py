"""Multi-hypothesis bearing EKF: a bank of EKFs with a clutter hypothesis, for indistinguishable
landmarks and false bearings.

A single EKF that must commit to one landmark per bearing fails where landmarks stand in tight groups
(two groups at different ranges can line up along one sight line, members of a group are a few
hundredths of a radian apart) and where other objects — other robots — give bearings that are not in
the map: one wrong commitment biases the pose, which makes the next association wrong too. Here each
hypothesis is an EKF over the state ``s = (x, y, ψ, g, k)`` with its own association history. Every
bearing branches each hypothesis into

- the *clutter* child (the bearing is not from a map landmark): state unchanged, log-weight
  ``+ log(p_clutter / (2·fov))`` (a false bearing is uniform over the field of view), and
- one child per landmark inside the field of view whose innovation passes the χ² gate and which the
  hypothesis has not used yet in the same frame: an EKF update, log-weight
  ``+ log(1 − p_clutter) + log N(ν; 0, S)``.

The children are sorted by log-weight; a child whose pose lies within ``merge_threshold`` (squared
Mahalanobis distance, pose part) of a better one is dropped (its mass is discarded) or, with
``moment_merge``, merged into it by moment matching; the best
``max_hypotheses`` are kept and hypotheses more than ``prune_log_ratio`` below the best are discarded.
The estimate at each bearing is the best hypothesis, and the association reported for the bearing is
the one that hypothesis made (−1: clutter).

The gain state ``g`` scales the odometry's heading increment (commanded turn rates that the robot
does not fully reach, e.g. MRCLAM's iRobot Creates turn at ~0.9 of the command); it is a random walk
with ``gain_walk`` [1/√s]. With ``estimate_gain=False`` it stays at its initial value. The scale state
``k`` does the same for the translation (MRCLAM's commanded speeds overstate the distance driven by
8–12 %), with ``scale_walk`` and ``estimate_scale``.

The motion and measurement models of each hypothesis, `Hypothesis` and `MhtConfig` live in
`loc2d.estimation.bearing_mht_model` (re-exported here).

Moving unmapped objects (other robots of a team, whose positions their own localizers estimate) can
be given per frame (``objects`` of `track_mht`): each adds, for every hypothesis, a child that explains
the bearing by object j without updating the state or the confirmation history (the object's
estimate is correlated with nothing this bank knows, and a wrong object estimate should cost at most
one bearing), log-weight
``+ log(1 − p_clutter) + log N(ν_j; 0, S_j)`` with ``S_j = H P Hᵀ + H_o C_j H_oᵀ + σ_β²`` (C_j the
object's position covariance). Without it those bearings can only be clutter, and an object near a
landmark's sight line is fused as that landmark.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from loc2d._progress import Progress, track
from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation._bearing_mht_kernel import bank_params, branch_prune, predict_bank, prune_bank
from loc2d.estimation._bearing_mht_nodes import OBJECT_BASE, Node, branch, branch_objects, prune
from loc2d.estimation._bearing_mht_ranges import (
    branch_objects_range,
    branch_range,
    log_clutter_range,
    missed_detections,
)
from loc2d.estimation.bearing_mht_model import (
    Hypothesis,
    MhtConfig,
    bearing_jacobians,
    check_known,
    check_ranges,
    predict_hypothesis,
    predict_jacobian,
)

__all__ = [
    "OBJECT_BASE",
    "Hypothesis",
    "MhtConfig",
    "MhtTrack",
    "bearing_jacobians",
    "check_known",
    "predict_hypothesis",
    "predict_jacobian",
    "track_mht",
]


@dataclass(frozen=True, eq=False)
class MhtTrack:
    """A multi-hypothesis run over K bearing events.

    centers : (K, 3) best hypothesis' pose after each event
    covs : (K, 3, 3) its pose covariance
    gains : (K,) its turn gain g
    scales : (K,) its translation scale k
    landmarks : (K,) association of each bearing in the best hypothesis (−1: clutter)
    n_hypotheses : (K,) hypotheses alive after each event
    runner_up : (K,) log-weight of the second-best hypothesis relative to the best (−inf if none)
    seeded_at : (S,) events before which the ``seed`` callback added hypotheses
    """

    centers: FloatArray
    covs: FloatArray
    gains: FloatArray
    scales: FloatArray
    landmarks: IntArray
    n_hypotheses: IntArray
    runner_up: FloatArray
    seeded_at: IntArray


SeedFn = Callable[[int, Hypothesis, IntArray], list[Hypothesis]]
ObjectFn = Callable[[int], tuple[FloatArray, FloatArray] | None]


def _check_stream(stamps: FloatArray, bearings: FloatArray, inc: FloatArray, cov_inc: FloatArray) -> None:
    k = stamps.shape[0]
    if bearings.shape != (k,) or inc.shape != (k, 3) or cov_inc.shape != (k, 3, 3):
        raise InputError(
            f"stamps (K,), bearings (K,), increments (K, 3) and their covariances (K, 3, 3) must agree, "
            f"got {stamps.shape}, {bearings.shape}, {inc.shape}, {cov_inc.shape}"
        )
    named = (("stamps", stamps), ("bearings", bearings), ("increments", inc), ("covariances", cov_inc))
    for name, a in named:
        if not np.all(np.isfinite(a)):
            raise InputError(f"{name} must be finite")
    if k > 1 and np.any(np.diff(stamps) < 0):
        raise InputError("stamps must be non-decreasing")


def _check_objects(obj: tuple[FloatArray, FloatArray] | None) -> tuple[FloatArray, FloatArray] | None:
    if obj is None:
        return None
    if not isinstance(obj, tuple | list) or len(obj) != 2:
        raise InputError("objects must return None or (positions (J, 2), covariances (J, 2, 2))")
    pos = np.asarray(obj[0], dtype=np.float64)
    cov = np.asarray(obj[1], dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 2 or cov.shape != (pos.shape[0], 2, 2):
        raise InputError(
            f"objects must be positions (J, 2) and covariances (J, 2, 2), got {pos.shape}, {cov.shape}"
        )
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(cov))):
        raise InputError("object positions and covariances must be finite")
    return (pos, cov) if pos.shape[0] else None


def track_mht(
    hypotheses: list[Hypothesis],
    stamps: ArrayLike,
    bearings: ArrayLike,
    increments: ArrayLike,
    cov_increments: ArrayLike,
    landmarks: ArrayLike,
    config: MhtConfig | None = None,
    *,
    seed: SeedFn | None = None,
    objects: ObjectFn | None = None,
    known: ArrayLike | None = None,
    ranges: ArrayLike | None = None,
    progress: Progress | None = None,
    desc: str = "EKF bank",
) -> MhtTrack:
    """Run the bank over K bearing events.

    Parameters
    ----------
    hypotheses : initial hypotheses (one for a known start; several for an ambiguous initialisation).
    stamps : (K,) event times [s]; bearings with equal stamps form one frame (a landmark is used at
        most once per frame and hypothesis).
    bearings : (K,) [rad], CCW from the robot's heading.
    increments : (K, 3) odometry increment from event k−1 to event k (robot frame at k−1; zero within a
        frame; row 0 is applied before the first bearing).
    cov_increments : (K, 3, 3) covariance of each increment's error.
    landmarks : (M, 2) map landmarks (M ≤ 62).
    seed : called at the first event of each frame with the event index, the current best
        hypothesis and the associations so far (k,); returns hypotheses to add (log-weights
        relative to the best; duplicates merge).
    objects : called at the first event of each frame with the event index; returns the positions
        (J, 2) and position covariances (J, 2, 2) of moving unmapped objects at that time (or None):
        each object may explain one bearing per frame and hypothesis (association code
        ``OBJECT_BASE − j`` in ``MhtTrack.landmarks``), without a state update.
    known : (K,) optional identities: bearing k may only be associated with landmark ``known[k]``
        (−1: it is not from a map landmark), still subject to the gate and the clutter child. For
        identified landmarks (barcodes, tags), and to measure what association costs a bearing tracker.
    ranges : (K,) optional ranges [m] of the bearings (range–bearing sensors; NaN: none for that
        bearing): each landmark child is then the joint (β, ρ) update with σ_ρ from ``config``
        (`loc2d.estimation._bearing_mht_ranges`), and the clutter density includes the range.
    progress, desc : progress report (`loc2d._progress.Progress`), one step per frame, labelled ``desc``.
    """
    cfg = config or MhtConfig()
    t = np.asarray(stamps, dtype=np.float64).reshape(-1)
    b = np.asarray(bearings, dtype=np.float64).reshape(-1)
    inc = np.asarray(increments, dtype=np.float64)
    qinc = np.asarray(cov_increments, dtype=np.float64)
    lm = np.ascontiguousarray(landmarks, dtype=np.float64)
    if lm.ndim != 2 or lm.shape[1] != 2:
        raise InputError(f"landmarks must be (M, 2), got {lm.shape}")
    _check_stream(t, b, inc, qinc)
    if not hypotheses:
        raise InputError("track_mht needs at least one initial hypothesis")
    if lm.shape[0] > 62 or not np.all(np.isfinite(lm)):
        raise InputError("landmarks must be finite and at most 62")
    k_all = t.shape[0]
    ids = check_known(known, k_all, lm.shape[0])
    rr = check_ranges(ranges, k_all)
    log_clutter_r = log_clutter_range(cfg)
    log_clutter = math.log(cfg.p_clutter / (2.0 * cfg.fov))
    log_detect = math.log1p(-cfg.p_clutter)
    edges = np.r_[np.flatnonzero(np.r_[True, t[1:] > t[:-1]]), k_all] if k_all else np.zeros(1, dtype=np.intp)
    # the compiled bank (no Python object per hypothesis) covers the bearing-only model; anything it does
    # not implement (moving objects, ranges, negative information) runs the node path below, which is its
    # reference
    if objects is None and rr is None and cfg.p_detect <= 0.0:
        frames = (t, b, inc, qinc, np.asarray(edges, dtype=np.intp))
        return _track_compiled(hypotheses, frames, lm, cfg, seed, ids, progress, desc)
    never = np.full(lm.shape[0], -np.inf)
    nodes = prune([Node(h, 0, -1, never, i) for i, h in enumerate(hypotheses)], cfg)
    out = _Recorder.empty(k_all, len(hypotheses))
    obj: tuple[FloatArray, FloatArray] | None = None
    for f in track(range(edges.size - 1), progress, total=edges.size - 1, desc=desc):
        k0 = int(edges[f])
        nodes = _start_frame(nodes, k0, t, inc, qinc, cfg, seed, out, never)
        if objects is not None:
            obj = _check_objects(objects(k0))
        for k in range(k0, int(edges[f + 1])):
            kids: list[Node] = []
            only = None if ids is None else int(ids[k])
            rk = math.nan if rr is None else float(rr[k])
            for n in nodes:
                if math.isfinite(rk):
                    kids.extend(branch_range(n, float(b[k]), rk, float(t[k]), lm, cfg, log_clutter_r,
                                             log_detect, only))
                else:
                    kids.extend(branch(n, float(b[k]), float(t[k]), lm, cfg, log_clutter, log_detect, only))
                if obj is not None and math.isfinite(rk):
                    kids.extend(branch_objects_range(n, float(b[k]), rk, obj, cfg, log_clutter_r, log_detect))
                elif obj is not None:
                    kids.extend(branch_objects(n, float(b[k]), obj, cfg, log_detect))
            nodes = prune(kids, cfg)
            out.record(k, nodes)
        if cfg.p_detect > 0.0:  # negative information of the frame (`missed_detections`)
            nodes = prune(missed_detections(nodes, lm, cfg), cfg)
            out.record(int(edges[f + 1]) - 1, nodes)
    return out.track()


Bank = tuple[FloatArray, FloatArray, FloatArray, IntArray, IntArray, FloatArray, IntArray]


def _track_compiled(
    hypotheses: list[Hypothesis], frames: tuple[FloatArray, FloatArray, FloatArray, FloatArray, IntArray],
    lm: FloatArray, cfg: MhtConfig,
    seed: SeedFn | None, ids: IntArray | None, progress: Progress | None, desc: str,
) -> MhtTrack:  # fmt: skip
    """`track_mht` without moving objects on the compiled bank (`loc2d.estimation._bearing_mht_kernel`):
    the same steps as the node path (predict at each frame's first event, seed, branch and prune on
    every bearing)."""
    t, b, inc, qinc, edges = frames
    params = bank_params(
        cfg.sigma_bearing, cfg.gate, cfg.fov, cfg.max_range, math.log(cfg.p_clutter / (2.0 * cfg.fov)),
        math.log1p(-cfg.p_clutter), cfg.confirm_window, cfg.merge_threshold, cfg.moment_merge, cfg.per_root,
        cfg.max_hypotheses, cfg.prune_log_ratio, cfg.gain_walk, cfg.estimate_gain, cfg.scale_walk,
        cfg.estimate_scale,
    )  # fmt: skip
    never = np.full(lm.shape[0], -np.inf)
    bank = prune_bank(*_bank_of(hypotheses, never, 0), params)
    out = _Recorder.empty(t.shape[0], len(hypotheses))
    for f in track(range(edges.size - 1), progress, total=edges.size - 1, desc=desc):
        k = int(edges[f])
        mean, cov, lw, _, _, near, root = bank
        dt = float(t[k] - t[k - 1]) if k > 0 else 0.0
        if dt > 0.0 or np.any(inc[k] != 0.0) or np.any(qinc[k] != 0.0):
            predict_bank(mean, cov, np.ascontiguousarray(inc[k]), np.ascontiguousarray(qinc[k]), dt, params)
        n = lw.shape[0]
        bank = (mean, cov, lw, np.zeros(n, dtype=np.int64), np.full(n, -1, dtype=np.int64), near, root)
        extra = [] if seed is None else seed(k, Hypothesis(mean[0].copy(), cov[0].copy(), float(lw[0])),
                                             out.assoc[:k])  # fmt: skip
        if extra:
            out.seeded.append(k)
            fresh = _bank_of(extra, never, out.n_roots)
            out.n_roots += len(extra)
            joined = tuple(np.concatenate([a, c]) for a, c in zip(bank, fresh, strict=True))
            bank = prune_bank(*joined, params)  # type: ignore[call-arg]
        for e in range(k, int(edges[f + 1])):
            only = -2 if ids is None else int(ids[e])
            bank = branch_prune(*bank, float(b[e]), float(t[e]), lm, only, params)
            out.record_bank(e, bank)
    return out.track()


def _bank_of(hyps: list[Hypothesis], never: FloatArray, first_root: int) -> Bank:
    """Hypotheses as a bank of arrays (nothing used in the frame, no association yet)."""
    n = len(hyps)
    return (
        np.array([h.mean for h in hyps], dtype=np.float64).reshape(n, 5),
        np.array([h.cov for h in hyps], dtype=np.float64).reshape(n, 5, 5),
        np.array([h.log_weight for h in hyps], dtype=np.float64),
        np.zeros(n, dtype=np.int64),
        np.full(n, -1, dtype=np.int64),
        np.tile(never, (n, 1)),
        np.arange(first_root, first_root + n, dtype=np.int64),
    )


def _start_frame(
    nodes: list[Node], k: int, t: FloatArray, inc: FloatArray, qinc: FloatArray, cfg: MhtConfig,
    seed: SeedFn | None, out: _Recorder, never: FloatArray,
) -> list[Node]:  # fmt: skip
    """Predict the hypotheses to the first event k of a frame, clear their per-frame landmark masks and
    add the hypotheses the ``seed`` callback asks for."""
    dt = float(t[k] - t[k - 1]) if k > 0 else 0.0
    if dt > 0.0 or np.any(inc[k] != 0.0) or np.any(qinc[k] != 0.0):
        nodes = [Node(predict_hypothesis(n.hyp, inc[k], qinc[k], dt, cfg), 0, -1, n.near, n.root, n.unmapped)
                 for n in nodes]  # fmt: skip
    else:
        nodes = [Node(n.hyp, 0, -1, n.near, n.root, n.unmapped) for n in nodes]
    if seed is not None:
        extra = seed(k, nodes[0].hyp, out.assoc[:k])
        if extra:
            out.seeded.append(k)
            fresh = [Node(h, 0, -1, never, out.n_roots + i) for i, h in enumerate(extra)]
            out.n_roots += len(extra)
            nodes = prune(nodes + fresh, cfg)
    return nodes


@dataclass(eq=False)
class _Recorder:
    """The best hypothesis after each event, collected into an `MhtTrack`."""

    centers: FloatArray
    covs: FloatArray
    gains: FloatArray
    scales: FloatArray
    assoc: IntArray
    n_h: IntArray
    runner: FloatArray
    seeded: list[int]
    n_roots: int

    @classmethod
    def empty(cls, k_all: int, n_roots: int) -> _Recorder:
        return cls(np.zeros((k_all, 3)), np.zeros((k_all, 3, 3)), np.zeros(k_all), np.zeros(k_all),
                   np.full(k_all, -1, dtype=np.intp), np.zeros(k_all, dtype=np.intp), np.full(k_all, -np.inf),
                   [], n_roots)  # fmt: skip

    def record(self, k: int, nodes: list[Node]) -> None:
        rep = nodes[0]
        if len(nodes) > 1:
            self.runner[k] = nodes[1].hyp.log_weight
        best = rep.hyp
        self.centers[k] = best.mean[:3]
        self.covs[k] = best.cov[:3, :3]
        self.gains[k] = best.mean[3]
        self.scales[k] = best.mean[4]
        self.assoc[k] = rep.landmark
        self.n_h[k] = len(nodes)

    def record_bank(self, k: int, bank: Bank) -> None:
        mean, cov, lw, _, lmk, _, _ = bank
        if lw.shape[0] > 1:
            self.runner[k] = lw[1]
        self.centers[k] = mean[0, :3]
        self.covs[k] = cov[0, :3, :3]
        self.gains[k] = mean[0, 3]
        self.scales[k] = mean[0, 4]
        self.assoc[k] = lmk[0]
        self.n_h[k] = lw.shape[0]

    def track(self) -> MhtTrack:
        return MhtTrack(self.centers, self.covs, self.gains, self.scales, self.assoc, self.n_h, self.runner,
                        np.array(self.seeded, dtype=np.intp))  # fmt: skip
