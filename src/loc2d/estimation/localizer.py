"""A streaming line-map localizer: odometry and scans in, one estimate per scan out.

`Localizer` wraps the line EKF of Teslić et al. 2010 (`loc2d.estimation.line_ekf`: prediction eq. (2),
correction eqs. (4)–(8)) for a live loop or a ROS node: raw odometry poses arrive through
`Localizer.add_odometry` (any number between two scans), scans through `Localizer.add_scan`, which
predicts through the odometry increments received since the previous scan, extracts the scan's
lines, matches them to the map and corrects. Nothing reads ahead: an estimate depends only on what
was added before it. The batch log pipeline (`loc2d.experiments.logs.localize`) is this loop over a
log's records, so a log gives the same poses whether it is run in batch or call by call.

Frames: the odometry poses are the robot in the odometry frame (only their increments are used); the
estimate is the robot in the map frame.

Start and integrity (`loc2d.estimation.line_tracker.LineTracker`): with an initial pose the filter
tracks from it; without one it searches the map for the pose (`LocalizeConfig.start` = ``global``:
`loc2d.estimation.global_lines`, a hypothesis bank, status ``initializing`` or ``ambiguous`` until
one wins), or takes the map frame to be the odometry frame (``odometry``). Every tracked scan's
status and protection radius come from the integrity monitor (`loc2d.estimation.line_integrity`);
a failure held for a while starts a global search in the background, which also recovers a
kidnapped robot.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import InputError
from loc2d.estimation.ekf import Gaussian
from loc2d.estimation.global_lines_window import hypothesizer
from loc2d.estimation.line_ekf import LineEkfModel, extract
from loc2d.estimation.line_integrity import LineMonitor
from loc2d.estimation.line_matching import Correction
from loc2d.estimation.line_tracker import LineTracker, TrackerStep
from loc2d.estimation.localizer_config import LocalizeConfig, LocalizerStatus, StampPolicy, StartMode
from loc2d.maps.linemap import LineMap
from loc2d.sensors.odometry import IncrementNoise, PoseIncrement

__all__ = ["Estimate", "Localizer", "LocalizerStatus"]


class Estimate(NamedTuple):
    """The localizer's answer to one scan (an immutable value; arrays are read-only).

    Attributes
    ----------
    stamp : float
        The scan's stamp [s], as given.
    pose : ndarray, shape (3,)
        Posterior mean, robot in the map frame ``[x, y, heading]``.
    cov : ndarray, shape (3, 3)
        Posterior covariance.
    status : str
        A `LocalizerStatus` word: ``tracking``, or ``lost`` when the largest position σ exceeds
        `LocalizeConfig.lost_sigma`.
    n_lines : int
        Lines extracted from the scan.
    n_matched : int
        Lines matched to the map and fused.
    matches : ndarray of int, shape (n_lines,)
        The map segment each extracted line matched, −1 when unmatched
        (`loc2d.estimation.line_ekf.Correction.matches`).
    nis : float
        Normalised innovation squared of the update (``2 · n_matched`` dof; 0 when nothing matched).
    protection_m : float
        Bound on the position error at the monitor's integrity risk while ``tracking`` (inf otherwise).
    explained : float
        Share of the scan's returned beams that the map explains at the pose (NaN when not computed).
    has_pose : bool
        False before the first hypothesis of a global start (pose and cov then mean nothing).
    """

    stamp: float
    pose: FloatArray
    cov: FloatArray
    status: str
    n_lines: int
    n_matched: int
    matches: IntArray
    nis: float
    protection_m: float = math.inf
    explained: float = math.nan
    has_pose: bool = True

    @property
    def sigma_position(self) -> float:
        """sqrt of the largest eigenvalue of the position covariance [m]."""
        return _sigma_position(self.cov)

    def matched_segments(self) -> IntArray:
        """The map segments the scan's lines matched, (n_matched,)."""
        return self.matches[self.matches >= 0]


def _sigma_position(cov: FloatArray) -> float:
    """sqrt(λ_max) of the 2×2 position block of ``cov`` (3, 3), in closed form."""
    a, b, c = float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])
    lam = 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)
    return math.sqrt(max(lam, 0.0))


def _wrap(a: float) -> float:
    """`wrap_angle` of one float, bit for bit: Python's float ``%`` is numpy's ``np.mod`` (fmod, then
    the divisor's sign), and the rest is the same two operations (no array round trip)."""
    w = (float(a) + math.pi) % _TWO_PI - math.pi
    return w - _TWO_PI if w >= math.pi else w


_TWO_PI = 2.0 * math.pi


def _increment_terms(
    odom_a: FloatArray, odom_b: FloatArray, noise: IncrementNoise
) -> tuple[float, float, float, FloatArray]:
    """``(dx, dy, dθ, cov)``: the increment ``Δ = (⊖a) ⊕ b`` from odometry pose ``odom_a`` (3,) to
    ``odom_b`` (3,) and its covariance (3, 3) under ``noise``, with the floating-point operations of
    `PoseIncrement.from_odometry_poses` (`increment_from_poses`, `increment_covariance`) in their
    order, on scalars (bit-equal, tested)."""
    ca, sa = np.cos(odom_a[2]), np.sin(odom_a[2])  # Δ = (⊖a) ⊕ b
    ix = -ca * odom_a[0] - sa * odom_a[1]
    iy = sa * odom_a[0] - ca * odom_a[1]
    ith = _wrap(-odom_a[2])
    cb, sb = np.cos(ith), np.sin(ith)
    dx = ix + cb * odom_b[0] - sb * odom_b[1]
    dy = iy + sb * odom_b[0] + cb * odom_b[1]
    dth = _wrap(ith + odom_b[2])
    dist = np.hypot(dx, dy)  # the increment's covariance (proportional model)
    st = noise.sigma_trans_per_m * dist + noise.sigma_trans_floor
    sr = noise.sigma_rot_per_rad * np.abs(dth) + noise.sigma_rot_per_m * dist + noise.sigma_rot_floor
    cov_inc = np.zeros((3, 3))
    cov_inc[0, 0] = cov_inc[1, 1] = st**2  # pow, as the model squares (x * x can differ by 1 ulp)
    cov_inc[2, 2] = sr**2
    return dx, dy, dth, cov_inc


def _predict_increment(
    belief: Gaussian, odom_a: FloatArray, odom_b: FloatArray, noise: IncrementNoise
) -> Gaussian:
    """Teslić eq. (2) through the odometry increment from pose ``odom_a`` (3,) to ``odom_b`` (3,).

    The same floating-point operations, in the same order, as
    ``predict_odometry(belief, PoseIncrement.from_odometry_poses(odom_a, odom_b, noise))``
    (`loc2d.sensors.odometry.increment_from_poses`, `increment_covariance`, `predict_increment`,
    `loc2d.estimation.ekf.predict`), so the results are bit-equal (tested), on scalars and without
    the per-call shape and positive-definiteness checks (``add_odometry`` validated the poses; the
    correction kernel checks the belief): 5× faster per scan.
    """
    return _predict_terms(belief, *_increment_terms(odom_a, odom_b, noise))


def _predict_terms(belief: Gaussian, dx: float, dy: float, dth: float, cov_inc: FloatArray) -> Gaussian:
    """``belief ⊕ Δ`` for the increment ``Δ = (dx, dy, dθ)`` with covariance ``cov_inc`` (3, 3)
    (`_increment_terms`): `predict_increment` and `ekf.predict`, operation for operation."""
    x, p0 = belief.mean, belief.cov
    c, s = np.cos(x[2]), np.sin(x[2])  # x ⊕ Δ and its Jacobians
    jac_x = np.eye(3)
    jac_x[0, 2] = -s * dx - c * dy
    jac_x[1, 2] = c * dx - s * dy
    jac_d = np.zeros((3, 3))
    jac_d[0, 0] = jac_d[1, 1] = c
    jac_d[0, 1] = -s
    jac_d[1, 0] = s
    jac_d[2, 2] = 1.0
    mean = np.array([x[0] + c * dx - s * dy, x[1] + s * dx + c * dy, _wrap(x[2] + dth)])
    p = jac_x @ p0 @ jac_x.T + jac_d @ cov_inc @ jac_d.T
    return Gaussian(mean, 0.5 * (p + p.T))


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.setflags(write=False)
    return v


def _stamp(stamp: float, what: str) -> float:
    try:
        t = float(stamp)
    except (TypeError, ValueError):
        raise InputError(f"{what}: stamp must be a number, got {stamp!r}") from None
    if not math.isfinite(t):
        raise InputError(f"{what}: stamp must be finite, got {t}")
    return t


def _pose(pose: ArrayLike, what: str) -> FloatArray:
    p = np.array(pose, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InputError(f"{what} must be 3 finite numbers [x, y, heading], got shape {p.shape}")
    return p


def _cov(cov: ArrayLike, what: str) -> FloatArray:
    p = np.array(cov, dtype=np.float64)
    if p.shape != (3, 3) or not np.all(np.isfinite(p)) or not np.allclose(p, p.T):
        raise InputError(f"{what} must be a finite symmetric (3, 3) matrix, got shape {p.shape}")
    try:
        np.linalg.cholesky(p)
    except np.linalg.LinAlgError:
        raise InputError(f"{what} must be positive definite") from None
    return p


class Localizer:
    """Line-EKF localization against ``line_map``, fed one odometry pose and one scan at a time.

    Parameters
    ----------
    line_map : LineMap
        The map (at least one segment).
    config : LocalizeConfig
        Extraction, filter, odometry noise, initial σ, the ``lost`` rule, the stamp policy.
    initial_pose : (3,) or None
        The robot in the map at the first odometry pose (or the first scan, when no odometry came
        before it). None: the map frame is the odometry frame, the belief starts at the odometry
        pose at the first scan (at the origin without odometry).
    initial_cov : (3, 3) or None
        Its covariance (default: diag(σxy0², σxy0², σheading0²) of the config).
    mounting_pose : (3,) or None
        The laser in the robot frame (default: ``config.mounting_pose``).

    Odometry that arrives between two scans is applied as consecutive increments (`PoseIncrement`
    with ``config.odometry`` noise, Teslić eq. (2)) at the next scan; a scan without odometry since
    the previous one is not predicted. The first odometry pose only anchors the increments (no
    motion is known before it).
    """

    def __init__(
        self,
        line_map: LineMap,
        config: LocalizeConfig | None = None,
        *,
        initial_pose: ArrayLike | None = None,
        initial_cov: ArrayLike | None = None,
        mounting_pose: ArrayLike | None = None,
    ) -> None:
        if not isinstance(line_map, LineMap):
            raise InputError(f"Localizer: line_map must be a LineMap, got {type(line_map).__name__}")
        if len(line_map) == 0:
            raise InputError("Localizer: the map has no segments")
        self.config = config if config is not None else LocalizeConfig()
        if not isinstance(self.config, LocalizeConfig):
            raise InputError(f"Localizer: config must be a LocalizeConfig, got {type(config).__name__}")
        cfg = self.config
        self.line_map = line_map
        mount = cfg.mounting_pose if mounting_pose is None else mounting_pose
        self.mounting_pose = _pose(mount, "Localizer: mounting_pose")
        self._cov0 = np.diag([cfg.sigma_xy0**2, cfg.sigma_xy0**2, cfg.sigma_heading0**2])
        self._models: dict[float, LineEkfModel] = {}
        self._belief: Gaussian | None = None
        self._start_cov = self._cov0
        self._anchor: FloatArray | None = None  # the odometry pose the belief was last predicted to
        self._pending: list[FloatArray] = []  # odometry poses since then, in arrival order
        self._last_scan_stamp = -math.inf
        self._last_odometry_stamp = -math.inf
        self.n_scans = 0
        self.n_odometry = 0
        self.backward_stamps = 0
        self.last_correction: Correction | None = None
        self.last_step: TrackerStep | None = None
        self._tracker: LineTracker | None = None
        self.reset(initial_pose, initial_cov)

    # ------------------------------------------------------------------------------------ state
    @property
    def belief(self) -> Gaussian | None:
        """The current belief (robot in the map; None until the first scan without an initial pose)."""
        return self._belief

    def reset(self, pose: ArrayLike | None = None, cov: ArrayLike | None = None) -> None:
        """Restart the filter at ``pose`` (3,) with ``cov`` (3, 3) (default: the config's initial σ).

        ``pose`` is the robot in the map now, at the latest odometry pose received; odometry not yet
        used by a scan is dropped. None: start again without a pose (`LocalizeConfig.start`: a global
        search, or the odometry pose at the next scan with ``cov``).
        """
        c = self._cov0 if cov is None else _cov(cov, "Localizer.reset: cov")
        self._start_cov = c
        self._belief = None if pose is None else Gaussian(_pose(pose, "Localizer.reset: pose"), c)
        if self._tracker is not None:
            self._tracker.reset(self._belief)
            self._started = self._belief is not None or self.config.start is StartMode.GLOBAL
        else:
            self._started = False
        if self._pending:
            self._anchor = self._pending[-1]
            self._pending = []

    # ------------------------------------------------------------------------------------ input
    def _backwards(self, t: float, last: float, what: str) -> bool:
        """Whether ``t`` is before ``last`` (raises under `StampPolicy.ERROR`)."""
        if t < last:
            if self.config.backward_stamps is StampPolicy.ERROR:
                raise InputError(f"{what}: stamp {t!r} is before the previous one ({last!r})")
            return True
        return False

    def add_odometry(self, stamp: float, pose_odometry: ArrayLike) -> None:
        """Add a raw odometry pose (3,) (the robot in the odometry frame) at ``stamp`` [s]."""
        t = _stamp(stamp, "add_odometry")
        p = _pose(pose_odometry, "add_odometry: pose_odometry")
        self.backward_stamps += self._backwards(t, self._last_odometry_stamp, "add_odometry")
        self._last_odometry_stamp = t
        self.n_odometry += 1
        if self._anchor is None:
            self._anchor = p
        else:
            self._pending.append(p)

    def _model(self, max_range: float) -> LineEkfModel:
        """The line-EKF model for a scanner of range ``max_range`` (built once per range)."""
        model = self._models.get(max_range)
        if model is None:
            from dataclasses import replace

            cfg = self.config
            ext = cfg.extraction
            pipeline = replace(cfg.filter.extraction, method=ext.method, segmentation=ext.segmentation)
            model = LineEkfModel.create(
                self.line_map,
                mounting_pose=self.mounting_pose,
                sigma_d=ext.sigma_d or 0.0,
                sigma_theta=ext.sigma_theta or 0.0,
                max_range=max_range,
                config=replace(cfg.filter, extraction=pipeline),
            )
            self._models[max_range] = model
        return model

    def _start_belief(self, odometry: FloatArray | None) -> Gaussian:
        """The belief at the first scan without a pose: the odometry pose ``odometry`` (3,) (the origin
        without odometry) with the start covariance, the map frame taken as the odometry frame.
        (A global start from the scan's lines replaces this.)"""
        x0 = np.zeros(3) if odometry is None else np.array(odometry, dtype=np.float64)
        return Gaussian(x0, self._start_cov)

    def add_scan(
        self, stamp: float, ranges: ArrayLike, angles: ArrayLike, *, max_range: float = math.inf
    ) -> Estimate:
        """Localize with one scan: predict through the odometry since the previous scan, correct.

        ``ranges``, ``angles`` (n,) [m], [rad] are the scan in the sensor frame; readings
        ``>= max_range`` are no-return beams (set to ``inf``), and NaN, inf or non-positive ranges are
        dropped by the extraction, as in the batch pipeline. Returns the `Estimate` after the scan.
        """
        t = _stamp(stamp, "add_scan")
        r = np.asarray(ranges, dtype=np.float64)
        a = np.asarray(angles, dtype=np.float64)
        if r.ndim != 1 or a.shape != r.shape:
            raise InputError(
                f"add_scan: ranges and angles must be 1-D of one length, got shapes {r.shape}, {a.shape}"
            )
        mr = float(max_range)
        if not mr > 0:
            raise InputError(f"add_scan: max_range must be positive, got {max_range!r}")
        if math.isfinite(mr):
            r = np.where(r >= mr, np.inf, r)
        backwards = self._backwards(t, self._last_scan_stamp, "add_scan")
        model = self._model(mr)
        lines = extract(model, r, a)  # before the prediction: a scan it rejects leaves the state as it was
        tracker = self._tracker_for(model)
        predict, increment = self._motion()
        if not self._started:  # the first scan without a global start: the odometry frame is the map's
            tracker.reset(self._start_belief(self._anchor))
            self._started = True
            predict, increment = (lambda g: g), None
        st = tracker.step(t, increment, lines, r, a, predict=predict)
        self.backward_stamps += backwards
        self._last_scan_stamp = t
        self.n_scans += 1
        self.last_step = st
        self.last_correction = st.correction
        self._belief = belief = st.belief
        corr = st.correction
        if belief is None:
            return Estimate(t, _readonly(np.zeros(3)), _readonly(np.diag([1e12, 1e12, 1e12])), st.status,
                            st.n_lines, 0, _readonly(np.full(len(lines), -1, dtype=np.intp)), 0.0,
                            math.inf, math.nan, False)  # fmt: skip
        matches = corr.matches if corr is not None else np.full(len(lines), -1, dtype=np.intp)
        return Estimate(
            t, _readonly(belief.mean), _readonly(belief.cov), self._status(belief, st.status),
            len(matches), st.n_matched, _readonly(matches), corr.nis if corr is not None else 0.0,
            st.protection_m, st.explained, True,
        )  # fmt: skip

    def _tracker_for(self, model: LineEkfModel) -> LineTracker:
        """The tracker (built at the first scan; a scanner of another range swaps in its model)."""
        tr = self._tracker
        cfg = self.config
        if tr is None:
            entry = None if cfg.integrity_entry is None else LineMonitor(cfg.integrity_entry)
            tr = LineTracker(model, hypothesizer(model, cfg.global_search), LineMonitor(cfg.integrity),
                             cfg.tracker, entry_monitor=entry)  # fmt: skip
            tr.reset(self._belief)
            self._tracker = tr
            self._started = self._belief is not None or cfg.start is StartMode.GLOBAL
        elif tr.model is not model:
            tr.model, tr.hypothesize = model, hypothesizer(model, cfg.global_search)
        return tr

    def _motion(self) -> tuple[Callable[[Gaussian], Gaussian], PoseIncrement | None]:
        """Consume the pending odometry: a function predicting any belief through it (bit-equal to
        the line EKF's `predict_odometry`, `_predict_increment`), and the whole increment (for the
        global search's window of scans; None without motion)."""
        anchor, pending = self._anchor, self._pending
        noise = self.config.odometry
        if pending:
            self._anchor = pending[-1]
            self._pending = []

        if anchor is not None and len(pending) == 1:  # one odometry pose since the last scan
            terms = _increment_terms(anchor, pending[0], noise)
            inc = PoseIncrement(np.array(terms[:3]), terms[3])
            return (lambda g: _predict_terms(g, *terms)), inc

        def predict(g: Gaussian) -> Gaussian:
            a = anchor
            for p in pending:
                if a is not None:
                    g = _predict_increment(g, a, p, noise)
                a = p
            return g

        whole = None
        if anchor is not None and pending:
            whole = PoseIncrement.from_odometry_poses(anchor, pending[-1], noise)
        return predict, whole

    def _status(self, belief: Gaussian, status: str) -> str:
        """The scan's status word: the tracker's (integrity monitor, bank), and ``lost`` whenever the
        position σ exceeds `LocalizeConfig.lost_sigma`."""
        if _sigma_position(belief.cov) > self.config.lost_sigma:
            return LocalizerStatus.LOST
        return status
